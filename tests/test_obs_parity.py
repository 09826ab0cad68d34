"""The deployed policy sees what training saw: the training environment and the harness with
the ``policy`` controller, run on the same physics from the same state, give the same
observation frames, stacked history and actions (noise, randomization and pushes off)."""

import dataclasses

import numpy as np
import torch

from controllers.eco_policy import spec
from controllers.eco_policy.training.env import BruceVecEnv
from controllers.eco_policy.training.randomization import ObsNoise, Perturbations, Randomization
from controllers.eco_policy.policy import PolicyController, checkpoints_for, load_checkpoint
from controllers.eco_policy.training.config import config_from_dict
from sim.harness import EpisodeConfig, VelocityCommand, run_episode
from sim.mujoco_engine import MujocoEngine

CHECKPOINT = checkpoints_for("ppo")[0]  # the committed PPO policy
SPEED = 0.15


class Recording(PolicyController):
    def act(self, obs):
        out = super().act(obs)
        self.seen_frames.append(self.history.stack[-1].copy())
        self.seen_histories.append(self.history.stack.reshape(-1).copy())
        self.seen_actions.append(self.action.copy())
        return out


def env_rollout(seconds: float, restart_at_s: float):
    """Frames, stacked observations and actions of one training environment at 1 ms physics,
    with a reset of the episode at ``restart_at_s``."""
    policy, raw = load_checkpoint(CHECKPOINT)
    cfg = config_from_dict({k: v for k, v in raw.items() if k not in ("reference_scale", "assist_scale", "robust_scale")})
    env_cfg = dataclasses.replace(cfg.env, num_envs=1, nthread=1, physics_dt_s=0.001, command_vx_mps=(SPEED, SPEED),
                                  randomization=Randomization.off(), perturbations=Perturbations.off(), noise=ObsNoise.off(),
                                  spread_episode_starts=False)  # the harness starts each episode at clock 0
    env = BruceVecEnv(env_cfg, seed=0)
    obs, _ = env.reset()
    frames, stacks, actions = [], [], []
    steps = int(round(seconds / env_cfg.policy_dt_s))
    for k in range(steps):
        if k == int(round(restart_at_s / env_cfg.policy_dt_s)):
            env._reset_envs(np.arange(1))
            obs, _ = env._observe(np.arange(1), fill_history=True)
        frames.append(env.obs_hist[0, -1].copy())
        stacks.append(obs[0].copy())
        with torch.no_grad():
            action = policy.action_mean(torch.from_numpy(obs))[0].numpy().astype(float)
        actions.append(np.clip(action, -env_cfg.action_clip, env_cfg.action_clip))
        obs, *_ = env.step(action[None])
    env.close()
    return np.array(frames), np.array(stacks), np.array(actions)


def harness_rollout(seconds: float):
    ctrl = Recording("policy", checkpoint=CHECKPOINT)
    ctrl.seen_frames, ctrl.seen_histories, ctrl.seen_actions = [], [], []
    result = run_episode(ctrl, EpisodeConfig(duration_s=seconds, command=VelocityCommand.constant(SPEED)), MujocoEngine())
    assert not result.fell
    return np.array(ctrl.seen_frames), np.array(ctrl.seen_histories), np.array(ctrl.seen_actions)


def test_training_env_and_harness_give_the_policy_the_same_observations_and_actions():
    first, second = 1.2, 1.0  # a reset at 1.2 s, then 1 s of the new episode
    env_frames, env_stacks, env_actions = env_rollout(first + second, restart_at_s=first)
    split = int(round(first / 0.01))
    for part, (lo, hi, seconds) in enumerate(((0, split, first), (split, len(env_frames), second))):
        frames, stacks, actions = harness_rollout(seconds)
        n = hi - lo
        assert len(frames) == n, part
        np.testing.assert_allclose(frames, env_frames[lo:hi], atol=1e-6, err_msg=f"frames of episode {part}")
        np.testing.assert_allclose(stacks, env_stacks[lo:hi], atol=1e-6, err_msg=f"stacked history of episode {part}")
        np.testing.assert_allclose(actions, env_actions[lo:hi], atol=1e-5, err_msg=f"actions of episode {part}")
        sin_c, cos_c = spec.gait_clock(np.arange(n) * 0.01 / spec.GAIT_CYCLE_S)  # the clock restarts with the episode
        np.testing.assert_allclose(frames[:, spec.SLICE_CLOCK], np.stack([sin_c, cos_c], 1), atol=1e-6)


def test_mirror_maps_are_involutions_that_swap_the_legs():
    rng = np.random.default_rng(0)
    obs = torch.from_numpy(rng.normal(size=(8, 15 * spec.OBS_FRAME)).astype(np.float32))
    act = torch.from_numpy(rng.normal(size=(8, spec.ACTIONS)).astype(np.float32))
    assert torch.allclose(spec.mirror_obs(spec.mirror_obs(obs)), obs, atol=1e-6)
    assert torch.allclose(spec.mirror_action(spec.mirror_action(act)), act, atol=1e-6)
    swapped = spec.mirror_action(act)
    assert not torch.allclose(swapped, act)
    assert torch.allclose(swapped[:, :5].abs(), act[:, 5:].abs()) and torch.allclose(swapped[:, 5:].abs(), act[:, :5].abs())
