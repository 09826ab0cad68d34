"""Training-environment throughput against raw ``mujoco.rollout`` of the same model.

    python -m controllers.eco_policy.bench [--num-envs 1024] [--seconds 10]

Environment: every reward term, domain randomization, pushes, observation noise and the
policy's inference on. Raw: rollout of the same model and batch with constant controls.
Both in this run, at 1 ms and 2 ms physics; the last line is the 1 ms ratio.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from controllers.eco_policy import spec
from controllers.eco_policy.env import BruceVecEnv, EnvConfig
from controllers.eco_policy.networks import ActorCritic


def env_rate(cfg: EnvConfig, seconds: float) -> float:
    env = BruceVecEnv(cfg, seed=0)
    policy = ActorCritic(env.num_obs, env.num_critic_obs, spec.ACTIONS, (256, 128, 64), (512, 256, 128), 0.5)
    obs, _ = env.reset()
    env.step(np.zeros((cfg.num_envs, 10)))
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        with torch.no_grad():
            dist = policy.distribution(torch.from_numpy(obs))
            actions = dist.sample().numpy()
        obs, *_ = env.step(actions)
        steps += cfg.num_envs
    rate = steps / (time.perf_counter() - start)
    env.close()
    return rate


def raw_rate(cfg: EnvConfig, seconds: float) -> float:
    env = BruceVecEnv(cfg, seed=0)  # the same (randomized) models and initial states
    env.reset()
    ctrl = np.zeros((cfg.num_envs, cfg.substeps, env.model.nu))
    ctrl[:, :, env.index.leg_act] = env.targets[:, None, :]
    ctrl[:, :, env.index.arm_act] = env.arm_ctrl
    state = env.state.copy()
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        env._rollout.rollout(env.models, env.datas, state, ctrl)
        steps += cfg.num_envs
    rate = steps / (time.perf_counter() - start)
    env.close()
    return rate


def main(argv=None) -> None:
    p = argparse.ArgumentParser(prog="python -m controllers.eco_policy.bench", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--num-envs", type=int, default=1024)
    p.add_argument("--seconds", type=float, default=10.0)
    args = p.parse_args(argv)
    ratios = {}
    for dt in (0.002, 0.001):
        cfg = EnvConfig(num_envs=args.num_envs, physics_dt_s=dt)
        raw = raw_rate(cfg, args.seconds)
        env = env_rate(cfg, args.seconds)
        ratios[dt] = env / raw
        print(f"physics {dt * 1000:.0f} ms: env {env:8.0f} policy steps/s, raw rollout {raw:8.0f} steps/s, "
              f"ratio {env / raw:.3f}")
    print(f"ratio env/raw at 1 ms: {ratios[0.001]:.3f}")


if __name__ == "__main__":
    main()
