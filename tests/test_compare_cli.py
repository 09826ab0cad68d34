import json
import math

import pytest

from evaluation import compare

FIELDS = {"controller", "speed_cmd_mps", "run", "seed", "fell", "duration_s", "speed_mean_mps", "speed_error_mps",
          "power_mean_w", "positive_power_w", "electrical_power_w", "electrical_regen_power_w", "energy_j",
          "body_height_mean_m", "body_height_std_m", "cost_of_transport", "electrical_power_low_w", "electrical_power_high_w",
          "electrical_regen_power_low_w", "electrical_regen_power_high_w"}


def test_compare_stand_and_zero(tmp_path, capsys):
    out = tmp_path / "cmp"
    rc = compare.main(["--controllers", "stand,zero", "--speeds", "0.0", "--runs", "2", "--duration", "3",
                       "--warmup", "1", "--seed", "0", "--out", str(out), "--jobs", "2"])
    assert rc == 0
    records = json.loads((out / "summary.json").read_text())["runs"]
    assert len(records) == 4 and all(FIELDS <= set(r) for r in records)
    by = {(r["controller"], r["run"]): r for r in records}
    assert not by["stand", 0]["fell"] and by["zero", 0]["fell"]
    assert by["stand", 1]["seed"] == 1
    assert (out / "summary.csv").read_text().startswith("controller,speed_cmd_mps,run,seed,fell")
    assert {"positive_power_w", "electrical_power_w", "electrical_regen_power_w"} <= set(
        (out / "summary.csv").read_text().splitlines()[0].split(","))
    stats_head = (out / "stats.csv").read_text().splitlines()[0].split(",")
    assert {"positive_power_w_mean", "electrical_power_w_ci95", "electrical_regen_power_w_mean",
            "electrical_power_low_w_mean", "electrical_regen_power_high_w_ci95"} <= set(stats_head)
    stand = by["stand", 0]
    assert stand["electrical_regen_power_w"] <= stand["electrical_power_w"] and stand["positive_power_w"] <= stand["power_mean_w"]
    # standing: copper losses dominate, so the band orders the electrical power as it orders R
    assert stand["electrical_power_low_w"] < stand["electrical_power_w"] < stand["electrical_power_high_w"]
    report = (out / "report.md").read_text()
    assert "## Energy models" in report and "R / k_t^2" in report and (out / "energy_models.png").exists()
    assert "P_el low c [W]" in report and "high R = 0.6 ohm (c = 4.90 W/(N m)^2)" in report  # the band, explained
    assert "stand" in capsys.readouterr().out

    # a second call with the same --out resumes: nothing is re-run
    rc = compare.main(["--controllers", "stand,zero", "--speeds", "0.0", "--runs", "2", "--duration", "3",
                       "--warmup", "1", "--out", str(out)])
    assert rc == 0 and "resuming: 4 of 4" in capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [
    (["--controllers", "nope"], "unknown controller 'nope'"),
    (["--controllers", "stand", "--duration", "-2"], "--duration must be a positive"),
    (["--controllers", "stand", "--out", "/no/such/parent/out"], "create it first"),
    (["--controllers", "stand", "--speeds", "fast"], "--speeds: must be comma-separated numbers"),
])
def test_bad_input_gives_one_line_error(argv, message, capsys):
    assert compare.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_compare_writes_a_clip_per_controller_into_the_report(tmp_path):
    out = tmp_path / "clips"
    assert compare.main(["--controllers", "stand", "--speeds", "0.0", "--runs", "1", "--duration", "1.0", "--warmup", "0.5",
                 "--jobs", "1", "--videos", "--out", str(out)]) == 0
    assert (out / "video_stand.gif").stat().st_size > 0
    assert "video_stand.gif" in (out / "report.md").read_text()
    assert (out / "speed_tracking.png").exists()


ECO = "controllers/eco_policy/checkpoints/eco/v0.30/checkpoint.pt"
PPO = "controllers/eco_policy/checkpoints/ppo/v0.30/checkpoint.pt"


