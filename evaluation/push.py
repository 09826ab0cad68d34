"""Push-recovery sweep: the largest push each controller survives, per direction, and the weakest direction.

    python -m evaluation.push --controllers stand,eco --speed 0.1 --directions 16 --refine-deg 5 --out results/push

For each controller, push duration, direction (0 deg = forward, counter-clockwise; --directions
N: every 360/N deg, default 8, or a list of angles) and vulnerable moment (double support ->
lift-off of the left foot, and of the right foot), the threshold is found by bisection between
0 and --max-force N to 1 N resolution. The reported threshold per direction is the smaller of
the two moments (as in the paper). **Survival: no fall (base below 0.25 m, tilt above 1 rad, or
a non-foot link on the floor) within 3 s after the push ends.**

The weakest direction is the smallest threshold over every evaluated angle and moment. With
--refine-deg D, a golden-section search in angle (:func:`search_weakest_angle`) then narrows
the bracket between the weakest grid direction's two neighbours, at its weaker lift-off foot,
until it is at most D deg wide; every angle it evaluates is kept. The mirror check compares
the threshold at angle a with left lift-off against -a with right lift-off (equal for a
mirror-symmetric gait).

Each (controller, duration, moment) walks to the moment once; every trial of its
bisections then starts from that snapshot (simulator + controller state) instead of
re-simulating the warm-up. Tasks run in parallel processes (--jobs) or on a Ray cluster
(--executor ray). Each finished task is written atomically to --out/tasks/<key>.json, its
key a digest of everything that changes its result (controller and its checkpoint hashes,
the model file, duration, moment, speed, warm-up, bisection range and resolution, seed,
directions, the engine when it is not MuJoCo (--engine drake); for a refinement also its
bracket and --refine-deg); a re-run with the same --out
runs only the tasks whose key is not there. push.json / push.csv are rebuilt from all stored
tasks made with the request's settings.

As a library: ``run_push_sweep(PushSweepSettings(out=..., controllers=("eco",)))`` -> :class:`PushSweep`.
"""

from __future__ import annotations

import csv
import io
import math
import re
import sys
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Callable

from controllers.registry import split_label
from evaluation.cli import (
    DEFAULT_CONTROLLERS, MAX_PUSH_FORCE_N, UsageError, check_engine, check_out_dir, controller_fingerprints, names,
    numbers, option, parser_for, run_command, settings_from, text_of,
)
from evaluation.parallel import EXECUTORS, default_jobs, run_parallel
from evaluation.trials import (
    StoredTask, current_fingerprints, digest, load_records, single_thread_numerics, summary_records, with_engine,
    write_json_atomic,
)
from sim.files import write_text_atomic
from sim.engine import DEFAULT_ENGINE, ENGINES

DIRECTIONS_DEG = tuple(range(0, 360, 45))
MOMENTS = ("liftoff_left", "liftoff_right")
SURVIVAL_S = 3.0
MAX_DIRECTIONS = 360
"""Largest --directions count."""
MIN_REFINE_DEG = 0.1
"""Narrowest --refine-deg bracket (the refined angles are rounded to ANGLE_DECIMALS)."""
ANGLE_DECIMALS = 3
GOLDEN = (3.0 - math.sqrt(5.0)) / 2.0
"""Golden-section fraction: a probe goes this far into the larger part of the bracket."""


@dataclass(frozen=True)
class PushTask(StoredTask):
    controller: str
    duration_s: float
    moment: str
    speed_mps: float
    warmup_s: float = 2.0
    max_force_n: float = MAX_PUSH_FORCE_N
    resolution_n: float = 1.0
    seed: int = 0
    directions_deg: tuple = DIRECTIONS_DEG
    fingerprint: str = ""
    """:func:`evaluation.trials.controller_fingerprint` of the controller."""
    engine: str = DEFAULT_ENGINE
    """Physics engine of every trial (:data:`sim.engine.ENGINES`)."""

    def identity(self) -> dict:
        """The task's fields, the engine as :func:`evaluation.trials.with_engine` gives it."""
        return with_engine(asdict(self), self.engine)

    @property
    def settings_key(self) -> str:
        """Identity of the sweep's settings (not controller, duration or moment)."""
        return digest({k: v for k, v in self.identity().items()
                       if k not in ("controller", "duration_s", "moment", "fingerprint")})


def _config(task: PushTask, pushes=(), duration_s=None):
    from sim.harness import EpisodeConfig, VelocityCommand

    return EpisodeConfig(duration_s=duration_s or task.warmup_s + 10.0, pushes=pushes, seed=task.seed,
                         command=VelocityCommand.constant(task.speed_mps), init_joint_noise_rad=0.0, engine=task.engine)


