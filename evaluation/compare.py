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
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import os
import re
import sys
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import numpy as np
from scipy import stats

from controllers import registry
from evaluation.trials import (
    CONDITIONS, TrialSpec, VariedCondition, clean_floats, controller_fingerprint, default_jobs, load_trials,
    run_trials, write_json_atomic, write_text_atomic,
)
from sim.actuator import BEAR_KOALA, COPPER_LOSS_BAND
from sim.harness import ENGINES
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
ENGINE_CPU_S_PER_SIM_S = {"mujoco": 0.0, "drake": 0.7}
"""CPU seconds an engine adds per simulated second over MuJoCo, for the same estimate (Drake's
point-contact step with the harness's Python around it: 0.44-0.7 ms per 1 ms step measured on
this 2-core machine, 2026-12-17)."""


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
                   help=f"comma-separated names: {', '.join(registry.available())}, package.module:Factory or "
                        "LABEL=CHECKPOINT (any label for the policy in a checkpoint file, e.g. a=runs/eco/checkpoint.pt)")
    p.add_argument("--speeds", default="0.1,0.15,0.2", help="commanded forward speeds [m/s], comma-separated")
    p.add_argument("--vy", type=float, default=0.0, help="commanded lateral speed [m/s]")
    p.add_argument("--yaw-rate", type=float, default=0.0, help="commanded yaw rate [rad/s]")
    p.add_argument("--runs", type=int, default=10, help="repeated runs per controller and speed")
    p.add_argument("--duration", type=float, default=12.0, help="episode length [s], warm-up included")
    p.add_argument("--warmup", type=float, default=2.0, help="seconds excluded from the metrics")
    p.add_argument("--seed", type=int, default=0, help="seed of run 0 (run r uses seed + r)")
    p.add_argument("--condition", choices=CONDITIONS, default="varied",
                   help=f"what differs between repeated runs: varied = the initial state and "
                        f"{VariedCondition().describe()}; nominal = only the initial state ({initial_state_text()})")
    p.add_argument("--engine", choices=ENGINES, default="mujoco",
                   help="physics engine: mujoco, or drake (the same robot, actuator law, sensors and metrics in "
                        "Drake's MultibodyPlant: sim/drake_engine.py)")
    p.add_argument("--vary", action="append", default=[], metavar="NAME=VALUE",
                   help="a physics variation or sensor fault for every trial (repeatable; sim/physics.py, e.g. "
                        "imu_pitch_bias_rad=0.05; evaluation.robustness sweeps several values)")
    p.add_argument("--reference", default="eco", help="label whose power the others are divided by in the ratio table")
    p.add_argument("--jobs", type=int, default=default_jobs(), help="worker processes")
    p.add_argument("--out", default=None, help="output folder (default: results/compare-<timestamp>)")
    p.add_argument("--save-records", action="store_true", help="also save every run's per-step record (.npz)")
    p.add_argument("--videos", action="store_true",
                   help="also render a 6 s GIF of run 0 of each controller at the first speed into the report")
    args = p.parse_args(argv)

    args.controller_names, args.fingerprints = parse_controllers(args.controllers)
    check_engine(args.engine)
    args.physics = parse_physics(args.vary, args.engine)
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


def parse_physics(vary: list[str], engine: str) -> dict:
    """``--vary NAME=VALUE`` options -> the non-nominal fields of one PhysicsVariation (one-line errors)."""
    from sim.physics import PhysicsVariation, parse_variation

    changes = {}
    try:
        for text in vary:
            name, values = parse_variation(text)
            if len(values) != 1:
                raise ValueError(f"--vary {text}: give one value (evaluation.robustness sweeps several)")
            changes[name] = values[0]
        variation = PhysicsVariation(**changes)
        if engine == "drake":
            from sim.drake_engine import check_supported

            check_supported(variation)
    except (ValueError, TypeError) as exc:
        raise UsageError(str(exc))
    return variation.changes()


