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
    import json

    for label, joules in (("b40J", 40.0), ("b80J", 80.0)):  # each run trained with its own threshold
        cfg = json.loads((logdir / "threshold" / label / "seed0" / "config.json").read_text())
        assert cfg["algo"]["energy_limit_w"] == joules / cfg["env"]["episode_length_s"]
    data = studies.collect(logdir / "algorithms")
    assert sorted(data) == ["eco", "ppo"] and len(data["eco"]) == 2
    assert "energy_limit_w" not in data["ppo"][0] and "energy_limit_w" in data["eco"][0]  # PPO has a penalty
    x, mean, std = studies.mean_std(data["eco"], "energy_cost_w")
    assert list(x) == [1.0, 2.0] and (std >= 0).all()
    eco_runs = [f"eco={logdir / 'algorithms' / 'eco' / f'seed{k}'}" for k in (0, 1)]
    assert studies.main(["runs", *eco_runs, f"ppo={logdir / 'algorithms' / 'ppo' / 'seed0'}",
                         "--out", str(tmp_path / "eco_vs_ppo.png")]) == 0
    assert (tmp_path / "eco_vs_ppo.png").stat().st_size > 0
    assert studies.main(["runs", "no-equals-sign", "--out", str(tmp_path / "x.png")]) == 2


def test_harness_of_a_study_tabulates_and_plots_each_run(tmp_path, capsys):
    logdir = tmp_path / "studies"
    assert studies.main(["plan", "threshold", "--logdir", str(logdir), "--seeds", "0", "--iterations", "1",
                         "--num-envs", "8", "--thresholds", "40,80", "--extra", TINY + " --no-curriculum", "--run"]) == 0
    out = tmp_path / "h"
    assert studies.main(["harness", str(logdir / "threshold"), "--speeds", "0.1", "--runs", "1", "--duration", "1", "--warmup", "0.5",
                         "--jobs", "1", "--out", str(out)]) == 0
    table = (out / "table.md").read_text()
    assert table.index("| b40J |") < table.index("| b80J |") and "0.10 m/s: falls, speed, power W" in table
    assert (out / "harness_threshold.png").stat().st_size > 0
    assert studies.label_value("energy-coef", "mu0.03") == 0.03 and studies.label_value("threshold", "b60J") == 60
    assert studies.main(["harness", str(tmp_path)]) == 2