def take_snapshot(task: PushTask):
    """Walk to the first ``task.moment`` after the warm-up; the snapshot just before the push."""
    from controllers.registry import make
    from sim.harness import run_episode
    from sim.pushes import PushSpec

    probe = PushSpec(force_n=0.0, direction_deg=0.0, duration_s=task.duration_s, at_s=task.warmup_s, trigger=task.moment)
    result = run_episode(make(task.controller), _config(task, (probe,)), snapshot_on_push=True)
    if result.failed or result.fell or result.snapshot is None:
        why = result.error or (f"fell at {result.fall_time_s:.2f} s" if result.fell else f"no {task.moment} event")
        raise RuntimeError(f"{task.controller}: could not reach {task.moment} after {task.warmup_s} s ({why})")
    return result.snapshot


def survives(task: PushTask, snapshot, force_n: float, direction_deg: float) -> bool:
    """One trial from the snapshot: push, then no fall for SURVIVAL_S after it ends."""
    from sim.harness import run_episode
    from sim.pushes import PushSpec

    t0 = snapshot.step * _config(task).timestep_s
    push = PushSpec(force_n=force_n, direction_deg=direction_deg, duration_s=task.duration_s, at_s=t0)
    result = run_episode(None, _config(task, (push,), t0 + task.duration_s + SURVIVAL_S), start=snapshot)
    return not result.fell and not result.failed


def max_trials(task: PushTask) -> int:
    """Upper bound of the bisection trials of one direction (the progress bar's unit)."""
    return 1 + max(0, math.ceil(math.log2(task.max_force_n / task.resolution_n)))


def bisect(task: PushTask, snapshot, direction_deg: float, on_trial=None) -> tuple[float, int]:
    """(largest surviving force to task.resolution_n, trials run); ``on_trial()`` after each trial."""
    tick = on_trial or (lambda: None)
    survived = survives(task, snapshot, task.max_force_n, direction_deg)
    tick()
    if survived:
        return task.max_force_n, 1
    lo, hi, trials = 0.0, task.max_force_n, 1
    while hi - lo > task.resolution_n:
        mid = math.floor((lo + hi) / 2.0 / task.resolution_n) * task.resolution_n
        if mid <= lo:
            break
        trials += 1
        survived = survives(task, snapshot, mid, direction_deg)
        tick()
        if survived:
            lo = mid
        else:
            hi = mid
    return lo, trials


def run_task(task: PushTask, on_trial=None) -> dict:
    """All directions of one (controller, duration, moment); errors become a record.
    ``on_trial()`` runs after every bisection trial (the parent's progress bar)."""
    out = {"task": asdict(task), "key": task.key, "settings_key": task.settings_key, "controller": task.controller,
           "fingerprint": task.fingerprint, "thresholds_n": {}, "trials": 0, "error": None}
    try:
        snapshot = take_snapshot(task)
        out["push_time_s"] = snapshot.step * _config(task).timestep_s
        for direction in task.directions_deg:
            force, trials = bisect(task, snapshot, direction, on_trial)
            out["thresholds_n"][str(direction)] = force
            out["trials"] += trials
    except Exception as exc:
        out["error"] = f"{type(exc).__name__}: {exc}"
    return out


def evenly_spaced(count: int) -> tuple[float, ...]:
    """``count`` directions every 360/count deg, starting at 0 deg (forward)."""
    return tuple(i * 360.0 / count for i in range(count))


def parse_directions(text: str) -> tuple[float, ...]:
    """--directions: an integer N (N evenly spaced directions from 0 deg) or comma-separated angles
    in [0, 360) deg (one angle: ``90,`` or ``90.0``). Raises ValueError."""
    if re.fullmatch(r"\s*\d+\s*", text):
        count = int(text)
        if not 1 <= count <= MAX_DIRECTIONS:
            raise ValueError(f"a count of directions must be 1 to {MAX_DIRECTIONS}, got {count} "
                             f"(one angle: --directions {count}.0)")
        return evenly_spaced(count)
    try:
        angles = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise ValueError(f"expected a count (e.g. 16) or comma-separated angles in degrees (e.g. 0,90,180,270), "
                         f"got {text!r}") from None
    check_directions(angles)
    return angles


def check_directions(angles_deg: tuple[float, ...]) -> None:
    """At least one direction, each finite and in [0, 360) deg, none twice (a ValueError otherwise)."""
    if not angles_deg or not all(math.isfinite(a) and 0 <= a < 360 for a in angles_deg):
        raise ValueError(f"angles must be finite and in [0, 360) degrees, got {text_of(angles_deg)!r}")
    if len(set(angles_deg)) < len(angles_deg):
        raise ValueError(f"angles must not repeat, got {text_of(angles_deg)!r}")


def parse_refine_deg(text: str) -> float:
    """--refine-deg: 0 (grid only) or the final bracket width in [MIN_REFINE_DEG, 360) deg."""
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"expected a number of degrees (e.g. 5), got {text!r}") from None
    check_refine_deg(value)
    return value


