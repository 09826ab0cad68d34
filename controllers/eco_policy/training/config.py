"""The training configuration (one frozen dataclass of frozen dataclasses), its dict form
(config.json, checkpoints, model cards) and the recipe's defaults that depend on the command."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from controllers.eco_policy.training import curriculum as C
from controllers.eco_policy.training.algorithms import AlgoConfig
from controllers.eco_policy.training.env import EnvConfig
from controllers.eco_policy.training.randomization import ObsNoise, Perturbations, Randomization
from sim.harness import FallCriteria



GATE_WINDOW = 10
"""Iterations over which the gates and the threshold's hold rule average what they measure."""


def time_between_falls_s(fall_rates: list[float], policy_dt_s: float) -> float:
    """Mean robot time between falls (s) from per-step fall rates (inf: no fall)."""
    rate = float(np.mean(fall_rates)) if len(fall_rates) else math.nan
    return policy_dt_s / rate if rate > 0 else math.inf


@dataclass(frozen=True)
class Pipeline:
    """Gates and settings of the phases of the one-command recipe (``--recipe pipeline``)."""

    min_time_between_falls_s: float = 20.0
    """Gate of walk and track: mean robot time between falls over the last 10 iterations (s)."""
    walk_energy_threshold_j: float = 480.0
    """ECO's slack energy threshold while walking and tracking (J per episode; eco/v0.30's)."""
    walk_hold_iterations: int = 20
    """walk ends this many iterations after the training wheels are off (and the fall gate holds)."""
    walk_max_iterations: int = 1000
    """walk ends here at the latest."""
    walker_num_envs: int = 102
    """Environments from the track phase on (the walker-start rollout, ``WalkerStart``)."""
    walker_steps_per_env: int = 240
    """Steps per environment per iteration from the track phase on."""
    speed_range_mps: tuple = (0.1, 0.2)
    """Forward speed commands from the track phase on (m/s)."""
    tracking_mean_vel_scale: float = 6.0
    """Scale of the gait-cycle mean-speed term from the track phase on: at 3.0 (docs/energy_constraint.md)
    the lean gait walked 18-40 % too fast under the randomization at r = 0.5, at 6.0 on the command
    (docs/lean_robust.md)."""
    track_speed_tolerance: float = 0.1
    """track ends when |speed / command - 1| over the last 10 iterations is at most this ..."""
    track_min_iterations: int = 30
    """... after at least this many iterations ..."""
    track_max_iterations: int = 200
    """... or at this many."""
    robust_max_scale: float = 0.5
    """Scale r of the paper's randomization and noise ranges the robust phase ramps to."""
    robust_step: float = 0.01
    """Increase of r per iteration that passes the robustness gate."""
    perturbation_max_scale: float = 1.0
    """Once r is at robust_max_scale, the gate goes on raising the training pushes and velocity
    impulses up to this multiple of the paper's (2.5: impulses of 0.5 m/s; ``RobustRamp``)."""
    push_force_n: float = 100.0
    """Training pushes: largest force per horizontal axis (N) at r = robust_max_scale."""
    push_duration_s: float = 0.001
    """Training pushes: duration (s); the paper's 1 ms (the impulse is kept at 2 ms physics)."""
    terrain_slope_deg: float = 4.0
    """Terrain: each episode's floor plane is pitched and rolled by up to this (deg) at r =
    robust_max_scale (the ramp scales it like the randomization; 0: level floor only)."""
    energy_threshold_j: float = 90.0
    """ECO's final energy threshold (J per episode). At r = 0.5 with the paper's disturbances, 80 J
    was out of reach of the lean gait (3.7-3.9 W against 3.33 W) and it ran away once lambda passed
    ~0.8; at 90 J it held within 4 % (docs/lean_robust.md)."""
    lambda_max: float = 1.0
    """Cap of ECO's multipliers from the energy phase on (the runaways began at lambda_energy 0.8-1.5)."""
    energy_ramp_iterations: int = 200
    """Equal steps in which the threshold moves from the gait's energy to the final one, at most one
    per iteration (PPO: the energy phase's length)."""
    energy_tolerance: float = 0.1
    """energy ends once the ramp is over and the training energy of the last 10 iterations is within
    this fraction above the final threshold ..."""
    energy_max_iterations: int = 1000
    """... or at this many iterations. The threshold steps down only while the energy follows it
    (``TrainConfig.energy_limit_hold_tolerance`` = energy_tolerance): seed 0 of the fixed 200-iteration
    ramp (30.9 -> 3.75 W) lagged at 1.3-2.5 x its threshold, lambda_E reached its cap and the
    episodes fell from 24 s to 2 s (docs/training.md). Under the hold rule seed 0 met the earlier
    limit of 600 at a threshold of 6.05 W, still descending; the robust phase from there ran away
    (1.7-2.2 x the command, 2-3 s episodes by +30); the energy phase continued from the same state
    went on down (4.43 W by 1150) and, once the PID integral was bounded (``pid_multipliers``), passed
    the gate at iteration 1270 (883 energy iterations)."""
    ppo_energy_coef: float = 0.1
    """PPO's energy penalty in the energy phase (reward -coef * W)."""
    settle_iterations: int = 300
    """The run's last this many iterations are the settle phase (0: none, robust runs to the end)."""
    settle_max_std: float = 0.1
    """In settle, every action's std is bounded by this (``AlgoConfig.max_std``): the deployed controller acts
    with the mean, which at the robust phase's std of 0.17-0.49 walked 0.85 x the speed, at 0.69 x the power,
    of the sampled actions the constraint and the speed term had measured (seed 1, iteration 1375)."""
    settle_energy_threshold_j: float = 70.0
    """In settle, ECO's threshold steps on down towards this (J per episode) by the energy phase's hold
    rule, over the phase's first half at most: the bounded actions spend less than the sampled ones."""
    settle_perturbation_max_scale: float = 1.0
    """In settle, the gate goes on raising the training pushes and velocity impulses up to this multiple
    of the paper's (``RobustRamp.perturbation_max_scale``; never below the robust phase's). 2.5 with
    ``settle_max_speed_ratio`` 1.1 left seed 0's weakest push within the snapshot-to-snapshot spread of
    the recipe's settle (9.2 against 8.0 N over the last five snapshots, 6-12 N) and sent seed 1 to
    1.17-1.26 x the command with falls under payload, motor strength 0.8 and a headwind
    (docs/training.md), so it is off by default."""
    settle_max_speed_ratio: float = math.inf
    """In settle, the ramp's speed ceiling (``RobustRamp.max_speed_ratio``; never above the robust phase's)."""
    settle_final_desired_kl: float = 0.0
    """In settle, the adaptive schedule's KL target falls geometrically from ``AlgoConfig.desired_kl`` to
    this over the phase's second half (``TrainConfig.desired_kl_schedule``), so that the deployed policy
    is where the run came to rest rather than one more full-size step (0: the target holds). 0.001 from
    both seeds' settle starts raised the weakest push of the last five snapshots from 8.0 to 10.8 N (seed
    0) and 10.2 to 11.0 N (seed 1) at 7-8 % less power and within 6 % in power of each other, but they
    sped up under motor strength 0.8 (+44 / +54 % against +18 / +8 %) and fell there in 14 of 20 runs
    against 5 (docs/training.md), so it is off by default."""
    settle_payload_kg: tuple | None = None
    """In settle, the payload range (kg, at r = 1 as ``Randomization.payload_kg``, so r = 0.5 draws half of it;
    None: the robust phase's). (-1, 2) with ``settle_motor_strength`` (0.6, 1.2), i.e. -0.5..+1 kg and 0.8..1.1 at
    r = 0.5, kept both seeds on the command with weaker motors (motor strength 0.8: 0 / -3 % against +18 / +8 %)
    but left seed 1 falling there and in the headwind as often or more, 29 % apart in power (docs/training.md,
    arm W), so it is off by default."""
    settle_motor_strength: tuple | None = None
    """In settle, the range of the factor on the leg motors' torque (at r = 1; None: the robust phase's)."""

    def __post_init__(self):
        for name in ("settle_payload_kg", "settle_motor_strength"):
            bounds = getattr(self, name)
            if bounds is not None and (len(bounds) != 2 or not bounds[0] <= bounds[1]):
                raise ValueError(f"pipeline.{name} must be two numbers lo <= hi, got {bounds}")
        if self.settle_motor_strength is not None and self.settle_motor_strength[0] <= 0:
            raise ValueError(f"pipeline.settle_motor_strength must be positive, got {self.settle_motor_strength}")
        if self.energy_tolerance < 0 or self.min_time_between_falls_s < 0:
            raise ValueError("pipeline.energy_tolerance and pipeline.min_time_between_falls_s must be >= 0")
        if self.settle_perturbation_max_scale < 1.0 or self.settle_max_speed_ratio <= 0:
            raise ValueError("pipeline.settle_perturbation_max_scale must be >= 1 and settle_max_speed_ratio > 0")
        if self.settle_final_desired_kl < 0:
            raise ValueError(f"pipeline.settle_final_desired_kl must be >= 0, got {self.settle_final_desired_kl}")
        if self.energy_max_iterations < self.energy_ramp_iterations:
            raise ValueError(f"pipeline.energy_max_iterations ({self.energy_max_iterations}) is below "
                             f"energy_ramp_iterations ({self.energy_ramp_iterations}): the energy gate could never pass")

    def max_iterations(self, phase: str) -> float:
        return {"walk": self.walk_max_iterations, "track": self.track_max_iterations,
                "energy": self.energy_max_iterations, "robust": math.inf, "settle": math.inf}[phase]


