"""Reward terms (plain functions over (N, ...) arrays) and the named reward sets.

``phi(e, w) = exp(-w ||e||^2)`` is the paper's tracking kernel. Each term returns (N,).
The total is sum_i scale_i * r_i * policy_dt (legged_gym convention), negative totals
clipped to zero when ``only_positive`` (the ECO authors' setting).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FOOT_RADIUS_M = 0.008


def phi(error: np.ndarray, weight: float) -> np.ndarray:
    """exp(-weight * ||error||^2) over the last axis (or of a scalar per env)."""
    e = np.asarray(error)
    sq = e * e if e.ndim == 1 else (e * e).sum(axis=-1)
    return np.exp(-weight * sq)


# --- the paper's table (Table "Summary of additional reward functions") -----------------

def tracking_lin_vel(cmd_xy, base_vel_xy, weight=10.0):
    return phi(cmd_xy - base_vel_xy, weight)


def tracking_ang_vel(cmd_yaw_rate, yaw_rate, weight=10.0):
    return phi(cmd_yaw_rate - yaw_rate, weight)


def foot_air_time(air_time_s, first_contact, max_s=0.5):
    """Sum over feet of min(t_air, 0.5) at the step a foot touches down."""
    return (np.minimum(air_time_s, max_s) * first_contact).sum(axis=-1)


def foot_contact_velocity(foot_vel_xy, contact):
    """Sum over feet of sqrt(||v_foot||) while in contact (slip), (N, 2, 2), (N, 2)."""
    return (np.sqrt(np.linalg.norm(foot_vel_xy, axis=-1)) * contact).sum(axis=-1)


def foot_clearance(foot_height_m, swing, target_m=0.03, tol_m=0.01):
    """Number of swing feet whose height is within tol of the target."""
    return ((np.abs(foot_height_m - target_m) < tol_m) & swing).sum(axis=-1).astype(float)


def swing_height(foot_height_m, swing_weight, target_m=0.03):
    """Sum over feet of w min(h / target, 1), w the planned swing's progress (spec.swing_weight): a floor
    under the swing that pays for every mm up to the target and nothing above it. Unlike the band of
    foot_clearance (2-4 cm) it also pays a gait that steps lower, such as the lean ECO gait's few mm."""
    return (swing_weight * np.clip(np.asarray(foot_height_m) / target_m, 0.0, 1.0)).sum(axis=-1)


def foot_contact_number(contact, stance):
    """Fraction of feet whose contact matches the planned stance."""
    return (contact == stance).mean(axis=-1)


def base_orientation(roll_pitch, gravity_xy):
    return 0.5 * (phi(roll_pitch, 10.0) + phi(gravity_xy, 20.0))


def foot_contact_forces(force_n, max_n=50.0):
    return np.clip(force_n - max_n, 0.0, None).sum(axis=-1)


def default_joint_pos(q_yaw_roll, q0_yaw_roll, weight=100.0):
    return phi(q_yaw_roll - q0_yaw_roll, weight)


def base_height(height_m, target_m=0.45, weight=100.0):
    return phi(height_m - target_m, weight)


def self_collision(count):
    return (np.asarray(count) > 0).astype(float)


def action_smoothness(a, a_prev, a_prev2):
    return ((a - a_prev) ** 2).sum(-1) + ((a - 2 * a_prev + a_prev2) ** 2).sum(-1) + 0.05 * np.abs(a).sum(-1)


# --- extra terms of the ECO authors' (Humanoid-Gym style) configuration ------------------

def vel_mismatch(base_vel_z, ang_vel_xy):
    return 0.5 * (phi(base_vel_z, 10.0) + phi(ang_vel_xy, 5.0))


def low_speed(cmd_x, vel_x):
    """-1 too slow (< 50 %), 0 too fast (> 120 %), +1.2 in between, 0 when moving the wrong way."""
    speed, cmd = np.abs(vel_x), np.abs(cmd_x)
    out = np.where(speed < 0.5 * cmd, -1.0, np.where(speed > 1.2 * cmd, 0.0, 1.2))
    return np.where(np.sign(vel_x) != np.sign(cmd_x), -2.0, out) * (cmd > 0.1 - 1e-9)


def track_vel_hard(cmd_xy, vel_xy, cmd_yaw, yaw_rate):
    lin = np.linalg.norm(cmd_xy - vel_xy, axis=-1)
    ang = np.abs(cmd_yaw - yaw_rate)
    return 0.5 * (np.exp(-10 * lin) + np.exp(-10 * ang)) - 0.2 * (lin + ang)


def feet_distance(feet_lateral_m, min_m=0.13, max_m=0.2):
    return 0.5 * (np.exp(-100 * np.abs(np.clip(feet_lateral_m - min_m, None, 0.0)))
                  + np.exp(-100 * np.abs(np.clip(feet_lateral_m - max_m, 0.0, None))))


def base_acc(base_acc_mps2):
    return np.exp(-3.0 * np.linalg.norm(base_acc_mps2, axis=-1))


def dof_acc(qdd):
    return (qdd ** 2).sum(axis=-1)


MEAN_VEL_WEIGHT = 200.0
"""Default sharpness of ``tracking_mean_vel`` (1 / (m/s)^2; ``EnvConfig.tracking_mean_vel_weight``)."""


