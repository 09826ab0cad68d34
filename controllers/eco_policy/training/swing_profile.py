"""How high, and when, does a policy lift its feet? The foot heights over the gait clock, in the training
environment.

    python -m controllers.eco_policy.swing_profile controllers/eco_policy/checkpoints/eco/v0.60/checkpoint.pt
    python -m controllers.eco_policy.swing_profile RUN_A/checkpoint.pt RUN_B/checkpoint.pt --speed 0.2

The robots walk at nominal physics without noise, pushes or randomization, commanded ``--speed``, with the
policy's mean action. After ``--settle-s`` of walking, each foot's height above the floor (its lowest point,
``foot_height`` of the reward terms, mm) is averaged in ``--bins`` equal bins of the gait clock. Printed per
checkpoint: the two profiles, each foot's peak, and the mean of the ``swing_height`` term (a 3 cm floor
under the clock's planned swing; 2 / pi = 0.64 for a foot at or above 3 cm over the whole swing). The
clock plans the right foot's swing over the first half cycle and the left's over the second
(``spec.stance_mask``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from controllers.eco_policy import spec
from controllers.eco_policy.policy import CheckpointError
from controllers.eco_policy.training import rewards as R
from controllers.eco_policy.training.start_map import mean_actions, nominal_env


def swing_profile(checkpoint: str | Path, speed_mps: float = 0.15, duration_s: float = 6.0, settle_s: float = 2.0,
                  bins: int = 8, num_envs: int = 4) -> tuple[np.ndarray, float, int]:
    """((bins, 2) mean foot height (m) of (right, left) per bin of the gait clock, mean swing_height term,
    number of robots that fell). Steps of a robot that fell, and the steps after its fall, are left out."""
    policy, env = nominal_env(checkpoint, num_envs, speed_mps)
    dt = env.cfg.policy_dt_s
    obs, _ = env.reset()
    standing = np.ones(num_envs, bool)
    sums, counts, terms = np.zeros((bins, 2)), np.zeros(bins), []
    for k in range(int(round(duration_s / dt))):
        obs, _, _, _, fallen, _, info = env.step(mean_actions(policy, obs))
        standing &= ~fallen
        if (k + 1) * dt <= settle_s or not standing.any():
            continue
        phase = env.phase()[standing]  # the clock the step was rewarded at: nobody counted here was reset
        height = info["foot_height_m"][standing]
        b = np.minimum((phase * bins).astype(int), bins - 1)
        np.add.at(sums, b, height)
        np.add.at(counts, b, 1)
        terms.append(R.swing_height(height, spec.swing_weight(phase)).mean())
    env.close()
    with np.errstate(invalid="ignore"):
        return sums / counts[:, None], float(np.mean(terms)) if terms else float("nan"), int((~standing).sum())


def format_profile(profile_m: np.ndarray) -> str:
    bins = len(profile_m)
    rows = ["clock " + " ".join(f"{i / bins:>5.2f}" for i in range(bins)) + "   peak"]
    for name, col in (("right", 0), ("left", 1)):
        mm = 1000.0 * profile_m[:, col]
        rows.append(f"{name:>5} " + " ".join(f"{x:5.1f}" for x in mm) + f"  {np.nanmax(mm):5.1f} mm")
    return "\n".join(rows)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m controllers.eco_policy.swing_profile", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("checkpoints", nargs="+", help="checkpoint.pt files (a run's, a snapshot's or a committed one)")
    p.add_argument("--speed", type=float, default=0.15, help="commanded forward speed [m/s]")
    p.add_argument("--duration-s", type=float, default=6.0, help="length of the walk [s]")
    p.add_argument("--settle-s", type=float, default=2.0, help="first seconds of the walk left out [s]")
    p.add_argument("--bins", type=int, default=8, help="bins of the gait clock")
    args = p.parse_args(argv)
    if args.bins < 2 or args.settle_s < 0 or args.duration_s <= args.settle_s:
        p.error("needs --bins >= 2 and 0 <= --settle-s < --duration-s")
    for path in args.checkpoints:
        try:
            profile, term, fell = swing_profile(path, args.speed, args.duration_s, args.settle_s, args.bins)
        except CheckpointError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        print(f"{path}: swing_height term {term:.3f} (3 cm floor met: {2 / np.pi:.2f})" + (f", {fell} robots fell" if fell else ""))
        print(format_profile(profile))
    return 0


if __name__ == "__main__":
    sys.exit(main())
