"""Compare controllers on BRUCE: speed tracking, motor power / energy, body height, CoT.

    python -m evaluation.compare --controllers stand,zero --speeds 0.0 --runs 2 --duration 5

Each (controller, speed, run) is one harness episode; run r uses seed ``seed + r``. Under
``--condition varied`` (the default) the seed draws the run's schedule of small pushes
(:class:`evaluation.trials.VariedCondition`, the same for every controller) and its initial
joint noise; under ``nominal`` only the initial joint angles differ. Metrics are measured
after ``--warmup`` seconds; per controller and speed: mean, std and the 95 % t-interval of
the mean, and Welch's t-test of power, electrical power and speed between controllers
(:func:`ci95_half_width`, :func:`welch_test`). Power is reported under every energy model of
:mod:`sim.metrics` (:data:`ENERGY_MODELS`), each also as a ratio to ``--reference``'s.

A controller is a name (``mpc``, ``eco``, ``package.module:Factory``) or ``LABEL=CHECKPOINT``:
any label for the learned controller in a checkpoint file (its kind is read from the file);
tables and figures show the label.

Every finished trial is written atomically to ``--out``/trials/<key>.json, its key a digest
of everything that changes its result (controller, its options and checkpoint hashes, the
model file, command, duration, warm-up, seed, condition and its pushes, and the physics engine
when it is not MuJoCo: ``--engine drake`` runs every trial in Drake, with Drake's version and
contact parameters in its key, so no MuJoCo result is ever reused for it). Re-running with the
same ``--out`` runs only the trials whose key is not there. summary.json, summary.csv,
stats.csv and report.md are rebuilt from all trials in the folder made with the
request's settings (any controller or speed, with its current checkpoint); trials made with
other settings stay on disk, out of the summary.

As a library: ``run_comparison(CompareSettings(controllers=("mpc", "eco"), runs=3))`` runs the same
and returns a :class:`Comparison` (the runs, groups, tests and ratios); ``main(argv)`` only turns
flags into the settings and prints.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import stats

from controllers import registry
from evaluation.cli import (
    DEFAULT_CONTROLLERS, DEFAULT_SPEEDS_MPS, UsageError, check_engine, controller_fingerprints, describe, names,
    numbers, option, output_folder, parser_for, run_command, settings_from, text_of,
)
from evaluation.parallel import default_jobs, run_parallel
from evaluation.trials import (
    CONDITIONS, TrialSpec, VariedCondition, clean_floats, current_fingerprints, load_trials, run_trial, summary_records,
    write_json_atomic,
)
from sim.actuator import BEAR_KOALA, COPPER_LOSS_BAND
from sim.files import write_text_atomic
from sim.engine import DEFAULT_ENGINE, ENGINES, engine_class
from sim.metrics import ELECTRICAL_METRICS, band_metric

BAND_METRICS = tuple(band_metric(m, level) for m in ELECTRICAL_METRICS for level in COPPER_LOSS_BAND)
"""The electrical metrics at the ends of the winding-resistance band (``electrical_power_low_w``, ...)."""

SUMMARY_FIELDS = (
    "controller", "speed_cmd_mps", "run", "seed", "fell", "duration_s", "speed_mean_mps", "speed_error_mps",
    "power_mean_w", "positive_power_w", "electrical_power_w", "electrical_regen_power_w", "energy_j", "body_height_mean_m", "body_height_std_m", "cost_of_transport",
    *BAND_METRICS, "lateral_speed_mean_mps", "yaw_rate_mean_radps", "fall_reason", "failed", "error", "condition", "controller_spec",
    "engine",
)
TABLE_METRICS = (
    ("speed_mean_mps", "speed [m/s]"), ("lateral_speed_mean_mps", "vy [m/s]"), ("yaw_rate_mean_radps", "yaw rate [rad/s]"),
    ("power_mean_w", "power [W]"), ("positive_power_w", "P+ [W]"), ("electrical_power_w", "P_el [W]"),
    (band_metric("electrical_power_w", "low"), "P_el low c [W]"), (band_metric("electrical_power_w", "high"), "P_el high c [W]"),
    ("electrical_regen_power_w", "P_el,regen [W]"), ("energy_j", "energy [J]"),
    ("body_height_mean_m", "height [m]"), ("cost_of_transport", "CoT"),
)
STAT_METRICS = (
    "speed_mean_mps", "speed_error_mps", "lateral_speed_mean_mps", "yaw_rate_mean_radps", "power_mean_w",
    "positive_power_w", "electrical_power_w", "electrical_regen_power_w", *BAND_METRICS, "energy_j",
    "body_height_mean_m", "body_height_std_m", "cost_of_transport",
)
"""Every metric of a run; each gets ``<metric>_mean``, ``_std``, ``_ci95`` and ``_n`` per controller and speed."""


def _coefficient(level: str) -> str:
    """``c = R / k_t^2`` of a level of the band ("central": :data:`BEAR_KOALA`), for labels."""
    return f"c = {(COPPER_LOSS_BAND.get(level) or BEAR_KOALA).copper_loss_w_per_nm2:.2f} W/(N m)^2"


CENTRAL_ENERGY_MODELS = (
    ("power_mean_w", "mechanical sum |tau qd| (paper)"),
    ("positive_power_w", "positive mechanical sum max(tau qd, 0)"),
    ("electrical_power_w", "electrical, no regeneration"),
    ("electrical_regen_power_w", "electrical, full regeneration"),
)
"""One power metric per energy model, the electrical ones at the central coefficient (the figure's panels)."""
ENERGY_MODELS = (
    *CENTRAL_ENERGY_MODELS[:3],
    *((band_metric("electrical_power_w", level), f"electrical, no regeneration, {level} {_coefficient(level)}")
      for level in COPPER_LOSS_BAND),
    CENTRAL_ENERGY_MODELS[3],
    *((band_metric("electrical_regen_power_w", level), f"electrical, full regeneration, {level} {_coefficient(level)}")
      for level in COPPER_LOSS_BAND),
)
"""The power metrics of :mod:`sim.metrics` and their labels, in the ratio table's order: every
energy model, the electrical ones at the central coefficient and at both ends of the band."""
PAIRWISE_METRICS = (("power_mean_w", "power [W]"), ("electrical_power_w", "P_el [W]"), ("speed_mean_mps", "speed [m/s]"))
ALPHA = 0.05
"""Significance level of the pairwise tests."""
TEST_NAME = "Welch's two-sided t-test (unequal variances; scipy.stats.ttest_ind(equal_var=False))"
REAL_TIME_FACTOR = {"mpc": 1.7, "centroidal_mpc": 1.1, "mpc_pd": 0.8, "wbc_balance": 1.0, "policy": 12.0,
                    "stand": 30.0, "zero": 30.0}
"""Simulated seconds per second of one worker's CPU time (5 s episodes at 0.1 m/s, controller
creation included, on this 2-core machine, 2026-12-17: ``mpc`` 1.72-1.73, ``centroidal_mpc``
1.11-1.12 after issue 26's in-place QPs), for the estimate printed before a run. Learned controllers and
``LABEL=CHECKPOINT`` count as "policy"; any other controller: 1.0."""
WORKER_START_S = 5.0
"""Start-up of one worker process (imports, model, first controller), for the same estimate."""


def parse_vary(texts: list[str]) -> dict:
    """``--vary NAME=VALUE`` options -> the non-nominal fields of one PhysicsVariation."""
    from sim.physics import PhysicsVariation, parse_variation

    changes = {}
    for text in texts:
        name, values = parse_variation(text)
        if len(values) != 1:
            raise ValueError(f"--vary {text}: give one value (evaluation.robustness sweeps several)")
        changes[name] = values[0]
    return PhysicsVariation(**changes).changes()


def check_physics(physics: dict, engine: str) -> None:
    """A UsageError when ``physics`` is no PhysicsVariation, or one the engine does not simulate."""
    from sim.physics import PhysicsVariation

    try:
        engine_class(engine).check_variation(PhysicsVariation(**physics))
    except (ValueError, TypeError) as exc:
        raise UsageError(str(exc)) from None


@dataclass(frozen=True)
class CompareSettings:
    """One comparison; each field is a flag of ``python -m evaluation.compare``, its help the field's."""

    controllers: tuple[str, ...] = field(default=DEFAULT_CONTROLLERS, metadata=option(
        "comma-separated names: {available}, package.module:Factory or LABEL=CHECKPOINT (any label for the policy "
        "in a checkpoint file, e.g. a=runs/eco/checkpoint.pt)", parse=names))
    speeds_mps: tuple[float, ...] = field(default=DEFAULT_SPEEDS_MPS, metadata=option(
        "commanded forward speeds [m/s], comma-separated", flag="--speeds", parse=numbers))
    vy_mps: float = field(default=0.0, metadata=option("commanded lateral speed [m/s]", flag="--vy"))
    yaw_rate_radps: float = field(default=0.0, metadata=option("commanded yaw rate [rad/s]", flag="--yaw-rate"))
    runs: int = field(default=10, metadata=option("repeated runs per controller and speed"))
    duration_s: float = field(default=12.0, metadata=option("episode length [s], warm-up included", flag="--duration"))
    warmup_s: float = field(default=2.0, metadata=option("seconds excluded from the metrics", flag="--warmup"))
    seed: int = field(default=0, metadata=option("seed of run 0 (run r uses seed + r)"))
    condition: str = field(default="varied", metadata=option(
        "what differs between repeated runs: varied = the initial state and {varied}; nominal = only the initial "
        "state ({initial})", choices=CONDITIONS))
    engine: str = field(default=DEFAULT_ENGINE, metadata=option(
        "physics engine: mujoco, or drake (the same robot, actuator law, sensors and metrics in Drake's "
        "MultibodyPlant: sim/drake_engine.py)", choices=ENGINES))
    physics: dict = field(default_factory=dict, metadata=option(
        "a physics variation or sensor fault for every trial (repeatable; sim/physics.py, e.g. "
        "imu_pitch_bias_rad=0.05; evaluation.robustness sweeps several values)", flag="--vary", parse=parse_vary,
        action="append", metavar="NAME=VALUE"))
    """The non-nominal fields of one :class:`sim.physics.PhysicsVariation`."""
    reference: str = field(default="eco", metadata=option("label whose power the others are divided by in the ratio table"))
    jobs: int = field(default_factory=default_jobs, metadata=option("worker processes"))
    out: Path | None = field(default=None, metadata=option("output folder (default: results/compare-<timestamp>)",
                                                           parse=Path))
    save_records: bool = field(default=False, metadata=option("also save every run's per-step record (.npz)"))
    videos: bool = field(default=False, metadata=option(
        "also render a 6 s GIF of run 0 of each controller at the first speed into the report"))

    def __post_init__(self):
        if not self.speeds_mps or not all(math.isfinite(v) for v in self.speeds_mps):
            raise UsageError(f"--speeds needs at least one finite number, got {text_of(self.speeds_mps)!r}")
        if any(abs(v) > 1.0 for v in self.speeds_mps):
            raise UsageError(f"--speeds {text_of(self.speeds_mps)}: BRUCE walks at |v| <= 1.0 m/s; give speeds in m/s")
        if not math.isfinite(self.vy_mps) or abs(self.vy_mps) > 0.5:
            raise UsageError(f"--vy must be a finite lateral speed within +-0.5 m/s, got {self.vy_mps}")
        if not math.isfinite(self.yaw_rate_radps) or abs(self.yaw_rate_radps) > 2.0:
            raise UsageError(f"--yaw-rate must be a finite turning rate within +-2 rad/s, got {self.yaw_rate_radps}")
        if not self.duration_s > 0 or not math.isfinite(self.duration_s):
            raise UsageError(f"--duration must be a positive number of seconds, got {self.duration_s}")
        if not 0 <= self.warmup_s < self.duration_s:
            raise UsageError(f"--warmup must be in [0, duration), got {self.warmup_s} with --duration {self.duration_s}")
        if self.runs < 1:
            raise UsageError(f"--runs must be at least 1, got {self.runs}")
        if self.jobs < 1:
            raise UsageError(f"--jobs must be at least 1, got {self.jobs}")
        if self.condition not in CONDITIONS or self.engine not in ENGINES:
            raise UsageError(f"condition {self.condition!r} or engine {self.engine!r} unknown: choose from "
                             f"{', '.join(CONDITIONS)} and {', '.join(ENGINES)}")
        check_physics(self.physics, self.engine)

    @property
    def labels(self) -> list[str]:
        """The controllers' labels (``LABEL=CHECKPOINT``: LABEL), as tables and figures show them."""
        return [registry.split_label(n)[0] for n in self.controllers]


@dataclass(frozen=True)
class Comparison:
    """What :func:`run_comparison` measured: every stored run made with its settings, summarized."""

    settings: CompareSettings
    out: Path
    """The folder of its trials and outputs."""
    condition: dict
    """The condition's identity (:meth:`evaluation.trials.VariedCondition.identity`, or ``{"name": "nominal"}``)."""
    runs: list[dict]
    """One record per run, ``controller`` its label (:func:`labelled`)."""
    groups: list[dict]
    """Per controller and speed: every metric's mean, std, 95 % CI half-width and count (:func:`aggregate`)."""
    pairwise: list[dict]
    """Welch's tests between the controllers (:func:`pairwise`)."""
    ratios: list[dict]
    """Each controller's power over the reference's under each energy model (:func:`power_ratios`)."""
    figures: tuple[Path, ...]

    @property
    def failed(self) -> list[dict]:
        return [r for r in self.runs if r.get("failed")]


def condition_identity(condition: str) -> dict:
    """What a summary records of the condition (the varied one's parameters)."""
    return VariedCondition().identity() if condition == "varied" else {"name": "nominal"}


def controller_notes(names: list[str]) -> list[str]:
    """One report line per LABEL=CHECKPOINT controller: its checkpoint and the kind read from it."""
    notes = []
    for name in names:
        label, path = registry.split_label(name)
        if path is not None:
            notes.append(f"- `{label}`: the {registry.checkpoint_kind(path)} policy in `{path}`")
    return notes


def _finite(values) -> np.ndarray:
    v = np.asarray([x for x in values if x is not None], dtype=float)
    return v[np.isfinite(v)]


def ci95_half_width(values) -> float:
    """Half-width of the 95 % t-interval of the mean of ``values`` (sample std, n - 1 degrees
    of freedom; non-finite values left out): NaN below two values, 0 without spread."""
    v = _finite(values)
    if len(v) < 2:
        return math.nan
    sem = float(stats.sem(v))
    if sem == 0.0:
        return 0.0
    lo, hi = stats.t.interval(0.95, len(v) - 1, loc=float(v.mean()), scale=sem)
    return float(hi - lo) / 2


@dataclass(frozen=True)
class WelchTest:
    """Welch's two-sided t-test of mean(b) - mean(a)."""

    n_a: int
    n_b: int
    mean_a: float
    mean_b: float
    t: float
    df: float
    p: float

    @property
    def diff(self) -> float:
        return self.mean_b - self.mean_a

    @property
    def significant(self) -> bool | None:
        """p < ALPHA; None where the test is undefined (fewer than 2 runs on a side, no spread)."""
        return None if not math.isfinite(self.p) else bool(self.p < ALPHA)


def welch_test(a, b) -> WelchTest:
    """Welch's t-test (unequal variances) between two samples, non-finite values left out."""
    a, b = _finite(a), _finite(b)
    mean = lambda v: float(v.mean()) if len(v) else math.nan
    t = df = p = math.nan
    if len(a) >= 2 and len(b) >= 2 and (a.var() > 0 or b.var() > 0):
        res = stats.ttest_ind(b, a, equal_var=False)
        t, df, p = float(res.statistic), float(res.df), float(res.pvalue)
    return WelchTest(n_a=len(a), n_b=len(b), mean_a=mean(a), mean_b=mean(b), t=t, df=df, p=p)


def _ok(runs: list[dict]) -> list[dict]:
    return [r for r in runs if not r.get("fell") and not r.get("failed")]


def aggregate(records: list[dict]) -> list[dict]:
    """Per (controller, speed) over the runs that neither fell nor failed: for every metric its
    mean, std (population, as the figures' error bars), 95 % CI half-width and count."""
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        groups.setdefault((r["controller"], r["speed_cmd_mps"]), []).append(r)
    rows = []
    for (ctrl, speed), runs in sorted(groups.items()):
        ok = _ok(runs)
        row = dict(controller=ctrl, speed_cmd_mps=speed, runs=len(runs),
                   falls=sum(bool(r.get("fell")) for r in runs), failures=sum(bool(r.get("failed")) for r in runs))
        for key in STAT_METRICS:
            vals = _finite(r.get(key) for r in ok)
            row[f"{key}_mean"] = float(vals.mean()) if len(vals) else math.nan
            row[f"{key}_std"] = float(vals.std()) if len(vals) else math.nan
            row[f"{key}_ci95"] = ci95_half_width(vals)
            row[f"{key}_n"] = len(vals)
        rows.append(row)
    return rows


def pairwise(records: list[dict], order: list[str]) -> list[dict]:
    """Welch's t-test of power and speed between every two controllers at each speed (``order``
    first, then the others by name), over the runs that neither fell nor failed."""
    by: dict[tuple, list[dict]] = {}
    for r in records:
        by.setdefault((r["speed_cmd_mps"], r["controller"]), []).append(r)
    names = list(dict.fromkeys([*order, *sorted({r["controller"] for r in records})]))
    rows = []
    for speed in sorted({r["speed_cmd_mps"] for r in records}):
        here = [c for c in names if (speed, c) in by]
        for i, a in enumerate(here):
            for b in here[i + 1:]:
                for key, _ in PAIRWISE_METRICS:
                    w = welch_test([r.get(key) for r in _ok(by[speed, a])], [r.get(key) for r in _ok(by[speed, b])])
                    rows.append(dict(speed_cmd_mps=speed, a=a, b=b, metric=key, n_a=w.n_a, n_b=w.n_b, mean_a=w.mean_a,
                                     mean_b=w.mean_b, diff=w.diff, t=w.t, df=w.df, p=w.p, significant=w.significant))
    return rows


def _columns(lines: list[list[str]]) -> str:
    widths = [max(len(row[i]) for row in lines) for i in range(len(lines[0]))]
    fmt = lambda row: "  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip()
    return "\n".join([fmt(lines[0]), "  ".join("-" * w for w in widths)] + [fmt(r) for r in lines[1:]])


def format_table(rows: list[dict]) -> str:
    """mean ± 95 % CI half-width per controller and speed (the mean alone below two runs)."""
    head = ["controller", "v_cmd", "falls"] + [label for _, label in TABLE_METRICS]
    lines = [head]
    for r in rows:
        cells = [r["controller"], f"{r['speed_cmd_mps']:.3f}", f"{r['falls']}/{r['runs']}"
                 + (f" ({r['failures']} failed)" if r["failures"] else "")]
        for key, _ in TABLE_METRICS:
            m, ci = r[f"{key}_mean"], r[f"{key}_ci95"]
            cells.append("-" if not math.isfinite(m) else f"{m:.4g} ± {ci:.2g}" if math.isfinite(ci) else f"{m:.4g}")
        lines.append(cells)
    return _columns(lines)


def power_ratios(groups: list[dict], reference: str, models=ENERGY_MODELS) -> list[dict]:
    """Every other controller's mean power over the reference's at each speed, under each
    energy model (``metric``: its power metric; the paper's PPO / ECO and MPC / ECO factors
    are those of ``power_mean_w``); none where the reference is not in ``groups``."""
    rows = []
    for metric, _ in models:
        key = f"{metric}_mean"
        ref = {g["speed_cmd_mps"]: g.get(key) for g in groups if g["controller"] == reference}
        for g in groups:
            base, value = ref.get(g["speed_cmd_mps"]), g.get(key)
            if g["controller"] == reference or value is None or base is None or not base > 0 or not math.isfinite(value):
                continue
            rows.append(dict(controller=g["controller"], reference=reference, speed_cmd_mps=g["speed_cmd_mps"],
                             metric=metric, power_ratio=value / base))
    return rows


def format_ratios(rows: list[dict], models=ENERGY_MODELS) -> str:
    """One row per energy model, one column per (controller, speed): power / the reference's."""
    speeds = sorted({r["speed_cmd_mps"] for r in rows})
    columns = [(c, v) for c in dict.fromkeys(r["controller"] for r in rows) for v in speeds]
    by = {(r.get("metric", "power_mean_w"), r["controller"], r["speed_cmd_mps"]): r["power_ratio"] for r in rows}
    lines = [[f"power / {rows[0]['reference']}"] + [f"{c} {v:.3f} m/s" for c, v in columns]]
    for metric, label in models:
        if any(key[0] == metric for key in by):
            lines.append([label] + [f"{by[metric, c, v]:.2f}" if (metric, c, v) in by else "-" for c, v in columns])
    return _columns(lines)


def format_pairwise(rows: list[dict]) -> str:
    head = ["v_cmd", "metric", "a", "b", "mean a", "mean b", "b - a", "p", f"p < {ALPHA:g}"]
    lines = [head]
    labels = dict(PAIRWISE_METRICS)
    for r in rows:
        verdict = {True: "yes", False: "NOT SIGNIFICANT", None: "n/a (< 2 runs or no spread)"}[r["significant"]]
        num = lambda x, f: "-" if not math.isfinite(x) else format(x, f)
        lines.append([f"{r['speed_cmd_mps']:.3f}", labels[r["metric"]], r["a"], r["b"], num(r["mean_a"], ".4g"),
                      num(r["mean_b"], ".4g"), num(r["diff"], "+.3g"), num(r["p"], ".2g"), verdict])
    return _columns(lines)


def condition_text(settings: CompareSettings, records: list[dict]) -> str:
    if settings.condition == "varied":
        counts = sorted({len(r.get("pushes") or ()) for r in records}) or [0]
        return (f"Condition `varied`: runs differ in their initial state ({initial_state_text()}) and in "
                f"{VariedCondition().describe()}; run r uses seed {settings.seed} + r. "
                f"Pushes per run here: {counts[0]}" + (f" to {counts[-1]}" if counts[-1] != counts[0] else "")
                + " (each run's in summary.json).")
    return (f"Condition `nominal`: runs differ only in their initial state ({initial_state_text()}; seed "
            f"{settings.seed} + r); no pushes.")


def initial_state_text() -> str:
    """What differs between the initial states of repeated runs (``TrialSpec``'s defaults)."""
    return (f"uniform ±{TrialSpec.init_joint_noise_rad} rad on the leg joint angles, ±{TrialSpec.init_base_velocity_mps} m/s "
            f"on the horizontal base velocity, a hold of the nominal pose of 0-{TrialSpec.init_hold_max_s} s before the "
            "controller starts")


def write_summary(out: Path, records: list[dict], settings: CompareSettings, command: str | None) -> Comparison:
    """summary.json (``runs``: one row per run; ``groups``: per controller and speed every metric's
    mean, std, 95 % CI half-width and count; ``pairwise``: the tests), summary.csv (the runs),
    stats.csv (the groups) and report.md, from records labelled by :func:`labelled` (``command``:
    the command line that made them, for the report; None: a library call, the settings instead)."""
    records = sorted(records, key=lambda r: (r["controller"], r["speed_cmd_mps"], r["run"]))
    groups, pairs = aggregate(records), pairwise(records, settings.labels)
    ratios = power_ratios(groups, settings.reference)
    summary = Comparison(settings, out, condition_identity(settings.condition), records, groups, pairs, ratios, ())
    write_json_atomic(out / "summary.json", {"condition": summary.condition, "engine": settings.engine,
                                             "confidence_interval": "95 % t-interval of the mean",
                                             "test": TEST_NAME, "alpha": ALPHA, "runs": records, "groups": groups,
                                             "pairwise": pairs, "power_ratios": ratios})
    write_text_atomic(out / "summary.csv", _csv(records, SUMMARY_FIELDS))
    write_text_atomic(out / "stats.csv", _csv(groups, list(groups[0]) if groups else ["controller"]))
    notes = [f"- `{r['controller']}` v={r['speed_cmd_mps']} run {r['run']}: "
             + (f"FAILED: {r['error']}" if r.get("failed") else f"fell at {r.get('fall_time_s'):.2f} s ({r.get('fall_reason')})")
             for r in records if r.get("failed") or r.get("fell")]
    report = [
        "# Controller comparison", "",
        f"Command: {command}" if command else f"Settings (`evaluation.compare.run_comparison`): {describe(settings)}", "",
        f"Episodes of {settings.duration_s} s; metrics over the window after a {settings.warmup_s} s warm-up; "
        "power is sum over the 10 leg joints of |tau qdot| at every 1 kHz physics step (P+, P_el, P_el,regen: "
        "the other energy models below); "
        "mean ± half-width of the 95 % confidence interval of the mean (t-interval, n - 1 degrees of freedom) "
        "over the runs that did not fall or fail (std and every metric in stats.csv and summary.json).", "",
        condition_text(settings, records), "",
        engine_class(settings.engine).describe(), "",
        state_text(records), "",
    ]
    if settings.physics:
        report += ["Physics and sensors changed in every trial: "
                   + ", ".join(f"{k}={v}" for k, v in settings.physics.items()) + ".", ""]
    checkpoints = controller_notes(settings.controllers)
    report += checkpoints + ([""] if checkpoints else [])
    report += ["```", format_table(groups), "```", ""]
    report += ["## Energy models", "", energy_models_text(), ""]
    if ratios:
        report += [f"## Power relative to `{settings.reference}`", "",
                   f"Mean power of each controller over `{settings.reference}`'s at the same speed, one row per energy model.", "",
                   "```", format_ratios(ratios), "```", ""]
    if pairs:
        report += ["## Pairwise differences", "",
                   f"{TEST_NAME} of mean(b) - mean(a) at each speed over the runs given; NOT SIGNIFICANT: p >= {ALPHA:g}, "
                   "the difference may be chance at this number of runs.", "",
                   "```", format_pairwise(pairs), "```", ""]
    if notes:
        report += ["## Falls and failures", ""] + notes + [""]
    write_text_atomic(out / "report.md", "\n".join(report))
    return summary


def state_text(records: list[dict]) -> str:
    """The report's line on what each controller knows of its state: the simulator's truth
    (``uses_privileged_state``), or its own estimate, with the estimator's mean errors."""
    parts = []
    for name in sorted({r["controller"] for r in records}):
        diags = [r.get("diagnostics") or {} for r in records if r["controller"] == name and not r.get("failed")]
        if any(d.get("uses_privileged_state") for d in diags):
            parts.append(f"`{name}` reads the simulator's true base state and contacts (privileged)")
        elif any("estimate_velocity_xy_rms_mps" in d for d in diags):
            mean = lambda key: float(np.mean([d[key] for d in diags if key in d]))
            parts.append(f"`{name}` estimates them from proprioception (error against the truth, mean RMS over the runs: "
                         f"horizontal velocity {mean('estimate_velocity_xy_rms_mps'):.3f} m/s, height "
                         f"{1000 * mean('estimate_height_rms_m'):.1f} mm)")
        else:
            parts.append(f"`{name}` sees proprioception only")
    return "State: " + "; ".join(parts) + "."


def energy_models_text() -> str:
    """The report's paragraph on the energy models and the actuator constants they use."""
    band = ", ".join(f"{level} R = {a.winding_resistance_ohm:g} ohm ({_coefficient(level)})" for level, a in COPPER_LOSS_BAND.items())
    return ("All from the same logged leg torques and joint velocities at 1 kHz (`sim/metrics.py`): "
            "power = sum_j |tau_j qd_j| (the paper's; negative work counted positive); "
            "P+ = sum_j max(tau_j qd_j, 0) (negative work free); "
            "P_el = sum_m max(tau_m qd_m + R / k_t^2 tau_m^2, 0) over the 10 leg motors m, whose torques tau_m = T^T tau "
            "and speeds qd_m = T^-1 qd come from the joints' through BRUCE's transmission (hip roll and pitch "
            "by a differential of two motors, knee and ankle by a linkage; `sim/actuator.py`) (electrical, with "
            "copper losses, no motor gives energy back); P_el,regen = sum_m (tau_m qd_m + R / k_t^2 tau_m^2) (every "
            f"motor's negative electrical power returned without loss). Actuator ({BEAR_KOALA.source}): "
            f"{BEAR_KOALA.describe()}. The winding resistance is not public: the electrical models are also given "
            f"at the ends of a band, {band} (P_el low c / high c, and one ratio row each).")


def _csv(rows: list[dict], fields) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(fields), extrasaction="ignore")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: r.get(k) for k in fields})
    return buf.getvalue()


