"""Push-recovery sweep: the largest push each controller survives, in 8 directions.

    python -m evaluation.push --controllers stand,eco --speed 0.1 --durations 0.1 --out results/push

For each controller, push duration, direction (0 deg = forward, counter-clockwise, every
45 deg) and vulnerable moment (double support -> lift-off of the left foot, and of the
right foot), the threshold is found by bisection between 0 and --max-force N to 1 N
resolution. The reported threshold per direction is the smaller of the two moments (as in
the paper). **Survival: no fall (base below 0.25 m, tilt above 1 rad, or a non-foot link
on the floor) within 3 s after the push ends.**

Each (controller, duration, moment) walks to the moment once; every trial of its
bisections then starts from that snapshot (simulator + controller state) instead of
re-simulating the warm-up. Tasks run in parallel processes (--jobs) or on a Ray cluster
(--executor ray). Each finished task is written atomically to --out/tasks/<key>.json, its
key a digest of everything that changes its result (controller and its checkpoint hashes,
the model file, duration, moment, speed, warm-up, bisection range and resolution, seed,
directions); a re-run with the same --out runs only the tasks whose key is not there.
push.json / push.csv are rebuilt from all stored tasks made with the request's settings.
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path

from tqdm import tqdm

from evaluation.trials import (
    default_jobs, digest, load_records, worker_context, write_json_atomic, write_text_atomic,
)

DIRECTIONS_DEG = tuple(range(0, 360, 45))
MOMENTS = ("liftoff_left", "liftoff_right")
SURVIVAL_S = 3.0


@dataclass(frozen=True)
class PushTask:
    controller: str
    duration_s: float
    moment: str
    speed_mps: float
    warmup_s: float = 2.0
    max_force_n: float = 300.0
    resolution_n: float = 1.0
    seed: int = 0
    directions_deg: tuple = DIRECTIONS_DEG
    fingerprint: str = ""
    """:func:`evaluation.trials.controller_fingerprint` of the controller."""

    @property
    def key(self) -> str:
        """Identity of the task: a digest of everything that changes its result."""
        return digest(asdict(self))

    @property
    def settings_key(self) -> str:
        """Identity of the sweep's settings (not controller, duration or moment)."""
        return digest({k: v for k, v in asdict(self).items()
                       if k not in ("controller", "duration_s", "moment", "fingerprint")})


def _config(task: PushTask, pushes=(), duration_s=None):
    from sim.harness import EpisodeConfig, VelocityCommand

    return EpisodeConfig(duration_s=duration_s or task.warmup_s + 10.0, pushes=pushes, seed=task.seed,
                         command=VelocityCommand.constant(task.speed_mps), init_joint_noise_rad=0.0)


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


def summarize(task_results: list[dict]) -> list[dict]:
    """Rows per (controller, duration, direction): per-moment thresholds and their minimum."""
    rows: dict[tuple, dict] = {}
    for r in task_results:
        t = r["task"]
        for direction in t["directions_deg"]:
            key = (t["controller"], t["duration_s"], direction)
            row = rows.setdefault(key, {"controller": t["controller"], "duration_s": t["duration_s"],
                                        "direction_deg": direction, "errors": []})
            value = r["thresholds_n"].get(str(direction))
            row[f"threshold_{t['moment']}_n"] = value
            if r["error"]:
                row["errors"].append(r["error"])
    out = []
    for row in rows.values():
        values = [row.get(f"threshold_{m}_n") for m in MOMENTS]
        row["threshold_n"] = min(v for v in values if v is not None) if any(v is not None for v in values) else None
        row["impulse_ns"] = None if row["threshold_n"] is None else row["threshold_n"] * row["duration_s"]
        row["errors"] = "; ".join(row["errors"])
        out.append(row)
    return sorted(out, key=lambda r: (r["controller"], r["duration_s"], r["direction_deg"]))


def write_outputs(out: Path, task_results: list[dict]) -> list[dict]:
    rows = summarize(task_results)
    write_json_atomic(out / "push.json", {"survival": f"no fall within {SURVIVAL_S:g} s after the push ends",
                                          "tasks": task_results, "thresholds": rows})
    fields = ["controller", "duration_s", "direction_deg", "threshold_n", "impulse_ns",
              *[f"threshold_{m}_n" for m in MOMENTS], "errors"]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields)
    w.writeheader()
    w.writerows(rows)
    write_text_atomic(out / "push.csv", buf.getvalue())
    return rows