@pytest.mark.parametrize("controllers, message", [
    ("eco,eco", "label 'eco' is given twice"),
    (f"eco,eco={PPO}", f"label 'eco' names both 'eco' and 'eco={PPO}'"),
    (f"a={ECO},a={PPO}", "label 'a' names both"),
    ("eco,a=missing.pt", "checkpoint missing.pt of 'a' does not exist"),
])
def test_label_collisions_and_missing_checkpoints_are_one_line_errors(controllers, message, capsys, tmp_path):
    assert compare.main(["--controllers", controllers, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_ci95_is_the_t_interval_of_the_mean():
    # mean 3, sample std sqrt(2.5), t(0.975, 4) = 2.776445: half-width 2.776445 * sqrt(2.5 / 5)
    assert compare.ci95_half_width([1, 2, 3, 4, 5]) == pytest.approx(1.9632432, rel=1e-6)
    assert compare.ci95_half_width([1.0, 3.0]) == pytest.approx(12.706205, rel=1e-6)  # t(0.975, 1) * 1
    assert compare.ci95_half_width([2.0, 2.0, 2.0]) == 0.0
    assert math.isnan(compare.ci95_half_width([1.0])) and math.isnan(compare.ci95_half_width([]))
    assert compare.ci95_half_width([1, 2, 3, 4, 5, None, float("nan")]) == pytest.approx(1.9632432, rel=1e-6)


def test_welch_test_matches_the_textbook_formula():
    # means 3 and 6, variances 2.5 and 10, n 5 and 5: t = 3 / sqrt(2.5 / 5 + 10 / 5) = 1.897367,
    # Welch-Satterthwaite df = 2.5^2 / (0.5^2 / 4 + 2^2 / 4) = 5.882353, two-sided p = 0.10753
    w = compare.welch_test([1, 2, 3, 4, 5], [2, 4, 6, 8, 10])
    assert (w.n_a, w.n_b, w.mean_a, w.mean_b, w.diff) == (5, 5, 3.0, 6.0, 3.0)
    assert w.t == pytest.approx(1.8973666, rel=1e-6) and w.df == pytest.approx(5.8823529, rel=1e-6)
    assert w.p == pytest.approx(0.1075312, rel=1e-5) and w.significant is False
    far = compare.welch_test([1.0, 1.1, 0.9, 1.05], [2.0, 2.1, 1.9, 2.05])
    assert far.p < 1e-4 and far.significant is True and far.t > 0
    assert compare.welch_test([1.0], [2.0, 3.0]).significant is None  # fewer than 2 runs
    assert compare.welch_test([1.0, 1.0], [2.0, 2.0]).significant is None  # no spread


def test_stats_per_group_and_pairs():
    runs = [dict(controller=c, speed_cmd_mps=0.1, run=i, fell=False, failed=False, power_mean_w=p, speed_mean_mps=0.1)
            for c, ps in (("a", [1, 2, 3, 4, 5]), ("b", [2, 4, 6, 8, 10])) for i, p in enumerate(ps)]
    runs.append(dict(controller="b", speed_cmd_mps=0.1, run=5, fell=True, failed=False, power_mean_w=99.0))
    groups = {g["controller"]: g for g in compare.aggregate(runs)}
    assert groups["a"]["power_mean_w_ci95"] == pytest.approx(1.9632432, rel=1e-6)
    assert groups["b"]["power_mean_w_n"] == 5 and groups["b"]["falls"] == 1 and groups["b"]["power_mean_w_mean"] == 6.0
    assert all(f"{m}_ci95" in groups["a"] for m in compare.STAT_METRICS)
    pairs = {r["metric"]: r for r in compare.pairwise(runs, ["b", "a"])}
    assert pairs["power_mean_w"]["a"] == "b" and pairs["power_mean_w"]["diff"] == -3.0
    assert pairs["power_mean_w"]["p"] == pytest.approx(0.1075312, rel=1e-5) and pairs["speed_mean_mps"]["significant"] is None
    assert "NOT SIGNIFICANT" in compare.format_pairwise(list(pairs.values()))


def test_the_condition_is_in_the_trial_identity_and_nominal_trials_of_the_old_initial_state_rerun():
    from evaluation.trials import TrialSpec, VariedCondition

    nominal = TrialSpec(controller="stand", speed_cmd_mps=0.1, run=1, seed=1, duration_s=2.0, fingerprint="f")
    # the keys before the initial state's perturbation (issue 43): such stored results run again
    assert nominal.key != "c713f6204371c061" and nominal.settings_key != "c9c4914b558b8653"
    cond = VariedCondition()
    varied = [TrialSpec(controller="stand", speed_cmd_mps=0.1, run=r, seed=r, duration_s=12.0, fingerprint="f",
                        pushes=cond.pushes(r, 2.0, 12.0), condition=cond.identity()) for r in range(3)]
    assert cond.pushes(1, 2.0, 12.0) == varied[1].pushes and varied[0].pushes != varied[1].pushes
    assert len({s.settings_key for s in varied}) == 1  # one request, whatever each run's pushes
    plain = TrialSpec(controller="stand", speed_cmd_mps=0.1, run=0, seed=0, duration_s=12.0, fingerprint="f")
    assert varied[0].key != plain.key and varied[0].settings_key != plain.settings_key
    other = VariedCondition(push_force_n=(5.0, 15.0))
    assert TrialSpec(**{**varied[0].__dict__, "condition": other.identity()}).settings_key != varied[0].settings_key
    for p in varied[0].pushes:
        assert 3.0 <= p.force_n <= 8.0 and p.duration_s == 0.1 and 2.5 <= p.at_s <= 12.0 - 0.1 and p.trigger == "time"
    gaps = [b.at_s - a.at_s for a, b in zip(varied[0].pushes, varied[0].pushes[1:])]
    assert len(varied[0].pushes) >= 2 and all(3.0 - 1e-9 <= g <= 5.0 + 1e-9 for g in gaps)


def test_labels_of_stored_trials_never_merge_two_controllers():
    recs = [dict(controller=c, run=0) for c in ("eco", "a=x.pt", "a=y.pt", "b=z.pt", "b=w.pt")]
    out = compare.labelled(recs, ["eco", "a=y.pt"])
    assert [(r["controller"], r["controller_spec"]) for r in out] == [("eco", "eco"), ("a", "a=y.pt")]


def test_estimate_counts_each_controller_at_its_speed():
    from evaluation.trials import TrialSpec

    specs = [TrialSpec(controller=c, speed_cmd_mps=0.1, run=r, seed=r, duration_s=12.0) for r in range(10) for c in ("mpc", "eco")]
    mpc, eco = 12.0 / compare.REAL_TIME_FACTOR["mpc"], 12.0 / compare.REAL_TIME_FACTOR["policy"]
    assert compare.estimate_s(specs, 2) == pytest.approx(compare.WORKER_START_S + 10 * (mpc + eco) / 2)
    assert "about" in compare.estimate_text(specs, 2) and "20 runs of 12 s on 2 workers" in compare.estimate_text(specs, 2)


def test_a_labelled_checkpoint_and_the_condition_in_the_outputs(tmp_path, capsys):
    out = tmp_path / "lab"
    argv = ["--controllers", f"stand,my eco={ECO}", "--speeds", "0.1", "--runs", "2", "--duration", "2.5", "--warmup", "0.5",
            "--jobs", "1", "--out", str(out)]
    assert compare.main(argv) == 0
    assert "estimate: about" in capsys.readouterr().err
    records = json.loads((out / "summary.json").read_text())["runs"]
    assert {r["controller"] for r in records} == {"stand", "my eco"} and {r["condition"] for r in records} == {"varied"}
    assert all(r["pushes"] for r in records) and {r["controller_spec"] for r in records} == {"stand", f"my eco={ECO}"}
    push_of = {(r["controller"], r["run"]): r["pushes"] for r in records}
    assert push_of["stand", 0] == push_of["my eco", 0] != push_of["stand", 1]  # the same pushes for every controller
    st = json.loads((out / "summary.json").read_text())
    assert st["condition"]["name"] == "varied" and "Welch" in st["test"]
    assert {"power_mean_w_ci95", "speed_mean_mps_ci95"} <= set(st["groups"][0])
    assert len(st["pairwise"]) == len(compare.PAIRWISE_METRICS)  # one pair of controllers at one speed
    assert "power_mean_w_ci95" in (out / "stats.csv").read_text().splitlines()[0]
    report = (out / "report.md").read_text()
    assert f"`my eco`: the eco policy in `{ECO}`" in report and "Condition `varied`" in report and "Welch" in report
    assert "my eco" in (out / "summary.csv").read_text()

    # the other condition in the same folder: measured again, never mixed with the varied runs
    assert compare.main([*argv, "--condition", "nominal"]) == 0
    assert "other settings" in capsys.readouterr().err
    records = json.loads((out / "summary.json").read_text())["runs"]
    assert len(records) == 4 and {r["condition"] for r in records} == {"nominal"} and not any(r["pushes"] for r in records)
    assert "Condition `nominal`" in (out / "report.md").read_text()


def test_every_push_of_a_varied_schedule_reaches_the_robot():
    from evaluation.trials import TrialSpec, VariedCondition, run_trial

    cond = VariedCondition()
    pushes = cond.pushes(4, 1.0, 9.0)
    assert len(pushes) >= 2
    trial = lambda p: run_trial(TrialSpec(controller="stand", speed_cmd_mps=0.0, run=0, seed=4, duration_s=9.0,
                                          warmup_s=1.0, pushes=p, condition=cond.identity()))
    record, first_only = trial(pushes), trial(pushes[:1])
    assert not record["fell"] and record["condition"] == "varied"
    assert record["push_start_s"] == pytest.approx([p.at_s for p in pushes], abs=1.5e-3)
    assert record["lateral_speed_mean_mps"] != first_only["lateral_speed_mean_mps"]  # the later pushes act too


def test_power_ratios_against_a_reference_controller():
    groups = [dict(controller=c, speed_cmd_mps=v, power_mean_w_mean=p)
              for c, v, p in (("eco", 0.1, 2.0), ("eco", 0.2, 4.0), ("mpc", 0.1, 8.0), ("mpc", 0.2, 10.0), ("ppo", 0.1, 3.0))]
    rows = compare.power_ratios(groups, "eco")
    assert {(r["controller"], r["speed_cmd_mps"]): r["power_ratio"] for r in rows} == {
        ("mpc", 0.1): 4.0, ("mpc", 0.2): 2.5, ("ppo", 0.1): 1.5}
    table = compare.format_ratios(rows)
    assert "power / eco" in table and "4.00" in table and "-" in table.splitlines()[-1]
    assert compare.power_ratios(groups, "student") == []


def test_the_ratio_table_has_one_row_per_energy_model():
    models = [m for m, _ in compare.ENERGY_MODELS]
    assert {"electrical_power_low_w", "electrical_power_high_w", "electrical_regen_power_low_w"} <= set(models)  # the band
    groups = [dict(controller=c, speed_cmd_mps=0.15, **{f"{m}_mean": p * (1 + i) for i, m in enumerate(models)})
              for c, p in (("eco", 2.0), ("ppo", 4.0), ("mpc", 9.0))]
    groups[1]["electrical_power_w_mean"] = 0.9 * groups[0]["electrical_power_w_mean"]  # the order flips
    rows = compare.power_ratios(groups, "eco")
    assert len(rows) == 2 * len(models) and {r["metric"] for r in rows} == set(models)
    ratio = {(r["metric"], r["controller"]): r["power_ratio"] for r in rows}
    assert ratio["power_mean_w", "ppo"] == pytest.approx(2.0) and ratio["electrical_power_w", "ppo"] == pytest.approx(0.9)
    lines = compare.format_ratios(rows).splitlines()
    assert len(lines) == 2 + len(models) and "ppo 0.150 m/s" in lines[0] and "mpc 0.150 m/s" in lines[0]
    assert [line.split("  ")[0] for line in lines[2:]] == [label for _, label in compare.ENERGY_MODELS]


def test_trials_measured_by_older_metric_code_run_again(tmp_path, capsys):
    from evaluation.trials import METRICS_KEY, load_trials, write_json_atomic

    write_json_atomic(tmp_path / "old.json", {"trial_key": "old", "power_mean_w": 1.0})  # before the energy models
    write_json_atomic(tmp_path / "new.json", {"trial_key": "new", "metrics_key": METRICS_KEY})
    assert set(load_trials(tmp_path)) == {"new"}
    assert "1 stored trials" in capsys.readouterr().err
