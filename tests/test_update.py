"""The PPO / ECO update gives the parameters of its plainest formulation.

The trainer's update normalizes and mirrors the batch once and runs the actor on a state and
its mirror image in one pass; the reference below does every minibatch from raw
observations, one forward pass each, as the method is written down. One update from the same
start with the same seed must land on the same parameters."""

import copy

import pytest
import torch

from controllers.eco_policy import spec
from controllers.eco_policy.training.algorithms import AlgoConfig, Batch, ConstrainedPPO
from controllers.eco_policy.networks import ActorCritic

OBS, CRITIC_OBS, SAMPLES = 3 * spec.OBS_FRAME, 70, 2048


def reference_update(learner: ConstrainedPPO, batch: Batch, energy_w: float, mirror_cost: float, generator) -> None:
    cfg, pol = learner.cfg, learner.policy
    learner.update_multipliers(energy_w, mirror_cost)
    adv = (batch.advantages - batch.advantages.mean()) / (batch.advantages.std() + 1e-8)
    cadv = batch.cost_advantages - batch.cost_advantages.mean()
    mb = SAMPLES // cfg.num_minibatches
    for _ in range(cfg.num_epochs):
        perm = torch.randperm(SAMPLES, generator=generator)
        for start in range(0, SAMPLES - mb + 1, mb):
            i = perm[start : start + mb]
            dist = pol.distribution(batch.obs[i])
            log_ratio = dist.log_prob(batch.actions[i]).sum(-1) - batch.log_prob[i]
            ratio = log_ratio.exp()
            clipped = ratio.clamp(1 - cfg.clip, 1 + cfg.clip)
            surr_r = torch.min(ratio * adv[i], clipped * adv[i]).mean()
            surr_c = torch.max(ratio * cadv[i], clipped * cadv[i]).mean()
            mirrored = spec.mirror_action(pol.action_mean(spec.mirror_obs(batch.obs[i])))
            mirror = ((dist.mean.detach() - mirrored) ** 2).sum(-1).mean()
            loss_pi = learner.policy_loss(surr_r, surr_c, mirror, energy_w, mirror_cost)
            value = pol.value(batch.critic_obs[i])
            v_clip = batch.values[i] + (value - batch.values[i]).clamp(-cfg.value_clip, cfg.value_clip)
            loss_v = torch.max((value - batch.returns[i]) ** 2, (v_clip - batch.returns[i]) ** 2).mean()
            loss = loss_pi + cfg.value_coef * loss_v - cfg.entropy_coef * dist.entropy().sum(-1).mean()
            learner.optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(pol.parameters(), cfg.max_grad_norm)
            learner.optimizer.step()
            learner.adapt_learning_rate(((ratio - 1.0) - log_ratio).mean().item())  # the schedule is not under test


def policy_and_batch(samples: int = SAMPLES) -> tuple[ActorCritic, Batch]:
    """A small policy with fitted normalizers and a batch of its own actions on random states."""
    g = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    policy = ActorCritic(OBS, CRITIC_OBS, spec.ACTIONS, (64, 32), (64, 32), init_std=0.5)
    policy.obs_norm.update(torch.randn(512, OBS, generator=g) * 2 + 1)
    policy.critic_norm.update(torch.randn(512, CRITIC_OBS, generator=g))
    obs, critic_obs = torch.randn(samples, OBS, generator=g), torch.randn(samples, CRITIC_OBS, generator=g)
    with torch.no_grad():
        dist = policy.distribution(obs)
        actions = dist.mean + dist.stddev * torch.randn(dist.mean.shape, generator=g)
        batch = Batch(obs, critic_obs, actions, dist.log_prob(actions).sum(-1), policy.value(critic_obs),
                      torch.randn(samples, generator=g), torch.randn(samples, generator=g),
                      torch.randn(samples, generator=g))
    return policy, batch


@pytest.mark.parametrize("algo", ["eco", "ppo"])
def test_one_update_matches_the_plain_formulation(algo):
    policy, batch = policy_and_batch()
    cfg = AlgoConfig(algo=algo, lambda_init=0.3)
    fast = ConstrainedPPO(policy, cfg, spec.mirror_obs, spec.mirror_action)
    plain = ConstrainedPPO(copy.deepcopy(policy), cfg, spec.mirror_obs, spec.mirror_action)
    before = {k: v.detach().clone() for k, v in policy.named_parameters()}
    fast.update(batch, 6.0, 0.2, generator=torch.Generator().manual_seed(1))
    reference_update(plain, batch, 6.0, 0.2, torch.Generator().manual_seed(1))
    for (name, p_fast), p_plain in zip(fast.policy.named_parameters(), plain.policy.parameters()):
        torch.testing.assert_close(p_fast, p_plain, rtol=1e-5, atol=1e-6, msg=name)
        assert not torch.equal(p_fast, before[name]), f"{name} did not move: the comparison would be vacuous"
    assert fast.learning_rate == plain.learning_rate
    torch.testing.assert_close(fast.lambdas, plain.lambdas)


def test_multipliers_stay_within_their_upper_bound():
    policy = ActorCritic(OBS, CRITIC_OBS, spec.ACTIONS, (16,), (16,), init_std=0.5)
    learner = ConstrainedPPO(policy, AlgoConfig(algo="eco", energy_limit_w=2.5, lambda_lr=0.5, lambda_max=1.0),
                             spec.mirror_obs, spec.mirror_action)
    for _ in range(20):  # violated by far every time: Adam moves each multiplier by ~lr per step
        learner.update_multipliers(energy_cost_w=10.0, mirror_cost=1.0)
    assert learner.lambdas.detach().tolist() == [1.0, 1.0]
    for _ in range(50):  # satisfied: the energy multiplier comes back down to 0
        learner.update_multipliers(energy_cost_w=0.0, mirror_cost=1.0)
    assert learner.lambdas.detach().tolist() == [0.0, 1.0]


def test_the_std_bound_clips_only_the_stds_above_it():
    policy, _ = policy_and_batch()
    with torch.no_grad():
        policy.log_std.copy_(torch.linspace(-3.0, 0.0, policy.log_std.numel()))
    before = policy.log_std.detach().clone()
    ConstrainedPPO(policy, AlgoConfig(algo="eco")).bound_std()  # 0: no bound
    assert torch.equal(policy.log_std, before)
    ConstrainedPPO(policy, AlgoConfig(algo="eco", max_std=0.1)).bound_std()
    std = policy.log_std.detach().exp()
    assert float(std.max()) == pytest.approx(0.1)
    below = before.exp() < 0.1
    assert torch.equal(policy.log_std[below], before[below])


def test_the_adaptive_schedule_follows_the_moving_kl_target():
    policy, _ = policy_and_batch(64)
    learner = ConstrainedPPO(policy, AlgoConfig(learning_rate=1e-3), spec.mirror_obs, spec.mirror_action)
    learner.adapt_learning_rate(0.005)  # within [0.5, 2] x the default target: holds
    assert learner.learning_rate == pytest.approx(1e-3)
    learner.desired_kl = 0.001
    learner.adapt_learning_rate(0.005)  # the same KL is now too large: the step shrinks
    assert learner.learning_rate == pytest.approx(1e-3 / 1.5)
