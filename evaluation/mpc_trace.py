"""Capture point against the support region in one run of the comparison's ``varied`` condition.

    python -m evaluation.mpc_trace --speed 0.15 --seed 2 --out docs/mpc/capture_0.15_s2.png
    python -m evaluation.mpc_trace --speed 0.15 --seed 2 --no-guard     (the former controller)

Runs ``centroidal_mpc`` (with or without its DCM guard, ``CentroidalConfig.dcm_guard``) through
the same trial as ``python -m evaluation.compare`` run ``seed`` (the seeded push schedule, the
initial joint noise) and plots, over the last ``--window`` seconds before the fall (or the end):
the DCM (capture point) and the stance foot (toe-heel segment) forwards, the DCM law's centre of
pressure outside the foot (along and across it: the support margins the guard tests), the pushes
and the steps the guard handed to the DCM law.
"""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

import numpy as np

from controllers.mpc.centroidal import CentroidalMpcController
from controllers.mpc.dcm import omega
from evaluation.trials import TrialSpec, VariedCondition, episode_config
from sim.harness import run_episode


def trace_run(speed_mps: float, seed: int, *, guard: bool, duration_s: float = 20.0, warmup_s: float = 2.0) -> dict:
    """Run the varied trial and return its per-tick trace arrays and outcome."""
    condition = VariedCondition()
    spec = TrialSpec(controller="centroidal_mpc", speed_cmd_mps=speed_mps, run=seed, seed=seed, duration_s=duration_s,
                     warmup_s=warmup_s, pushes=condition.pushes(seed, warmup_s, duration_s), condition=condition.identity())
    controller = CentroidalMpcController(dcm_guard=guard)
    controller.trace = []
    result = run_episode(controller, episode_config(spec))
    walking = [r for r in controller.trace if "support" in r]
    w = omega(controller.step_cfg.z0_m)
    out = {
        "t": np.array([r["t"] for r in walking]),
        "xi": np.array([r["com"][:2] + r["com_vel"][:2] / w for r in walking]),
        "stance_points": np.array([r["points"][[0, 1] if r["stance"] == 0 else [2, 3], :2] for r in walking]),
        "support": np.array([r["support"] for r in walking]),
        "guarded": np.array([r["guarded"] for r in walking]),
        "fell": result.fell, "fall_time_s": result.fall_time_s, "pushes": spec.pushes,
        "guard_steps": result.diagnostics.get("guard_steps", 0),
    }
    return out


def plot(trace: dict, path: Path, window_s: float, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    end = trace["fall_time_s"] if trace["fell"] else trace["t"][-1]
    sel = trace["t"] >= end - window_s
    t, xi, pts, sup, guarded = (trace[k][sel] for k in ("t", "xi", "stance_points", "support", "guarded"))
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    ax1.fill_between(t, pts[:, :, 0].min(1), pts[:, :, 0].max(1), color="0.8", step="post", label="stance foot (heel-toe)")
    ax1.plot(t, xi[:, 0], "C0", lw=1.2, label="capture point (DCM) x")
    ax2.plot(t, sup[:, 0] * 100, "C1", lw=1, label="CoP of the DCM law beyond toe / heel [cm]")
    ax2.plot(t, sup[:, 1] * 100, "C2", lw=1, label="across the foot line [cm]")
    ax2.axhline(0.0, color="k", lw=0.5)
    for ax in (ax1, ax2):
        for p in trace["pushes"]:
            if end - window_s <= p.at_s <= end:
                ax.axvspan(p.at_s, p.at_s + p.duration_s, color="C3", alpha=0.25)
        if guarded.any():
            ax.fill_between(t, 0, 1, where=guarded, transform=ax.get_xaxis_transform(), color="C4", alpha=0.15, lw=0)
    ax1.set_ylabel("x [m] (world)")
    ax2.set_ylabel("outside [cm]")
    ax2.set_xlabel("time [s] (red: push; violet: DCM law in charge)")
    ax1.set_title(title, fontsize=9)
    ax1.legend(fontsize=7, loc="upper left")
    ax2.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def main(argv=None) -> None:
    p = argparse.ArgumentParser(prog="python -m evaluation.mpc_trace", description=__doc__.split("\n\n")[0])
    p.add_argument("--speed", type=float, default=0.15, help="commanded forward speed [m/s]")
    p.add_argument("--seed", type=int, default=2, help="the comparison's run (seed 0 + run)")
    p.add_argument("--duration", type=float, default=20.0, help="episode length [s]")
    p.add_argument("--window", type=float, default=3.0, help="seconds plotted before the fall / the end")
    p.add_argument("--no-guard", action="store_true", help="without the DCM guard (the former controller)")
    p.add_argument("--out", default=None, help="PNG to write (default: none, only the summary line)")
    args = p.parse_args(argv)
    warnings.filterwarnings("ignore")
    trace = trace_run(args.speed, args.seed, guard=not args.no_guard, duration_s=args.duration)
    outside = trace["support"][:, 0] > 0
    print(f"speed {args.speed} seed {args.seed} guard {not args.no_guard}: fell={trace['fell']} at {trace['fall_time_s']}; "
          f"guard steps {trace['guard_steps']}; CoP of the DCM law beyond the foot in {100 * outside.mean():.1f} % of ticks, "
          f"max {100 * trace['support'][:, 0].max():.1f} cm along, {100 * trace['support'][:, 1].max():.1f} cm across")
    if args.out:
        label = "with the DCM guard" if not args.no_guard else "without the guard"
        print(plot(trace, Path(args.out), args.window,
                   f"centroidal_mpc {label}: {args.speed:g} m/s, varied run {args.seed}"
                   + (f", fell at {trace['fall_time_s']:.1f} s" if trace["fell"] else ", no fall")))


if __name__ == "__main__":
    main()