@dataclass(frozen=True)
class TrainConfig:
    env: EnvConfig = field(default_factory=EnvConfig)
    algo: AlgoConfig = field(default_factory=AlgoConfig)
    iterations: int = 2000
    """Total training iterations (also when resuming). 2000 since 2026-12-22 (was 1500): a slow seed's
    energy phase may take up to ``Pipeline.energy_max_iterations`` (1000, seed 0 needed more than 600),
    and the robust phase needed ~400 iterations to ramp r to 0.5 (seed 1)."""
    steps_per_env: int = 24
    """Policy steps per environment per iteration (batch = num_envs x this)."""
    seed: int = 0
    """Seed of the environments, the network initialization and the sampling."""
    save_every: int = 25
    """Checkpoint, resume state and snapshot every this many iterations."""
    curriculum: C.Curriculum = field(default_factory=C.Curriculum)
    """Training wheels: the performance-gated fade of the assist and the stepping reference."""
    robust_ramp: C.RobustRamp = field(default_factory=C.RobustRamp)
    """With randomization, noise or pushes on: their gated ramp, after the training wheels."""
    multipliers_after_curriculum: bool = True
    """ECO's Lagrange multipliers hold their initial value until the training wheels are off:
    with the mirror multiplier growing from the start, ECO stalled at the last of the assist."""
    reference_fade: tuple = (0, 0)
    """Only without the curriculum: stepping reference at full weight until iteration
    ``reference_fade[0]``, then linearly faded to zero at iteration ``reference_fade[1]``.
    (0, 0): never on. Absolute iterations, so that a resumed run fades the same way."""
    mirror_samples: int = 4096
    """States sampled from each batch to estimate the mirror cost for the constraint."""
    init_from: str = ""
    """Checkpoint whose actor and observation normalizer the run starts from ("" = from scratch);
    the critic(s) are new."""
    keep_start_std: bool = False
    """With init_from: the action std starts at the starting policy's own (else at algo.init_std);
    a fresh std of 0.5 on top of a trained ECO walker (std 0.24-0.48) cut its episodes to 1-3 s."""
    critic_warmup_iterations: int = 0
    """First iterations in which only the value function learns (actor, std and multipliers hold)."""
    actor_start_lr: float = 1e-5
    """With init_from: the learning rate (and fresh optimizer moments) of the actor when it starts
    learning; the adaptive schedule raises it while the KL stays small."""
    bc_weight: float = 0.0
    """Behaviour-cloning term bc_weight * ||mu(s) - mu_start(s)||^2 towards the starting actor ..."""
    bc_until_iteration: int = 0
    """... faded linearly to zero at this iteration."""
    freeze_obs_norm: bool = False
    """Keep the observation normalizer as it is (a started actor keeps seeing the inputs it knows)."""
    energy_limit_schedule: tuple = ()
    """(start_w, end_w, from_iteration, to_iteration): the energy threshold moves from start to end
    in equal steps between the two iterations (later with energy_limit_hold_tolerance);
    () = algo.energy_limit_w throughout."""
    desired_kl_schedule: tuple = ()
    """(start, end, from_iteration, to_iteration): the adaptive learning-rate schedule's KL target moves
    geometrically from start to end between the two iterations, so the policy's steps shrink towards the
    end of a run; () = algo.desired_kl throughout."""
    energy_limit_hold_tolerance: float = math.inf
    """With a schedule: its threshold takes its next step down only while the training energy of the
    last 10 iterations is within this fraction above the threshold and the robots fall less than
    once per pipeline.min_time_between_falls_s; it never moves faster than the schedule (inf: the
    plain linear schedule). The pipeline's energy phase sets it to pipeline.energy_tolerance."""
    energy_limit_release_on_falls: bool = False
    """With the hold rule: while the fall gate fails, the threshold rises to the recent training energy
    (at most to the schedule's start) instead of only holding, so the violation and the multiplier
    relax. Candidate, not A/B-tested on its own: its one probe (training_runs/probes/release-s1) ran
    before the IMU-error bound, whose absence caused that collapse; the PID anti-windup now relaxes
    lambda once the energy falls below the threshold."""
    swing_floor: float = 0.0
    """Mean per-step ``swing_height`` reward term that a multiplier on its scale holds the run to, from the
    end of the training wheels on (0: off; 2 / pi: a 3 cm floor met over every swing; seed 1 at its energy
    start stepped 25 mm at 0.24, ``ppo`` v0.60 24 mm at 0.38). Needs a ``swing_height`` scale > 0 in
    env.reward_scales_override. The reward at a fixed scale of 6 only slowed the energy phase's
    flattening of the step (docs/training.md, SE6). Floor 0.3 with the defaults below from seed 1's energy
    start held a 28-30 mm step to ~5 W, but at ~4 W the walker ran at 1.2-1.7 x the command and fell every
    2-14 s, missed the energy gate and collapsed in the robust phase (docs/training.md, SEG), so it is off."""
    swing_floor_gain: float = 0.2
    """The swing floor's multiplier g grows by this x (1 - term / swing_floor) per iteration, within [0,
    ``swing_floor_max``]; the term's scale is (1 + g) x its configured one (curriculum.next_floor_guard)."""
    swing_floor_max: float = 10.0
    """Largest swing-floor multiplier g."""
    recipe: str = "single"
    """"pipeline": the phases walk -> track -> energy -> robust in one run, each entered by its
    gate (pipeline.py); "single": one phase, as configured."""
    pipeline: Pipeline = field(default_factory=Pipeline)
    """Gates and settings of the pipeline's phases."""

    def __post_init__(self):
        if self.swing_floor < 0 or self.swing_floor_gain < 0 or self.swing_floor_max < 0:
            raise ValueError(f"swing_floor, swing_floor_gain and swing_floor_max must be >= 0, got {self.swing_floor}, "
                             f"{self.swing_floor_gain} and {self.swing_floor_max}")
        if self.swing_floor > 0 and self.env.reward_scales().get("swing_height", 0.0) <= 0:
            raise ValueError("swing_floor needs a swing_height scale > 0 (env.reward_scales_override, e.g. swing_height=6)")
        if self.energy_limit_hold_tolerance < 0:
            raise ValueError(f"energy_limit_hold_tolerance must be >= 0, got {self.energy_limit_hold_tolerance}")
        if self.desired_kl_schedule and (len(self.desired_kl_schedule) != 4 or min(self.desired_kl_schedule[:2]) <= 0):
            raise ValueError(f"desired_kl_schedule is (start, end, from_iteration, to_iteration) with start, end > 0, "
                             f"got {self.desired_kl_schedule}")

    def scheduled_limit_w(self, iteration: int) -> float:
        """The threshold (W) of the plain schedule at ``iteration``."""
        if not self.energy_limit_schedule:
            return self.algo.energy_limit_w
        start_w, end_w, first, last = self.energy_limit_schedule
        frac = min(max((iteration - first) / max(last - first, 1e-9), 0.0), 1.0)
        return start_w + frac * (end_w - start_w)

    def next_limit_w(self, iteration: int, limit_w: float, recent: list[tuple[float, float]]) -> float:
        """The threshold (W) to train ``iteration`` with, after ``limit_w`` last iteration, where ``recent``
        are the (training energy W, fall rate) of the last GATE_WINDOW iterations, this one's included."""
        if (math.isinf(self.energy_limit_hold_tolerance) or not self.energy_limit_schedule
                or iteration <= self.energy_limit_schedule[2]):
            return self.scheduled_limit_w(iteration)
        energy_w = float(np.mean([e for e, _ in recent]))
        steady = time_between_falls_s([f for _, f in recent], self.env.policy_dt_s) \
            >= self.pipeline.min_time_between_falls_s
        start_w, end_w, first, last = self.energy_limit_schedule
        if not steady and self.energy_limit_release_on_falls:
            return min(max(limit_w, energy_w), max(start_w, end_w))
        if not steady or energy_w > (1.0 + self.energy_limit_hold_tolerance) * limit_w:
            return limit_w
        step_w = abs(end_w - start_w) / max(last - first, 1)
        return max(end_w, limit_w - step_w) if end_w <= start_w else min(end_w, limit_w + step_w)

    def desired_kl_at(self, iteration: int) -> float:
        """The adaptive schedule's KL target at ``iteration``."""
        if not self.desired_kl_schedule:
            return self.algo.desired_kl
        start, end, first, last = self.desired_kl_schedule
        frac = min(max((iteration - first) / max(last - first, 1e-9), 0.0), 1.0)
        return start * (end / start) ** frac

    def bc_weight_at(self, iteration: int) -> float:
        if self.bc_weight <= 0 or iteration >= self.bc_until_iteration:
            return 0.0
        return self.bc_weight * (1.0 - iteration / max(self.bc_until_iteration, 1))

    def reference_scale(self, iteration: int) -> float:
        full, zero = self.reference_fade
        if iteration >= zero:
            return 0.0
        if iteration < full:
            return 1.0
        return (zero - iteration) / max(zero - full, 1e-9)


