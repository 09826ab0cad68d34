"""Electrical power per joint and per motor, and BRUCE's per-motor torque limit, from short runs.

    python -m evaluation.motor_power --controllers mpc,ppo,eco --speed 0.15 --duration 12

One harness episode per controller (seed 0; ``--push-n``: one push of 0.1 s at 4 s, else none). From its record it prints two
markdown tables: the mean electrical power over the window after ``--warmup`` as if every joint
had its own actuator and through BRUCE's transmission to its ten motors (:mod:`sim.actuator`),
each without and with regeneration, at the low, central and high copper-loss coefficient; and,
over the whole episode, how often a motor's torque (``tau_m = T^T tau``) exceeds the BEAR's
+-10.5 N m peak although the simulation clamps every joint at +-10.5 N m. An analysis only:
the simulated clamp stays per joint.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from controllers import registry
from evaluation.cli import DEFAULT_CONTROLLERS, names, text_of
from sim.actuator import BEAR_KOALA, COPPER_LOSS_BAND, LEG_MOTORS, MOTOR_PEAK_TORQUE_NM, ActuatorElectrics, motor_over_limit, motor_torque_nm
from sim.harness import EpisodeConfig, VelocityCommand, run_episode
from sim.pushes import PushSpec
from sim.metrics import electrical_power, mean_of, steady_window
from sim.robot import TORQUE_LIMIT_NM

LEVELS: tuple[tuple[str, ActuatorElectrics], ...] = (("low", COPPER_LOSS_BAND["low"]), ("central", BEAR_KOALA),
                                                    ("high", COPPER_LOSS_BAND["high"]))
"""The copper-loss coefficients of the power table, low to high."""


def power_by_model_w(tau_nm: np.ndarray, qd_radps: np.ndarray) -> dict[tuple[str, str, bool], float]:
    """Mean electrical power (W) of (samples, 10 leg joints) torques and speeds, keyed
    (level, "joint" or "motor", regeneration), for every level of :data:`LEVELS`."""
    return {(level, where, regen): mean_of(electrical_power(tau_nm, qd_radps, constants, regeneration=regen,
                                                            per_motor=where == "motor"))
            for level, constants in LEVELS for where in ("joint", "motor") for regen in (False, True)}


def over_limit_fraction(tau_joint_nm: np.ndarray, limit_nm: float = MOTOR_PEAK_TORQUE_NM) -> np.ndarray:
    """Per motor, the fraction of the (samples, 10 leg joints) torques' samples at which that
    motor's torque exceeds +-``limit_nm``: (10 motors,), in :data:`sim.actuator.LEG_MOTORS` order."""
    over = motor_over_limit(tau_joint_nm, limit_nm)
    return over.mean(axis=0) if len(over) else np.full(len(LEG_MOTORS), np.nan)


def measure(controller: str, speed_mps: float, duration_s: float, warmup_s: float,
            pushes: tuple[PushSpec, ...] = ()) -> dict:
    """One episode of ``controller``: its power by model (window after ``warmup_s``) and its
    motor torques against the limit (whole episode)."""
    result = run_episode(registry.make(controller), EpisodeConfig(duration_s=duration_s, pushes=pushes,
                                                                   command=VelocityCommand.constant(speed_mps)))
    rec = result.record
    win = steady_window(rec.t, warmup_s)
    tau_m = np.abs(motor_torque_nm(rec.tau))
    return dict(controller=controller, fell=bool(result.fell), duration_s=float(len(rec.t) * result.config.timestep_s),
                power=power_by_model_w(rec.tau[win], rec.qd_leg[win]), over=over_limit_fraction(rec.tau),
                any_over=float(motor_over_limit(rec.tau).any(axis=1).mean()) if len(rec.t) else np.nan,
                max_motor_nm=tau_m.max(axis=0) if len(rec.t) else np.full(len(LEG_MOTORS), np.nan),
                max_joint_nm=float(np.abs(rec.tau).max()) if len(rec.t) else np.nan,
                joint_clamped=float((np.abs(rec.tau) >= TORQUE_LIMIT_NM - 1e-6).any(axis=1).mean()) if len(rec.t) else np.nan)


def power_table(rows: list[dict]) -> str:
    """Markdown: per controller and coefficient, per-joint and per-motor power without / with regeneration."""
    lines = ["| controller | c [W/(N m)²] | per joint [W] | per motor [W] | per motor / per joint | "
             "per joint, regen. [W] | per motor, regen. [W] |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        for level, constants in LEVELS:
            p = r["power"]
            lines.append(f"| `{r['controller']}` | {constants.copper_loss_w_per_nm2:.2f} ({level}) | {p[level, 'joint', False]:.1f} | "
                         f"{p[level, 'motor', False]:.1f} | {p[level, 'motor', False] / p[level, 'joint', False]:.2f} | "
                         f"{p[level, 'joint', True]:.1f} | {p[level, 'motor', True]:.1f} |")
    return "\n".join(lines)


def limit_table(rows: list[dict]) -> str:
    """Markdown: per controller the share of samples with a motor over its peak, and each motor's largest torque."""
    over_motors = [m for m in LEG_MOTORS if any(r["max_motor_nm"][LEG_MOTORS.index(m)] > MOTOR_PEAK_TORQUE_NM for r in rows)]
    head = ["controller", "samples with a joint at its clamp", "samples with a motor over its peak",
            *(f"`{m}` over [% / max N m]" for m in over_motors), "largest joint torque [N m]", "largest motor torque [N m]"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        worst = int(np.argmax(r["max_motor_nm"]))
        cells = [f"`{r['controller']}`", f"{100 * r['joint_clamped']:.2f} %", f"{100 * r['any_over']:.2f} %",
                 *(f"{100 * r['over'][LEG_MOTORS.index(m)]:.2f} % / {r['max_motor_nm'][LEG_MOTORS.index(m)]:.1f}" for m in over_motors),
                 f"{r['max_joint_nm']:.1f}", f"{r['max_motor_nm'][worst]:.1f} (`{LEG_MOTORS[worst]}`)"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m evaluation.motor_power", description=__doc__.split("\n\n")[0])
    p.add_argument("--controllers", default=text_of(DEFAULT_CONTROLLERS), help="comma-separated controller names")
    p.add_argument("--speed", type=float, default=0.15, help="commanded forward speed [m/s]")
    p.add_argument("--duration", type=float, default=12.0, help="episode length [s]")
    p.add_argument("--warmup", type=float, default=2.0, help="seconds left out of the power means [s]")
    p.add_argument("--push-n", type=float, default=0.0, help="force of one 0.1 s push at 4 s [N] (0: no push)")
    p.add_argument("--push-deg", type=float, default=90.0, help="its direction, 0 = forward, 90 = left [deg]")
    args = p.parse_args(argv)
    if not 0 <= args.warmup < args.duration:
        print(f"error: need 0 <= --warmup < --duration, got {args.warmup} and {args.duration}", file=sys.stderr)
        return 2
    pushes = (PushSpec(force_n=args.push_n, direction_deg=args.push_deg, duration_s=0.1, at_s=4.0),) if args.push_n > 0 else ()
    rows = [measure(c, args.speed, args.duration, args.warmup, pushes) for c in names(args.controllers)]
    for r in rows:
        if r["fell"]:
            print(f"note: `{r['controller']}` fell at {r['duration_s']:.2f} s", file=sys.stderr)
    print(power_table(rows), "", limit_table(rows), sep="\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