def tracking_mean_vel(cmd_xy, mean_vel_xy, weight=MEAN_VEL_WEIGHT):
    """Planar velocity averaged over about a gait cycle against the command (an extension of ours).

    The harness scores the mean speed, and the instantaneous kernel is flat near the command
    (exp(-10 e^2) = 0.90 at e = 0.1 m/s: standing earns 90 % of it at 0.1 m/s, and an energy
    constraint found that trap). exp(-200 e^2) is 0.96 at e = 0.015 m/s, 0.61 at 0.05, 0.14 at 0.1.
    """
    return phi(cmd_xy - mean_vel_xy, weight)


def energy(power_w):
    """Motor power sum |tau qd| (W): the PPO baseline's penalty term."""
    return np.asarray(power_w)


@dataclass(frozen=True)
class RewardSet:
    name: str
    scales: dict  # term name -> scale (before * policy_dt)
    only_positive: bool = True


PAPER = RewardSet("paper", {
    "tracking_lin_vel": 1.2, "tracking_ang_vel": 1.1, "foot_air_time": 1.0, "foot_contact_velocity": -0.05,
    "foot_clearance": 1.0, "foot_contact_number": 1.2, "base_orientation": 1.0, "foot_contact_forces": -0.01,
    "default_joint_pos": 0.5, "base_height": 0.2, "self_collision": -1.0, "action_smoothness": -0.002,
})
AUTHORS = RewardSet("authors", {
    "tracking_lin_vel": 1.2, "tracking_ang_vel": 1.1, "vel_mismatch": 0.5, "low_speed": 0.2, "track_vel_hard": 0.5,
    "foot_clearance": 1.0, "foot_contact_number": 1.2, "foot_air_time": 1.0, "foot_contact_velocity": -0.05,
    "feet_distance": 0.2, "foot_contact_forces": -0.01, "default_joint_pos": 0.5, "base_orientation": 1.0,
    "base_height": 0.2, "base_acc": 0.2, "action_smoothness": -0.002, "dof_acc": -1e-7, "self_collision": -1.0,
})
REWARD_SETS = {s.name: s for s in (PAPER, AUTHORS)}
OPTIONAL_TERMS = ("energy", "tracking_mean_vel", "swing_height")
"""Terms in no set, switched on by giving them a scale."""


def compute_terms(ctx: dict, names, mean_vel_weight: float = MEAN_VEL_WEIGHT) -> dict:
    """Evaluate the named terms on an environment context of arrays (see env._reward_context);
    ``mean_vel_weight``: the sharpness of ``tracking_mean_vel``."""
    f = {
        "tracking_lin_vel": lambda: tracking_lin_vel(ctx["cmd"][:, :2], ctx["vel_heading"][:, :2]),
        "tracking_ang_vel": lambda: tracking_ang_vel(ctx["cmd"][:, 2], ctx["yaw_rate"]),
        "tracking_mean_vel": lambda: tracking_mean_vel(ctx["cmd"][:, :2], ctx["mean_vel_xy"], mean_vel_weight),
        "foot_air_time": lambda: foot_air_time(ctx["air_time"], ctx["first_contact"]),
        "foot_contact_velocity": lambda: foot_contact_velocity(ctx["foot_vel_xy"], ctx["contact"]),
        "foot_clearance": lambda: foot_clearance(ctx["foot_height"], ~ctx["stance"]),
        "swing_height": lambda: swing_height(ctx["foot_height"], ctx["swing_weight"]),
        "foot_contact_number": lambda: foot_contact_number(ctx["contact"], ctx["stance"]),
        "base_orientation": lambda: base_orientation(ctx["roll_pitch"], ctx["gravity_b"][:, :2]),
        "foot_contact_forces": lambda: foot_contact_forces(ctx["foot_force"]),
        "default_joint_pos": lambda: default_joint_pos(ctx["q_yaw_roll"], ctx["q0_yaw_roll"]),
        "base_height": lambda: base_height(ctx["base_height"]),
        "self_collision": lambda: self_collision(ctx["self_contact"]),
        "action_smoothness": lambda: action_smoothness(ctx["action"], ctx["action_prev"], ctx["action_prev2"]),
        "vel_mismatch": lambda: vel_mismatch(ctx["vel_heading"][:, 2], ctx["ang_vel_base"][:, :2]),
        "low_speed": lambda: low_speed(ctx["cmd"][:, 0], ctx["vel_heading"][:, 0]),
        "track_vel_hard": lambda: track_vel_hard(ctx["cmd"][:, :2], ctx["vel_heading"][:, :2], ctx["cmd"][:, 2],
                                                 ctx["yaw_rate"]),
        "feet_distance": lambda: feet_distance(ctx["feet_lateral"]),
        "base_acc": lambda: base_acc(ctx["base_acc"]),
        "dof_acc": lambda: dof_acc(ctx["qdd"]),
        "energy": lambda: energy(ctx["power"]),
    }
    unknown = set(names) - set(f)
    if unknown:
        raise KeyError(f"unknown reward terms {sorted(unknown)}; known: {sorted(f)}")
    return {name: f[name]() for name in names}


def total_reward(terms: dict, scales: dict, dt_s: float, only_positive: bool) -> np.ndarray:
    total = sum(scales[k] * dt_s * v for k, v in terms.items())
    return np.clip(total, 0.0, None) if only_positive else total