def config_to_dict(cfg) -> dict:
    return dataclasses.asdict(cfg)


def config_from_dict(d: dict) -> TrainConfig:
    def tuples(x):
        return {k: tuple(tuple(i) if isinstance(i, list) else i for i in v) if isinstance(v, list) else v for k, v in x.items()}

    env = dict(tuples(d["env"]))
    env["randomization"] = Randomization(**tuples(env["randomization"]))
    env["perturbations"] = Perturbations(**env["perturbations"])
    env["noise"] = ObsNoise(**env["noise"])
    env["fall"] = FallCriteria(**env["fall"])
    env["assist"] = C.Assist(**env.get("assist", {}))
    # runs written before the ramp existed switched their robustness terms on at once
    ramp = C.RobustRamp(**d["robust_ramp"]) if "robust_ramp" in d else C.RobustRamp(start_scale=1.0)
    # runs written before the curriculum existed trained without it
    curriculum = C.Curriculum(**d["curriculum"]) if "curriculum" in d else C.Curriculum(enabled=False)
    # the robust phase had a gate of its own before it ran to the end of the run
    retired = ("robust_hold_iterations", "robust_max_iterations")
    pipeline = Pipeline(**{k: v for k, v in tuples(d["pipeline"]).items() if k not in retired}) \
        if "pipeline" in d else Pipeline()
    nested = ("env", "algo", "curriculum", "robust_ramp", "pipeline")
    rest = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items() if k not in nested}
    # runs written before the state estimator existed trained without it
    algo = AlgoConfig(**{"velocity_estimator": False, "estimate_imu_bias": False, **tuples(d["algo"])})
    return TrainConfig(env=EnvConfig(**env), algo=algo, curriculum=curriculum,
                       robust_ramp=ramp, pipeline=pipeline, **rest)


