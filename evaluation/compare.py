"""Compare controllers on BRUCE: speed tracking, motor power / energy, body height, CoT.

    python -m evaluation.compare --controllers stand,zero --speeds 0.0 --runs 2 --duration 5

Each (controller, speed, run) is one harness episode; run r uses seed ``seed + r`` (it
perturbs the initial joint angles). Metrics are measured after ``--warmup`` seconds.

Every finished trial is written atomically to ``--out``/trials/<key>.json, its key a digest
of everything that changes its result (controller, its options and checkpoint hashes, the
model file, command, duration, warm-up, seed). Re-running with the same ``--out`` runs only
the trials whose key is not there. summary.json, summary.csv and report.md are rebuilt from
all trials in the folder made with the request's settings (any controller or speed, with
its current checkpoint); trials made with other settings stay on disk, out of the summary.
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import os
import re
import sys
from datetime import datetime
from pathlib import Path

import numpy as np

from controllers import registry
from evaluation.trials import (
    TrialSpec, clean_floats, controller_fingerprint, default_jobs, load_records, run_trials, write_json_atomic,
    write_text_atomic,
)

SUMMARY_FIELDS = (
    "controller", "speed_cmd_mps", "run", "seed", "fell", "duration_s", "speed_mean_mps", "speed_error_mps",
    "power_mean_w", "energy_j", "body_height_mean_m", "body_height_std_m", "cost_of_transport",
    "lateral_speed_mean_mps", "yaw_rate_mean_radps", "fall_reason", "failed", "error",
)
TABLE_METRICS = (
    ("speed_mean_mps", "speed [m/s]"), ("lateral_speed_mean_mps", "vy [m/s]"), ("yaw_rate_mean_radps", "yaw rate [rad/s]"),
    ("power_mean_w", "power [W]"), ("energy_j", "energy [J]"),
    ("body_height_mean_m", "height [m]"), ("cost_of_transport", "CoT"),
)


class UsageError(Exception):
    """Bad command-line input: printed as one line, exit code 2."""


def _float_list(text: str, what: str) -> list[float]:
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise UsageError(f"--{what} must be comma-separated numbers, got {text!r} (example: --{what} 0.1,0.15,0.2)")
    if not values or not all(math.isfinite(v) for v in values):
        raise UsageError(f"--{what} needs at least one finite number, got {text!r}")
    return values


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m evaluation.compare", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--controllers", default="mpc,ppo,eco",
                   help=f"comma-separated names: {', '.join(registry.available())}, NAME=CHECKPOINT or "
                        "package.module:Factory")
    p.add_argument("--speeds", default="0.1,0.15,0.2", help="commanded forward speeds [m/s], comma-separated")
    p.add_argument("--vy", type=float, default=0.0, help="commanded lateral speed [m/s]")
    p.add_argument("--yaw-rate", type=float, default=0.0, help="commanded yaw rate [rad/s]")
    p.add_argument("--runs", type=int, default=10, help="repeated runs per controller and speed")
    p.add_argument("--duration", type=float, default=12.0, help="episode length [s], warm-up included")
    p.add_argument("--warmup", type=float, default=2.0, help="seconds excluded from the metrics")
    p.add_argument("--seed", type=int, default=0, help="seed of run 0 (run r uses seed + r)")
    p.add_argument("--jobs", type=int, default=default_jobs(), help="worker processes")
    p.add_argument("--out", default=None, help="output folder (default: results/compare-<timestamp>)")
    p.add_argument("--save-records", action="store_true", help="also save every run's per-step record (.npz)")
    p.add_argument("--videos", action="store_true",
                   help="also render a 6 s GIF of run 0 of each controller at the first speed into the report")
    args = p.parse_args(argv)

    args.controller_names, args.fingerprints = parse_controllers(args.controllers)
    args.speed_list = _float_list(args.speeds, "speeds")
    if any(abs(v) > 1.0 for v in args.speed_list):
        raise UsageError(f"--speeds {args.speeds}: BRUCE walks at |v| <= 1.0 m/s; give speeds in m/s")
    if not math.isfinite(args.vy) or abs(args.vy) > 0.5:
        raise UsageError(f"--vy must be a finite lateral speed within +-0.5 m/s, got {args.vy}")
    if not math.isfinite(args.yaw_rate) or abs(args.yaw_rate) > 2.0:
        raise UsageError(f"--yaw-rate must be a finite turning rate within +-2 rad/s, got {args.yaw_rate}")
    if not args.duration > 0 or not math.isfinite(args.duration):
        raise UsageError(f"--duration must be a positive number of seconds, got {args.duration}")
    if not 0 <= args.warmup < args.duration:
        raise UsageError(f"--warmup must be in [0, duration), got {args.warmup} with --duration {args.duration}")
    if args.runs < 1:
        raise UsageError(f"--runs must be at least 1, got {args.runs}")
    if args.jobs < 1:
        raise UsageError(f"--jobs must be at least 1, got {args.jobs}")
    if args.out is None:
        args.out = str(Path("results") / f"compare-{datetime.now().strftime('%Y%m%d-%H%M%S')}")
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    check_out_dir(Path(args.out))
    return args


def parse_controllers(text: str) -> tuple[list[str], dict[str, str]]:
    """--controllers as names and their fingerprints; a name that does not resolve is a UsageError."""
    names = [c.strip() for c in text.split(",") if c.strip()]
    if not names:
        raise UsageError("--controllers is empty; give names such as --controllers stand,zero")
    fingerprints = {}
    for name in names:
        try:
            fingerprints[name] = controller_fingerprint(name, registry.resolve(name))
        except registry.ControllerError as exc:
            raise UsageError(f"{exc} (fix --controllers)")
    return names, fingerprints


def check_out_dir(out: Path) -> None:
    """An --out folder that exists (or can be made in an existing folder) and is writable."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} is a file, not a folder; give a folder")
    if not out.parent.is_dir():
        raise UsageError(f"--out {out}: parent folder {out.parent} does not exist; create it first (mkdir -p {out.parent})")
    if not os.access(out if out.exists() else out.parent, os.W_OK | os.X_OK):
        raise UsageError(f"--out {out}: no permission to write there; choose another folder")
    try:
        out.mkdir(exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot write there ({exc.strerror or exc}); choose another folder")


def aggregate(records: list[dict]) -> list[dict]:
    """mean and std per (controller, speed) over the runs that neither fell nor failed."""
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        groups.setdefault((r["controller"], r["speed_cmd_mps"]), []).append(r)
    rows = []
    for (ctrl, speed), runs in sorted(groups.items()):
        ok = [r for r in runs if not r.get("fell") and not r.get("failed")]
        row = dict(controller=ctrl, speed_cmd_mps=speed, runs=len(runs),
                   falls=sum(bool(r.get("fell")) for r in runs), failures=sum(bool(r.get("failed")) for r in runs))
        for key, _ in TABLE_METRICS:
            vals = np.array([r[key] for r in ok if r.get(key) is not None], dtype=float)
            vals = vals[np.isfinite(vals)]
            row[f"{key}_mean"] = float(vals.mean()) if len(vals) else math.nan
            row[f"{key}_std"] = float(vals.std()) if len(vals) else math.nan
        rows.append(row)
    return rows


def format_table(rows: list[dict]) -> str:
    head = ["controller", "v_cmd", "falls"] + [label for _, label in TABLE_METRICS]
    lines = [head]
    for r in rows:
        cells = [r["controller"], f"{r['speed_cmd_mps']:.3f}", f"{r['falls']}/{r['runs']}"
                 + (f" ({r['failures']} failed)" if r["failures"] else "")]
        for key, _ in TABLE_METRICS:
            m, s = r[f"{key}_mean"], r[f"{key}_std"]
            cells.append("-" if not math.isfinite(m) else f"{m:.4g} ± {s:.2g}")
        lines.append(cells)
    widths = [max(len(row[i]) for row in lines) for i in range(len(head))]
    fmt = lambda row: "  ".join(c.ljust(w) for c, w in zip(row, widths))
    return "\n".join([fmt(lines[0]), "  ".join("-" * w for w in widths)] + [fmt(r) for r in lines[1:]])


def write_summary(out: Path, records: list[dict], args: argparse.Namespace) -> None:
    records = sorted(records, key=lambda r: (r["controller"], r["speed_cmd_mps"], r["run"]))
    write_json_atomic(out / "summary.json", records)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=SUMMARY_FIELDS, extrasaction="ignore")
    writer.writeheader()
    for r in records:
        writer.writerow({k: r.get(k) for k in SUMMARY_FIELDS})
    write_text_atomic(out / "summary.csv", buf.getvalue())
    table = format_table(aggregate(records))
    notes = [f"- `{r['controller']}` v={r['speed_cmd_mps']} run {r['run']}: "
             + (f"FAILED: {r['error']}" if r.get("failed") else f"fell at {r.get('fall_time_s'):.2f} s ({r.get('fall_reason')})")
             for r in records if r.get("failed") or r.get("fell")]
    report = [
        "# Controller comparison", "",
        f"Command: python -m evaluation.compare {' '.join(sys.argv[1:]) if args.argv is None else ' '.join(args.argv)}", "",
        f"Episodes of {args.duration} s; metrics over the window after a {args.warmup} s warm-up; "
        "power is sum over the 10 leg joints of |tau qdot| at every 1 kHz physics step; "
        "mean ± std over the runs that did not fall or fail.", "",
        "```", table, "```", "",
    ]
    if notes:
        report += ["## Falls and failures", ""] + notes + [""]
    write_text_atomic(out / "report.md", "\n".join(report))


