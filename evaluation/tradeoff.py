"""The energy-robustness trade-off: harness power against the weakest push survived, one point
per controller (policies of several energy thresholds and penalties, the model-based walkers).

    python -m evaluation.tradeoff --controllers mpc,centroidal_mpc,ppo,eco,eco_80J=runs/a/checkpoint.pt \
        --out docs/tradeoff

Runs the comparison (nominal condition, one speed) and the push sweep (16 directions, the
weakest refined in angle) through :func:`evaluation.compare.run_comparison` and
:func:`evaluation.push.run_push_sweep`, into ``WORK/power`` and ``WORK/push`` (both
resumable: finished trials are kept), then writes ``OUT/tradeoff.csv``, ``OUT/tradeoff.md`` and
``OUT/tradeoff.png``. Each point is the mean power over the runs that did not fall; a controller
that fell in any run is drawn hollow.
"""

from __future__ import annotations

import argparse
import csv
import io
import sys
from pathlib import Path

from controllers.registry import split_label
from evaluation import compare, push
from evaluation.cli import names, run_command
from evaluation.figures import _plt, _save, controller_colors
from sim.files import write_text_atomic


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m evaluation.tradeoff", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--controllers", default="mpc,centroidal_mpc,ppo,eco",
                   help="comma-separated names or LABEL=CHECKPOINT, as in evaluation.compare")
    p.add_argument("--speed", type=float, default=0.15, help="commanded speed of the power measurement [m/s]")
    p.add_argument("--runs", type=int, default=3, help="runs of the power measurement per controller")
    p.add_argument("--duration", type=float, default=20.0, help="episode length of the power measurement [s]")
    p.add_argument("--push-speed", type=float, default=0.1, help="walking speed of the push sweep [m/s]")
    p.add_argument("--directions", default="16", help="push directions of the sweep (as in evaluation.push)")
    p.add_argument("--refine-deg", default="5", help="angle refinement of the weakest direction [deg] (0: grid only)")
    p.add_argument("--push-duration", type=float, default=0.1, help="push duration [s]")
    p.add_argument("--jobs", type=int, default=2, help="worker processes")
    p.add_argument("--out", required=True, help="folder of the table and the figure")
    p.add_argument("--work", default="results/tradeoff", help="folder of the comparison and push-sweep runs (resumable)")
    args = p.parse_args(argv)
    try:
        args.directions_deg = push.parse_directions(args.directions)
        args.refine_width_deg = push.parse_refine_deg(args.refine_deg)
    except ValueError as exc:
        p.error(f"--directions or --refine-deg: {exc}")
    return args


def energy_budget(training_cfg: dict | None, last_limit_w: float | None = None) -> str:
    """How a learned policy's training limited its energy, from its checkpoint's config: ECO's
    threshold in force at its last iteration (``last_limit_w``, W; else the end of its threshold
    schedule) in J per episode, or PPO's penalty weight; "" for a controller that was not trained."""
    if not training_cfg or "algo" not in training_cfg:
        return ""
    algo, env = training_cfg["algo"], training_cfg["env"]
    if algo["algo"] == "ppo":
        penalty = -dict(map(tuple, env.get("reward_scales_override", ()))).get("energy", 0.0)
        return f"penalty {penalty:g}" if penalty else "no energy term"
    if not algo.get("use_energy_constraint", True):
        return "no energy constraint"
    schedule = training_cfg.get("energy_limit_schedule")
    limit_w = last_limit_w if last_limit_w is not None else schedule[1] if schedule else algo["energy_limit_w"]
    return f"{limit_w * env['episode_length_s']:.0f} J"


def controller_budget(name: str) -> str:
    """:func:`energy_budget` of a controller name: its checkpoint's (a learned name: the newest one),
    with the threshold of the last row of the progress.csv beside it."""
    from controllers.eco_policy.policy import load_checkpoint
    from controllers.eco_policy.store import checkpoints_for, learned_names
    from controllers.eco_policy.training.curves import read_progress
    from controllers.registry import SPEED_LOOP_SUFFIX

    label, path = split_label(name.removesuffix(SPEED_LOOP_SUFFIX))
    if path is None:
        paths = checkpoints_for(label) if label in learned_names() else []
        if not paths:
            return ""
        path = paths[-1]
    limits = read_progress(Path(path).parent).get("energy_limit_w") if (Path(path).parent / "progress.csv").is_file() else None
    return energy_budget(load_checkpoint(path)[1], float(limits[-1]) if limits else None)


