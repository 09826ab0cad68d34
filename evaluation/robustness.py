"""Robustness: every controller under physics it was not designed or trained for.

    python -m evaluation.robustness --controllers mpc,ppo,eco --speed 0.15 --runs 5 --duration 20 \\
        --vary friction=0.3,0.7 --vary payload_kg=0.5,1.0 --vary motor_strength=0.8 \\
        --vary action_latency_s=0.01,0.02 --vary timestep_s=0.002

Each ``--vary NAME=V1,V2`` is a field of :class:`sim.physics.PhysicsVariation` (the harness
applies it to the model it simulates, never to a controller's own model). By default the
variations are swept one at a time around the nominal robot (which is always included);
``--grid`` runs every combination instead (with two variations, also a heat map of the grid
per controller: ``grid_<controller>.png``). Every trial goes through the comparison's trial
machinery (parallel workers, one atomic JSON per trial under --out/trials, resume that
reruns only trials whose settings or checkpoints changed), and the physics each trial ran
with is recorded in it. Writes summary.json, table.md (falls, speed, power per controller and
condition) and one heat-map figure per controller (fall rate and speed error per condition).
``--engine drake`` runs every trial in Drake (:mod:`sim.drake_engine`), refusing in one line a
variation it does not simulate.
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
from datetime import datetime
from pathlib import Path

import numpy as np

from controllers import registry
from evaluation.compare import UsageError, check_engine, check_out_dir, parse_controllers
from evaluation.trials import TrialSpec, clean_floats, default_jobs, load_trials, run_trials, write_json_atomic, write_text_atomic
from sim.harness import ENGINES
from sim.physics import PhysicsVariation, parse_variation, variation_names


def conditions(variations: list[tuple[str, list]], grid: bool) -> list[dict]:
    """The physics changes to run: nominal first, then one at a time (or the full grid)."""
    out: list[dict] = [{}]
    if grid:
        names = [n for n, _ in variations]
        for values in itertools.product(*[v for _, v in variations]):
            out.append(dict(zip(names, values)))
    else:
        for name, values in variations:
            out += [{name: v} for v in values]
    unique = []
    for c in out:
        changes = PhysicsVariation(**c).changes()  # validates; a nominal value drops out
        if changes not in unique:
            unique.append(changes)
    return unique


def condition_label(changes: dict) -> str:
    return "nominal" if not changes else ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                                                   for k, v in changes.items())


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m evaluation.robustness", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                                epilog="variation names: " + ", ".join(variation_names()))
    p.add_argument("--controllers", default="mpc,ppo,eco",
                   help=f"comma-separated names ({', '.join(registry.available())} or NAME=CHECKPOINT)")
    p.add_argument("--speed", type=float, default=0.15, help="commanded forward speed [m/s]")
    p.add_argument("--runs", type=int, default=5, help="repeated runs per controller and condition")
    p.add_argument("--duration", type=float, default=20.0, help="episode length [s], warm-up included")
    p.add_argument("--warmup", type=float, default=2.0, help="seconds excluded from the metrics")
    p.add_argument("--seed", type=int, default=0, help="seed of run 0 (run r uses seed + r)")
    p.add_argument("--vary", action="append", default=[], metavar="NAME=V1,V2",
                   help="a physics variation and its values (repeatable; see the names below)")
    p.add_argument("--grid", action="store_true", help="every combination of the variations, not one at a time")
    p.add_argument("--jobs", type=int, default=default_jobs(), help="worker processes")
    p.add_argument("--engine", choices=ENGINES, default="mujoco",
                   help="physics engine (as in evaluation.compare); drake refuses the variations it does not simulate")
    p.add_argument("--out", default=None, help="output folder (default: results/robustness-<timestamp>)")
    args = p.parse_args(argv)
    try:
        args.variations = [parse_variation(v) for v in args.vary]
        args.conditions = conditions(args.variations, args.grid)
    except (ValueError, TypeError) as exc:
        raise UsageError(str(exc))
    args.controller_names, args.fingerprints = parse_controllers(args.controllers)
    check_engine(args.engine)
    if args.engine == "drake":
        from sim.drake_engine import check_supported

        try:
            for changes in args.conditions:
                check_supported(PhysicsVariation(**changes))
        except ValueError as exc:
            raise UsageError(f"--vary: {exc}")
    if not math.isfinite(args.speed) or abs(args.speed) > 1.0:
        raise UsageError(f"--speed must be a finite speed within +-1 m/s, got {args.speed}")
    if not (math.isfinite(args.duration) and args.duration > 0) or not 0 <= args.warmup < args.duration:
        raise UsageError(f"--duration must be positive and --warmup in [0, duration), got {args.duration}, {args.warmup}")
    if args.runs < 1 or args.jobs < 1:
        raise UsageError("--runs and --jobs must be at least 1")
    if args.out is None:
        args.out = str(Path("results") / f"robustness-{datetime.now().strftime('%Y%m%d-%H%M%S')}")
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    check_out_dir(Path(args.out))
    return args


def summarize(records: list[dict], controllers: list[str], conds: list[dict], speed: float) -> list[dict]:
    rows = []
    for ctrl in controllers:
        for changes in conds:
            runs = [r for r in records if r["controller"] == ctrl and (r.get("physics") or {}) == changes]
            ok = [r for r in runs if not r.get("fell") and not r.get("failed")]
            def mean(key):
                values = [r[key] for r in ok if r.get(key) is not None]  # None: a NaN written as JSON null
                return float(np.mean(values)) if values else math.nan

            rows.append(dict(controller=ctrl, condition=condition_label(changes), physics=changes, runs=len(runs),
                             falls=sum(bool(r.get("fell")) for r in runs),
                             failures=sum(bool(r.get("failed")) for r in runs),
                             speed_mean_mps=mean("speed_mean_mps"), power_mean_w=mean("power_mean_w"),
                             cost_of_transport=mean("cost_of_transport"),
                             speed_error_pct=100 * (mean("speed_mean_mps") - speed) / speed if speed else math.nan))
    return rows


def format_table(rows: list[dict]) -> str:
    lines = ["| controller | condition | falls | speed [m/s] | speed error | power [W] | CoT |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        fmt = lambda v, f: "-" if not math.isfinite(v) else f.format(v)
        lines.append(f"| {r['controller']} | {r['condition']} | {r['falls']}/{r['runs']}"
                     + (f" ({r['failures']} failed)" if r["failures"] else "")
                     + f" | {fmt(r['speed_mean_mps'], '{:.3f}')} | {fmt(r['speed_error_pct'], '{:+.0f} %')} | "
                       f"{fmt(r['power_mean_w'], '{:.2f}')} | {fmt(r.get('cost_of_transport', math.nan), '{:.2f}')} |")
    return "\n".join(lines)


def heatmaps(rows: list[dict], controllers: list[str], out: Path) -> list[Path]:
    """Per controller: fall rate and speed error (colour) for every condition (rows)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for ctrl in controllers:
        mine = [r for r in rows if r["controller"] == ctrl]
        data = np.array([[r["falls"] / max(r["runs"], 1), abs(r["speed_error_pct"]) / 100 if math.isfinite(r["speed_error_pct"])
                          else math.nan] for r in mine])
        fig, ax = plt.subplots(figsize=(5.5, 0.45 * len(mine) + 1.4))
        shade = np.nan_to_num(data, nan=1.0)  # a condition with every run fallen: no speed, full colour
        im = ax.imshow(shade, cmap="Reds", vmin=0, vmax=1, aspect="auto")
        for i, r in enumerate(mine):
            ink = lambda j: "white" if shade[i, j] > 0.6 else "black"
            ax.text(0, i, f"{r['falls']}/{r['runs']}", ha="center", va="center", fontsize=8, color=ink(0))
            err = r["speed_error_pct"]
            ax.text(1, i, "fell" if not math.isfinite(err) else f"{err:+.0f} %", ha="center", va="center", fontsize=8,
                    color=ink(1))
        ax.set_xticks([0, 1], ["fall rate", "|speed error|"])
        ax.set_yticks(range(len(mine)), [r["condition"] for r in mine], fontsize=8)
        ax.set_title(f"{ctrl}: robustness (colour: 0 = good, 1 = all fell / 100 % error)", fontsize=9)
        paths.append(save_heatmap(fig, ax, im, out / f"robustness_{file_label(ctrl)}.png"))
    return paths


