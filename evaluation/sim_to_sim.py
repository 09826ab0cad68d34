"""Sim-to-sim: every controller in MuJoCo and in Drake, one table, and what breaks where a policy does not transfer.

    python -m evaluation.sim_to_sim --work results/sim_to_sim --out docs/sim_to_sim.md

Runs, into ``--work`` (resumable: each part is an ordinary resumable run of its library function):
``compare-<engine>/``: :func:`evaluation.compare.run_comparison` of every controller at 0.10 / 0.15 /
0.20 m/s (``--runs`` nominal runs of ``--duration`` s, every run's record kept), ``contact-mujoco/``:
:func:`evaluation.robustness.run_robustness` with MuJoCo's contact changed (``CONTACT_PROBES``), and
``push-<engine>/``: :func:`evaluation.push.run_push_sweep`, the 8-direction push thresholds (0.1 s
pushes at lift-off, walking at 0.1 m/s), for ``mujoco`` and ``drake``. It then writes ``--out`` (the
tables, a verdict per controller, the gait diagnostics and a trace figure per controller next to it).

A controller **transfers** when in Drake no run falls and, at every speed, its mean speed is within
``SPEED_TOLERANCE`` and its power within ``POWER_TOLERANCE`` of its MuJoCo values (the bars of
issue 36). Where it does not, :func:`gait_diagnostics` of the records says what differs: contacts
(time with no foot on the floor, peak contact force), slip (speed of the foot points while they
touch the floor) and timing (touchdowns per second, stance duration).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from evaluation.cli import DEFAULT_SPEEDS_MPS, UsageError, names, option, parser_for, run_command, settings_from
from evaluation.compare import CompareSettings, Comparison, record_path, run_comparison
from evaluation.push import PushSweep, PushSweepSettings, evenly_spaced, run_push_sweep
from evaluation.robustness import Robustness, RobustnessSettings, condition_label, run_robustness
from sim.files import write_text_atomic

ENGINES_COMPARED = ("mujoco", "drake")
"""The reference engine, then the one compared with it (names in :data:`sim.engine.ENGINES`)."""
CONTROLLERS = "mpc,centroidal_mpc,ppo,eco,student"
LEARNED = ("ppo", "eco", "student")
SPEED_TOLERANCE = 0.15
"""Largest relative difference of a transferring controller's mean speed from its MuJoCo speed."""
POWER_TOLERANCE = 0.30
"""Largest relative difference of a transferring controller's power from its MuJoCo power."""
CONTACT_N = 1.0
"""A foot point touches the floor above this normal force [N] (as the harness's push triggers)."""
TRACE_SPEED = 0.15
"""Speed of the runs shown in the trace figures [m/s]."""
CONTACT_PROBES = (("floor_timeconst_s", (0.01,)), ("friction", (2.0,)))
"""MuJoCo runs with a stiffer contact (solref time constant 0.01 s instead of 0.02) and more
friction: whether a controller's gait depends on MuJoCo's soft contact and its creep."""


@dataclass(frozen=True)
class Settings:
    """What the sim-to-sim comparison runs (each field a flag of ``python -m evaluation.sim_to_sim``)."""

    controllers: str = field(default=CONTROLLERS, metadata=option("comma-separated controller names"))
    runs: int = field(default=3, metadata=option("nominal runs per controller, speed and engine"))
    duration_s: float = field(default=20.0, metadata=option("episode length, warm-up included [s]", flag="--duration"))
    push_max_force_n: float = field(default=40.0, metadata=option(
        "upper end of the push bisection [N] (MuJoCo's weakest thresholds are 8-11 N)", flag="--push-max-force"))
    jobs: int = field(default=1, metadata=option("worker processes of each part"))

    def __post_init__(self):
        if self.runs < 1 or self.jobs < 1 or not self.duration_s > 2.0 or not self.push_max_force_n > 1.0:
            raise UsageError("--runs and --jobs must be >= 1, --duration > 2 s (the warm-up), --push-max-force > 1 N")