def labelled(records: list[dict], requested: list[str]) -> list[dict]:
    """Records with ``controller`` = the label (``controller_spec``: the name as given). A stored
    controller whose label another one also has is left out, unless it is the requested one."""
    label = lambda name: registry.split_label(name)[0]
    taken = {label(n): n for n in requested}
    specs_of: dict[str, set] = {}
    for r in records:
        specs_of.setdefault(label(r["controller"]), set()).add(r["controller"])
    out = []
    for r in records:
        lab = label(r["controller"])
        if taken.get(lab, r["controller"]) == r["controller"] and (lab in taken or len(specs_of[lab]) == 1):
            out.append({**r, "controller": lab, "controller_spec": r["controller"]})
    return out


def estimate_s(specs: list[TrialSpec], jobs: int) -> float:
    """Wall-clock estimate of running ``specs`` on ``jobs`` workers from :data:`REAL_TIME_FACTOR`."""
    if not specs:
        return 0.0
    cpu = [s.duration_s / REAL_TIME_FACTOR.get(kind_of(s.controller), 1.0)
           + s.duration_s * engine_class(s.engine).extra_cpu_s_per_sim_s for s in specs]
    workers = min(jobs, len(specs))
    return WORKER_START_S + max(sum(cpu) / workers, max(cpu))