def file_label(controller: str) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in controller)


def save_heatmap(fig, ax, image, path: Path) -> Path:
    """Colour bar, layout, PNG at 110 dpi; closes the figure."""
    import matplotlib.pyplot as plt

    fig.colorbar(image, ax=ax, fraction=0.05)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def grid_heatmaps(rows: list[dict], controllers: list[str], variations: list[tuple[str, list]], out: Path) -> list[Path]:
    """With ``--grid`` over exactly two variations: per controller, the fall rate (colour) and the
    speed error (text) on the grid of their values (rows: the first variation, columns: the
    second; a nominal value is the model's)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    (name_a, values_a), (name_b, values_b) = variations
    paths = []
    for ctrl in controllers:
        mine = [r for r in rows if r["controller"] == ctrl]
        fall = np.full((len(values_a), len(values_b)), np.nan)
        text = np.full(fall.shape, "", dtype=object)
        for i, va in enumerate(values_a):
            for j, vb in enumerate(values_b):
                want = PhysicsVariation(**{name_a: va, name_b: vb}).changes()
                row = next((r for r in mine if r["physics"] == want), None)
                if row is None:
                    continue
                fall[i, j] = row["falls"] / max(row["runs"], 1)
                err = row["speed_error_pct"]
                text[i, j] = f"{row['falls']}/{row['runs']}\n" + ("fell" if not math.isfinite(err) else f"{err:+.0f} %")
        fig, ax = plt.subplots(figsize=(1.1 * len(values_b) + 2.2, 0.7 * len(values_a) + 1.3))
        im = ax.imshow(np.nan_to_num(fall, nan=0.0), cmap="Reds", vmin=0, vmax=1, aspect="auto")
        for i in range(len(values_a)):
            for j in range(len(values_b)):
                ax.text(j, i, text[i, j], ha="center", va="center", fontsize=8, color="white" if fall[i, j] > 0.6 else "black")
        label = lambda v: "nominal" if v is None else f"{v:g}" if isinstance(v, float) else str(v)
        ax.set_xticks(range(len(values_b)), [label(v) for v in values_b])
        ax.set_yticks(range(len(values_a)), [label(v) for v in values_a])
        ax.set_xlabel(name_b)
        ax.set_ylabel(name_a)
        ax.set_title(f"{ctrl}: falls / runs, speed error (colour: fall rate)", fontsize=9)
        paths.append(save_heatmap(fig, ax, im, out / f"grid_{file_label(ctrl)}.png"))
    return paths


def first_falls(rows: list[dict], controllers: list[str]) -> str:
    """Per controller, the conditions with at least one fall (the table's summary line)."""
    lines = []
    for ctrl in controllers:
        bad = [r["condition"] for r in rows if r["controller"] == ctrl and r["falls"]]
        lines.append(f"- {ctrl}: " + ("no fall" if not bad else "falls at " + "; ".join(bad)))
    return "\n".join(lines)


def main(argv=None) -> int:
    try:
        args = parse_args(argv)
    except UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    (out / "trials").mkdir(exist_ok=True)
    # controllers interleaved, so that the progress bar's rate (and ETA) is not that of the slowest first
    specs = [TrialSpec(controller=ctrl, speed_cmd_mps=args.speed, run=run, seed=args.seed + run, duration_s=args.duration,
                       warmup_s=args.warmup, fingerprint=args.fingerprints[ctrl], physics=changes, engine=args.engine)
             for changes in args.conditions for run in range(args.runs) for ctrl in args.controller_names]
    stored = load_trials(out / "trials")
    todo = [s for s in specs if s.key not in stored]
    if len(todo) < len(specs):
        print(f"resuming: {len(specs) - len(todo)} of {len(specs)} trials already in {out}", file=sys.stderr)

    def current() -> list[dict]:
        return [stored[s.key] for s in specs if s.key in stored]

    def write(records):
        rows = summarize(records, args.controller_names, args.conditions, args.speed)
        write_json_atomic(out / "summary.json", {"speed_cmd_mps": args.speed, "runs": args.runs,
                                                 "duration_s": args.duration, "rows": rows, "trials": records})
        write_text_atomic(out / "table.md", "# Robustness\n\n" + format_table(rows) + "\n")
        return rows

    def on_result(spec, record):
        write_json_atomic(out / "trials" / f"{spec.key}.json", record)
        stored[spec.key] = clean_floats(record)
        write(current())

    run_trials(todo, jobs=args.jobs, desc="robustness", on_result=on_result)
    rows = write(current())
    figures = heatmaps(rows, args.controller_names, out)
    if args.grid and len(args.variations) == 2:
        figures += grid_heatmaps(rows, args.controller_names, args.variations, out)
    with open(out / "table.md", "a") as fh:
        fh.write("\n" + first_falls(rows, args.controller_names) + "\n\n" + "".join(f"![{p.stem}]({p.name})\n" for p in figures))
    print(format_table(rows))
    print(first_falls(rows, args.controller_names))
    print(f"results written to {out}/ (summary.json, table.md, {', '.join(p.name for p in figures)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