def check_refine_deg(value: float) -> None:
    if value != 0 and not (math.isfinite(value) and MIN_REFINE_DEG <= value < 360):
        raise ValueError(f"must be 0 (grid only) or an angle in [{MIN_REFINE_DEG:g}, 360) degrees, got {value:g}")


def norm_deg(angle_deg: float) -> float:
    """The angle in [0, 360), rounded to ANGLE_DECIMALS."""
    out = round(angle_deg % 360.0, ANGLE_DECIMALS)
    return 0.0 if out >= 360.0 else out


def golden_probe(lo_deg: float, mid_deg: float, hi_deg: float) -> float:
    """The next angle of the search: GOLDEN of the way from mid into the larger part of
    [lo, hi] (the upper part when both are equal)."""
    if hi_deg - mid_deg >= mid_deg - lo_deg:
        return mid_deg + GOLDEN * (hi_deg - mid_deg)
    return mid_deg - GOLDEN * (mid_deg - lo_deg)


def golden_update(lo_deg: float, mid_deg: float, hi_deg: float, probe_deg: float,
                  weaker: bool) -> tuple[float, float, float]:
    """The bracket after a probe: around the probe if it is weaker than mid, else cut at the probe."""
    if weaker:
        return (mid_deg, probe_deg, hi_deg) if probe_deg > mid_deg else (lo_deg, probe_deg, mid_deg)
    return (lo_deg, mid_deg, probe_deg) if probe_deg > mid_deg else (probe_deg, mid_deg, hi_deg)


@dataclass(frozen=True)
class AngleSearch:
    evaluated: tuple[tuple[float, float], ...]
    """(angle in [0, 360) deg, threshold N) of each angle the search evaluated, in order."""
    bracket_deg: tuple[float, float, float]
    """The final (lo, weakest, hi), unwrapped (lo may be below 0, hi above 360)."""
    weakest_deg: float
    """The weakest angle found, in [0, 360)."""
    weakest_force_n: float


def search_weakest_angle(threshold: Callable[[float], float], lo_deg: float, mid_deg: float, hi_deg: float,
                         mid_force_n: float, width_deg: float) -> AngleSearch:
    """Golden-section search for the angle of the smallest ``threshold(angle)`` inside [lo, hi],
    where ``mid_force_n = threshold(mid)`` is no larger than the thresholds at lo and hi (the
    weakest grid direction and its two neighbours); stops when hi - lo <= width_deg.
    ``threshold`` gets angles in [0, 360) rounded to ANGLE_DECIMALS; a probe replaces mid only
    when strictly weaker, so the result is deterministic and never above ``mid_force_n``."""
    if not lo_deg < mid_deg < hi_deg:
        raise ValueError(f"need lo < mid < hi, got {lo_deg}, {mid_deg}, {hi_deg}")
    if not (math.isfinite(width_deg) and width_deg > 0):
        raise ValueError(f"width_deg must be finite and positive, got {width_deg}")
    lo, mid, hi, weakest = lo_deg, mid_deg, hi_deg, mid_force_n
    seen: dict[float, float] = {}
    while hi - lo > width_deg:
        probe = round(golden_probe(lo, mid, hi), ANGLE_DECIMALS)
        if not lo < probe < hi or probe == mid:  # the bracket is down to the angle rounding
            break
        angle = norm_deg(probe)
        if angle not in seen:
            seen[angle] = threshold(angle)
        force = seen[angle]
        lo, mid, hi = golden_update(lo, mid, hi, probe, force < weakest)
        weakest = min(weakest, force)
    return AngleSearch(tuple(seen.items()), (lo, mid, hi), norm_deg(mid), weakest)


def search_evaluations_bound(lo_deg: float, mid_deg: float, hi_deg: float, width_deg: float) -> int:
    """Most threshold evaluations :func:`search_weakest_angle` can need for this bracket,
    over every outcome of its comparisons (the progress bar's budget)."""
    @lru_cache(maxsize=None)
    def worst(below: float, above: float) -> int:
        if below + above <= width_deg:
            return 0
        probe = golden_probe(0.0, below, below + above)
        return 1 + max(worst(round(m - lo, 9), round(hi - m, 9))
                       for lo, m, hi in (golden_update(0.0, below, below + above, probe, w) for w in (True, False)))

    return worst(round(mid_deg - lo_deg, 9), round(hi_deg - mid_deg, 9))


def grid_bracket(directions_deg, weakest_deg: float) -> tuple[float, float]:
    """The weakest grid direction's two neighbours (lo < weakest < hi, unwrapped around the
    circle); half a turn either side for a grid of one direction."""
    dirs = sorted(directions_deg)
    if len(dirs) == 1:
        return weakest_deg - 180.0, weakest_deg + 180.0
    i = dirs.index(weakest_deg)
    lo = dirs[i - 1] - (360.0 if i == 0 else 0.0)
    hi = dirs[(i + 1) % len(dirs)] + (360.0 if i == len(dirs) - 1 else 0.0)
    return lo, hi


