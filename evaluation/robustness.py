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
variation it does not simulate. As a library: ``run_robustness(RobustnessSettings(...))`` ->
:class:`Robustness`.
"""

from __future__ import annotations

import itertools
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from controllers import registry
from evaluation.cli import (
    DEFAULT_CONTROLLERS, UsageError, check_engine, controller_fingerprints, names, option, output_folder, parser_for,
    run_command, settings_from,
)
from evaluation.parallel import default_jobs, run_parallel
from evaluation.trials import TrialSpec, clean_floats, load_trials, run_trial, write_json_atomic
from sim.files import write_text_atomic
from sim.engine import DEFAULT_ENGINE, ENGINES, engine_class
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


def parse_variations(texts: list[str]) -> tuple[tuple[str, tuple], ...]:
    """``--vary NAME=V1,V2`` options -> (name, values) per variation."""
    return tuple((name, tuple(values)) for name, values in map(parse_variation, texts))


@dataclass(frozen=True)
class RobustnessSettings:
    """One robustness grid; each field is a flag of ``python -m evaluation.robustness``, its help the field's."""

    controllers: tuple[str, ...] = field(default=DEFAULT_CONTROLLERS, metadata=option(
        "comma-separated names ({available} or NAME=CHECKPOINT)", parse=names))
    speed_mps: float = field(default=0.15, metadata=option("commanded forward speed [m/s]", flag="--speed"))
    runs: int = field(default=5, metadata=option("repeated runs per controller and condition"))
    duration_s: float = field(default=20.0, metadata=option("episode length [s], warm-up included", flag="--duration"))
    warmup_s: float = field(default=2.0, metadata=option("seconds excluded from the metrics", flag="--warmup"))
    seed: int = field(default=0, metadata=option("seed of run 0 (run r uses seed + r)"))
    variations: tuple[tuple[str, tuple], ...] = field(default=(), metadata=option(
        "a physics variation and its values (repeatable; see the names below)", flag="--vary", parse=parse_variations,
        action="append", metavar="NAME=V1,V2"))
    """(field of :class:`sim.physics.PhysicsVariation`, its values) per variation."""
    grid: bool = field(default=False, metadata=option("every combination of the variations, not one at a time"))
    jobs: int = field(default_factory=default_jobs, metadata=option("worker processes"))
    engine: str = field(default=DEFAULT_ENGINE, metadata=option(
        "physics engine (as in evaluation.compare); drake refuses the variations it does not simulate", choices=ENGINES))
    out: Path | None = field(default=None, metadata=option("output folder (default: results/robustness-<timestamp>)",
                                                           parse=Path))

    def __post_init__(self):
        try:
            changes = self.conditions
        except (ValueError, TypeError) as exc:
            raise UsageError(str(exc)) from None
        try:
            for c in changes:
                engine_class(self.engine).check_variation(PhysicsVariation(**c))
        except ValueError as exc:
            raise UsageError(f"--vary: {exc}") from None
        if not math.isfinite(self.speed_mps) or abs(self.speed_mps) > 1.0:
            raise UsageError(f"--speed must be a finite speed within +-1 m/s, got {self.speed_mps}")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0) or not 0 <= self.warmup_s < self.duration_s:
            raise UsageError(f"--duration must be positive and --warmup in [0, duration), got {self.duration_s}, "
                             f"{self.warmup_s}")
        if self.runs < 1 or self.jobs < 1:
            raise UsageError("--runs and --jobs must be at least 1")

    @property
    def conditions(self) -> list[dict]:
        """The physics changes to run (:func:`conditions`)."""
        return conditions([(n, list(v)) for n, v in self.variations], self.grid)


@dataclass(frozen=True)
class Robustness:
    """What :func:`run_robustness` measured."""

    settings: RobustnessSettings
    out: Path
    rows: list[dict]
    """Per controller and condition: runs, falls, failures, mean speed, power and CoT (:func:`summarize`)."""
    trials: list[dict]
    """The trial records of the request."""
    figures: tuple[Path, ...]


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


def run_robustness(settings: RobustnessSettings, run_missing: bool = True) -> Robustness:
    """Run the trials of ``settings`` that its folder does not hold yet (``run_missing=False``:
    none); write summary.json, table.md and the heat maps from the request's stored trials. Bad
    controllers are a UsageError before anything is written."""
    s = settings
    fingerprints = controller_fingerprints(s.controllers)
    check_engine(s.engine)
    out = output_folder(s.out, "robustness")
    (out / "trials").mkdir(exist_ok=True)
    conds = s.conditions
    # controllers interleaved, so that the progress bar's rate (and ETA) is not that of the slowest first
    specs = [TrialSpec(controller=ctrl, speed_cmd_mps=s.speed_mps, run=run, seed=s.seed + run, duration_s=s.duration_s,
                       warmup_s=s.warmup_s, fingerprint=fingerprints[ctrl], physics=changes, engine=s.engine)
             for changes in conds for run in range(s.runs) for ctrl in s.controllers]
    stored = load_trials(out / "trials")
    todo = [spec for spec in specs if spec.key not in stored] if run_missing else []
    if run_missing and len(todo) < len(specs):
        print(f"resuming: {len(specs) - len(todo)} of {len(specs)} trials already in {out}", file=sys.stderr)

    def current() -> list[dict]:
        return [stored[spec.key] for spec in specs if spec.key in stored]

    def write(records):
        rows = summarize(records, list(s.controllers), conds, s.speed_mps)
        write_json_atomic(out / "summary.json", {"speed_cmd_mps": s.speed_mps, "runs": s.runs,
                                                 "duration_s": s.duration_s, "rows": rows, "trials": records})
        write_text_atomic(out / "table.md", "# Robustness\n\n" + format_table(rows) + "\n")
        return rows

    def on_result(spec, record):
        write_json_atomic(out / "trials" / f"{spec.key}.json", record)
        stored[spec.key] = clean_floats(record)
        write(current())

    run_parallel(run_trial, todo, jobs=s.jobs, desc="robustness", unit="trial", on_result=on_result)
    records = current()
    rows = write(records)
    figures = heatmaps(rows, list(s.controllers), out)
    if s.grid and len(s.variations) == 2:
        figures += grid_heatmaps(rows, list(s.controllers), [(n, list(v)) for n, v in s.variations], out)
    with open(out / "table.md", "a") as fh:
        fh.write("\n" + first_falls(rows, list(s.controllers)) + "\n\n" + "".join(f"![{p.stem}]({p.name})\n" for p in figures))
    return Robustness(settings, out, rows, records, tuple(figures))


def main(argv=None) -> int:
    def body() -> int:
        p = parser_for("python -m evaluation.robustness", __doc__, RobustnessSettings,
                       epilog="variation names: " + ", ".join(variation_names()), available=", ".join(registry.available()))
        result = run_robustness(settings_from(RobustnessSettings, p.parse_args(argv)))
        print(format_table(result.rows))
        print(first_falls(result.rows, list(result.settings.controllers)))
        print(f"results written to {result.out}/ (summary.json, table.md, {', '.join(p.name for p in result.figures)})")
        return 0

    return run_command(body)


if __name__ == "__main__":
    sys.exit(main())