@dataclass(frozen=True)
class Parts:
    """What the sim-to-sim comparison measured, per engine where it runs in both."""

    comparisons: dict[str, Comparison]
    contact: Robustness
    """MuJoCo with the ``CONTACT_PROBES``."""
    pushes: dict[str, PushSweep]


def run_parts(work: Path, s: Settings, run_missing: bool = True) -> Parts:
    """The comparisons first (both engines), the contact probes, then the push sweeps (MuJoCo, then
    Drake); ``run_missing=False``: run nothing, summarize what ``work`` holds."""
    controllers = names(s.controllers)
    comparisons = {engine: run_comparison(CompareSettings(
        engine=engine, controllers=controllers, speeds_mps=DEFAULT_SPEEDS_MPS, runs=s.runs, duration_s=s.duration_s,
        condition="nominal", save_records=True, jobs=s.jobs, out=work / f"compare-{engine}"), run_missing=run_missing)
        for engine in ENGINES_COMPARED}
    contact = run_robustness(RobustnessSettings(
        controllers=controllers, speed_mps=TRACE_SPEED, runs=1, duration_s=s.duration_s, variations=CONTACT_PROBES,
        jobs=s.jobs, out=work / "contact-mujoco"), run_missing=run_missing)
    pushes = {engine: run_push_sweep(PushSweepSettings(
        out=work / f"push-{engine}", engine=engine, controllers=controllers, speed_mps=0.1, durations_s=(0.1,),
        directions_deg=evenly_spaced(8), max_force_n=s.push_max_force_n, jobs=s.jobs), run_missing=run_missing)
        for engine in ENGINES_COMPARED}
    return Parts(comparisons, contact, pushes)


def gait_diagnostics(path: Path, warmup_s: float, model: mujoco.MjModel | None = None, every: int = 5) -> dict:
    """Contacts, slip and timing of one saved episode record, after the warm-up (every ``every``-th step).

    ``flight_frac``: fraction of the time with no foot on the floor; ``peak_force_bw``: 99th
    percentile of the summed contact force over the weight; ``slip_mps``: mean horizontal speed of
    the foot points while they touch; ``touchdowns_hz``: foot touchdowns per second (both feet);
    ``stance_s``: mean duration of a foot's contact."""
    from sim.robot import RobotIndex, load_model

    model = model or load_model()
    idx = RobotIndex.of(model)
    data = mujoco.MjData(model)
    with np.load(path) as f:
        t, qpos, touch, mass = f["t"], f["qpos"], f["foot_touch_n"], float(f["meta_total_mass_kg"])
        fell = bool(f["meta_fell"])
    rows = np.flatnonzero(t >= warmup_s - 1e-9)[::every]
    out = {"fell": fell, "fall_time_s": float(t[-1]) if fell else None}
    if len(rows) < 3:
        return {**out, "flight_frac": math.nan, "peak_force_bw": math.nan, "slip_mps": math.nan,
                "touchdowns_hz": math.nan, "stance_s": math.nan}
    p_feet = np.empty((len(rows), 4, 3))
    for k, i in enumerate(rows):
        data.qpos[:] = qpos[i]
        mujoco.mj_kinematics(model, data)
        p_feet[k] = data.site_xpos[idx.foot_sites]
    dt = t[rows[1]] - t[rows[0]]
    v_feet = np.linalg.norm(np.gradient(p_feet[:, :, :2], dt, axis=0), axis=-1)  # (k, 4) horizontal speed
    on = touch[rows] > CONTACT_N  # (k, 4)
    feet = np.stack([on[:, 0] | on[:, 1], on[:, 2] | on[:, 3]], axis=1)  # (k, 2) right, left
    touchdowns = int((np.diff(feet.astype(int), axis=0) == 1).sum())
    span = t[rows[-1]] - t[rows[0]]
    stances = [n * dt for side in range(2) for n in _run_lengths(feet[:, side])]
    return {**out,
            "flight_frac": float((~feet.any(axis=1)).mean()),
            "peak_force_bw": float(np.percentile(touch[rows].sum(axis=1), 99) / (mass * 9.81)),
            "slip_mps": float(v_feet[on].mean()) if on.any() else math.nan,
            "touchdowns_hz": float(touchdowns / span) if span > 0 else math.nan,
            "stance_s": float(np.mean(stances)) if stances else math.nan}