@dataclass(frozen=True)
class RefineTask(StoredTask):
    """The angle search of one (controller, duration) around its weakest grid direction."""
    grid: PushTask
    """The grid task of the weaker lift-off moment: controller, moment and every bisection setting."""
    lo_deg: float
    mid_deg: float
    hi_deg: float
    mid_force_n: float
    """The grid's weakest threshold (at mid_deg, grid.moment)."""
    refine_deg: float

    def identity(self) -> dict:
        return {"refine": {**asdict(self), "grid": self.grid.identity()}}

    @property
    def settings_key(self) -> str:
        return refine_settings_key(self.grid.settings_key, self.refine_deg)


def refine_settings_key(grid_settings_key: str, refine_deg: float) -> str:
    return digest({"grid": grid_settings_key, "refine_deg": refine_deg})


def run_refine_task(task: RefineTask, on_trial=None) -> dict:
    """The angle search of one refinement; each angle's threshold by :func:`bisect` from one
    snapshot of the moment; errors become a record. ``thresholds_n`` keeps every angle, in order."""
    out = {"kind": "refine", "task": asdict(task), "key": task.key, "settings_key": task.settings_key,
           "controller": task.grid.controller, "fingerprint": task.grid.fingerprint, "moment": task.grid.moment,
           "thresholds_n": {}, "trials": 0, "error": None}
    snapshot = None  # taken at the first angle (none when the bracket is already narrow enough)
    try:
        def threshold(angle_deg: float) -> float:
            nonlocal snapshot
            if snapshot is None:
                snapshot = take_snapshot(task.grid)
                out["push_time_s"] = snapshot.step * _config(task.grid).timestep_s
            force, trials = bisect(task.grid, snapshot, angle_deg, on_trial)
            out["thresholds_n"][str(angle_deg)] = force
            out["trials"] += trials
            return force

        found = search_weakest_angle(threshold, task.lo_deg, task.mid_deg, task.hi_deg, task.mid_force_n,
                                     task.refine_deg)
        out["bracket_deg"] = list(found.bracket_deg)
    except Exception as exc:
        out["error"] = f"{type(exc).__name__}: {exc}"
    return out


def run_any(task, on_trial=None) -> dict:
    """:func:`run_refine_task` or :func:`run_task`, by the task's type (one entry point for the executors)."""
    with single_thread_numerics():
        return run_refine_task(task, on_trial) if isinstance(task, RefineTask) else run_task(task, on_trial)


def trial_budget(task) -> int:
    """Upper bound of a task's bisection trials."""
    if isinstance(task, RefineTask):
        return max_trials(task.grid) * search_evaluations_bound(task.lo_deg, task.mid_deg, task.hi_deg,
                                                                task.refine_deg)
    return max_trials(task) * len(task.directions_deg)


def weakest_point(points) -> tuple[float, str, float] | None:
    """The (direction, moment, force) of the smallest force among such points (a None force: not
    run); ties go to the smaller direction, then to the moment first in MOMENTS."""
    found = [(force, direction, MOMENTS.index(moment), moment) for direction, moment, force in points
             if force is not None]
    if not found:
        return None
    force, direction, _, moment = min(found)
    return direction, moment, force


def grid_task_of(record: dict) -> PushTask:
    """The :class:`PushTask` of a stored grid record."""
    return PushTask(**{**record["task"], "directions_deg": tuple(record["task"]["directions_deg"])})


def plan_refinements(tasks: list[PushTask], records: dict[str, dict], refine_deg: float) -> list[RefineTask]:
    """One refinement per (controller, duration) whose grid tasks (both moments) all finished
    without error, around its weakest grid direction at the weaker moment."""
    groups: dict[tuple, dict[str, PushTask]] = {}
    for t in tasks:
        groups.setdefault((t.controller, t.duration_s), {})[t.moment] = t
    out = []
    for by_moment in groups.values():
        done = {m: records.get(t.key) for m, t in by_moment.items()}
        if set(done) != set(MOMENTS) or any(r is None or r.get("error") for r in done.values()):
            continue
        weakest = weakest_point((float(d), m, r["thresholds_n"].get(str(d)))
                                for m, r in done.items() for d in by_moment[m].directions_deg)
        if weakest is None:
            continue
        direction, moment, force = weakest
        lo, hi = grid_bracket(by_moment[moment].directions_deg, direction)
        out.append(RefineTask(by_moment[moment], lo, direction, hi, force, refine_deg))
    return out


