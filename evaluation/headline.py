"""The results page in one command: comparison (nominal and varied), push sweep, energy models.

    python -m evaluation.headline --out docs/results

runs :func:`evaluation.compare.run_comparison` under both conditions and
:func:`evaluation.push.run_push_sweep` on the committed controllers (their trials, traces and tasks
in ``--work``, resumable like those commands), then writes ``--out``/README.md (tables, figures, the date, the commit, the
checkpoints' SHA-256 digests and how long each step took) and copies the headline table into
``--readme`` between the lines ``<!-- results:start -->`` and ``<!-- results:end -->``, so
that no number of the README is copied by hand.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import shutil
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from controllers import registry
from controllers.eco_policy.store import checkpoints_for, repo_relative
from evaluation import compare, push
from evaluation.cli import (
    DEFAULT_CONTROLLERS, DEFAULT_SPEEDS_MPS, MAX_PUSH_FORCE_N, add_options, describe, names, numbers, option,
    run_command, settings_from, text_of,
)
from evaluation.parallel import default_jobs
from evaluation.trials import model_digest
from sim.files import write_text_atomic
from sim.actuator import BEAR_KOALA, COPPER_LOSS_BAND
from sim.metrics import ELECTRICAL_METRICS, band_metric
from sim.robot import MODEL_FILE

MARK_START = "<!-- results:start -->"
MARK_END = "<!-- results:end -->"
CONDITIONS = ("nominal", "varied")


@dataclass(frozen=True)
class HeadlineSettings:
    """What the page measures (each field is a flag, its help the field's: ``--push-speed-mps 0.1``)."""

    controllers: str = field(default=text_of(DEFAULT_CONTROLLERS), metadata=option("controllers, as in evaluation.compare"))
    reference: str = field(default="eco", metadata=option("controller whose power the others are divided by"))
    speeds: str = field(default=text_of(DEFAULT_SPEEDS_MPS), metadata=option(
        "commanded forward speeds of the comparison [m/s]"))
    runs: int = field(default=10, metadata=option("runs per controller, speed and condition"))
    duration_s: float = field(default=20.0, metadata=option("episode length of the comparison [s]"))
    warmup_s: float = field(default=2.0, metadata=option(
        "seconds excluded from the metrics; the push sweep's walk before the push [s]"))
    seed: int = field(default=0, metadata=option("seed of run 0"))
    push_speed_mps: float = field(default=0.1, metadata=option("walking speed of the push sweep [m/s]"))
    push_durations: str = field(default="0.1", metadata=option("push durations of the sweep [s]"))
    push_directions: str = field(default="8", metadata=option("push directions, as in evaluation.push"))
    push_max_force_n: float = field(default=MAX_PUSH_FORCE_N, metadata=option("upper end of the push bisection [N]"))
    push_resolution_n: float = field(default=1.0, metadata=option("push bisection resolution [N]"))
    mpc_default: str = field(default="mpc", metadata=option(
        "the default model-based controller; when it is among --controllers, --mpc-variants are measured too"))
    mpc_variants: str = field(
        default="centroidal_mpc,controllers.mpc.variants:mpc_low_impact,controllers.mpc.variants:centroidal_mpc_low_impact",
        metadata=option("model-based variants compared under both conditions; the page reports the power ratio of "
                        "the best of them (least nominal power, no fall) next to the default's"))

    def __post_init__(self):
        if self.runs < 1 or not self.duration_s > self.warmup_s >= 0:
            raise ValueError(f"need runs >= 1 and duration_s > warmup_s >= 0, got {self.runs}, {self.duration_s}, "
                             f"{self.warmup_s}")
        for name, parse in (("speeds", numbers), ("push_durations", numbers), ("push_directions", push.parse_directions)):
            try:
                parse(getattr(self, name))
            except ValueError as exc:
                raise ValueError(f"--{name.replace('_', '-')}: {exc}") from None

    @property
    def variants(self) -> list[str]:
        """The MPC variants measured besides ``controllers`` (none without the default MPC among them)."""
        given = names(self.controllers)
        if self.mpc_default not in given:
            return []
        return [v for v in names(self.mpc_variants) if v not in given]

    @property
    def compared(self) -> list[str]:
        """Every controller of the comparison: ``controllers``, then the MPC variants."""
        return [*names(self.controllers), *self.variants]

    def compare_settings(self, condition: str, out: Path, jobs: int) -> compare.CompareSettings:
        """The comparison of one condition, every controller and MPC variant."""
        return compare.CompareSettings(
            controllers=tuple(self.compared), speeds_mps=numbers(self.speeds), runs=self.runs, duration_s=self.duration_s,
            warmup_s=self.warmup_s, seed=self.seed, condition=condition, reference=self.reference, jobs=jobs, out=out)

    def push_settings(self, out: Path, jobs: int) -> push.PushSweepSettings:
        """The push sweep, of ``controllers`` only."""
        return push.PushSweepSettings(
            out=out, controllers=names(self.controllers), speed_mps=self.push_speed_mps,
            durations_s=numbers(self.push_durations), directions_deg=push.parse_directions(self.push_directions),
            max_force_n=self.push_max_force_n, resolution_n=self.push_resolution_n, warmup_s=self.warmup_s,
            seed=self.seed, jobs=jobs)


def estimate_s(s: HeadlineSettings, jobs: int) -> float:
    """Wall-clock estimate from the comparison's real-time factors: both conditions (the MPC
    variants included), and per push task the walk to the moment plus every bisection trial
    (push and 3 s after it)."""
    rtf = {n: compare.REAL_TIME_FACTOR.get(compare.kind_of(n), 1.0) for n in s.compared}
    n_speeds = len(numbers(s.speeds))
    cpu = sum(len(CONDITIONS) * s.runs * n_speeds * s.duration_s / rtf[n] for n in s.compared)
    durations = numbers(s.push_durations)
    n_dirs = len(push.parse_directions(s.push_directions))
    trials = 1 + max(0, math.ceil(math.log2(s.push_max_force_n / s.push_resolution_n)))
    for n in names(s.controllers):
        for d in durations:
            cpu += len(push.MOMENTS) * (s.warmup_s + 1.0 + n_dirs * trials * (d + push.SURVIVAL_S)) / rtf[n]
    return 3 * compare.WORKER_START_S + cpu / max(1, jobs)


def _workers(jobs: int) -> str:
    return f"{jobs} worker" + ("s" if jobs != 1 else "")


def git_stamp() -> str:
    """Short commit of the working tree, "+ uncommitted changes" when it has some."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True).stdout
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True,
                               check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return "unknown commit (not a git checkout)"
    return f"commit `{head.strip()}`" + (" + uncommitted changes" if dirty.strip() else "")


def sha256_16(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def runs_took(path: Path, took: dict[str, float]) -> dict[str, float]:
    """How long each step's runs took: a step that resumed finished runs from ``--work`` (much
    faster than the stored time of the invocation that made them) keeps the stored time."""
    stored = json.loads(path.read_text()) if path.exists() else {}
    merged = {k: v if v >= 0.5 * stored.get(k, 0.0) else stored[k] for k, v in took.items()}
    merged["total"] = sum(v for k, v in merged.items() if k != "total")
    write_text_atomic(path, json.dumps(merged, indent=1))
    return merged


def checkpoint_lines(names: list[str]) -> list[str]:
    """One line per controller: the checkpoint files it may run with their digests (the first
    16 hex digits of SHA-256, as in the trials' fingerprints), or that it has none."""
    lines = []
    for name in names:
        label, path = registry.split_label(name)
        paths = [Path(path)] if path else checkpoints_for(name) if name in registry.LEARNED else []
        files = ", ".join(f"`{repo_relative(p)}` `{sha256_16(p)}`" for p in paths) or "no checkpoint (model-based)"
        lines.append(f"- `{label}`: {files}")
    return lines


def _md(text: str) -> str:
    """Text for a markdown table cell (a "|" would end the cell)."""
    return text.replace("|", "\\|")


def _num(value, fmt: str) -> str:
    return "-" if value is None or not math.isfinite(value) else format(value, fmt)


HEADLINE_COLUMNS = (("speed_mean_mps", "speed [m/s]", ".3f"), ("power_mean_w", "Σ\\|τ·q̇\\| [W]", ".3g"),
                    ("positive_power_w", "Σ max(τ·q̇, 0) [W]", ".3g"), ("electrical_power_w", "electrical [W]", ".3g"),
                    ("electrical_regen_power_w", "electrical, regen. [W]", ".3g"), ("cost_of_transport", "CoT", ".2f"))
"""The headline table's columns; an electrical one shows its value at the central coefficient and,
in brackets, at the ends of the band (:func:`band_cell`)."""
BAND_NOTE = (f"electrical power at the central copper-loss coefficient R / k_t² = {BEAR_KOALA.copper_loss_w_per_nm2:.2f} "
             "W/(N m)², in brackets at the ends of its band, "
             + "-".join(f"{a.copper_loss_w_per_nm2:.2f}" for a in COPPER_LOSS_BAND.values())
             + " (the winding resistance is not public)")


def band_cell(values: dict, metric: str, fmt: str, suffix: str = "_mean") -> str:
    """A table cell of ``metric`` from ``values`` (keyed ``<metric><suffix>``): for an electrical
    metric "central (low-high)", the band's ends from :func:`sim.metrics.band_metric`."""
    cell = _num(values.get(f"{metric}{suffix}"), fmt)
    if metric not in ELECTRICAL_METRICS:
        return cell
    ends = [_num(values.get(f"{band_metric(metric, level)}{suffix}"), fmt) for level in COPPER_LOSS_BAND]
    return cell if all(e == "-" for e in ends) else f"{cell} ({'-'.join(ends)})"


def headline_table(groups: dict[str, list[dict]], labels: list[str]) -> str:
    """Markdown: per controller and speed the nominal means and the falls under both conditions."""
    head = ["controller", "v_cmd [m/s]", *(label for _, label, _ in HEADLINE_COLUMNS), "falls nominal / varied"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    by = {(c, g["controller"], g["speed_cmd_mps"]): g for c, rows in groups.items() for g in rows}
    for label in labels:
        for speed in sorted({g["speed_cmd_mps"] for g in groups["nominal"] if g["controller"] == label}):
            g = by["nominal", label, speed]
            falls = " / ".join(f"{by[c, label, speed]['falls']}/{by[c, label, speed]['runs']}" if (c, label, speed) in by
                               else "-" for c in CONDITIONS)
            cells = [f"`{label}`", f"{speed:.2f}", *(band_cell(g, k, f) for k, _, f in HEADLINE_COLUMNS), falls]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _ratio_cell(by: dict, metric: str, controller: str, speed: float, band_in_cells: bool) -> str:
    """One cell of :func:`ratio_table` from ``by`` ((metric, controller, speed) -> ratio)."""
    if not band_in_cells:
        return _num(by.get((metric, controller, speed)), ".2f")
    return band_cell({m: by.get((m, controller, speed)) for m, _ in compare.ENERGY_MODELS}, metric, ".2f", suffix="")


def ratio_table(groups: list[dict], reference: str, band_in_cells: bool = False) -> str:
    """Markdown: one row per energy model, one column per (controller, speed): power / reference's
    (every row of ``compare.ENERGY_MODELS``; ``band_in_cells``: one row per energy model, an
    electrical one's band in brackets, as in :func:`band_cell`)."""
    rows = compare.power_ratios(groups, reference)
    if not rows:
        return f"(no ratios: `{reference}` was not measured)"
    columns = list(dict.fromkeys((r["controller"], r["speed_cmd_mps"]) for r in rows))
    by = {(r["metric"], r["controller"], r["speed_cmd_mps"]): r["power_ratio"] for r in rows}
    lines = ["| power / `" + reference + "` | " + " | ".join(f"`{c}` {v:.2f}" for c, v in columns) + " |",
             "|" + "---|" * (len(columns) + 1)]
    for metric, label in (compare.CENTRAL_ENERGY_MODELS if band_in_cells else compare.ENERGY_MODELS):
        if any(k[0] == metric for k in by):
            lines.append(f"| {_md(label)} | " + " | ".join(_ratio_cell(by, metric, c, v, band_in_cells) for c, v in columns) + " |")
    return "\n".join(lines)


def best_variants(groups: dict[str, list[dict]], candidates: list[str]) -> dict[float, dict]:
    """Per speed, the nominal group of the candidate with the least nominal power (paper's
    metric) among those that did not fall in any run of either condition (none: absent)."""
    by = {(c, g["controller"], g["speed_cmd_mps"]): g for c, rows in groups.items() for g in rows}
    best = {}
    for speed in sorted({g["speed_cmd_mps"] for g in groups["nominal"] if g["controller"] in candidates}):
        ok = [by["nominal", c, speed] for c in candidates if ("nominal", c, speed) in by
              and all(by[k, c, speed]["falls"] == 0 and not by[k, c, speed].get("failures") for k in CONDITIONS
                      if (k, c, speed) in by)
              and math.isfinite(by["nominal", c, speed].get("power_mean_w_mean", math.nan))]
        if ok:
            best[speed] = min(ok, key=lambda g: g["power_mean_w_mean"])
    return best


def best_variant_table(groups: dict[str, list[dict]], default: str, variants: list[str], reference: str) -> str:
    """Markdown: per speed, the default MPC's power over the reference's and that of the best
    MPC variant (``best_variants`` of the default and the variants), under each energy model."""
    best = best_variants(groups, [default, *variants])
    ratios = {(r["metric"], r["controller"], r["speed_cmd_mps"]): r["power_ratio"]
              for r in compare.power_ratios(groups["nominal"], reference)}
    models = [(m, label) for m, label in compare.ENERGY_MODELS if any(k[0] == m for k in ratios)]
    if not best or not models:
        return f"(no best MPC variant: none of `{default}`, {', '.join(f'`{v}`' for v in variants)} measured without a fall)"
    head = ["v_cmd [m/s]", f"`{default}` / `{reference}` (paper)", "best MPC variant (no fall)",
            *(f"best / `{reference}`: {_md(label)}" for _, label in models)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for speed, g in best.items():
        label = g["controller"]
        cells = [f"{speed:.2f}", _num(ratios.get((models[0][0], default, speed)), ".2f"), f"`{label}`",
                 *(_num(ratios.get((m, label, speed)), ".2f") for m, _ in models)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def best_variant_line(groups: dict[str, list[dict]], default: str, variants: list[str], reference: str) -> str:
    """One sentence for the README: per speed, the best MPC variant's power over the reference's
    (paper's metric) next to the default's (the full table: ``best_variant_table``)."""
    best = best_variants(groups, [default, *variants])
    ratios = {(r["controller"], r["speed_cmd_mps"]): r["power_ratio"]
              for r in compare.power_ratios(groups["nominal"], reference, models=compare.ENERGY_MODELS[:1])}
    if not best:
        return f"No model-based variant walked without a fall ({', '.join(f'`{v}`' for v in [default, *variants])})."
    parts = [f"{speed:.2f} m/s `{g['controller']}` {_num(ratios.get((g['controller'], speed)), '.2f')} "
             f"(`{default}` {_num(ratios.get((default, speed)), '.2f')})" for speed, g in best.items()]
    return (f"Best model-based variant without a fall (of `{default}`, {', '.join(f'`{v}`' for v in variants)}; "
            f"nominal power / `{reference}`, paper's metric): " + ", ".join(parts) + ".")


def push_table(thresholds: list[dict], weakest: list[dict], labels: list[str]) -> str:
    """Markdown: the largest survived push per grid direction and the weakest point, per controller
    and duration (``thresholds`` and ``weakest`` of a :class:`evaluation.push.PushSweep`)."""
    grid = [r for r in thresholds if r["source"] == "grid" and r["controller"] in labels]
    directions = sorted({r["direction_deg"] for r in grid})
    lines = ["| controller | push [s] | " + " | ".join(f"{d:g}°" for d in directions) + " | weakest |",
             "|" + "---|" * (len(directions) + 3)]
    by_group = {(w["controller"], w["duration_s"]): w for w in weakest}
    for label in labels:
        for dur in sorted({r["duration_s"] for r in grid if r["controller"] == label}):
            at = {r["direction_deg"]: r["threshold_n"] for r in grid if r["controller"] == label and r["duration_s"] == dur}
            w = by_group.get((label, dur)) or {}
            worst = ("-" if w.get("weakest_force_n") is None else
                     f"{w['weakest_force_n']:g} N at {w['weakest_direction_deg']:g}°, {w['weakest_liftoff']} lift-off")
            lines.append(f"| `{label}` | {dur:g} | " + " | ".join(_num(at.get(d), "g") for d in directions)
                         + f" | {worst} |")
    return "\n".join(lines)


def push_line(weakest: list[dict], labels: list[str], s: HeadlineSettings) -> str:
    """One sentence per push duration: each controller's weakest survived push."""
    by_group = {(w["controller"], w["duration_s"]): w for w in weakest}
    n_dirs = len(push.parse_directions(s.push_directions))
    out = []
    for dur in sorted(set(numbers(s.push_durations))):
        parts = []
        for label in labels:
            w = by_group.get((label, dur)) or {}
            parts.append(f"`{label}` " + ("-" if w.get("weakest_force_n") is None else
                                           f"{w['weakest_force_n']:g} N at {w['weakest_direction_deg']:g}°"))
        out.append(f"Largest {dur:g} s push survived at lift-off, walking at {s.push_speed_mps:g} m/s, in the weakest of "
                   f"{n_dirs} directions: " + ", ".join(parts) + ".")
    return " ".join(out)


def readme_block(stamp: str, table: str, ratios: str, pushes: str, s: HeadlineSettings, best: str = "") -> str:
    """The part of the page that the README shows, between the markers (``best``: the
    ``best_variant_line``, when MPC variants were measured)."""
    return "\n".join([
        stamp, "",
        f"Nominal condition, {s.runs} runs x {s.duration_s:g} s per controller and speed, means (confidence "
        f"intervals, the varied condition, every push direction and the figures on the page; {BAND_NOTE}):", "", table, "",
        f"Power relative to `{s.reference}` under each energy model (nominal):", "", ratios, *(["", best] if best else []),
        "", pushes,
    ])


def replace_block(text: str, block: str, start: str = MARK_START, end: str = MARK_END) -> str:
    """``text`` with everything between its one ``start`` and its one ``end`` line replaced by ``block``."""
    if text.count(start) != 1 or text.count(end) != 1 or text.index(start) > text.index(end):
        raise ValueError(f"the README needs exactly one {start} line followed by one {end} line")
    head, rest = text.split(start, 1)
    return f"{head}{start}\n{block.strip()}\n{end}{rest.split(end, 1)[1]}"


COMPARISON_FIGURES = ("energy_models.png", "power.png", "speed_tracking.png")
"""The comparison's figures that the page shows, per condition."""


def copy_figures(comparisons: dict[str, compare.Comparison], sweep: push.PushSweep, out: Path) -> list[Path]:
    """The figures of the comparisons and the push sweep, under names of the page's own."""
    pairs = [(p, out / f"{p.stem}_{c}.png") for c, comparison in comparisons.items() for name in COMPARISON_FIGURES
             for p in comparison.figures if p.name == name]
    pairs += [(p, out / p.name) for p in sweep.figures]
    for src, dest in pairs:
        shutil.copyfile(src, dest)
    return [dest for _, dest in pairs]


def parse_args(argv):
    p = argparse.ArgumentParser(prog="python -m evaluation.headline", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--out", default="docs/results", help="folder of the results page (README.md and figures)")
    p.add_argument("--work", default="results/headline", help="folder of the runs (trials, traces, push tasks; resumable)")
    p.add_argument("--readme", default="README.md", help="README whose marked block gets the headline table ('' = none)")
    p.add_argument("--jobs", type=int, default=default_jobs(), help="worker processes")
    add_options(p, HeadlineSettings)
    args = p.parse_args(argv)
    args.settings = settings_from(HeadlineSettings, args)
    return args


def main(argv: list[str] | None = None) -> int:
    return run_command(lambda: make_page(parse_args(argv)))


def make_page(args: argparse.Namespace) -> int:
    """Run the comparisons and the push sweep, write the page and the README's block."""
    s, work, out = args.settings, Path(args.work), Path(args.out)
    readme = Path(args.readme) if args.readme else None
    if readme is not None:  # fail before an hour of runs, not after
        try:
            replace_block(readme.read_text(), "")
        except (OSError, ValueError) as exc:
            print(f"error: --readme {readme}: {exc}", file=sys.stderr)
            return 2
    work.mkdir(parents=True, exist_ok=True)
    out.mkdir(parents=True, exist_ok=True)
    print(f"estimate: about {estimate_s(s, args.jobs) / 60:.0f} min on {_workers(args.jobs)} with a free core each",
          file=sys.stderr)
    took, start, comparisons = {}, time.monotonic(), {}
    for condition in CONDITIONS:
        t0 = time.monotonic()
        comparisons[condition] = compare.run_comparison(s.compare_settings(condition, work / condition, args.jobs))
        took[f"comparison, {condition}"] = time.monotonic() - t0
    t0 = time.monotonic()
    sweep = push.run_push_sweep(s.push_settings(work / "push", args.jobs))
    took["push sweep"] = time.monotonic() - t0
    took["total"] = time.monotonic() - start
    took = runs_took(work / "took.json", took)

    given = names(s.controllers)
    labels = [registry.split_label(n)[0] for n in given]
    variants = [registry.split_label(n)[0] for n in s.variants]
    speeds = set(numbers(s.speeds))
    measured = {c: [g for g in comparisons[c].groups if g["controller"] in labels + variants and g["speed_cmd_mps"] in speeds]
                for c in CONDITIONS}
    groups = {c: [g for g in rows if g["controller"] in labels] for c, rows in measured.items()}
    date = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    stamp = (f"Made by `python -m evaluation.headline` on {date} from {git_stamp()} in {took['total'] / 60:.1f} min "
             f"({_workers(args.jobs)})")
    tables = (headline_table(groups, labels), ratio_table(groups["nominal"], s.reference, band_in_cells=True),
              push_line(sweep.weakest, labels, s))
    default = registry.split_label(s.mpc_default)[0]
    best = best_variant_line(measured, default, variants, s.reference) if variants else ""
    page_link = f"[{out.as_posix()}/README.md]({out.as_posix()}/README.md)"
    block = readme_block(f"{stamp}; checkpoints, settings and figures: {page_link}.", *tables, s, best)
    figures = copy_figures(comparisons, sweep, out)
    page = [
        "# Results", "", "Written by `python -m evaluation.headline`; never edit it by hand.", "",
        readme_block(f"{stamp}.", *tables, s, best), "",
        "## Settings", "", "```", *(f"{k} = {v}" for k, v in asdict(s).items()), "```", "",
        "What it ran (`evaluation.compare.run_comparison`, `evaluation.push.run_push_sweep`; the settings that differ "
        "from their defaults):", "", "```",
        *(f"run_comparison: {describe(comparisons[c].settings)}" for c in CONDITIONS),
        f"run_push_sweep: {describe(sweep.settings)}", "```", "",
        "Time the runs took (a step resumed from `--work` keeps the time of the invocation that made its runs): "
        + ", ".join(f"{k} {v / 60:.1f} min" for k, v in took.items()) + ".", "",
        "## Checkpoints and model", "", *checkpoint_lines(given),
        f"- robot model `{MODEL_FILE.relative_to(MODEL_FILE.parents[2]).as_posix()}`: digest `{model_digest(MODEL_FILE)}`", "",
        "## Energy models", "", compare.energy_models_text(), f"The actuator constants' sources: `sim/actuator.py` "
        f"({'the winding resistance is an estimate' if BEAR_KOALA.resistance_is_estimate else 'all published'}).", "",
    ]
    for c in CONDITIONS:
        page += [f"## Every metric, `{c}` condition", "", f"Condition: `{json.dumps(comparisons[c].condition)}`. Mean ± half-width "
                 "of the 95 % confidence interval over the runs that did not fall.", "",
                 "```", compare.format_table(measured[c]), "```", "", f"Power relative to `{s.reference}`:", "",
                 ratio_table(measured[c], s.reference), ""]
    if variants:
        page += ["## The best model-based variant", "", f"Nominal power relative to `{s.reference}` of `{default}` and, per "
                 "speed, of the variant with the least nominal power among those without a fall in either condition:", "",
                 best_variant_table(measured, default, variants, s.reference), ""]
    page += ["## Push sweep", "", push_table(sweep.thresholds, sweep.weakest, labels), "", "## Figures", "",
             *(f"![{p.stem}]({p.name})" for p in figures), ""]
    write_text_atomic(out / "README.md", "\n".join(page))
    if readme is not None:
        write_text_atomic(readme, replace_block(readme.read_text(), block))
    print(block)
    print(f"results page written to {out}/README.md" + (f"; headline table copied into {readme}" if readme else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