def check_engine(engine: str) -> None:
    """A UsageError, in one line, when the engine's package is not installed."""
    if engine == "drake":
        try:
            import pydrake  # noqa: F401
        except ImportError:
            raise UsageError("--engine drake needs Drake's Python package: pip install -e \".[test,ray]\" installs it")


def engine_text(engine: str) -> str:
    """The report's line on the physics engine."""
    if engine == "mujoco":
        return "Physics engine: MuJoCo (`sim/harness.py`)."
    from sim.drake_engine import engine_identity

    ident = engine_identity()
    contact = ", ".join(f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}" for k, v in ident["contact"].items())
    return (f"Physics engine: Drake {ident['version']} (`sim/drake_engine.py`: the same MJCF, actuator law, "
            f"sensors and metrics; point contact: {contact}).")


def parse_controllers(text: str) -> tuple[list[str], dict[str, str]]:
    """--controllers as names and their fingerprints; a name that does not resolve, or two
    controllers with one label, is a UsageError."""
    names = [c.strip() for c in text.split(",") if c.strip()]
    if not names:
        raise UsageError("--controllers is empty; give names such as --controllers stand,zero")
    check_labels(names)
    fingerprints = {}
    for name in names:
        try:
            fingerprints[name] = controller_fingerprint(name, registry.resolve(name))
        except registry.ControllerError as exc:
            raise UsageError(f"{exc} (fix --controllers)")
    return names, fingerprints


def check_labels(names: list[str]) -> None:
    """Every controller of a request needs its own label (tables, figures and files are by label)."""
    seen: dict[str, str] = {}
    for name in names:
        label = registry.split_label(name)[0]
        if label in seen:
            same = "is given twice" if seen[label] == name else f"names both {seen[label]!r} and {name!r}"
            raise UsageError(f"--controllers: label {label!r} {same}; give each controller its own label (LABEL=CHECKPOINT)")
        seen[label] = name


def controller_notes(names: list[str]) -> list[str]:
    """One report line per LABEL=CHECKPOINT controller: its checkpoint and the kind read from it."""
    notes = []
    for name in names:
        label, path = registry.split_label(name)
        if path is not None:
            notes.append(f"- `{label}`: the {registry.checkpoint_kind(path)} policy in `{path}`")
    return notes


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


def condition_text(args, records: list[dict]) -> str:
    if args.condition == "varied":
        counts = sorted({len(r.get("pushes") or ()) for r in records}) or [0]
        return (f"Condition `varied`: runs differ in their initial state ({initial_state_text()}) and in "
                f"{VariedCondition().describe()}; run r uses seed {args.seed} + r. "
                f"Pushes per run here: {counts[0]}" + (f" to {counts[-1]}" if counts[-1] != counts[0] else "")
                + " (each run's in summary.json).")
    return (f"Condition `nominal`: runs differ only in their initial state ({initial_state_text()}; seed "
            f"{args.seed} + r); no pushes.")


def initial_state_text() -> str:
    """What differs between the initial states of repeated runs (``TrialSpec``'s defaults)."""
    return (f"uniform ±{TrialSpec.init_joint_noise_rad} rad on the leg joint angles, ±{TrialSpec.init_base_velocity_mps} m/s "
            f"on the horizontal base velocity, a hold of the nominal pose of 0-{TrialSpec.init_hold_max_s} s before the "
            "controller starts")


