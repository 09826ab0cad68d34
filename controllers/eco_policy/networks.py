"""Actor-critic MLPs and the running observation normalizer (part of every checkpoint)."""

from __future__ import annotations

import math

import torch
from torch import nn

from controllers.eco_policy import spec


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
    returns by Monte Carlo, as the paper does). ``estimator_hidden`` adds a concurrent state
    estimator (Ji et al., "Concurrent Training of a Control Policy and a State Estimator for
    Dynamic and Robust Legged Locomotion", RA-L 2022): a network from the normalized stacked
    observation to the base's linear velocity, learned by regression on the simulator's truth;
    its estimate, detached, is appended to the actor's input (the actor does not train it).
    ``estimate_imu_bias``: the estimator also estimates the error of the observed roll and pitch,
    and the actor reads every frame's attitude with that estimate removed (zero at the start)."""

    def __init__(self, num_obs: int, num_critic_obs: int, num_actions: int, actor_hidden=(512, 256, 128),
                 critic_hidden=(768, 256, 128), init_std: float = 1.0, learn_std: bool = True,
                 num_cost_critics: int = 0, estimator_hidden: tuple | None = None, estimate_imu_bias: bool = False):
        super().__init__()
        self.obs_norm = Normalizer(num_obs)
        self.critic_norm = Normalizer(num_critic_obs)
        self.estimate_imu_bias = bool(estimator_hidden) and estimate_imu_bias
        outputs = spec.ESTIMATE_SIZE + (spec.BIAS_SIZE if self.estimate_imu_bias else 0)
        self.estimator = mlp(num_obs, tuple(estimator_hidden), outputs) if estimator_hidden else None
        if self.estimate_imu_bias:
            with torch.no_grad():
                self.estimator[-1].weight[spec.ESTIMATE_SIZE:].zero_()
                self.estimator[-1].bias[spec.ESTIMATE_SIZE:].zero_()
            frames = num_obs // spec.OBS_FRAME
            self.register_buffer("attitude_columns", torch.as_tensor(
                [f * spec.OBS_FRAME + c for f in range(frames) for c in range(*spec.SLICE_ROLL_PITCH.indices(spec.OBS_FRAME))]))
            spread = torch.zeros(spec.BIAS_SIZE, num_obs)
            spread[torch.arange(len(self.attitude_columns)) % spec.BIAS_SIZE, self.attitude_columns] = 1.0
            self.register_buffer("attitude_spread", spread, persistent=False)
            """(roll, pitch) error -> every frame's attitude columns: a product, which ONNX exports
            (an index_add with a batch did not run in onnxruntime)."""
            self.register_buffer("imu_error_bound_rad", torch.tensor(math.inf))
            """The largest IMU error the correction removes (rad): the training sets it to the bias range
            it draws, and a checkpoint keeps the last. Without it, the estimate's first update on a nonzero
            error (an Adam step on weights whose gradient had been zero through the nominal phases) reached
            0.03-0.08 rad against a true 0.002 rad, and the gait collapsed within 4 iterations (seeds 0
            and 1 at the robust phase's start, docs/training.md)."""
        self.actor = mlp(num_obs + (spec.ESTIMATE_SIZE if estimator_hidden else 0), tuple(actor_hidden), num_actions)
        self.critic = mlp(num_critic_obs, tuple(critic_hidden), 1)
        self.cost_critics = nn.ModuleList(mlp(num_critic_obs, tuple(critic_hidden), 1) for _ in range(num_cost_critics))
        self.log_std = nn.Parameter(torch.full((num_actions,), math.log(init_std)), requires_grad=learn_std)
        with torch.no_grad():  # small initial actions: start near the nominal pose
            self.actor[-1].weight.mul_(0.01)
            self.actor[-1].bias.zero_()

    def actor_input(self, normalized_obs: torch.Tensor) -> torch.Tensor:
        """The actor's input for normalized observations (..., num_obs): with an estimator, its
        detached velocity estimate appended (and, with ``estimate_imu_bias``, the attitude of every
        frame corrected by the estimated IMU error, in the normalizer's units)."""
        if self.estimator is None:
            return normalized_obs
        estimate = self.estimator(normalized_obs).detach()
        if self.estimate_imu_bias:
            error = estimate[..., spec.ESTIMATE_SIZE:]
            correction = torch.maximum(torch.minimum(error, self.imu_error_bound_rad), -self.imu_error_bound_rad) \
                @ self.attitude_spread
            normalized_obs = (normalized_obs - correction / torch.sqrt(self.obs_norm.var + self.obs_norm.eps)).clamp(
                -self.obs_norm.clip, self.obs_norm.clip)
        return torch.cat([normalized_obs, estimate[..., :spec.ESTIMATE_SIZE]], dim=-1)

    def action_mean(self, obs: torch.Tensor) -> torch.Tensor:
        """Deterministic action for raw (unnormalized) observations."""
        return self.actor(self.actor_input(self.obs_norm(obs)))

    def start_from(self, other: "ActorCritic") -> None:
        """Take ``other``'s actor, observation normalizer and estimator (if both have one). An
        actor without the estimate's inputs is widened by zero weights on them: the started
        policy acts exactly as ``other`` until it learns to use the estimate."""
        self.obs_norm.load_state_dict(other.obs_norm.state_dict())
        state = other.actor.state_dict()
        first = self.actor[0].weight
        if state["0.weight"].shape[1] < first.shape[1]:
            widened = first.new_zeros(first.shape)
            widened[:, : state["0.weight"].shape[1]] = state["0.weight"]
            state = {**state, "0.weight": widened}
        self.actor.load_state_dict(state)
        if self.estimator is not None and other.estimator is not None:
            self.estimator.load_state_dict(other.estimator.state_dict())

    def distribution(self, obs: torch.Tensor) -> torch.distributions.Normal:
        mean = self.action_mean(obs)
        return torch.distributions.Normal(mean, self.log_std.exp().expand_as(mean))

    def value(self, critic_obs: torch.Tensor) -> torch.Tensor:
        return self.critic(self.critic_norm(critic_obs)).squeeze(-1)

    def cost_values(self, critic_obs: torch.Tensor) -> torch.Tensor:
        """(num_cost_critics, batch) cost value estimates."""
        x = self.critic_norm(critic_obs)
        return torch.stack([c(x).squeeze(-1) for c in self.cost_critics]) if len(self.cost_critics) else x.new_zeros((0, x.shape[0]))
