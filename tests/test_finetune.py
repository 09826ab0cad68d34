"""Continued training from a walker: the advantage estimator, its defaults and its diagnostics."""

import dataclasses

import numpy as np
import pytest
import torch

from controllers.eco_policy import spec
from controllers.eco_policy.training import finetune_check as F
from controllers.eco_policy.training.algorithms import advantage_value_share, gae
from controllers.eco_policy.training.cli import build_config, make_parser
from controllers.eco_policy.training.config import WalkerStart
from controllers.eco_policy.training.config_fields import given_fields, replace_fields
from controllers.eco_policy.training.env import BruceVecEnv, EnvConfig
from controllers.eco_policy.training.randomization import ObsNoise, Perturbations, Randomization

GAMMA, SIGMA, DECAY = 0.994, 0.3, 0.5


def policy_gradient(steps: int, envs: int, lam: float, critic_bias: float, theta: float = 0.8, seed: int = 0) -> float:
    """Mean of A * dlog pi / dtheta on a synthetic 'speed' task, for the advantages of GAE(lam)
    over rollouts of ``steps`` with a deliberately biased critic.

    Speed v follows v' = 0.5 v + 0.5 a, a ~ N(theta, 0.3^2); reward 0.05 - 0.05 (v' - 1)^2 per step
    (a walker's ~0.05 per step), so the return grows with theta up to 1. The critic is the
    value of the current speed plus ``critic_bias`` * v: an error along the direction an action
    moves the next state, as a critic fitted on a walker's narrow data makes it."""
    gen = torch.Generator().manual_seed(seed)
    v = torch.full((envs,), theta)  # the policy's steady speed
    rewards, values, actions = torch.zeros(steps, envs), torch.zeros(steps, envs), torch.zeros(steps, envs)

    def critic(speed):  # the value of a constant speed (1 - gamma)^-1 * reward, plus the bias
        return (0.05 - 0.05 * (speed - 1.0) ** 2) / (1.0 - GAMMA) + critic_bias * speed

    for t in range(steps):
        values[t] = critic(v)
        actions[t] = theta + SIGMA * torch.randn(envs, generator=gen)
        v = DECAY * v + (1.0 - DECAY) * actions[t]
        rewards[t] = 0.05 - 0.05 * (v - 1.0) ** 2
    adv, _ = gae(rewards, values, torch.zeros(steps, envs), critic(v), GAMMA, lam)
    adv = (adv - adv.mean()) / adv.std()
    return float((adv * (actions - theta) / SIGMA**2).mean())


def test_a_biased_critic_reverses_short_gae_but_not_the_walker_start_estimator():
    """The reward's gradient is positive (speed below its optimum). A critic error of -4 per m/s
    along the speed (0.04 for a 0.01 m/s change: about one step of reward) flips the expected
    gradient of 24-step GAE(0.95), the from-scratch recipe; the walker-start estimator (240 steps,
    lambda 1) keeps the reward's sign. Large batches (same size for both), so that the test sees
    the estimators' expectations, not their noise."""
    short, long = dict(steps=24, envs=102_400, lam=0.95), dict(steps=WalkerStart.steps_per_env, envs=10_240,
                                                                lam=WalkerStart.lam)
    assert policy_gradient(**short, critic_bias=0.0) > 0 and policy_gradient(**long, critic_bias=0.0) > 0
    assert policy_gradient(**short, critic_bias=-4.0) < 0
    assert policy_gradient(**long, critic_bias=-4.0) > 0


def test_advantage_value_share_splits_rewards_from_the_critic():
    gen = torch.Generator().manual_seed(0)
    rewards = torch.rand(24, 64, generator=gen)
    zeros, dones = torch.zeros(24, 64), torch.zeros(24, 64)
    assert advantage_value_share(rewards, zeros, zeros, dones, zeros[0], 0.99, 0.95) == pytest.approx(0.0, abs=1e-6)
    noisy = 10.0 * torch.randn(24, 64, generator=gen)  # a critic of pure noise dominates the advantage
    assert advantage_value_share(rewards, zeros, noisy, dones, zeros[0], 0.99, 0.95) > 0.9


def config_for(*argv):
    args = make_parser().parse_args(list(argv))
    return replace_fields(build_config(args), given_fields(args))


def test_a_run_from_a_walker_defaults_to_long_monte_carlo_like_rollouts(tmp_path):
    scratch = config_for("--algo", "ppo")
    assert (scratch.env.num_envs, scratch.steps_per_env, scratch.algo.lam) == (1024, 24, 0.95)  # recipe unchanged
    walker = config_for("--algo", "ppo", "--init-from", str(tmp_path / "x.pt"))
    start = WalkerStart()
    assert (walker.env.num_envs, walker.steps_per_env, walker.algo.lam) == (start.num_envs, start.steps_per_env, start.lam)
    assert abs(walker.env.num_envs * walker.steps_per_env - 1024 * 24) < 0.01 * 1024 * 24  # same batch size
    mine = config_for("--init-from", str(tmp_path / "x.pt"), "--num-envs", "64", "--steps-per-env", "8",
                      "--algo.lam", "0.9")
    assert (mine.env.num_envs, mine.steps_per_env, mine.algo.lam) == (64, 8, 0.9)  # given flags win


QUIET = dict(randomization=Randomization.off(), perturbations=Perturbations.off(), noise=ObsNoise.off())