def polar_plot(rows: list[dict], duration_s: float, path: Path, max_force_n: float) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig = plt.figure(figsize=(5.5, 5.5))
    ax = fig.add_subplot(projection="polar")
    largest = 0.0
    for ctrl in sorted({r["controller"] for r in rows}):
        sel = sorted((r for r in rows if r["controller"] == ctrl and r["duration_s"] == duration_s),
                     key=lambda r: r["direction_deg"])
        if not sel:
            continue
        angles = np.radians([r["direction_deg"] for r in sel] + [sel[0]["direction_deg"]])
        forces = [r["threshold_n"] or 0.0 for r in sel] + [sel[0]["threshold_n"] or 0.0]
        ax.plot(angles, forces, marker="o", label=ctrl)
        largest = max(largest, *forces)
    ax.set_theta_zero_location("N")  # 0 deg = forward, counter-clockwise
    ax.set_rlim(0, min(max_force_n, 1.15 * largest) if largest > 0 else max_force_n)  # readable for small pushes
    ax.set_title(f"largest survived push [N], {duration_s:g} s pushes (impulse [N s] = N x {duration_s:g})\n"
                 "0° = forward, counter-clockwise; survival: no fall for 3 s after the push", fontsize=9)
    ax.legend(loc="lower left", bbox_to_anchor=(-0.15, -0.15), fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def execute(tasks: list[PushTask], *, executor: str, jobs: int, ray_address: str | None, on_result) -> None:
    """Run the tasks; the bar counts bisection trials (a task's unused budget is added when it
    ends), so that its ETA follows the work, not the few tasks."""
    budget = {t.key: max_trials(t) * len(t.directions_deg) for t in tasks}
    bar = tqdm(total=sum(budget.values()), desc="push sweep", unit="trial")

    def finished(result: dict, trials_ticked: int) -> None:
        bar.update(budget[result["key"]] - trials_ticked)
        on_result(result)

    if executor == "ray":
        try:
            import ray
        except ImportError:
            raise SystemExit("error: --executor ray needs Ray: pip install 'bruce-eco[ray]' (or pip install ray)")
        ray.init(address=ray_address, ignore_reinit_error=True)
        remote = ray.remote(run_task)
        pending = {remote.remote(t): t for t in tasks}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                pending.pop(ref)
                finished(ray.get(ref), 0)
    elif jobs <= 1:
        for t in tasks:
            result = run_task(t, bar.update)
            finished(result, min(result["trials"], budget[t.key]))
    else:
        import queue
        import threading

        manager = worker_context().Manager()
        progress, stop = manager.Queue(), threading.Event()

        def drain():
            while not stop.is_set():
                try:
                    bar.update(progress.get(timeout=0.2))
                except queue.Empty:
                    pass

        reader = threading.Thread(target=drain, daemon=True)
        reader.start()
        with ProcessPoolExecutor(max_workers=jobs, mp_context=worker_context()) as pool:
            for fut in as_completed([pool.submit(run_task, t, partial(progress.put, 1)) for t in tasks]):
                result = fut.result()
                finished(result, min(result["trials"], budget[result["key"]]))
        stop.set()
        reader.join()
        manager.shutdown()
    bar.close()


def main(argv=None) -> int:
    from evaluation.compare import UsageError, check_out_dir, current_fingerprints, parse_controllers, summary_records

    p = argparse.ArgumentParser(prog="python -m evaluation.push", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--controllers", default="mpc,ppo,eco",
                   help="comma-separated controller names (as in evaluation.compare), or NAME=CHECKPOINT")
    p.add_argument("--speed", type=float, default=0.1, help="walking speed command [m/s]")
    p.add_argument("--durations", default="0.1", help="push durations [s], comma-separated")
    p.add_argument("--max-force", type=float, default=300.0, help="upper end of the bisection [N]")
    p.add_argument("--resolution", type=float, default=1.0, help="bisection resolution [N]")
    p.add_argument("--warmup", type=float, default=2.0, help="walk this long before the push moment [s]")
    p.add_argument("--directions", default=",".join(map(str, DIRECTIONS_DEG)), help="degrees, comma-separated")
    p.add_argument("--seed", type=int, default=0, help="seed of the walking episode before the push")
    p.add_argument("--jobs", type=int, default=default_jobs(), help="worker processes")
    p.add_argument("--executor", choices=("local", "ray"), default="local", help="local process pool or a Ray cluster")
    p.add_argument("--ray-address", default=None, help="ray.init(address=...) (default: start or join a local Ray)")
    p.add_argument("--out", required=True, help="output folder (resumable: finished tasks are kept)")
    args = p.parse_args(argv)

    def fail(msg: str) -> int:
        print(f"error: {msg}", file=sys.stderr)
        return 2

    try:
        names, fingerprints = parse_controllers(args.controllers)
    except UsageError as exc:
        return fail(str(exc))
    try:
        durations = [float(x) for x in args.durations.split(",") if x.strip()]
        directions = tuple(float(x) for x in args.directions.split(",") if x.strip())
    except ValueError:
        return fail("--durations and --directions must be comma-separated numbers (e.g. --durations 0.1,0.2)")
    if not durations or not all(math.isfinite(d) and 0 < d <= 5.0 for d in durations):
        return fail(f"--durations must be finite push lengths in (0, 5] s, got {args.durations!r}")
    if not directions or not all(math.isfinite(a) and 0 <= a < 360 for a in directions):
        return fail(f"--directions must be finite angles in [0, 360) degrees, got {args.directions!r}")
    if not all(math.isfinite(v) and v > 0 for v in (args.max_force, args.resolution)) or args.resolution > args.max_force:
        return fail(f"--max-force and --resolution must be finite, positive and resolution <= max-force, "
                    f"got {args.max_force} and {args.resolution}")
    if not math.isfinite(args.speed) or abs(args.speed) > 1.0:
        return fail(f"--speed must be a finite speed within +-1 m/s, got {args.speed}")
    if not math.isfinite(args.warmup) or args.warmup < 0:
        return fail(f"--warmup must be a finite, non-negative number of seconds, got {args.warmup}")
    out = Path(args.out)
    try:
        check_out_dir(out)
    except UsageError as exc:
        return fail(str(exc))
    (out / "tasks").mkdir(exist_ok=True)

    tasks = [PushTask(c, d, m, args.speed, args.warmup, args.max_force, args.resolution, args.seed, directions,
                      fingerprints[c]) for c in names for d in durations for m in MOMENTS]
    stored = load_records(out / "tasks", "key")
    todo = [t for t in tasks if t.key not in stored]
    if len(todo) < len(tasks):
        print(f"resuming: {len(tasks) - len(todo)} of {len(tasks)} tasks already in {out}", file=sys.stderr)
    settings = tasks[0].settings_key
    current = current_fingerprints(stored, fingerprints)
    other = [r for r in stored.values() if r.get("settings_key") != settings]
    if other:
        print(f"note: {len(other)} tasks in {out}/tasks were made with other settings (speed, directions, force "
              f"range, warm-up, seed); kept on disk, left out of push.json", file=sys.stderr)

    def matching() -> list[dict]:
        return summary_records(stored, settings, current)

    def on_result(r: dict) -> None:
        if r["error"] is None:  # failed tasks are reported, and tried again by the next run
            write_json_atomic(out / "tasks" / f"{r['key']}.json", r)
        stored[r["key"]] = r
        write_outputs(out, matching())

    execute(todo, executor=args.executor, jobs=args.jobs, ray_address=args.ray_address, on_result=on_result)
    results = matching()
    rows = write_outputs(out, results)
    for d in durations:
        polar_plot(rows, d, out / f"push_polar_{d:g}s.png", args.max_force)
    print(f"{'controller':<10} {'dur[s]':>6} " + " ".join(f"{f'{a:g}°':>6}" for a in directions) + "   (threshold N)")
    for c in names:
        for d in durations:
            sel = {r["direction_deg"]: r for r in rows if r["controller"] == c and r["duration_s"] == d}
            cells = " ".join(f"{sel[a]['threshold_n']:>6.0f}" if sel.get(a) and sel[a]["threshold_n"] is not None
                             else f"{'-':>6}" for a in directions)
            print(f"{c:<10} {d:>6g} {cells}")
    for r in results:
        if r["error"]:
            print(f"failed: {r['key']}: {r['error']}", file=sys.stderr)
    print(f"results written to {out}/ (push.json, push.csv, push_polar_*.png); survival = no fall within "
          f"{SURVIVAL_S:g} s after the push ends")
    return 0


if __name__ == "__main__":
    sys.exit(main())
