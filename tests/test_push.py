import json

import numpy as np
import pytest

from controllers import registry
from controllers.basic import StandController
from evaluation import push
from sim.harness import EpisodeConfig, VelocityCommand, run_episode
from sim.pushes import PushSpec
from sim.robot import NOMINAL_LEG_Q


class Tap(StandController):
    """Stands; briefly lifts the left foot at 1.0 s and the right foot at 4.5 s."""

    name = "tap_test"

    def act(self, obs):
        q = NOMINAL_LEG_Q.copy()
        for start, j in ((1.0, 5), (4.5, 0)):
            if start <= obs.t_s < start + 0.03:
                q[j + 2] += 0.15
                q[j + 3] -= 0.3
        return q


registry.register("tap_test", Tap, overwrite=True)


def test_trial_from_snapshot_equals_trial_from_scratch():
    task = push.PushTask("tap_test", 0.1, "liftoff_left", 0.0, warmup_s=0.5)
    snap = push.take_snapshot(task)
    t0 = snap.step * 0.001
    assert 1.0 < t0 < 1.1
    spec_time = PushSpec(force_n=15.0, direction_deg=90.0, duration_s=0.1, at_s=t0)
    spec_event = PushSpec(force_n=15.0, direction_deg=90.0, duration_s=0.1, at_s=0.5, trigger="liftoff_left")
    duration = t0 + 0.1 + push.SURVIVAL_S
    config = lambda p: EpisodeConfig(duration_s=duration, pushes=(p,), command=VelocityCommand.constant(0.0),
                                     init_joint_noise_rad=0.0)
    from_snapshot = run_episode(None, config(spec_time), start=snap)
    from_scratch = run_episode(Tap(), config(spec_event))
    assert from_scratch.push_start_s[0] == pytest.approx(t0)
    assert from_snapshot.fell == from_scratch.fell
    n = len(from_snapshot.record.t)
    assert np.array_equal(from_scratch.record.qpos[snap.step: snap.step + n], from_snapshot.record.qpos)


def test_bisection_brackets_the_threshold():
    task = push.PushTask("tap_test", 0.1, "liftoff_left", 0.0, warmup_s=0.5, max_force_n=80.0, resolution_n=2.0)
    snap = push.take_snapshot(task)
    ticks = []
    force, trials = push.bisect(task, snap, 0.0, on_trial=lambda: ticks.append(1))
    assert 0.0 < force < 80.0 and trials <= push.max_trials(task) == 7
    assert len(ticks) == trials  # the progress bar moves once per trial
    assert push.survives(task, snap, force, 0.0)
    assert not push.survives(task, snap, force + 2.0, 0.0)


def _sweep(tmp_path, name, jobs, controller="tap_test"):
    out = tmp_path / name
    rc = push.main(["--controllers", controller, "--speed", "0.0", "--durations", "0.1", "--directions", "0,180",
                    "--max-force", "64", "--resolution", "4", "--warmup", "0.5", "--jobs", str(jobs), "--out", str(out)])
    assert rc == 0
    return out, json.loads((out / "push.json").read_text())


def test_sweep_outputs_and_parallel_equals_serial(tmp_path):
    out, serial = _sweep(tmp_path, "serial", 1)
    _, parallel = _sweep(tmp_path, "parallel", 2, "tests.test_push:Tap")  # workers are fresh interpreters
    strip = lambda rows: [{k: v for k, v in r.items() if k != "controller"} for r in rows]
    assert strip(serial["thresholds"]) == strip(parallel["thresholds"])
    rows = serial["thresholds"]
    assert {r["direction_deg"] for r in rows} == {0.0, 180.0}
    for r in rows:
        lo = [r["threshold_liftoff_left_n"], r["threshold_liftoff_right_n"]]
        assert r["threshold_n"] == min(lo) and r["impulse_ns"] == pytest.approx(r["threshold_n"] * 0.1)
    assert (out / "push.csv").exists() and (out / "push_polar_0.1s.png").exists()
    assert "3 s after the push" in serial["survival"]


def test_ray_executor_gives_the_same_numbers(tmp_path, monkeypatch):
    ray = pytest.importorskip("ray")
    from pathlib import Path

    # Ray workers are fresh interpreters: name the test controller by module path
    monkeypatch.setenv("PYTHONPATH", str(Path(__file__).resolve().parents[1]))
    controller = "tests.test_push:Tap"
    _, local = _sweep(tmp_path, "local", 1, controller)
    out = tmp_path / "ray"
    try:
        rc = push.main(["--controllers", controller, "--speed", "0.0", "--durations", "0.1", "--directions", "0,180",
                        "--max-force", "64", "--resolution", "4", "--warmup", "0.5", "--executor", "ray",
                        "--out", str(out)])
    finally:
        ray.shutdown()
    assert rc == 0
    assert json.loads((out / "push.json").read_text())["thresholds"] == local["thresholds"]
