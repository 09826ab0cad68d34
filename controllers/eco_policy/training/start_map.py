"""Which starts from standing does a policy survive? A grid of steady horizontal forces on the base
and initial forward drifts, in the training environment.

    python -m controllers.eco_policy.start_map controllers/eco_policy/checkpoints/eco/v0.60/checkpoint.pt
    python -m controllers.eco_policy.start_map RUN_A/checkpoint.pt RUN_B/checkpoint.pt --forces-n=-3,-2,-1,0,1

Every robot of one vectorized environment starts standing at the gait clock's 0, at nominal physics
without noise, pushes or randomization, commanded ``--speed``; robot (i, j) has the steady force
``forces_n[i]`` along x (negative: a headwind) from t = 0 and the initial forward velocity
``drifts_mps[j]``. The policy acts with its mean action. Printed per checkpoint: the grid, each
cell the time of the fall (s) or ``.`` where the robot stood to the end, and the count of falls.

The harness's headwind check (``python -m evaluation.robustness --vary wind_force_x_n=-2``) starts the
same way, with its own start noise (joint angles +-0.02 rad, base velocity +-0.02 m/s): a map that
falls at -2 N for a drift of -0.02 m/s falls there on the harness's seeds that draw a backward drift.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np
import torch

from controllers.eco_policy.policy import CheckpointError, load_checkpoint
from controllers.eco_policy.training.config import config_from_dict
from controllers.eco_policy.training.env import BruceVecEnv
from controllers.eco_policy.training.randomization import ObsNoise, Perturbations, Randomization

DEFAULT_FORCES_N = (-3.0, -2.5, -2.0, -1.5, -1.0, 0.0, 2.0)
DEFAULT_DRIFTS_MPS = (-0.1, -0.05, -0.02, 0.0, 0.02, 0.05)


def nominal_env(checkpoint: str | Path, num_envs: int, speed_mps: float):
    """(policy, env) for a checkpoint: its training environment at nominal physics, without noise, pushes or
    the assist, every robot commanded ``speed_mps`` forwards from the gait clock's 0."""
    policy, raw = load_checkpoint(checkpoint)
    cfg = config_from_dict({k: v for k, v in raw.items() if k not in ("reference_scale", "assist_scale")})
    env_cfg = dataclasses.replace(cfg.env, num_envs=num_envs, nthread=1, command_vx_mps=(speed_mps, speed_mps),
                                  command_vy_mps=(0.0, 0.0), command_yaw_radps=(0.0, 0.0),
                                  randomization=Randomization.off(), perturbations=Perturbations.off(),
                                  noise=ObsNoise.off(), spread_episode_starts=False)
    env = BruceVecEnv(env_cfg, seed=0)
    env.reference_scale, env.assist_scale = raw["reference_scale"], 0.0
    return policy, env


def mean_actions(policy, obs: np.ndarray) -> np.ndarray:
    """The policy's mean action for a batch of observations: what the deployed controller acts with."""
    with torch.no_grad():
        return policy.action_mean(torch.as_tensor(obs, dtype=torch.float32)).numpy().astype(float)


def start_map(checkpoint: str | Path, forces_n, drifts_mps, speed_mps: float = 0.15, duration_s: float = 3.0) -> np.ndarray:
    """(len(forces_n), len(drifts_mps)) time of each robot's first fall [s], NaN where it stood."""
    force, drift = (a.ravel() for a in np.meshgrid(np.asarray(forces_n, float), np.asarray(drifts_mps, float), indexing="ij"))
    policy, env = nominal_env(checkpoint, len(force), speed_mps)
    dt = env.cfg.policy_dt_s
    obs, _ = env.reset()
    env.state[:, env.sl_base_linvel.start] = drift
    fell_s = np.full(len(force), np.nan)
    for k in range(int(round(duration_s / dt))):
        env.steady_force[:, 0] = force  # a robot's reset clears its force: only its first fall counts
        obs, _, _, _, fallen, _, _ = env.step(mean_actions(policy, obs))
        fell_s[fallen & np.isnan(fell_s)] = (k + 1) * dt
    env.close()
    return fell_s.reshape(len(forces_n), len(drifts_mps))


def format_map(fell_s: np.ndarray, forces_n, drifts_mps) -> str:
    rows = ["force N \\ drift m/s " + " ".join(f"{d:>6g}" for d in drifts_mps)]
    for f, row in zip(forces_n, fell_s):
        rows.append(f"{f:>20g} " + " ".join("     ." if np.isnan(t) else f"{t:6.2f}" for t in row))
    return "\n".join(rows)


def _numbers(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be comma-separated numbers, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError("needs at least one number")
    return values


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m controllers.eco_policy.start_map", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("checkpoints", nargs="+", help="checkpoint.pt files (a run's, a snapshot's or a committed one)")
    p.add_argument("--forces-n", type=_numbers, default=DEFAULT_FORCES_N,
                   help="steady forces along x on the base [N], comma-separated (negative: a headwind)")
    p.add_argument("--drifts-mps", type=_numbers, default=DEFAULT_DRIFTS_MPS,
                   help="initial forward base velocities [m/s], comma-separated")
    p.add_argument("--speed", type=float, default=0.15, help="commanded forward speed [m/s]")
    p.add_argument("--duration-s", type=float, default=3.0, help="length of each start [s]")
    args = p.parse_args(argv)
    if args.duration_s <= 0:
        p.error("--duration-s must be > 0")
    for path in args.checkpoints:
        try:
            fell_s = start_map(path, args.forces_n, args.drifts_mps, args.speed, args.duration_s)
        except CheckpointError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        print(f"{path}: {int(np.sum(~np.isnan(fell_s)))} of {fell_s.size} starts fall within {args.duration_s:g} s")
        print(format_map(fell_s, args.forces_n, args.drifts_mps))
    return 0


if __name__ == "__main__":
    sys.exit(main())