def points(groups: list[dict], weakest_pushes: list[dict], speed_mps: float,
           budgets: dict[str, str] | None = None) -> list[dict]:
    """One row per controller: mean power at the speed (``groups`` of a comparison), falls, the
    weakest push and its direction (``weakest`` of a push sweep), its training energy budget."""
    weakest = {w["controller"]: w for w in weakest_pushes}
    rows = []
    for g in groups:
        if abs(g["speed_cmd_mps"] - speed_mps) > 1e-9 or g["controller"] not in weakest:
            continue
        w = weakest[g["controller"]]
        rows.append({"controller": g["controller"], "power_w": g["power_mean_w_mean"], "power_ci95_w": g["power_mean_w_ci95"],
                     "speed_mps": g["speed_mean_mps_mean"], "falls": g["falls"], "runs": g["runs"],
                     "weakest_push_n": w["weakest_force_n"], "weakest_direction_deg": w["weakest_direction_deg"],
                     "weakest_liftoff": w["weakest_liftoff"], "energy_budget": (budgets or {}).get(g["controller"], "")})
    return rows


def write_outputs(out: Path, rows: list[dict], args) -> Path:
    fields = list(rows[0]) if rows else ["controller"]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields)
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomic(out / "tradeoff.csv", buf.getvalue())
    lines = ["# Energy against robustness", "",
             f"Command: python -m evaluation.tradeoff {' '.join(args.argv) if args.argv else ''}".rstrip(), "",
             f"Power: nominal condition, {args.runs} x {args.duration:g} s at {args.speed:g} m/s (mean over the runs "
             f"that did not fall). Push: the weakest of {args.directions} directions at either lift-off, "
             f"{args.push_duration:g} s pushes at {args.push_speed:g} m/s, refined to {args.refine_deg} deg.", "",
             "Training energy budget: ECO's threshold per training episode at its last iteration, PPO's penalty weight per W.", "",
             "| controller | training energy budget | power [W] | speed [m/s] | falls | weakest push [N] | at [deg] | lift-off |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['controller']} | {r.get('energy_budget', '')} | {r['power_w']:.2f} ± {r['power_ci95_w']:.2f} | {r['speed_mps']:.3f} | "
                     f"{r['falls']}/{r['runs']} | {r['weakest_push_n']:.0f} | {r['weakest_direction_deg']:.1f} | "
                     f"{r['weakest_liftoff']} |")
    write_text_atomic(out / "tradeoff.md", "\n".join(lines) + "\n")
    return plot(rows, out / "tradeoff.png", args.speed)


def plot(rows: list[dict], path: Path, speed_mps: float) -> Path:
    plt = _plt()
    colors = controller_colors([r["controller"] for r in rows])
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for r in rows:
        c = colors[r["controller"]]
        ax.errorbar(r["weakest_push_n"], r["power_w"], yerr=r["power_ci95_w"], fmt="o", ms=8, color=c,
                    mfc=c if not r["falls"] else "none", capsize=3, label=r["controller"])
        budget = f" ({r['energy_budget']})" if r.get("energy_budget") else ""
        ax.annotate(r["controller"] + budget, (r["weakest_push_n"], r["power_w"]), textcoords="offset points", xytext=(6, 4),
                    fontsize=8)
    ax.set_xlabel("weakest push survived [N] (0.1 s, any direction, either lift-off)")
    ax.set_ylabel(f"power at {speed_mps:g} m/s [W]")
    ax.set_title("energy against robustness (lower right is better)")
    ax.set_ylim(bottom=0)
    ax.set_xlim(right=max([r["weakest_push_n"] for r in rows], default=0) * 1.25 + 1)  # room for the labels
    return _save(fig, [ax], path)


def main(argv=None) -> int:
    args = parse_args(argv)
    args.argv = argv if argv is not None else sys.argv[1:]
    return run_command(lambda: make_tradeoff(args))


def make_tradeoff(args: argparse.Namespace) -> int:
    """The comparison and the push sweep of ``args``, then the table and the figure."""
    out, work = Path(args.out), Path(args.work)
    out.mkdir(parents=True, exist_ok=True)
    work.mkdir(parents=True, exist_ok=True)
    controllers = names(args.controllers)
    power = compare.run_comparison(compare.CompareSettings(
        controllers=controllers, speeds_mps=(args.speed,), runs=args.runs, duration_s=args.duration,
        condition="nominal", jobs=args.jobs, reference=split_label(controllers[0])[0] if controllers else "",
        out=work / "power"))
    sweep = push.run_push_sweep(push.PushSweepSettings(
        out=work / "push", controllers=controllers, speed_mps=args.push_speed, durations_s=(args.push_duration,),
        directions_deg=args.directions_deg, refine_deg=args.refine_width_deg,
        jobs=args.jobs))
    budgets = {split_label(c)[0]: controller_budget(c) for c in controllers}
    rows = points(power.groups, sweep.weakest, args.speed, budgets)
    figure = write_outputs(out, rows, args)
    print((out / "tradeoff.md").read_text())
    print(f"written: {out}/tradeoff.csv, tradeoff.md, {figure.name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
