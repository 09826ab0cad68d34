"""Training curves of runs (the trainer's progress.csv) as one PNG; also drawn into model cards.

The command line is ``python -m evaluation.curves``.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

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
    logged_limit = False
    for run in runs:
        data = read_progress(run)
        if not data:
            continue
        steps = [s / 1e6 for s in data["env_steps"]]
        for ax, (key, label) in zip(axes.flat, PANELS):
            if key in data:
                ax.plot(steps, data[key], label=Path(run).name, lw=1.2)
            if limits and key == "energy_cost_w" and key in limits and "energy_limit_w" in data:
                # the threshold as logged per iteration (it moves with --energy-schedule)
                ax.plot(steps, data["energy_limit_w"], color="k", ls="--", lw=0.8,
                        label=None if logged_limit else "threshold")
                logged_limit = True
    for ax, (key, label) in zip(axes.flat, PANELS):
        ax.set_title(label, fontsize=10)
        ax.grid(alpha=0.3)
        if limits and key in limits and not (key == "energy_cost_w" and logged_limit):
            ax.axhline(limits[key], color="k", ls="--", lw=0.8, label="threshold")
    for ax in axes[-1]:
        ax.set_xlabel("environment steps [millions]")
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