def energy_threshold_j_for(speed_mps: float) -> float:
    """The paper's thresholds: 60, 70, 80 J per 24 s at 0.10, 0.15, 0.20 m/s (linear between)."""
    return 60.0 + (speed_mps - 0.10) * 200.0


@dataclass(frozen=True)
class WalkerStart:
    """The rollout of a run that starts from a walker (``--init-from``): the defaults there.

    On a walker the critic cannot tell states apart finely enough to steer the policy: its
    explained variance stayed at 0.0-0.35 after 30 warm-up iterations on the frozen policy
    (standardized return targets did not raise it), and 24-step GAE(0.95) advantages, mostly
    its terms, sent every continued walker downhill (reward per step -13 to -44 % in 30 actor
    iterations, power x1.7-3.4), whatever its inputs, learning rate, clipping, discount or the
    KL target (docs/finetune.md). Rollouts of 2.4 s with lambda = 1 give each action its measured
    reward, the critic only a baseline and a far-off bootstrap: the same walkers then improve.
    Same batch size (102 x 240 = 24,480 samples, against 1024 x 24 = 24,576)."""

    num_envs: int = 102
    steps_per_env: int = 240
    lam: float = 1.0


DEFAULT_SPEED_RANGE = EnvConfig.command_vx_mps
DEFAULT_ENERGY_COEF = 0.001


def robustness_on(env: EnvConfig) -> bool:
    return (env.randomization.needs_model_copies or env.perturbations != Perturbations.off()
            or env.noise != ObsNoise.off())


def robust_env(env: EnvConfig, robust: bool) -> EnvConfig:
    """The paper's domain randomization, observation noise and training pushes on (or all off)."""
    if robust:
        return dataclasses.replace(env, randomization=Randomization(), perturbations=Perturbations(), noise=ObsNoise())
    return dataclasses.replace(env, randomization=Randomization.off(), perturbations=Perturbations.off(),
                               noise=ObsNoise.off())


def energy_schedule_w(schedule_j, episode_s: float) -> tuple:
    """--energy-schedule START_J,END_J,FROM,TO as TrainConfig.energy_limit_schedule (W); () if not given."""
    if schedule_j is None:
        return ()
    start_j, end_j, first, last = schedule_j
    return start_j / episode_s, end_j / episode_s, int(first), int(last)