def write_summary(out: Path, records: list[dict], args: argparse.Namespace) -> None:
    """summary.json (``runs``: one row per run; ``groups``: per controller and speed every metric's
    mean, std, 95 % CI half-width and count; ``pairwise``: the tests), summary.csv (the runs),
    stats.csv (the groups) and report.md, from records labelled by :func:`labelled`."""
    records = sorted(records, key=lambda r: (r["controller"], r["speed_cmd_mps"], r["run"]))
    groups, pairs = aggregate(records), pairwise(records, args.controller_labels)
    condition = VariedCondition().identity() if args.condition == "varied" else {"name": "nominal"}
    write_json_atomic(out / "summary.json", {"condition": condition, "engine": getattr(args, "engine", "mujoco"),
                                             "confidence_interval": "95 % t-interval of the mean",
                                             "test": TEST_NAME, "alpha": ALPHA, "runs": records, "groups": groups,
                                             "pairwise": pairs, "power_ratios": power_ratios(groups, args.reference)})
    write_text_atomic(out / "summary.csv", _csv(records, SUMMARY_FIELDS))
    write_text_atomic(out / "stats.csv", _csv(groups, list(groups[0]) if groups else ["controller"]))
    notes = [f"- `{r['controller']}` v={r['speed_cmd_mps']} run {r['run']}: "
             + (f"FAILED: {r['error']}" if r.get("failed") else f"fell at {r.get('fall_time_s'):.2f} s ({r.get('fall_reason')})")
             for r in records if r.get("failed") or r.get("fell")]
    report = [
        "# Controller comparison", "",
        f"Command: python -m evaluation.compare {' '.join(sys.argv[1:]) if args.argv is None else ' '.join(args.argv)}", "",
        f"Episodes of {args.duration} s; metrics over the window after a {args.warmup} s warm-up; "
        "power is sum over the 10 leg joints of |tau qdot| at every 1 kHz physics step (P+, P_el, P_el,regen: "
        "the other energy models below); "
        "mean ± half-width of the 95 % confidence interval of the mean (t-interval, n - 1 degrees of freedom) "
        "over the runs that did not fall or fail (std and every metric in stats.csv and summary.json).", "",
        condition_text(args, records), "",
        engine_text(getattr(args, "engine", "mujoco")), "",
        state_text(records), "",
    ]
    physics = getattr(args, "physics", {})
    if physics:
        report += ["Physics and sensors changed in every trial: " + ", ".join(f"{k}={v}" for k, v in physics.items()) + ".", ""]
    checkpoints = getattr(args, "checkpoint_notes", [])
    report += checkpoints + ([""] if checkpoints else [])
    report += ["```", format_table(groups), "```", ""]
    report += ["## Energy models", "", energy_models_text(), ""]
    ratios = power_ratios(groups, args.reference)
    if ratios:
        report += [f"## Power relative to `{args.reference}`", "",
                   f"Mean power of each controller over `{args.reference}`'s at the same speed, one row per energy model.", "",
                   "```", format_ratios(ratios), "```", ""]
    if pairs:
        report += ["## Pairwise differences", "",
                   f"{TEST_NAME} of mean(b) - mean(a) at each speed over the runs given; NOT SIGNIFICANT: p >= {ALPHA:g}, "
                   "the difference may be chance at this number of runs.", "",
                   "```", format_pairwise(pairs), "```", ""]
    if notes:
        report += ["## Falls and failures", ""] + notes + [""]
    write_text_atomic(out / "report.md", "\n".join(report))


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
    cpu = [s.duration_s / REAL_TIME_FACTOR.get(kind_of(s.controller), 1.0) + s.duration_s * ENGINE_CPU_S_PER_SIM_S[s.engine]
           for s in specs]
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
    from evaluation.figures import energy_model_bars, power_bars, speed_tracking, trace_figures

    traces = {}
    for ctrl, label in zip(args.controller_names, args.controller_labels):
        for speed in args.speed_list:
            for folder, name in (("traces", f"{file_stem(ctrl)}_v{speed:.3f}.npz"), ("records", f"{file_stem(ctrl)}_v{speed:.3f}_run0.npz")):
                if (out / folder / name).exists():
                    traces[(label, speed)] = out / folder / name
    groups, order = aggregate(records), args.controller_labels
    paths = [speed_tracking(groups, out / "speed_tracking.png", order), power_bars(groups, out / "power.png", order),
             energy_model_bars(groups, out / "energy_models.png", CENTRAL_ENERGY_MODELS, order)]
    paths += trace_figures(traces, args.warmup, out, order)
    with open(out / "report.md", "a") as fh:
        fh.write("\n## Figures\n\n" + "".join(f"![{p.stem}]({p.name})\n" for p in paths))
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
    for ctrl, label in zip(args.controller_names, args.controller_labels):
        path = traces.get((label, args.speed_list[0]))
        if path is None:
            continue
        with np.load(path) as f:
            clips.append(record_video(label, f["t"], f["qpos"], f["command"], model,
                                      out / f"video_{file_stem(ctrl)}.gif", fps=10, width=320, height=240, max_s=6.0))
    return clips


