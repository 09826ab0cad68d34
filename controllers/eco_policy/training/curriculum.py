"""The "training wheels" curriculum that lets PPO and ECO learn to walk from scratch on a CPU.

One weight ``w`` runs from ``start_weight`` (2) down to 0:

- ``assist_scale(w) = clip(w - 1, 0, 1)`` scales the assist wrench on the base (a
  restoring torque against tilt, optionally a force towards the commanded velocity), so
  that early episodes do not end in a fall within a second: with the paper's PD gains BRUCE
  cannot stand passively (ankle stiffness 2 x 1.5 Nm/rad << m g h ~ 20 Nm/rad);
- ``reference_scale(w) = clip(w, 0, 1)`` scales the clock-driven stepping reference added to
  the joint targets, with the policy's residual on the joints it drives bounded to
  +-(margin + (1 - s) |amplitude|) while it is on, so that the policy cannot cancel the
  stepping (the standing trap of the earlier runs).

``w`` drops by ``step`` after each iteration whose statistics pass the gate (robots survive,
step in time with the clock and move forward); otherwise it holds. The mean time between
falls is the iteration's simulated robot-time over its falls, and it is trusted only once
every robot could have lived that long (the run has simulated at least that much time):
before then, "no fall yet" says nothing, and the gate stays shut.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Curriculum:
    """Performance-gated fade of the assist torque (w: 2 -> 1), then the reference (1 -> 0)."""

    enabled: bool = True
    """Off: no assist, and the reference follows TrainConfig.reference_fade."""
    start_weight: float = 2.0
    """Initial w: 2 = full assist and full reference, 1 = reference only, 0 = neither."""
    step: float = 0.02
    """Decrease of w after an iteration that passes the gate."""
    min_time_between_falls_s: float = 8.0
    """Gate: the iteration's robot-time / its falls (s); trusted once the run has simulated this long."""
    min_contact_number: float = 0.6
    """Gate: mean foot_contact_number term (fraction of feet matching the planned stance). At
    0.7 (the probe's value) a walking PPO seed sat at w = 0.04 with the term at 0.58-0.63."""
    min_speed_ratio: float = 0.5
    """Gate: mean forward speed / mean commanded forward speed (walks forward, not in place)."""


@dataclass(frozen=True)
class Assist:
    """Gains of the assist wrench on the base (world frame), at assist scale 1."""

    kp_nm_per_rad: float = 30.0
    """Restoring torque stiffness against roll / pitch (Nm/rad)."""
    kd_nms_per_rad: float = 3.0
    """Restoring torque damping (Nms/rad)."""
    velocity_gain_per_s: float = 4.0
    """Horizontal force mass * gain * (commanded - actual velocity) (N); 0: off. Without it,
    assisted robots of two seeds out of three learned to walk backwards or in place."""


def assist_scale(weight: float) -> float:
    return float(np.clip(weight - 1.0, 0.0, 1.0))


def reference_scale(weight: float) -> float:
    return float(np.clip(weight, 0.0, 1.0))


@dataclass(frozen=True)
class GateStats:
    """What one iteration measured, for the gate."""

    robot_time_s: float
    """Simulated time summed over the robots in this iteration."""
    falls: int
    run_time_s: float
    """Simulated time per robot since the run started (how old the oldest episode can be)."""
    contact_number: float
    speed_ratio: float

    @property
    def time_between_falls_s(self) -> float:
        return self.robot_time_s / self.falls if self.falls else math.inf


def gate_open(stats: GateStats, cfg: Curriculum) -> bool:
    return (stats.run_time_s >= cfg.min_time_between_falls_s
            and stats.time_between_falls_s >= cfg.min_time_between_falls_s
            and stats.contact_number >= cfg.min_contact_number
            and stats.speed_ratio >= cfg.min_speed_ratio)


def next_weight(weight: float, stats: GateStats, cfg: Curriculum) -> float:
    return max(0.0, weight - cfg.step) if gate_open(stats, cfg) else weight


