"""The sim-to-sim report: transfer verdicts, gait diagnostics, and the compare / push CLIs with --engine."""

import pytest

pytest.importorskip("pydrake", reason="the drake engine needs Drake (installed with the project on Linux x86_64 and macOS arm64)")

import json

import numpy as np

from controllers.basic import StandController
from evaluation import compare, sim_to_sim
from evaluation.push import PushTask
from evaluation.trials import TrialSpec, digest
from sim.harness import EpisodeConfig, run_episode


def group(falls=0, speed=0.15, power=4.0, runs=3):
    return {"falls": falls, "failures": 0, "runs": runs, "speed_mean_mps_mean": speed, "power_mean_w_mean": power}


def test_verdict_applies_the_bars():
    speeds = [0.15]
    mj = {("ppo", 0.15): group()}
    assert sim_to_sim.verdict("ppo", {"mujoco": mj, "drake": {("ppo", 0.15): group(speed=0.17, power=5.1)}}, speeds) == (True, [])
    ok, why = sim_to_sim.verdict("ppo", {"mujoco": mj, "drake": {("ppo", 0.15): group(speed=0.18, power=5.3)}}, speeds)
    assert not ok and why == ["speed at 0.15 m/s +20 % (bar ±15 %)", "power at 0.15 m/s +32 % (bar ±30 %)"]
    ok, why = sim_to_sim.verdict("ppo", {"mujoco": mj, "drake": {("ppo", 0.15): group(falls=1)}}, speeds)
    assert not ok and why == ["1/3 Drake runs fell at 0.15 m/s"]
    assert sim_to_sim.verdict("ppo", {"mujoco": mj, "drake": {}}, speeds)[0] is None


def test_run_lengths_leave_out_cut_runs():
    mask = np.array([1, 1, 0, 1, 1, 1, 0, 0, 1, 0, 1, 1], dtype=bool)
    assert sim_to_sim._run_lengths(mask) == [3, 1]


def test_gait_diagnostics_of_a_standing_robot(tmp_path):
    result = run_episode(StandController(), EpisodeConfig(duration_s=1.0))
    path = result.save(tmp_path / "stand.npz")
    d = sim_to_sim.gait_diagnostics(path, warmup_s=0.5)
    assert not d["fell"] and d["flight_frac"] == 0.0 and d["touchdowns_hz"] == 0.0
    assert d["slip_mps"] < 0.01 and 0.2 < d["peak_force_bw"] < 1.2


def test_engine_is_in_every_non_mujoco_identity():
    """MuJoCo trials and push tasks keep the keys they had before the second engine; a Drake
    one differs and carries Drake's version and contact parameters."""
    spec = TrialSpec("mpc", 0.1, 0, 0, 5.0)
    drake = TrialSpec("mpc", 0.1, 0, 0, 5.0, engine="drake")
    assert "engine" not in spec.identity() and drake.key != spec.key and drake.settings_key != spec.settings_key
    assert drake.identity()["engine"]["name"] == "drake" and "contact" in drake.identity()["engine"]
    task = PushTask("mpc", 0.1, "liftoff_left", 0.1)
    legacy = {k: v for k, v in task.identity().items()}
    assert "engine" not in legacy and task.key == digest(legacy)
    assert PushTask("mpc", 0.1, "liftoff_left", 0.1, engine="drake").key != task.key


def test_compare_with_drake_writes_the_engine(tmp_path):
    out = tmp_path / "cmp"
    rc = compare.main(["--engine", "drake", "--controllers", "stand", "--speeds", "0.0", "--runs", "1", "--duration", "1",
                       "--warmup", "0.5", "--condition", "nominal", "--jobs", "1", "--out", str(out)])
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["engine"] == "drake" and summary["runs"][0]["engine"] == "drake" and not summary["runs"][0]["fell"]
    assert "Physics engine: Drake" in (out / "report.md").read_text()
    # the same request in MuJoCo runs its own trial: nothing is reused across engines
    rc = compare.main(["--controllers", "stand", "--speeds", "0.0", "--runs", "1", "--duration", "1",
                       "--warmup", "0.5", "--condition", "nominal", "--jobs", "1", "--out", str(out)])
    assert rc == 0
    assert len(list((out / "trials").glob("*.json"))) == 2
    assert json.loads((out / "summary.json").read_text())["runs"][0]["engine"] == "mujoco"


def test_unknown_engine_is_a_usage_error(capsys):
    with pytest.raises(SystemExit):
        compare.parse_args(["--engine", "bullet"])
    assert "invalid choice: 'bullet'" in capsys.readouterr().err