def main(argv: list[str] | None = None) -> int:
    try:
        args = parse_args(argv)
    except UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    args.argv = argv
    args.controller_labels = [registry.split_label(n)[0] for n in args.controller_names]
    args.checkpoint_notes = controller_notes(args.controller_names)
    out = Path(args.out)
    (out / "traces").mkdir(exist_ok=True)
    (out / "trials").mkdir(exist_ok=True)
    if args.save_records:
        (out / "records").mkdir(exist_ok=True)

    varied = VariedCondition() if args.condition == "varied" else None
    specs = []  # controllers interleaved, so that the progress bar's ETA is not that of the slowest first
    for run in range(args.runs):
        pushes = varied.pushes(args.seed + run, args.warmup, args.duration) if varied else ()
        for speed in args.speed_list:
            for ctrl in args.controller_names:
                rec = str(out / "records" / f"{file_stem(ctrl)}_v{speed:.3f}_run{run}.npz") if args.save_records else None
                if run == 0 and not args.save_records:  # one trace per group for the figures
                    rec = str(out / "traces" / f"{file_stem(ctrl)}_v{speed:.3f}.npz")
                specs.append(TrialSpec(controller=ctrl, speed_cmd_mps=speed, run=run, seed=args.seed + run,
                                       duration_s=args.duration, warmup_s=args.warmup, vy_cmd_mps=args.vy,
                                       yaw_rate_cmd_radps=args.yaw_rate, fingerprint=args.fingerprints[ctrl],
                                       record_path=rec, pushes=pushes, condition=varied.identity() if varied else {},
                                       physics=dict(args.physics), engine=args.engine))
    stored = load_trials(out / "trials")
    todo = [s for s in specs if s.key not in stored]
    if len(todo) < len(specs):
        print(f"resuming: {len(specs) - len(todo)} of {len(specs)} runs already in {out}", file=sys.stderr)
    settings = specs[0].settings_key
    fingerprints = current_fingerprints(stored, args.fingerprints)
    other = [r for r in stored.values() if r.get("settings_key") != settings]
    if other:
        print(f"note: {len(other)} trials in {out}/trials were made with other settings (duration, warm-up, "
              f"command, seed, condition); kept on disk, left out of this summary", file=sys.stderr)
    if todo:
        print(f"estimate: {estimate_text(todo, args.jobs)}", file=sys.stderr)

    def current() -> list[dict]:
        return labelled(summary_records(stored, settings, fingerprints), args.controller_names)

    def on_result(spec, record):
        write_json_atomic(out / "trials" / f"{spec.key}.json", record)
        stored[spec.key] = clean_floats(record)  # as a resumed run reads it back
        write_summary(out, current(), args)

    run_trials(todo, jobs=args.jobs, desc="compare", on_result=on_result)
    records = current()
    write_summary(out, records, args)
    figures = write_figures(out, records, args)
    groups = aggregate(records)
    print(format_table(groups))
    if power_ratios(groups, args.reference):
        print(format_ratios(power_ratios(groups, args.reference)))
    failed = [r for r in records if r.get("failed")]
    for r in failed:
        print(f"failed: {r['controller']} v={r['speed_cmd_mps']} run {r['run']}: {r['error']}", file=sys.stderr)
    print(f"results written to {out}/ (summary.json, summary.csv, stats.csv, report.md, "
          f"{', '.join(p.name for p in figures)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
