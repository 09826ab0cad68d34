import json
from dataclasses import asdict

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


# --- the weakest direction: angle search, summaries and CLI errors (no physics) ---

def v_shape(minimum_deg, floor_n=50.0, slope=0.5):
    """A threshold with one minimum at ``minimum_deg``, growing with the angular distance from it."""
    return lambda a: floor_n + slope * min(abs(a - minimum_deg) % 360.0, 360.0 - abs(a - minimum_deg) % 360.0)


@pytest.mark.parametrize("minimum_deg, width_deg", [(37.0, 2.0), (52.3, 5.0), (44.9, 0.5), (1.0, 1.0)])
def test_search_finds_a_minimum_between_grid_points(minimum_deg, width_deg):
    threshold = v_shape(minimum_deg)
    grid = push.evenly_spaced(8)
    mid = min(grid, key=threshold)
    lo, hi = push.grid_bracket(grid, mid)
    calls = []
    found = push.search_weakest_angle(lambda a: calls.append(a) or threshold(a), lo, mid, hi, threshold(mid), width_deg)
    assert abs(found.weakest_deg - minimum_deg) <= width_deg
    assert found.bracket_deg[2] - found.bracket_deg[0] <= width_deg
    assert found.weakest_force_n <= threshold(mid) and found.weakest_force_n == threshold(found.weakest_deg)
    assert [a for a, _ in found.evaluated] == calls and len(set(calls)) == len(calls)  # every angle kept, none twice
    assert all(0 <= a < 360 for a in calls) and len(calls) <= push.search_evaluations_bound(lo, mid, hi, width_deg)
    again = push.search_weakest_angle(threshold, lo, mid, hi, threshold(mid), width_deg)
    assert again == found  # deterministic


def test_search_wraps_around_zero_degrees():
    threshold = v_shape(350.0)
    grid = push.evenly_spaced(4)
    assert min(grid, key=threshold) == 0.0 and push.grid_bracket(grid, 0.0) == (-90.0, 90.0)
    found = push.search_weakest_angle(threshold, -90.0, 0.0, 90.0, threshold(0.0), 3.0)
    assert abs(found.weakest_deg - 350.0) <= 3.0


def test_search_keeps_the_grid_direction_when_nothing_is_weaker():
    found = push.search_weakest_angle(lambda a: 40.0, 0.0, 45.0, 90.0, 40.0, 10.0)
    assert found.weakest_deg == 45.0 and found.weakest_force_n == 40.0 and found.evaluated
    assert push.search_weakest_angle(lambda a: 0.0, 0.0, 45.0, 90.0, 40.0, 100.0).evaluated == ()  # already narrow
    with pytest.raises(ValueError):
        push.search_weakest_angle(lambda a: 0.0, 45.0, 0.0, 90.0, 40.0, 5.0)


def test_grid_brackets_and_evenly_spaced_directions():
    assert push.evenly_spaced(8) == tuple(float(a) for a in push.DIRECTIONS_DEG)
    assert push.grid_bracket((0.0, 90.0, 180.0, 270.0), 270.0) == (180.0, 360.0)
    assert push.grid_bracket((0.0, 180.0), 0.0) == (-180.0, 180.0)
    assert push.grid_bracket((30.0,), 30.0) == (-150.0, 210.0)


def _grid_record(moment, thresholds, controller="c", directions=(0.0, 90.0, 180.0, 270.0)):
    task = push.PushTask(controller, 0.1, moment, 0.1, directions_deg=directions)
    return task, {"task": asdict(task), "key": task.key, "settings_key": task.settings_key, "controller": controller,
                  "fingerprint": "", "error": None, "trials": 0,
                  "thresholds_n": {str(d): f for d, f in zip(directions, thresholds)}}


def test_refinement_plan_summary_and_mirror_check():
    (left, left_r), (right, right_r) = _grid_record("liftoff_left", [30, 25, 40, 28]), \
        _grid_record("liftoff_right", [31, 26, 41, 20])
    records = {left.key: left_r, right.key: right_r}
    assert push.grid_task_of(left_r).key == left.key
    (plan,) = push.plan_refinements([left, right], records, 5.0)
    assert (plan.grid.moment, plan.lo_deg, plan.mid_deg, plan.hi_deg, plan.mid_force_n) == \
        ("liftoff_right", 180.0, 270.0, 360.0, 20)
    assert plan.key != push.RefineTask(right, 180.0, 270.0, 360.0, 20, 10.0).key  # other --refine-deg, other result
    assert push.plan_refinements([left, right], {left.key: left_r}, 5.0) == []  # the grid is not done
    refine_r = {"kind": "refine", "task": asdict(plan), "key": plan.key, "settings_key": plan.settings_key,
                "controller": "c", "fingerprint": "", "moment": "liftoff_right", "error": None,
                "thresholds_n": {"304.377": 18.0, "325.623": 22.0}}
    rows = push.summarize([left_r, right_r, refine_r])
    grid = {r["direction_deg"]: r for r in rows if r["source"] == "grid"}
    # left(a) - right(-a): 0 vs 0, 90 vs 270, 180 vs 180, 270 vs 90
    assert [grid[a]["mirror_diff_n"] for a in (0.0, 90.0, 180.0, 270.0)] == [30 - 31, 25 - 20, 40 - 41, 28 - 26]
    refined = [r for r in rows if r["source"] == "refine"]
    assert [(r["direction_deg"], r["threshold_n"], r["threshold_liftoff_left_n"]) for r in refined] == \
        [(304.377, 18.0, None), (325.623, 22.0, None)]
    (w,) = push.weakest_summary(rows)
    assert (w["weakest_direction_deg"], w["weakest_liftoff"], w["weakest_force_n"]) == (304.377, "right", 18.0)
    assert (w["grid_weakest_direction_deg"], w["grid_weakest_force_n"], w["refined_angles"]) == (270.0, 20, 2)
    assert w["weakest_force_n"] <= min(r["threshold_n"] for r in grid.values())
    assert (w["mirror_max_abs_diff_n"], w["mirror_max_at_deg"], w["mirror_pairs"]) == (5, 90.0, 4)
    (w_grid,) = push.weakest_summary(push.summarize([left_r, right_r]))
    assert (w_grid["weakest_direction_deg"], w_grid["weakest_liftoff"], w_grid["weakest_force_n"]) == (270.0, "right", 20)
    (w_left,) = push.weakest_summary(push.summarize([left_r]))  # mid-run: one moment done
    assert (w_left["weakest_direction_deg"], w_left["weakest_liftoff"], w_left["mirror_pairs"]) == (90.0, "left", 0)


