"""Training curves of one or more runs (progress.csv written by the trainer) as a PNG.

    python -m evaluation.curves runs/eco_v0.10 runs/ppo_v0.10 --out curves.png
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

from controllers.eco_policy.algorithms import AlgoConfig

PANELS = (
    ("episode_length_s", "episode length [s]"),
    ("reward_per_step", "reward per step"),
    ("energy_cost_w", "energy cost: mean Σ|τ q̇| [W]"),
    ("curriculum_weight", "training wheels w (2: assist + reference, 0: none)"),
    ("speed_ratio", "forward speed / command"),
    ("mirror_cost", "mirror cost"),
    ("lambda_energy", "λ energy"),
    ("lambda_mirror", "λ mirror"),
    ("reward/tracking_lin_vel", "velocity tracking term"),
)


def read_progress(run: Path) -> dict[str, list[float]]:
    with open(Path(run) / "progress.csv") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return {}
    return {k: [float(r[k]) if r[k] not in ("", None) else math.nan for r in rows] for k in rows[0]}


def plot_runs(runs: list[Path], out: Path, limits: dict | None = None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 3, figsize=(13, 9.5), sharex=True)
    for run in runs:
        data = read_progress(run)
        if not data:
            continue
        steps = [s / 1e6 for s in data["env_steps"]]
        for ax, (key, label) in zip(axes.flat, PANELS):
            if key in data:
                ax.plot(steps, data[key], label=Path(run).name, lw=1.2)
    for ax, (key, label) in zip(axes.flat, PANELS):
        ax.set_title(label, fontsize=10)
        ax.grid(alpha=0.3)
        if limits and key in limits:
            ax.axhline(limits[key], color="k", ls="--", lw=0.8, label="threshold")
    for ax in axes[-1]:
        ax.set_xlabel("environment steps [millions]")
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m evaluation.curves", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("runs", nargs="+", help="run folders containing progress.csv")
    p.add_argument("--out", required=True, help="PNG file")
    p.add_argument("--energy-limit-w", type=float, default=None, help="draw this threshold on the energy panel")
    args = p.parse_args(argv)
    missing = [r for r in args.runs if not (Path(r) / "progress.csv").exists()]
    if missing:
        print(f"error: no progress.csv in {', '.join(missing)}", file=sys.stderr)
        return 2
    limits = {"energy_cost_w": args.energy_limit_w, "mirror_cost": AlgoConfig.mirror_limit} if args.energy_limit_w else {"mirror_cost": AlgoConfig.mirror_limit}
    print(plot_runs([Path(r) for r in args.runs], Path(args.out), limits))
    return 0


if __name__ == "__main__":
    sys.exit(main())