def estimate_text(specs: list[TrialSpec], jobs: int) -> str:
    seconds, workers = estimate_s(specs, jobs), min(jobs, len(specs))
    rates = ", ".join(f"{k} {REAL_TIME_FACTOR.get(k, 1.0):g}x" for k in dict.fromkeys(kind_of(s.controller) for s in specs))
    took = f"{seconds / 60:.0f} min" if seconds >= 120 else f"{seconds:.0f} s"
    return (f"about {took} for {len(specs)} runs of {specs[0].duration_s:g} s on {workers} worker"
            f"{'s' if workers > 1 else ''}, with a free core each (from real-time factors measured on a 2-core "
            f"machine: {rates}); longer when the cores are shared")


def kind_of(name: str) -> str:
    """The :data:`REAL_TIME_FACTOR` key of a controller name."""
    if "=" in name or name in registry.LEARNED:
        return "policy"
    return name


def file_stem(controller: str) -> str:
    """A controller name ("ppo=runs/x/checkpoint.pt", "pkg.mod:Factory") as a safe file name."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", controller).strip("_")


def record_path(out: Path, controller: str, speed_mps: float, run: int) -> Path:
    """Where a comparison with ``save_records`` keeps a run's per-step record (.npz)."""
    return Path(out) / "records" / f"{file_stem(controller)}_v{speed_mps:.3f}_run{run}.npz"