def test_outputs_report_the_weakest_direction(tmp_path):
    (_, left_r), (_, right_r) = _grid_record("liftoff_left", [30, 25]), _grid_record("liftoff_right", [31, 26])
    left_r["task"]["directions_deg"] = right_r["task"]["directions_deg"] = [0.0, 90.0]
    rows, weakest = push.write_outputs(tmp_path, [left_r, right_r])
    data = json.loads((tmp_path / "push.json").read_text())
    assert data["weakest"] == weakest and weakest[0]["weakest_direction_deg"] == 90.0
    lines = (tmp_path / "push.csv").read_text().splitlines()
    header = lines[0].split(",")
    for field in ("weakest_direction_deg", "weakest_liftoff", "weakest_force_n", "mirror_diff_n", "source"):
        assert field in header
    first = dict(zip(header, lines[1].split(",")))
    assert (first["weakest_liftoff"], first["weakest_force_n"], first["mirror_diff_n"]) == ("left", "25", "-1")
    push.polar_plot(rows, 0.1, tmp_path / "polar.png", 300.0, weakest)
    assert (tmp_path / "polar.png").stat().st_size > 0


@pytest.mark.parametrize("flag, value, message", [
    ("--directions", "0", "count of directions must be 1 to 360"),
    ("--directions", "400", "count of directions must be 1 to 360"),
    ("--directions", "abc", "expected a count"),
    ("--directions", "0,400", "[0, 360)"),
    ("--directions", "0,90,0", "must not repeat"),
    ("--directions", ",", "[0, 360)"),
    ("--refine-deg", "-1", "must be 0 (grid only)"),
    ("--refine-deg", "0.01", "must be 0 (grid only)"),
    ("--refine-deg", "nan", "must be 0 (grid only)"),
    ("--refine-deg", "360", "must be 0 (grid only)"),
    ("--refine-deg", "five", "expected a number of degrees"),
])
def test_bad_directions_and_refine_deg_are_one_line_errors(tmp_path, capsys, flag, value, message):
    assert push.main(["--controllers", "stand", flag, value, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {flag}: ") and message in err[0]
    assert not (tmp_path / "out").exists()  # nothing ran


def test_directions_count_or_list():
    assert push.parse_directions("16") == tuple(i * 22.5 for i in range(16))
    assert push.parse_directions(" 4 ") == (0.0, 90.0, 180.0, 270.0)
    assert push.parse_directions("90,") == push.parse_directions("90.0") == (90.0,)
    assert push.parse_directions("0,45,90") == (0.0, 45.0, 90.0)
    assert push.parse_refine_deg("0") == 0.0 and push.parse_refine_deg("2.5") == 2.5


def test_help_shows_defaults_and_units(capsys):
    with pytest.raises(SystemExit) as exc:
        push.main(["--help"])
    assert exc.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "--directions DIRECTIONS" in text and "(default: 8)" in text and "[deg]" in text
    assert "--refine-deg REFINE_DEG" in text and "(default: 0)" in text


def test_sweep_refines_the_weakest_direction_and_resumes(tmp_path, capsys):
    out = tmp_path / "refine"
    argv = ["--controllers", "tap_test", "--speed", "0.0", "--durations", "0.1", "--directions", "2",
            "--max-force", "64", "--resolution", "4", "--warmup", "0.5", "--jobs", "1", "--out", str(out)]
    assert push.main([*argv, "--refine-deg", "120"]) == 0
    first = json.loads((out / "push.json").read_text())
    (w,) = first["weakest"]
    refine = [r for r in first["tasks"] if r.get("kind") == "refine"]
    assert len(refine) == 1 and refine[0]["thresholds_n"] and w["refined_angles"] == len(refine[0]["thresholds_n"])
    forces = [r["threshold_n"] for r in first["thresholds"]]
    assert w["weakest_force_n"] == min(forces) <= w["grid_weakest_force_n"]
    assert f"weakest {w['weakest_direction_deg']:g}° at {w['weakest_liftoff']} lift-off" in capsys.readouterr().out
    assert push.main([*argv, "--refine-deg", "120"]) == 0  # resumed: nothing runs again
    assert "resuming: 1 of 1 refinements" in capsys.readouterr().err
    assert json.loads((out / "push.json").read_text())["thresholds"] == first["thresholds"]
    assert push.main(argv) == 0  # grid only: the stored refinement is left out
    grid_only = json.loads((out / "push.json").read_text())
    assert all(r["source"] == "grid" for r in grid_only["thresholds"]) and grid_only["weakest"][0]["refined_angles"] == 0