def _run_lengths(mask: np.ndarray) -> list[int]:
    """Lengths of the runs of True in a 1-D boolean array, leaving out a run cut by either end."""
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(int), 0]))
    starts, ends = edges[::2], edges[1::2]
    return [int(e - s) for s, e in zip(starts, ends) if s > 0 and e < len(mask)]


def groups_of(comparison: Comparison) -> dict[tuple[str, float], dict]:
    return {(g["controller"], round(g["speed_cmd_mps"], 6)): g for g in comparison.groups}


def grid_thresholds(sweep: PushSweep) -> dict[str, dict[float, float]]:
    """controller -> direction -> threshold of the 0.1 s grid directions with both lift-off moments run."""
    out: dict[str, dict[float, float]] = {}
    for r in sweep.thresholds:
        both = all(r.get(f"threshold_{m}_n") is not None for m in ("liftoff_left", "liftoff_right"))
        if r["source"] == "grid" and both and r["duration_s"] == 0.1:
            out.setdefault(r["controller"], {})[float(r["direction_deg"])] = r["threshold_n"]
    return out


def verdict(name: str, groups: dict[str, dict], speeds: list[float]) -> tuple[bool | None, list[str]]:
    """(transfers, reasons): None while either engine lacks a speed's runs."""
    reasons = []
    for v in speeds:
        mj, dk = (groups[e].get((name, v)) for e in ENGINES_COMPARED)
        if mj is None or dk is None:
            return None, [f"no {'MuJoCo' if mj is None else 'Drake'} runs at {v:g} m/s yet"]
        if dk["falls"] or dk["failures"]:
            reasons.append(f"{dk['falls']}/{dk['runs']} Drake runs fell at {v:g} m/s")
            continue
        for key, tol, what in (("speed_mean_mps_mean", SPEED_TOLERANCE, "speed"), ("power_mean_w_mean", POWER_TOLERANCE, "power")):
            a, b = mj.get(key), dk.get(key)
            if a is None or b is None or not (math.isfinite(a) and math.isfinite(b)) or a == 0:
                reasons.append(f"no {what} at {v:g} m/s")
            elif abs(b - a) / abs(a) > tol:
                reasons.append(f"{what} at {v:g} m/s {100 * (b - a) / a:+.0f} % (bar ±{100 * tol:.0f} %)")
    return not reasons, reasons


def standing_check(duration_s: float = 2.0) -> dict[str, dict]:
    """Per engine, the ``stand`` controller after ``duration_s``: the base height (mean of the last
    second) and the foot contact forces' sum over the weight (mean of the last 0.5 s)."""
    from controllers.basic import StandController
    from sim.harness import EpisodeConfig, run_episode

    out = {}
    for engine in ENGINES_COMPARED:
        r = run_episode(StandController(), EpisodeConfig(duration_s=duration_s, engine=engine))
        out[engine] = {"fell": r.fell, "base_height_m": float(r.record.base_pos[-1000:, 2].mean()),
                       "contact_over_weight": float(r.record.foot_touch_n[-500:].sum(axis=1).mean() / (r.total_mass_kg * 9.81))}
    return out


def _fmt(v, f="{:.3f}") -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f.format(v)