def trace_path(out: Path, controller: str, speed_mps: float) -> Path:
    """Where a comparison without ``save_records`` keeps run 0's record of a group (the figures')."""
    return Path(out) / "traces" / f"{file_stem(controller)}_v{speed_mps:.3f}.npz"


def write_figures(out: Path, records: list[dict], settings: CompareSettings) -> list[Path]:
    from evaluation.figures import energy_model_bars, power_bars, speed_tracking, trace_figures

    traces = {}
    for ctrl, label in zip(settings.controllers, settings.labels):
        for speed in settings.speeds_mps:
            for path in (trace_path(out, ctrl, speed), record_path(out, ctrl, speed, 0)):
                if path.exists():
                    traces[(label, speed)] = path
    groups, order = aggregate(records), settings.labels
    paths = [speed_tracking(groups, out / "speed_tracking.png", order), power_bars(groups, out / "power.png", order),
             energy_model_bars(groups, out / "energy_models.png", CENTRAL_ENERGY_MODELS, order)]
    paths += trace_figures(traces, settings.warmup_s, out, order)
    with open(out / "report.md", "a") as fh:
        fh.write("\n## Figures\n\n" + "".join(f"![{p.stem}]({p.name})\n" for p in paths))
    if settings.videos:
        clips = write_videos(out, traces, settings)
        with open(out / "report.md", "a") as fh:
            fh.write("\n## Videos (run 0, first 6 s)\n\n" + "".join(f"![{p.stem}]({p.name})\n" for p in clips))
        paths += clips
    return paths