def assist_wrench(tilt_axis_xy: np.ndarray, ang_vel_world_xy: np.ndarray, vel_error_xy: np.ndarray,
                  mass_kg: np.ndarray, scale: float, gains: Assist) -> tuple[np.ndarray, np.ndarray]:
    """(force (N, 3), torque (N, 3)) in the world frame on the base.

    ``tilt_axis_xy`` is (z_body x z_world)_xy, the restoring rotation axis times sin(tilt);
    the torque is kp * that - kd * angular velocity, the force mass * gain * velocity error."""
    n = len(tilt_axis_xy)
    force, torque = np.zeros((n, 3)), np.zeros((n, 3))
    if scale <= 0:
        return force, torque
    torque[:, :2] = scale * (gains.kp_nm_per_rad * tilt_axis_xy - gains.kd_nms_per_rad * ang_vel_world_xy)
    if gains.velocity_gain_per_s:
        force[:, :2] = scale * gains.velocity_gain_per_s * np.asarray(mass_kg)[:, None] * vel_error_xy
    return force, torque


@dataclass(frozen=True)
class RobustRamp:
    """Performance-gated ramp of the robustness phase: the domain randomization ranges (about the
    nominal model), observation noise and push magnitudes are applied at a scale r that grows
    from ``start_scale`` to ``max_scale`` by ``step`` after each iteration that passes the gate, once the
    training wheels are off. Switched on all at once (r = 1), the paper's randomization took the
    committed walkers' training episodes from 24 s to 1.4-5 s."""

    start_scale: float = 0.0
    """r when the robustness phase begins (1 = everything at once)."""
    max_scale: float = 1.0
    """r stops growing here. The push and velocity-impulse magnitudes ramp with r / max_scale, so
    they reach their configured size with the ceiling: a lean ECO gait took the paper's pushes
    at full size (probe C) but not the randomization at r = 1 (it stalled at r ~ 0.8)."""
    step: float = 0.01
    """Increase of r after an iteration that passes the gate."""
    min_time_between_falls_s: float = 10.0
    """Gate: the iteration's robot-time / its falls (s)."""
    min_speed_ratio: float = 0.7
    """Gate: mean forward speed / mean commanded forward speed."""
    backoff_below_s: float = 5.0
    """r drops by ``step`` after an iteration whose time between falls is below this (s): at a
    fixed r = 0.85, ECO's episodes went from 9.7 s to 1.5 s in 120 iterations."""
    perturbation_max_scale: float = 1.0
    """Once r is at ``max_scale``, each iteration that passes the gate goes on raising the push and
    velocity-impulse magnitudes by ``step / max_scale`` of their configured size, up to this multiple
    of it (the randomization and noise stay at ``max_scale``); 1: they stop with r."""
    perturbation_lead: float = 1.0
    """The push and impulse scale runs this many times ahead of level / ``max_scale`` (at most
    ``perturbation_max_scale``): with 2.5 and ``perturbation_max_scale`` 2.5 they reach 2.5 x the paper's
    where r reaches ``max_scale``; 1: they follow r and grow past it only once r is there. Without a lead,
    arm P's seed 0 reached r = 0.5 only in the settle phase (iteration ~1770), so the ramp past the paper's
    had not begun in its 500 robust iterations (docs/training.md, arm P)."""
    max_speed_ratio: float = math.inf
    """Gate: at most this mean forward speed / command. Above it the level drops by ``step``, but not
    below ``max_scale``: only the push size past the configured one goes (pushes ramped to 2.1 x the
    paper's sped the lean gait up to 1.22 x the command in training and +27..+39 % in the harness)."""
    speed_guard_gain: float = 0.0
    """The speed guard, which acts on the policy where the ceiling above acts only on the ramp: each iteration
    its multiplier g grows by this x (speed / command - ``max_speed_ratio``), kept within [0,
    ``speed_guard_max``], and the gait-cycle speed term's scale is (1 + g) x its configured one, so the term
    weighs more for as long as the gait walks faster than the ceiling (0: off; only with a finite ceiling).
    Gain 0.5 from arm P's settle start took the training speed from 1.21 to 0.86 x the command and let the pushes
    grow to 1.85 x the paper's, but its snapshots walked 14 % slow and fell in every headwind run (docs/training.md,
    arm PG), so it is off by default."""
    speed_guard_max: float = 3.0
    """Largest speed-guard multiplier g (the speed term at most (1 + g) x its scale)."""
    hold_multipliers: bool = True
    """ECO's Lagrange multipliers hold while r ramps towards ``max_scale`` (as while the training wheels are on);
    with ``step`` 0, r stays where it starts and the multipliers work at any r (nominal-physics ECO
    runs, r = 0, otherwise had no constraint at all)."""

    def __post_init__(self):
        if self.perturbation_lead < 1.0:
            raise ValueError(f"robust_ramp.perturbation_lead must be >= 1 (the pushes at least follow r), "
                             f"got {self.perturbation_lead}")
        if self.speed_guard_gain < 0 or self.speed_guard_max < 0:
            raise ValueError(f"robust_ramp.speed_guard_gain and speed_guard_max must be >= 0, got "
                             f"{self.speed_guard_gain} and {self.speed_guard_max}")


