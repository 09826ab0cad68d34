from evaluation import studies

TINY = "--steps-per-env 4 --actor-hidden 16 --critic-hidden 16 --threads 1"


def test_plan_run_and_plot_small_studies(tmp_path, capsys):
    logdir = tmp_path / "studies"
    for study, extra in (("algorithms", ["--algos", "ppo,eco"]), ("threshold", ["--thresholds", "40,80"])):
        rc = studies.main(["plan", study, "--logdir", str(logdir), "--seeds", "0,1", "--iterations", "2",
                           "--num-envs", "8", "--extra", TINY, *extra, "--run", "--jobs", "2"])
        assert rc == 0
    printed = capsys.readouterr().out
    assert printed.count("python -m controllers.eco_policy.train") == 8
    assert (logdir / "algorithms" / "eco" / "seed1" / "progress.csv").exists()
    (logdir / "lambda-lr" / "lr0.1").mkdir(parents=True)  # a planned study with no finished run yet
    assert studies.main(["plot", str(logdir), "--out", str(tmp_path / "fig")]) == 0
    out = capsys.readouterr().out
    assert "skipped" in out
    for name in ("study_algorithms.png", "study_threshold.png", "study_threshold_search.png"):
        assert (tmp_path / "fig" / name).stat().st_size > 0
