"""One iteration's rollout: (T, N, ...) tensors filled step by step, turned into the update's
flat :class:`Batch` with reward advantages (GAE) and energy-cost advantages."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from controllers.eco_policy.spec import estimator_targets
from controllers.eco_policy.training.algorithms import (
    AlgoConfig, Batch, advantage_value_share, gae, monte_carlo_cost_advantages,
)


@dataclass
class RolloutStorage:
    obs: torch.Tensor  # (T, N, num_obs)
    critic_obs: torch.Tensor  # (T, N, num_critic_obs)
    actions: torch.Tensor  # (T, N, A)
    log_prob: torch.Tensor  # (T, N)
    values: torch.Tensor  # (T, N)
    rewards: torch.Tensor  # (T, N) the environment's reward
    bootstrap: torch.Tensor  # (T, N) gamma * V(s_t+1) where the episode timed out after step t, else 0
    costs: torch.Tensor  # (T, N) energy cost (W)
    dones: torch.Tensor  # (T, N) 1: the episode ended after this step
    cost_values: torch.Tensor  # (T, N) with a cost critic, else zeros

    @classmethod
    def empty(cls, steps: int, envs: int, num_obs: int, num_critic_obs: int, num_actions: int) -> "RolloutStorage":
        z = lambda *shape: torch.zeros(steps, envs, *shape)
        return cls(z(num_obs), z(num_critic_obs), z(num_actions), z(), z(), z(), z(), z(), z(), z())

    def add(self, t: int, **step: torch.Tensor) -> None:
        """Store step t's tensors, by field name."""
        for name, value in step.items():
            getattr(self, name)[t] = value

    def value_share(self, algo: AlgoConfig, last_values: torch.Tensor) -> float:
        """Share of the reward advantages' variance that comes from the critic (see advantage_value_share)."""
        return advantage_value_share(self.rewards, self.bootstrap, self.values, self.dones, last_values, algo.gamma,
                                     algo.lam)

    def batch(self, algo: AlgoConfig, last_values: torch.Tensor, last_cost_values: torch.Tensor) -> Batch:
        steps, envs = self.rewards.shape
        adv, ret = gae(self.rewards + self.bootstrap, self.values, self.dones, last_values, algo.gamma, algo.lam)
        if algo.cost_critic:
            cadv, cret = gae(self.costs, self.cost_values, self.dones, last_cost_values, algo.cost_gamma, algo.cost_lam)
        else:  # Monte Carlo cost returns (paper), truncated at the rollout's end, per-step baseline
            cadv, cret = monte_carlo_cost_advantages(self.costs, self.dones, algo.cost_gamma), None
        flat = lambda x: x.reshape(steps * envs, *x.shape[2:])
        obs, critic_obs = flat(self.obs), flat(self.critic_obs)
        return Batch(obs, critic_obs, flat(self.actions), flat(self.log_prob), flat(self.values),
                     flat(ret), flat(adv), flat(cadv), flat(self.cost_values) if algo.cost_critic else None,
                     flat(cret) if algo.cost_critic else None, estimator_targets(obs, critic_obs))