def test_time_outs_give_the_critic_the_state_they_cut_and_resets_start_on_both_feet():
    env = BruceVecEnv(EnvConfig(num_envs=4, episode_length_s=0.05, spread_episode_starts=False, **QUIET), seed=0)
    _, critic = env.reset()
    frame, contact = spec.CRITIC_FRAME, slice(spec.CRITIC_FRAME - 2, spec.CRITIC_FRAME)
    for step in range(5):
        previous = critic
        _, critic, _, _, fallen, timed_out, info = env.step(np.zeros((4, 10)))
        if step < 4:
            assert not timed_out.any() and info["timeout_critic_obs"].shape == (0, critic.shape[1])
    assert timed_out.all() and not fallen.any()
    terminal = info["timeout_critic_obs"]
    assert np.array_equal(terminal[:, :-frame], previous[:, frame:])  # the history up to the cut, shifted by one
    assert not np.array_equal(terminal[:, -frame:], critic[:, -frame:])  # not the reset robot's frame
    assert (critic[:, -frame:][:, contact] == 1.0).all()  # a robot just reset stands on both feet
    env.close()


def run_progress(reward_before, reward_after, speed_after=1.0, energy_after=9.0, falls_after=0.0):
    """Progress columns of a 60-iteration run, 1000 samples per iteration, changing after 50."""
    after = [it > 50 for it in range(1, 61)]
    pick = lambda a, b: [b if x else a for x in after]
    return dict(iteration=[float(i) for i in range(1, 61)], env_steps=[i * 1000.0 for i in range(1, 61)],
                reward_per_step=pick(reward_before, reward_after), speed_ratio=pick(1.0, speed_after),
                energy_cost_w=pick(9.0, energy_after), fall_rate=pick(0.0, falls_after / 1000),
                explained_variance=[0.5] * 60)


def test_finetune_check_bars(capsys):
    assert F.report(run_progress(0.05, 0.051), 30, 10, "ppo", robust=True)
    assert not F.report(run_progress(0.05, 0.04), 30, 10, "ppo", robust=False)  # reward fell by 20 %
    assert not F.report(run_progress(0.05, 0.05, speed_after=1.3), 30, 10, "ppo", robust=False)
    assert not F.report(run_progress(0.05, 0.05, energy_after=12.0), 30, 10, "ppo", robust=False)
    assert not F.report(run_progress(0.05, 0.05, energy_after=9.0), 30, 10, "eco", robust=False)  # ECO must lower it
    assert not F.report(run_progress(0.05, 0.05, falls_after=3), 30, 10, "ppo", robust=True)
    assert F.report(run_progress(0.05, 0.05, falls_after=3), 30, 10, "ppo", robust=False)
    before = F.window(run_progress(0.05, 0.05), 21, 30)
    assert dataclasses.astuple(before)[:6] == pytest.approx((21, 30, 0.05, 1.0, 9.0, 0.0))
    with pytest.raises(ValueError):
        F.report({k: v[:35] for k, v in run_progress(0.05, 0.05).items()}, 30, 10, "ppo", robust=False)
    out = capsys.readouterr().out
    assert "PASS" in out and "FAIL" in out


def test_finetune_check_runs_continues_and_refuses_other_settings(tmp_path, capsys):
    tiny = ["--iterations", "3", "--warmup", "2", "--window", "1", "--out", str(tmp_path / "check"), "--",
            "--num-envs", "8", "--steps-per-env", "8", "--no-progress"]
    assert F.main(tiny) in (0, 1)  # the bars may fail after one tiny iteration; the check must run
    out = capsys.readouterr().out
    assert "iterations 2-2 (start policy) -> 3-3" in out and "reward per step" in out
    assert F.main(["--iterations", "4", *tiny[2:]]) in (0, 1)  # a longer check continues the same run
    assert len(F.read_progress(tmp_path / "check")["iteration"]) == 4
    capsys.readouterr()
    assert F.main([*tiny[:-1], "--seed", "3", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "other settings" in err and len(err.splitlines()) == 1


def test_resume_of_a_walker_into_a_new_phase_switches_to_the_walker_rollout(tmp_path):
    import json

    from controllers.eco_policy.train import main as train_main

    tiny = ["--algo", "ppo", "--iterations", "1", "--start-weight", "0", "--actor-hidden", "16", "--critic-hidden",
            "16", "--no-progress"]  # the recipe's rollout (1024 x 24); training wheels off: a walker
    for name, extra in (("switch", []), ("keep", ["--keep-rollout"])):
        out = tmp_path / name
        assert train_main([*tiny, "--out", str(out)]) == 0
        assert train_main(["--resume", str(out), "--iterations", "2", "--speed-range", "0.1,0.2", "--no-progress",
                           *extra]) == 0
        cfg = json.loads((out / "config.json").read_text())
        steps = [int(x) for x in F.read_progress(out)["env_steps"]]
        phase = json.loads((out / "phases.json").read_text())[0]
        if name == "switch":
            start = WalkerStart()
            assert (cfg["env"]["num_envs"], cfg["steps_per_env"], cfg["algo"]["lam"]) == (start.num_envs,
                                                                                          start.steps_per_env, start.lam)
            assert steps[1] - steps[0] == start.num_envs * start.steps_per_env
            assert phase["rollout"] == dataclasses.asdict(start)
        else:
            assert (cfg["env"]["num_envs"], cfg["steps_per_env"], steps[1] - steps[0]) == (1024, 24, 1024 * 24)
            assert "rollout" not in phase