def summarize(task_results: list[dict]) -> list[dict]:
    """Rows per (controller, duration, direction, source): per-moment thresholds and their minimum;
    source "grid" (both moments), or "refine" (an angle of the search, its one moment). A grid
    row's ``mirror_diff_n`` is its left lift-off threshold minus the right lift-off threshold at
    the mirrored direction (-a), where that direction is in the grid."""
    rows: dict[tuple, dict] = {}

    def row_of(t: dict, direction: float, source: str) -> dict:
        label = split_label(t["controller"])[0]  # LABEL=CHECKPOINT: the label names it
        key = (label, t["duration_s"], direction, source)
        return rows.setdefault(key, {"controller": label, "duration_s": t["duration_s"],
                                     "direction_deg": direction, "source": source, "errors": []})

    for r in task_results:
        if r.get("kind") == "refine":
            t = r["task"]["grid"]
            for direction, value in r["thresholds_n"].items():
                row = row_of(t, float(direction), "refine")
                row[f"threshold_{t['moment']}_n"] = value
                if r["error"]:
                    row["errors"].append(r["error"])
            continue
        t = r["task"]
        for direction in t["directions_deg"]:
            row = row_of(t, direction, "grid")
            row[f"threshold_{t['moment']}_n"] = r["thresholds_n"].get(str(direction))
            if r["error"]:
                row["errors"].append(r["error"])
    for row in rows.values():  # a moment not (yet) run
        for m in MOMENTS:
            row.setdefault(f"threshold_{m}_n", None)
    grid = {(r["controller"], r["duration_s"], round(float(r["direction_deg"]), 6)): r
            for r in rows.values() if r["source"] == "grid"}
    out = []
    for row in rows.values():
        values = [row[f"threshold_{m}_n"] for m in MOMENTS]
        row["threshold_n"] = min(v for v in values if v is not None) if any(v is not None for v in values) else None
        row["impulse_ns"] = None if row["threshold_n"] is None else row["threshold_n"] * row["duration_s"]
        row["mirror_diff_n"] = None
        if row["source"] == "grid":
            mirror = grid.get((row["controller"], row["duration_s"], round(-float(row["direction_deg"]) % 360.0, 6)))
            left = row["threshold_liftoff_left_n"]
            right = None if mirror is None else mirror["threshold_liftoff_right_n"]
            if left is not None and right is not None:
                row["mirror_diff_n"] = left - right
        row["errors"] = "; ".join(row["errors"])
        out.append(row)
    return sorted(out, key=lambda r: (r["controller"], r["duration_s"], r["direction_deg"], r["source"]))