def file_stem(controller: str) -> str:
    """A controller name ("ppo=runs/x/checkpoint.pt", "pkg.mod:Factory") as a safe file name."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", controller).strip("_")


def current_fingerprints(stored: dict[str, dict], requested: dict[str, str]) -> dict[str, str | None]:
    """Fingerprint of every controller that has stored trials, as its files are now."""
    current = dict(requested)
    for name in {r["controller"] for r in stored.values()} - set(current):
        try:
            current[name] = controller_fingerprint(name)
        except Exception:  # a controller that no longer exists: its trials stay out
            current[name] = None
    return current


def summary_records(stored: dict[str, dict], settings: str, fingerprints: dict) -> list[dict]:
    """The stored trials made with these settings, of controllers whose files are unchanged."""
    return [r for r in stored.values()
            if r.get("settings_key") == settings and r.get("fingerprint") == fingerprints.get(r["controller"])]


def write_figures(out: Path, records: list[dict], args) -> list[Path]:
    from evaluation.figures import power_bars, speed_tracking, trace_figures

    traces = {}
    for ctrl in args.controller_names:
        for speed in args.speed_list:
            for folder, name in (("traces", f"{file_stem(ctrl)}_v{speed:.3f}.npz"), ("records", f"{file_stem(ctrl)}_v{speed:.3f}_run0.npz")):
                if (out / folder / name).exists():
                    traces[(ctrl, speed)] = out / folder / name
    groups, order = aggregate(records), args.controller_names
    paths = [speed_tracking(groups, out / "speed_tracking.png", order), power_bars(groups, out / "power.png", order)]
    paths += trace_figures(traces, args.warmup, out, order)
    with open(out / "report.md", "a") as fh:
        fh.write("## Figures\n\n" + "".join(f"![{p.stem}]({p.name})\n" for p in paths))
    if getattr(args, "videos", False):
        clips = write_videos(out, traces, args)
        with open(out / "report.md", "a") as fh:
            fh.write("\n## Videos (run 0, first 6 s)\n\n" + "".join(f"![{p.stem}]({p.name})\n" for p in clips))
        paths += clips
    return paths


def write_videos(out: Path, traces: dict, args) -> list[Path]:
    """One short GIF per controller from its saved run-0 record at the first speed."""
    from sim.robot import load_model
    from sim.video import record_video

    model, clips = load_model(), []
    for ctrl in args.controller_names:
        path = traces.get((ctrl, args.speed_list[0]))
        if path is None:
            continue
        with np.load(path) as f:
            clips.append(record_video(ctrl, f["t"], f["qpos"], f["command"], model,
                                      out / f"video_{file_stem(ctrl)}.gif", fps=10, width=320, height=240, max_s=6.0))
    return clips


def main(argv: list[str] | None = None) -> int:
    try:
        args = parse_args(argv)
    except UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    args.argv = argv
    out = Path(args.out)
    (out / "traces").mkdir(exist_ok=True)
    (out / "trials").mkdir(exist_ok=True)
    if args.save_records:
        (out / "records").mkdir(exist_ok=True)

    specs = []  # controllers interleaved, so that the progress bar's ETA is not that of the slowest first
    for run in range(args.runs):
        for speed in args.speed_list:
            for ctrl in args.controller_names:
                rec = str(out / "records" / f"{file_stem(ctrl)}_v{speed:.3f}_run{run}.npz") if args.save_records else None
                if run == 0 and not args.save_records:  # one trace per group for the figures
                    rec = str(out / "traces" / f"{file_stem(ctrl)}_v{speed:.3f}.npz")
                specs.append(TrialSpec(controller=ctrl, speed_cmd_mps=speed, run=run, seed=args.seed + run,
                                       duration_s=args.duration, warmup_s=args.warmup, vy_cmd_mps=args.vy,
                                       yaw_rate_cmd_radps=args.yaw_rate, fingerprint=args.fingerprints[ctrl],
                                       record_path=rec))
    stored = load_records(out / "trials", "trial_key")
    todo = [s for s in specs if s.key not in stored]
    if len(todo) < len(specs):
        print(f"resuming: {len(specs) - len(todo)} of {len(specs)} runs already in {out}", file=sys.stderr)
    settings = specs[0].settings_key
    fingerprints = current_fingerprints(stored, args.fingerprints)
    other = [r for r in stored.values() if r.get("settings_key") != settings]
    if other:
        print(f"note: {len(other)} trials in {out}/trials were made with other settings (duration, warm-up, "
              f"command, seed); kept on disk, left out of this summary", file=sys.stderr)

    def on_result(spec, record):
        write_json_atomic(out / "trials" / f"{spec.key}.json", record)
        stored[spec.key] = clean_floats(record)  # as a resumed run reads it back
        write_summary(out, summary_records(stored, settings, fingerprints), args)

    run_trials(todo, jobs=args.jobs, desc="compare", on_result=on_result)
    records = summary_records(stored, settings, fingerprints)
    write_summary(out, records, args)
    figures = write_figures(out, records, args)
    print(format_table(aggregate(records)))
    failed = [r for r in records if r.get("failed")]
    for r in failed:
        print(f"failed: {r['controller']} v={r['speed_cmd_mps']} run {r['run']}: {r['error']}", file=sys.stderr)
    print(f"results written to {out}/ (summary.json, summary.csv, report.md, {', '.join(p.name for p in figures)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
