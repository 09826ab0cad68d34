"""Actor-critic MLPs and the running observation normalizer (part of every checkpoint)."""

from __future__ import annotations

import math

import torch
from torch import nn


def mlp(inputs: int, hidden: tuple[int, ...], outputs: int) -> nn.Sequential:
    layers, width = [], inputs
    for h in hidden:
        layers += [nn.Linear(width, h), nn.ELU()]
        width = h
    layers.append(nn.Linear(width, outputs))
    return nn.Sequential(*layers)


class Normalizer(nn.Module):
    """Running mean / variance of observations; ``update`` only while training."""

    def __init__(self, size: int, clip: float = 10.0, eps: float = 1e-2):
        super().__init__()
        self.register_buffer("mean", torch.zeros(size))
        self.register_buffer("var", torch.ones(size))
        self.register_buffer("count", torch.tensor(0.0))
        self.clip, self.eps = clip, eps

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        n = x.shape[0]
        batch_mean = x.mean(0)
        # two passes, in place: torch's var over dim 0 took 8x as long for a (1024, 600) batch
        batch_var = torch.sub(x, batch_mean).square_().mean(0)
        total = self.count + n
        delta = batch_mean - self.mean
        self.mean += delta * n / total
        self.var = (self.var * self.count + batch_var * n + delta**2 * self.count * n / total) / total
        self.count = total

    def forward(self, x: torch.Tensor, out: torch.Tensor | None = None) -> torch.Tensor:
        """Normalized ``x`` (into ``out`` if given); in place after the first operation: the same
        numbers as the plain formula with one temporary instead of four."""
        return torch.sub(x, self.mean, out=out).div_(torch.sqrt(self.var + self.eps)).clamp_(-self.clip, self.clip)


class ActorCritic(nn.Module):
    """Gaussian policy on normalized observations; asymmetric critic(s) on privileged ones.

    ``num_cost_critics`` adds value heads for costs (optional; the default estimates cost
    returns by Monte Carlo, as the paper does)."""

    def __init__(self, num_obs: int, num_critic_obs: int, num_actions: int, actor_hidden=(512, 256, 128),
                 critic_hidden=(768, 256, 128), init_std: float = 1.0, learn_std: bool = True,
                 num_cost_critics: int = 0):
        super().__init__()
        self.obs_norm = Normalizer(num_obs)
        self.critic_norm = Normalizer(num_critic_obs)
        self.actor = mlp(num_obs, tuple(actor_hidden), num_actions)
        self.critic = mlp(num_critic_obs, tuple(critic_hidden), 1)
        self.cost_critics = nn.ModuleList(mlp(num_critic_obs, tuple(critic_hidden), 1) for _ in range(num_cost_critics))
        self.log_std = nn.Parameter(torch.full((num_actions,), math.log(init_std)), requires_grad=learn_std)
        with torch.no_grad():  # small initial actions: start near the nominal pose
            self.actor[-1].weight.mul_(0.01)
            self.actor[-1].bias.zero_()

    def action_mean(self, obs: torch.Tensor) -> torch.Tensor:
        """Deterministic action for raw (unnormalized) observations."""
        return self.actor(self.obs_norm(obs))

    def distribution(self, obs: torch.Tensor) -> torch.distributions.Normal:
        mean = self.action_mean(obs)
        return torch.distributions.Normal(mean, self.log_std.exp().expand_as(mean))

    def value(self, critic_obs: torch.Tensor) -> torch.Tensor:
        return self.critic(self.critic_norm(critic_obs)).squeeze(-1)

    def cost_values(self, critic_obs: torch.Tensor) -> torch.Tensor:
        """(num_cost_critics, batch) cost value estimates."""
        x = self.critic_norm(critic_obs)
        return torch.stack([c(x).squeeze(-1) for c in self.cost_critics]) if len(self.cost_critics) else x.new_zeros((0, x.shape[0]))