def weakest_summary(rows: list[dict]) -> list[dict]:
    """Per (controller, duration): the weakest direction over every evaluated angle and moment
    (grid and refinement), the grid's own weakest, and the largest mirror difference."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["controller"], r["duration_s"]), []).append(r)
    out = []
    for (ctrl, dur), sel in sorted(groups.items()):
        def weakest_of(source_rows):
            return weakest_point((r["direction_deg"], m, r[f"threshold_{m}_n"]) for r in source_rows for m in MOMENTS)

        grid_rows = [r for r in sel if r["source"] == "grid"]
        found, on_grid = weakest_of(sel), weakest_of(grid_rows)
        mirrored = [r for r in grid_rows if r["mirror_diff_n"] is not None]
        widest = max(mirrored, key=lambda r: (abs(r["mirror_diff_n"]), -r["direction_deg"]), default=None)
        out.append({
            "controller": ctrl, "duration_s": dur,
            "weakest_direction_deg": found and found[0],
            "weakest_liftoff": found and found[1].removeprefix("liftoff_"),
            "weakest_force_n": found and found[2],
            "weakest_impulse_ns": found and found[2] * dur,
            "grid_weakest_direction_deg": on_grid and on_grid[0],
            "grid_weakest_liftoff": on_grid and on_grid[1].removeprefix("liftoff_"),
            "grid_weakest_force_n": on_grid and on_grid[2],
            "refined_angles": len(sel) - len(grid_rows),
            "mirror_max_abs_diff_n": None if widest is None else abs(widest["mirror_diff_n"]),
            "mirror_max_at_deg": None if widest is None else widest["direction_deg"],
            "mirror_pairs": len(mirrored),
        })
    return out


SUMMARY_FIELDS = ("weakest_direction_deg", "weakest_liftoff", "weakest_force_n", "mirror_max_abs_diff_n")
"""Per-(controller, duration) fields repeated on each of its push.csv rows."""


def write_outputs(out: Path, task_results: list[dict], refine_deg: float = 0.0) -> tuple[list[dict], list[dict]]:
    rows = summarize(task_results)
    weakest = weakest_summary(rows)
    write_json_atomic(out / "push.json", {"survival": f"no fall within {SURVIVAL_S:g} s after the push ends",
                                          "refine_deg": refine_deg, "tasks": task_results, "thresholds": rows,
                                          "weakest": weakest})
    fields = ["controller", "duration_s", "direction_deg", "threshold_n", "impulse_ns",
              *[f"threshold_{m}_n" for m in MOMENTS], "source", "mirror_diff_n", *SUMMARY_FIELDS, "errors"]
    per_group = {(w["controller"], w["duration_s"]): w for w in weakest}
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore")
    w.writeheader()
    w.writerows({**r, **{f: per_group[(r["controller"], r["duration_s"])][f] for f in SUMMARY_FIELDS}} for r in rows)
    write_text_atomic(out / "push.csv", buf.getvalue())
    return rows, weakest


def polar_plot(rows: list[dict], duration_s: float, path: Path, max_force_n: float, weakest=()) -> Path:
    """Grid thresholds per controller (line), refined angles (dots) and the weakest direction
    (star, labelled) of each controller in ``weakest`` (:func:`weakest_summary`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig = plt.figure(figsize=(5.5, 5.5))
    ax = fig.add_subplot(projection="polar")
    largest = 0.0
    marks = {(w["controller"], w["duration_s"]): w for w in weakest}
    for ctrl in sorted({r["controller"] for r in rows}):
        mine = [r for r in rows if r["controller"] == ctrl and r["duration_s"] == duration_s]
        sel = sorted((r for r in mine if r["source"] == "grid"), key=lambda r: r["direction_deg"])
        if not sel:
            continue
        angles = np.radians([r["direction_deg"] for r in sel] + [sel[0]["direction_deg"]])
        forces = [r["threshold_n"] or 0.0 for r in sel] + [sel[0]["threshold_n"] or 0.0]
        (line,) = ax.plot(angles, forces, marker="o", label=ctrl)
        largest = max(largest, *forces)
        refined = [r for r in mine if r["source"] == "refine" and r["threshold_n"] is not None]
        if refined:
            ax.plot(np.radians([r["direction_deg"] for r in refined]), [r["threshold_n"] for r in refined],
                    linestyle="none", marker=".", color=line.get_color())
        w = marks.get((ctrl, duration_s))
        if w and w["weakest_force_n"] is not None:
            ax.plot([math.radians(w["weakest_direction_deg"])], [w["weakest_force_n"]], linestyle="none",
                    marker="*", markersize=14, markeredgecolor="black", color=line.get_color(),
                    label=f"{ctrl} weakest: {w['weakest_direction_deg']:g}°, {w['weakest_liftoff']} lift-off, "
                          f"{w['weakest_force_n']:g} N")
    ax.set_theta_zero_location("N")  # 0 deg = forward, counter-clockwise
    ax.set_rlim(0, min(max_force_n, 1.15 * largest) if largest > 0 else max_force_n)  # readable for small pushes
    ax.set_title(f"largest survived push [N], {duration_s:g} s pushes (impulse [N s] = N x {duration_s:g})\n"
                 f"0° = forward, counter-clockwise; survival: no fall for {SURVIVAL_S:g} s after the push\n"
                 "star: weakest direction; dots: angles of the refinement", fontsize=9)
    ax.legend(loc="lower left", bbox_to_anchor=(-0.15, -0.2), fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _cell(value, fmt: str = ">6.0f") -> str:
    return f"{'-':>6}" if value is None else f"{value:{fmt}}"


def print_table(rows: list[dict], weakest: list[dict], names, durations, directions) -> None:
    """Grid thresholds per controller and duration with the weakest direction; under each, the
    mirror differences left(a) - right(-a) per direction and their largest magnitude."""
    print(f"{'controller':<10} {'dur[s]':>6} " + " ".join(f"{f'{a:g}°':>6}" for a in directions)
          + "   weakest (direction, lift-off, N)   [threshold N; mirror row: left(a) - right(-a) N]")
    by_group = {(w["controller"], w["duration_s"]): w for w in weakest}
    for c in names:
        for d in durations:
            sel = {r["direction_deg"]: r for r in rows
                   if r["controller"] == c and r["duration_s"] == d and r["source"] == "grid"}
            w = by_group.get((c, d))
            found = ("-" if w is None or w["weakest_force_n"] is None else
                     f"{w['weakest_direction_deg']:g}° {w['weakest_liftoff']} {w['weakest_force_n']:g}")
            cells = " ".join(_cell(sel[a]["threshold_n"] if a in sel else None) for a in directions)
            print(f"{c:<10} {d:>6g} {cells}   {found}")
            mirror = " ".join(_cell(sel[a]["mirror_diff_n"] if a in sel else None, ">+6.0f") for a in directions)
            largest = "-" if w is None or w["mirror_max_abs_diff_n"] is None else f"{w['mirror_max_abs_diff_n']:g}"
            print(f"{'  mirror':<10} {'':>6} {mirror}   max |diff| {largest}")
    for w in weakest:
        if w["weakest_force_n"] is None:
            continue
        refined = (f"{w['refined_angles']} refined angles" if w["refined_angles"] else "grid only")
        mirror = ("no mirrored pairs in the grid" if w["mirror_max_abs_diff_n"] is None else
                  f"largest |left(a) - right(-a)| = {w['mirror_max_abs_diff_n']:g} N at a = "
                  f"{w['mirror_max_at_deg']:g}° over {w['mirror_pairs']} directions")
        print(f"{w['controller']} {w['duration_s']:g} s: weakest {w['weakest_direction_deg']:g}° at "
              f"{w['weakest_liftoff']} lift-off, {w['weakest_force_n']:g} N ({w['weakest_impulse_ns']:g} N s); grid "
              f"{w['grid_weakest_direction_deg']:g}° {w['grid_weakest_liftoff']} {w['grid_weakest_force_n']:g} N, "
              f"{refined}; mirror check: {mirror}")


@dataclass(frozen=True)
class PushSweepSettings:
    """One push sweep; each field is a flag of ``python -m evaluation.push``, its help the field's."""

    out: Path = field(metadata=option("output folder (resumable: finished tasks are kept)", parse=Path))
    controllers: tuple[str, ...] = field(default=DEFAULT_CONTROLLERS, metadata=option(
        "comma-separated controller names (as in evaluation.compare), or NAME=CHECKPOINT", parse=names))
    speed_mps: float = field(default=0.1, metadata=option("walking speed command [m/s]", flag="--speed"))
    durations_s: tuple[float, ...] = field(default=(0.1,), metadata=option(
        "push durations [s], comma-separated", flag="--durations", parse=numbers))
    max_force_n: float = field(default=MAX_PUSH_FORCE_N, metadata=option("upper end of the bisection [N]",
                                                                         flag="--max-force"))
    resolution_n: float = field(default=1.0, metadata=option("bisection resolution [N]", flag="--resolution"))
    warmup_s: float = field(default=2.0, metadata=option("walk this long before the push moment [s]", flag="--warmup"))
    directions_deg: tuple[float, ...] = field(default=evenly_spaced(8), metadata=option(
        "push directions (0° = forward, counter-clockwise): an integer N = N evenly spaced from 0° (16 = every "
        "22.5°), or comma-separated angles in [0, 360) [deg] (one angle: 90.0)", flag="--directions",
        parse=parse_directions, default_text="8"))
    refine_deg: float = field(default=0.0, metadata=option(
        "after the grid, search in angle between the weakest grid direction's two neighbours (at its weaker lift-off "
        f"foot) until the bracket is this wide [deg], at least {MIN_REFINE_DEG:g}; 0 = grid only",
        parse=parse_refine_deg))
    seed: int = field(default=0, metadata=option("seed of the walking episode before the push"))
    engine: str = field(default=DEFAULT_ENGINE, metadata=option("physics engine (as in evaluation.compare)", choices=ENGINES))
    jobs: int = field(default_factory=default_jobs, metadata=option("worker processes"))
    executor: str = field(default="local", metadata=option("local process pool or a Ray cluster", choices=EXECUTORS))
    ray_address: str | None = field(default=None, metadata=option(
        "ray.init(address=...) (default: start or join a local Ray)"))

    def __post_init__(self):
        try:
            check_directions(self.directions_deg)
        except ValueError as exc:
            raise UsageError(f"--directions: {exc}") from None
        try:
            check_refine_deg(self.refine_deg)
        except ValueError as exc:
            raise UsageError(f"--refine-deg: {exc}") from None
        if not self.durations_s or not all(math.isfinite(d) and 0 < d <= 5.0 for d in self.durations_s):
            raise UsageError(f"--durations must be finite push lengths in (0, 5] s, got {text_of(self.durations_s)!r}")
        if not all(math.isfinite(v) and v > 0 for v in (self.max_force_n, self.resolution_n)) \
                or self.resolution_n > self.max_force_n:
            raise UsageError(f"--max-force and --resolution must be finite, positive and resolution <= max-force, "
                             f"got {self.max_force_n} and {self.resolution_n}")
        if not math.isfinite(self.speed_mps) or abs(self.speed_mps) > 1.0:
            raise UsageError(f"--speed must be a finite speed within +-1 m/s, got {self.speed_mps}")
        if not math.isfinite(self.warmup_s) or self.warmup_s < 0:
            raise UsageError(f"--warmup must be a finite, non-negative number of seconds, got {self.warmup_s}")
        if self.jobs < 1 or self.engine not in ENGINES:
            raise UsageError(f"--jobs must be at least 1 and --engine one of {', '.join(ENGINES)}")

    @property
    def labels(self) -> list[str]:
        return [split_label(n)[0] for n in self.controllers]


@dataclass(frozen=True)
class PushSweep:
    """What :func:`run_push_sweep` measured: every stored task made with its settings, summarized."""

    settings: PushSweepSettings
    out: Path
    tasks: list[dict]
    """The task records (grid and refinement) of the summary, as in push.json's ``tasks``."""
    thresholds: list[dict]
    """Per (controller, duration, direction, source) the thresholds at each moment (:func:`summarize`)."""
    weakest: list[dict]
    """Per (controller, duration) the weakest direction and the mirror check (:func:`weakest_summary`)."""
    figures: tuple[Path, ...]

    @property
    def requested_weakest(self) -> list[dict]:
        """``weakest`` of the settings' controllers and durations (the folder may hold others)."""
        return [w for w in self.weakest if w["controller"] in self.settings.labels
                and w["duration_s"] in self.settings.durations_s]


def run_push_sweep(settings: PushSweepSettings, run_missing: bool = True) -> PushSweep:
    """Run the tasks of ``settings`` that its folder does not hold yet (the grid, then with
    ``refine_deg`` the angle search of each weakest direction), then rebuild push.json, push.csv
    and the polar plots from every stored task made with these settings (``run_missing=False``:
    run nothing, summarize what is stored). Bad controllers are a UsageError before anything is
    written."""
    fingerprints = controller_fingerprints(settings.controllers)
    check_engine(settings.engine)
    out = Path(settings.out)
    check_out_dir(out)
    (out / "tasks").mkdir(exist_ok=True)
    s = settings
    tasks = [PushTask(c, d, m, s.speed_mps, s.warmup_s, s.max_force_n, s.resolution_n, s.seed, s.directions_deg,
                      fingerprints[c], s.engine) for c in s.controllers for d in s.durations_s for m in MOMENTS]
    stored = load_records(out / "tasks", "key")
    todo = [t for t in tasks if t.key not in stored]
    if len(todo) < len(tasks):
        print(f"resuming: {len(tasks) - len(todo)} of {len(tasks)} tasks already in {out}", file=sys.stderr)
    settings_key = tasks[0].settings_key
    refine_settings = refine_settings_key(settings_key, s.refine_deg) if s.refine_deg else None
    current = current_fingerprints(stored, fingerprints)
    other = [r for r in stored.values() if r.get("settings_key") not in (settings_key, refine_settings)]
    if other:
        print(f"note: {len(other)} tasks in {out}/tasks were made with other settings (speed, directions, force "
              f"range, warm-up, seed, refinement); kept on disk, left out of push.json", file=sys.stderr)
    refine_keys: list[str] = []  # the refinements planned from this grid (none before it is done)

    def matching() -> list[dict]:
        grid = [r for r in summary_records(stored, settings_key, current) if r.get("kind") != "refine"]
        return grid + [stored[k] for k in refine_keys if k in stored]

    def on_result(task, r: dict) -> None:
        if r["error"] is None:  # failed tasks are reported, and tried again by the next run
            write_json_atomic(out / "tasks" / f"{r['key']}.json", r)
        stored[r["key"]] = r
        write_outputs(out, matching(), s.refine_deg)

    def execute(todo: list, desc: str) -> None:
        run_parallel(run_any, todo if run_missing else [], jobs=s.jobs, executor=s.executor, ray_address=s.ray_address, desc=desc,
                     unit="trial", weight=trial_budget, on_result=on_result)

    execute(todo, "push sweep")
    if s.refine_deg:
        grid_tasks = {t.key: t for t in map(grid_task_of, matching())}  # stored controllers too, as in push.json
        grid_tasks.update((t.key, t) for t in tasks)
        planned = plan_refinements(list(grid_tasks.values()), stored, s.refine_deg)
        refine_keys.extend(t.key for t in planned)
        refinements = [t for t in planned if t.grid.controller in s.controllers and t.grid.duration_s in s.durations_s]
        todo = [t for t in refinements if t.key not in stored]
        if len(todo) < len(refinements):
            print(f"resuming: {len(refinements) - len(todo)} of {len(refinements)} refinements already in {out}",
                  file=sys.stderr)
        if len(refinements) < len(s.controllers) * len(s.durations_s):
            print(f"note: {len(s.controllers) * len(s.durations_s) - len(refinements)} (controller, duration) left "
                  "unrefined: a grid task failed", file=sys.stderr)
        execute(todo, "refine")
    results = matching()
    rows, weakest = write_outputs(out, results, s.refine_deg)
    figures = tuple(polar_plot(rows, d, out / f"push_polar_{d:g}s.png", s.max_force_n, weakest) for d in s.durations_s)
    return PushSweep(settings, out, results, rows, weakest, figures)


def main(argv=None) -> int:
    def body() -> int:
        p = parser_for("python -m evaluation.push", __doc__, PushSweepSettings)
        sweep = run_push_sweep(settings_from(PushSweepSettings, p.parse_args(argv)))
        s = sweep.settings
        print_table(sweep.thresholds, sweep.requested_weakest, s.labels, s.durations_s, s.directions_deg)
        for r in sweep.tasks:
            if r["error"]:
                print(f"failed: {r['key']}: {r['error']}", file=sys.stderr)
        print(f"results written to {sweep.out}/ (push.json, push.csv, push_polar_*.png); survival = no fall within "
              f"{SURVIVAL_S:g} s after the push ends")
        return 0

    return run_command(body)


if __name__ == "__main__":
    sys.exit(main())