def ramp_ceiling(cfg: RobustRamp) -> float:
    """Highest ramp level: r = ``max_scale`` with the pushes and impulses at ``perturbation_max_scale``."""
    return cfg.max_scale * max(1.0, cfg.perturbation_max_scale / cfg.perturbation_lead)


def robust_scale(level: float, cfg: RobustRamp) -> float:
    """r of the randomization and noise at ramp level ``level``: the level, at most ``max_scale``."""
    return min(level, cfg.max_scale)


def perturbation_scale(level: float, cfg: RobustRamp) -> float:
    """Scale of the push and impulse magnitudes at ramp level ``level``: perturbation_lead x level /
    max_scale, at most ``perturbation_max_scale`` (at most 1 until r reaches ``max_scale`` without a lead)."""
    if cfg.max_scale <= 0:
        return 1.0
    return min(max(1.0, cfg.perturbation_max_scale), cfg.perturbation_lead * level / cfg.max_scale)


def next_robust_scale(scale: float, stats: GateStats, cfg: RobustRamp) -> float:
    """Next ramp level: up by ``step`` after a passed gate (to ``ramp_ceiling``), down by it below the
    backoff or, to ``max_scale`` at the lowest, above the speed ceiling."""
    passed = (stats.time_between_falls_s >= cfg.min_time_between_falls_s
              and cfg.min_speed_ratio <= stats.speed_ratio <= cfg.max_speed_ratio)
    if passed:
        return min(ramp_ceiling(cfg), scale + cfg.step)
    if stats.time_between_falls_s < cfg.backoff_below_s:
        return max(0.0, scale - cfg.step)
    if stats.speed_ratio > cfg.max_speed_ratio:
        return max(min(scale, cfg.max_scale), scale - cfg.step)
    return scale


def next_speed_guard(guard: float, speed_ratio: float, cfg: RobustRamp) -> float:
    """The speed guard's multiplier after an iteration that walked at ``speed_ratio`` x the command: an
    integral on the excess over ``max_speed_ratio`` (it falls again while the gait is below it)."""
    if cfg.speed_guard_gain <= 0 or not math.isfinite(cfg.max_speed_ratio) or not math.isfinite(speed_ratio):
        return guard
    return integrate_guard(guard, cfg.speed_guard_gain * (speed_ratio - cfg.max_speed_ratio), cfg.speed_guard_max)


def next_floor_guard(guard: float, term: float, floor: float, gain: float, max_guard: float) -> float:
    """The swing floor's multiplier after an iteration whose ``swing_height`` term averaged ``term``: an
    integral on the relative shortfall 1 - term / floor, kept within [0, ``max_guard``] (it falls again
    while the term is above the floor). A Lagrange multiplier on the reward side, for the constraint
    term >= floor: the term's scale is (1 + g) x its configured one. ``floor`` 0: off."""
    if floor <= 0 or gain <= 0 or not math.isfinite(term):
        return guard
    return integrate_guard(guard, gain * (1.0 - term / floor), max_guard)


def integrate_guard(guard: float, step: float, max_guard: float) -> float:
    """A guard multiplier after one integral step, kept within [0, ``max_guard``]: the rule the speed guard and
    the swing floor share (each term's scale is (1 + g) x its configured one)."""
    return min(max_guard, max(0.0, guard + step))