def write_videos(out: Path, traces: dict, settings: CompareSettings) -> list[Path]:
    """One short GIF per controller from its saved run-0 record at the first speed."""
    from sim.robot import load_model
    from sim.video import record_video

    model, clips = load_model(), []
    for ctrl, label in zip(settings.controllers, settings.labels):
        path = traces.get((label, settings.speeds_mps[0]))
        if path is None:
            continue
        with np.load(path) as f:
            clips.append(record_video(label, f["t"], f["qpos"], f["command"], model,
                                      out / f"video_{file_stem(ctrl)}.gif", fps=10, width=320, height=240, max_s=6.0))
    return clips


def trial_specs(settings: CompareSettings, out: Path, fingerprints: dict[str, str]) -> list[TrialSpec]:
    """Every trial of a comparison, controllers interleaved (so that the progress bar's ETA is not
    that of the slowest first); run 0 of each group keeps its record for the figures."""
    from sim.physics import PhysicsVariation

    varied = VariedCondition() if settings.condition == "varied" else None
    physics = PhysicsVariation(**settings.physics).changes()  # a nominal value drops out of the trials' keys
    specs = []
    for run in range(settings.runs):
        seed = settings.seed + run
        pushes = varied.pushes(seed, settings.warmup_s, settings.duration_s) if varied else ()
        for speed in settings.speeds_mps:
            for ctrl in settings.controllers:
                rec = record_path(out, ctrl, speed, run) if settings.save_records else None
                if run == 0 and not settings.save_records:
                    rec = trace_path(out, ctrl, speed)
                specs.append(TrialSpec(controller=ctrl, speed_cmd_mps=speed, run=run, seed=seed,
                                       duration_s=settings.duration_s, warmup_s=settings.warmup_s,
                                       vy_cmd_mps=settings.vy_mps, yaw_rate_cmd_radps=settings.yaw_rate_radps,
                                       fingerprint=fingerprints[ctrl], record_path=None if rec is None else str(rec),
                                       pushes=pushes, condition=varied.identity() if varied else {},
                                       physics=dict(physics), engine=settings.engine))
    return specs


