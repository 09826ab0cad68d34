"""The training environment's observations: the policy frame with the paper's sensor noise,
the critic's privileged frame, and the stacked histories of both.

The clean policy frame itself is :func:`controllers.eco_policy.spec.policy_frame`, shared with
the deployed controller (the harness-parity test checks that the two agree)."""

from __future__ import annotations

import numpy as np

from controllers.eco_policy import spec
from controllers.eco_policy.training.randomization import ObsNoise


def noisy_policy_frame(frame_clean: np.ndarray, noise: ObsNoise, euler_bias: np.ndarray,
                       rng: np.random.Generator) -> np.ndarray:
    """Gaussian noise on joint angles, velocities, base rate and roll / pitch, plus the
    per-episode roll / pitch bias (noise terms drawn in that order)."""
    n = len(frame_clean)
    frame = frame_clean.copy()
    if noise.q_rad:
        frame[:, spec.SLICE_Q] += rng.normal(0, noise.q_rad, (n, 10))
    if noise.qd_radps:
        frame[:, spec.SLICE_QD] += rng.normal(0, noise.qd_radps, (n, 10)) * spec.OBS_SCALES["dof_vel"]
    if noise.ang_vel_radps:
        frame[:, spec.SLICE_ANG_VEL] += rng.normal(0, noise.ang_vel_radps, (n, 3))
    frame[:, spec.SLICE_ROLL_PITCH] += euler_bias + (rng.normal(0, noise.euler_rad, (n, 2)) if noise.euler_rad else 0)
    return frame


def critic_frame(frame_clean, vel_heading, yaw, push_force, push_torque, friction, mass_kg, stance, contact) -> np.ndarray:
    """The critic's privileged frame (CRITIC_FRAME values): the clean policy frame, heading-frame
    base velocity, heading, the push in force, floor friction, base mass, planned stance, contacts."""
    return np.concatenate([
        frame_clean, vel_heading * spec.OBS_SCALES["lin_vel"], yaw[:, None], push_force[:, :2] / 10.0,
        push_torque, friction[:, None], (mass_kg / 2.5)[:, None], stance.astype(float), contact], axis=1)


def push_frame(history: np.ndarray, frame: np.ndarray, refill) -> None:
    """Append ``frame`` to the (N, frames, size) history in place; rows ``refill`` (new
    episodes) are filled with it throughout."""
    history[:] = np.roll(history, -1, axis=1)
    history[:, -1] = frame
    if refill is not None and len(refill):
        history[refill] = frame[refill, None, :]