def trace_figure(records: dict[str, Path], label: str, path: Path) -> Path:
    """Base height, forward speed and foot contact force over the first 8 s, one line per engine."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 1, figsize=(8, 7.5), sharex=True)
    for engine, rec in records.items():
        with np.load(rec) as f:
            t, qpos, qvel, touch = f["t"], f["qpos"], f["qvel"], f["foot_touch_n"]
        keep = t <= 8.0
        style = ("-", "--")[ENGINES_COMPARED.index(engine)]
        axes[0].plot(t[keep], qpos[keep, 2], style, label=engine)
        window = 200
        axes[1].plot(t[keep], np.convolve(qvel[:, 0], np.ones(window) / window, mode="same")[keep], style, label=engine)
        axes[2].plot(t[keep], touch[keep, 0] + touch[keep, 1], style, lw=0.7, label=f"{engine} right foot")
        axes[3].plot(t[keep], touch[keep, 2] + touch[keep, 3], style, lw=0.7, label=f"{engine} left foot")
    for ax, ylabel in zip(axes, ("base height [m]", "forward speed,\n0.2 s mean [m/s]", "right foot\nforce [N]", "left foot\nforce [N]")):
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title(f"{label} at {TRACE_SPEED:g} m/s, run 0: MuJoCo (solid) and Drake (dashed)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write_report(parts: Parts, out: Path, s: Settings, command: str) -> str:
    from sim.drake_engine import engine_identity

    controllers = names(s.controllers)
    speeds = list(DEFAULT_SPEEDS_MPS)
    groups = {e: groups_of(c) for e, c in parts.comparisons.items()}
    pushes = {e: grid_thresholds(sweep) for e, sweep in parts.pushes.items()}
    ident = engine_identity()
    figures = out.parent / out.stem
    figures.mkdir(parents=True, exist_ok=True)
    lines = ["# Sim-to-sim: every controller in MuJoCo and in Drake", "",
             f"Made by `{command}`. MuJoCo {mujoco.__version__} (`sim/mujoco_engine.py`) and Drake {ident['version']} "
             "(`sim/drake_engine.py`): the same MJCF, the same leg PD law and ±10.5 Nm clamp evaluated at 1 kHz, "
             "the same observations, commands, pushes, fall criteria, records and metric code. Drake's contact: "
             + ", ".join(f"{k} {v}" for k, v in ident["contact"].items()) + ". What Drake does not model: "
             "MuJoCo's joint friction loss (0.01 Nm per joint), torsional / rolling friction, MuJoCo's soft-contact "
             "law (Drake: compliant point contact, Hunt-Crossley dissipation, its convex 'lagged' solver).", "",
             "Standing (controller `stand`, 2 s): " + "; ".join(
                 f"{e}: base height {v['base_height_m']:.4f} m, foot contact forces {v['contact_over_weight']:.3f} x weight"
                 + (" (fell)" if v["fell"] else "") for e, v in standing_check().items()) + ".", "",
             f"Nominal condition, {s.runs} runs x {s.duration_s:g} s per controller, speed and engine (metrics after "
             "a 2 s warm-up); means over the runs that did not fall. Transfers: in Drake no fall, speed within "
             f"{100 * SPEED_TOLERANCE:.0f} % and power within {100 * POWER_TOLERANCE:.0f} % of MuJoCo's at every speed.", "",
             "| controller | v_cmd [m/s] | falls MuJoCo / Drake | speed [m/s] MuJoCo / Drake | power [W] MuJoCo / Drake | CoT MuJoCo / Drake |",
             "|---|---|---|---|---|---|"]
    for name in controllers:
        for v in speeds:
            mj, dk = (groups[e].get((name, v)) for e in ENGINES_COMPARED)
            cell = lambda g, key, f="{:.3f}": "-" if g is None else _fmt(g.get(key), f)
            falls = lambda g: "-" if g is None else f"{g['falls']}/{g['runs']}"
            lines.append(f"| `{name}` | {v:.2f} | {falls(mj)} / {falls(dk)} | {cell(mj, 'speed_mean_mps_mean')} / "
                         f"{cell(dk, 'speed_mean_mps_mean')} | {cell(mj, 'power_mean_w_mean', '{:.2f}')} / "
                         f"{cell(dk, 'power_mean_w_mean', '{:.2f}')} | {cell(mj, 'cost_of_transport_mean', '{:.2f}')} / "
                         f"{cell(dk, 'cost_of_transport_mean', '{:.2f}')} |")
    directions = [float(a) for a in range(0, 360, 45)]
    lines += ["", f"## Push thresholds", "",
              "Largest 0.1 s push survived (N, bisection to 1 N up to "
              f"{s.push_max_force_n:g} N), the smaller of the two lift-off moments, walking at 0.1 m/s; "
              "0° = forward, counter-clockwise.", "",
              "| controller | engine | " + " | ".join(f"{a:g}°" for a in directions) + " | weakest |",
              "|---|---|" + "---|" * (len(directions) + 1)]
    for name in controllers:
        for e in ENGINES_COMPARED:
            th = pushes[e].get(name)
            if not th:
                lines.append(f"| `{name}` | {e} | " + " | ".join("-" for _ in directions) + " | not run yet |")
                continue
            weakest = min(th.items(), key=lambda kv: (kv[1], kv[0]))
            lines.append(f"| `{name}` | {e} | " + " | ".join(_fmt(th.get(a), "{:g}") for a in directions)
                         + f" | {weakest[1]:g} N at {weakest[0]:g}° |")
    rows = parts.contact.rows
    stiffer = condition_label({CONTACT_PROBES[0][0]: CONTACT_PROBES[0][1][0]})
    stiff = {r["controller"]: r["speed_mean_mps"] for r in rows if r["condition"] == stiffer}
    if rows:
        lines += ["", f"## MuJoCo's contact, changed", "",
                  f"One {s.duration_s:g} s run per controller at {TRACE_SPEED:g} m/s in MuJoCo with a stiffer contact "
                  "(solref time constant 0.01 s, the model's 0.02) and with friction 2 (the model's 1): does the gait "
                  "depend on MuJoCo's soft contact and its creep?", "",
                  "| controller | MuJoCo contact | falls | speed [m/s] | power [W] |", "|---|---|---|---|---|"]
        for r in rows:
            lines.append(f"| `{r['controller']}` | {r['condition']} | {r['falls']}/{r['runs']} | "
                         f"{_fmt(r['speed_mean_mps'])} | {_fmt(r['power_mean_w'], '{:.2f}')} |")
    lines += ["", "## Does it transfer?", ""]
    diag_rows = []
    for name in controllers:
        transfers, reasons = verdict(name, groups, speeds)
        kind = "learned policy" if name in LEARNED else "model-based controller"
        state = {True: "**transfers**", False: "**does not transfer**", None: "not decided yet"}[transfers]
        text = f"- `{name}` ({kind}): {state}" + (f": {'; '.join(reasons)}" if reasons else "")
        recs = {e: record_path(c.out, name, TRACE_SPEED, 0) for e, c in parts.comparisons.items()}
        if all(p.exists() for p in recs.values()):
            diag = {e: gait_diagnostics(p, 2.0) for e, p in recs.items()}
            for e in ENGINES_COMPARED:
                diag_rows.append((name, e, diag[e]))
            text += ". " + what_differs(diag)
            mj, dk = (groups[e].get((name, TRACE_SPEED)) for e in ENGINES_COMPARED)
            if stiff.get(name) is not None and mj and dk:
                text += (f" At {TRACE_SPEED:g} m/s MuJoCo walks it at {_fmt(mj['speed_mean_mps_mean'])} m/s, Drake at "
                         f"{_fmt(dk['speed_mean_mps_mean'])}, MuJoCo with the stiffer contact ({stiffer}) at "
                         f"{_fmt(stiff[name])}.")
            text += f" Trace: [{name}]({figures.name}/trace_{name}.png)."
            trace_figure(recs, name, figures / f"trace_{name}.png")
        lines.append(text)
    lines += ["", f"## Gait diagnostics (run 0 at {TRACE_SPEED:g} m/s, after the warm-up)", "",
              "flight: fraction of the time with no foot on the floor; peak force: 99th percentile of the summed foot "
              "contact force / weight; slip: mean horizontal speed of the foot points while they touch (> 1 N); "
              "touchdowns: foot touchdowns per second; stance: mean duration of one foot's contact.", "",
              "| controller | engine | fell | flight | peak force [body weights] | slip [m/s] | touchdowns [1/s] | stance [s] |",
              "|---|---|---|---|---|---|---|---|"]
    for name, e, d in diag_rows:
        fell = f"at {d['fall_time_s']:.1f} s" if d["fell"] else "no"
        lines.append(f"| `{name}` | {e} | {fell} | {_fmt(d['flight_frac'], '{:.2f}')} | {_fmt(d['peak_force_bw'], '{:.2f}')} | "
                     f"{_fmt(d['slip_mps'], '{:.3f}')} | {_fmt(d['touchdowns_hz'], '{:.2f}')} | {_fmt(d['stance_s'], '{:.3f}')} |")
    text = "\n".join(lines) + "\n"
    write_text_atomic(out, text)
    return text


def what_differs(diag: dict[str, dict]) -> str:
    """One sentence on the largest differences of Drake's gait from MuJoCo's: contacts, slip, timing."""
    mj, dk = (diag[e] for e in ENGINES_COMPARED)
    parts = []
    if dk["fell"]:
        parts.append(f"in Drake run 0 fell at {dk['fall_time_s']:.1f} s")

    def change(key):
        a, b = mj[key], dk[key]
        return None if not (math.isfinite(a) and math.isfinite(b)) or a == 0 else (b - a) / abs(a)

    for key, what, unit in (("flight_frac", "time with no foot down", ""), ("peak_force_bw", "peak contact force", " BW"),
                            ("slip_mps", "foot slip while in contact", " m/s"), ("touchdowns_hz", "touchdowns per second", "/s"),
                            ("stance_s", "stance duration", " s")):
        c = change(key)
        if key == "flight_frac" and abs(dk[key] - mj[key]) > 0.02:
            parts.append(f"{what} {mj[key]:.2f} -> {dk[key]:.2f} (contacts)")
        elif key != "flight_frac" and c is not None and abs(c) > 0.2:
            tag = {"peak_force_bw": "contacts", "slip_mps": "slip"}.get(key, "timing")
            parts.append(f"{what} {mj[key]:.3g} -> {dk[key]:.3g}{unit} ({100 * c:+.0f} %, {tag})")
    return ("MuJoCo -> Drake: " + "; ".join(parts) + ".") if parts else "Contacts, slip and timing within 20 % of MuJoCo's."


def main(argv=None) -> int:
    p = parser_for("python -m evaluation.sim_to_sim", __doc__, Settings)
    p.add_argument("--work", default="results/sim_to_sim", help="folder of the runs (resumable)")
    p.add_argument("--out", default="docs/sim_to_sim.md", help="the report (figures in a folder of its name)")
    p.add_argument("--report-only", action="store_true", help="write the report from what --work holds, run nothing")
    args = p.parse_args(argv)
    command = "python -m evaluation.sim_to_sim " + " ".join(a for a in (argv if argv is not None else sys.argv[1:])
                                                            if a != "--report-only")

    def body() -> int:
        settings = settings_from(Settings, args)
        work, out = Path(args.work), Path(args.out)
        work.mkdir(parents=True, exist_ok=True)
        out.parent.mkdir(parents=True, exist_ok=True)
        parts = run_parts(work, settings, run_missing=not args.report_only)
        print(write_report(parts, out, settings, command.strip()))
        print(f"written: {out}")
        return 0

    return run_command(body)


if __name__ == "__main__":
    sys.exit(main())