def run_comparison(settings: CompareSettings, command: str | None = None, run_missing: bool = True) -> Comparison:
    """Run the trials of ``settings`` that its folder does not hold yet, then summarize every stored
    trial made with these settings (any controller or speed, with its current checkpoint) into
    summary.json, summary.csv, stats.csv, report.md and the figures; trials made with other
    settings stay on disk, out of the summary. ``command``: the command line, for the report;
    ``run_missing=False``: run nothing, summarize what is stored. Bad settings or controllers are
    a UsageError before anything is written."""
    fingerprints = controller_fingerprints(settings.controllers)
    check_engine(settings.engine)
    out = output_folder(settings.out, "compare")
    for folder in ("traces", "trials") + (("records",) if settings.save_records else ()):
        (out / folder).mkdir(exist_ok=True)
    specs = trial_specs(settings, out, fingerprints)
    stored = load_trials(out / "trials")
    todo = [s for s in specs if s.key not in stored] if run_missing else []
    if run_missing and len(todo) < len(specs):
        print(f"resuming: {len(specs) - len(todo)} of {len(specs)} runs already in {out}", file=sys.stderr)
    settings_key = specs[0].settings_key
    current_prints = current_fingerprints(stored, fingerprints)
    other = [r for r in stored.values() if r.get("settings_key") != settings_key]
    if other:
        print(f"note: {len(other)} trials in {out}/trials were made with other settings (duration, warm-up, "
              f"command, seed, condition); kept on disk, left out of this summary", file=sys.stderr)
    if todo:
        print(f"estimate: {estimate_text(todo, settings.jobs)}", file=sys.stderr)

    def current() -> list[dict]:
        return labelled(summary_records(stored, settings_key, current_prints), list(settings.controllers))

    def on_result(spec: TrialSpec, record: dict) -> None:
        write_json_atomic(out / "trials" / f"{spec.key}.json", record)
        stored[spec.key] = clean_floats(record)  # as a resumed run reads it back
        write_summary(out, current(), settings, command)

    run_parallel(run_trial, todo, jobs=settings.jobs, desc="compare", unit="trial", on_result=on_result)
    records = current()
    summary = write_summary(out, records, settings, command)
    return dataclasses.replace(summary, figures=tuple(write_figures(out, records, settings)))


def parse_args(argv: list[str] | None = None) -> CompareSettings:
    """The settings of ``python -m evaluation.compare`` flags (a bad value: UsageError)."""
    p = parser_for("python -m evaluation.compare", __doc__, CompareSettings, available=", ".join(registry.available()),
                   varied=VariedCondition().describe(), initial=initial_state_text())
    return settings_from(CompareSettings, p.parse_args(argv))


def main(argv: list[str] | None = None) -> int:
    def body() -> int:
        settings = parse_args(argv)
        command = "python -m evaluation.compare " + " ".join(sys.argv[1:] if argv is None else argv)
        comparison = run_comparison(settings, command.strip())
        print(format_table(comparison.groups))
        if comparison.ratios:
            print(format_ratios(comparison.ratios))
        for r in comparison.failed:
            print(f"failed: {r['controller']} v={r['speed_cmd_mps']} run {r['run']}: {r['error']}", file=sys.stderr)
        print(f"results written to {comparison.out}/ (summary.json, summary.csv, stats.csv, report.md, "
              f"{', '.join(p.name for p in comparison.figures)})")
        return 0

    return run_command(body)


if __name__ == "__main__":
    sys.exit(main())
