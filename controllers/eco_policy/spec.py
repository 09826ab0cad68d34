"""Observation and action layout of the learned policies, and their mirror maps.

One frame of the policy observation (40 values), in the order of the paper's "State
Space" section: command (vx*2, vy*2, yaw rate*1), gait clock (sin, cos of 2 pi t / 0.55 s),
leg q - q_nominal (10), leg qd * 0.05 (10), base angular velocity (3, base frame), last
action (10), roll and pitch (2). Scales are the ECO authors' (their public training code, bigai-ai/ECO-humanoid); they
order the clock first, we follow the paper's order. 15 frames are stacked, oldest first.

The critic frame (55 values, the paper's "Number of Single Privileged Observation") is the
policy frame plus base linear velocity * 2 (3, heading frame), yaw (1), push force xy (2),
push torque (3), floor friction (1), body mass / 2.5 (1), stance mask (2: right, left),
foot contact (2: right, left); 3 frames stacked.
"""

from __future__ import annotations

import functools

import numpy as np
import torch

from sim.robot import LEG_JOINT_KINDS, NOMINAL_LEG_Q

OBS_FRAME = 40
CRITIC_FRAME = 55
ACTIONS = 10
GAIT_CYCLE_S = 0.55
ACTION_SCALE = 0.25
OBS_SCALES = dict(lin_vel=2.0, ang_vel=1.0, dof_vel=0.05, command=(2.0, 2.0, 1.0))

SLICE_COMMAND = slice(0, 3)
SLICE_CLOCK = slice(3, 5)
SLICE_Q = slice(5, 15)
SLICE_QD = slice(15, 25)
SLICE_ANG_VEL = slice(25, 28)
SLICE_LAST_ACTION = slice(28, 38)
SLICE_ROLL_PITCH = slice(38, 40)
CRITIC_SLICE_LIN_VEL = slice(OBS_FRAME, OBS_FRAME + 3)
"""The heading-frame base linear velocity (times OBS_SCALES["lin_vel"]) in a critic frame."""


def estimator_targets(obs, critic_obs):
    """(..., 5) what the state estimator learns, from the newest frames of stacked policy and critic
    observations: the scaled heading-frame base velocity (3) and the error of the observed roll and
    pitch (2, rad: the critic frame begins with the clean policy frame)."""
    newest_obs, newest_critic = obs[..., -OBS_FRAME:], critic_obs[..., -CRITIC_FRAME:]
    bias = newest_obs[..., SLICE_ROLL_PITCH] - newest_critic[..., SLICE_ROLL_PITCH]
    velocity = newest_critic[..., CRITIC_SLICE_LIN_VEL]
    return torch.cat([velocity, bias], -1) if isinstance(obs, torch.Tensor) else np.concatenate([velocity, bias], -1)


ESTIMATE_SIZE = 3
"""Outputs of the velocity estimator the actor reads: the base's heading-frame linear velocity
(x, y, z) in the critic frame's units (m/s times the lin_vel observation scale)."""
BIAS_SIZE = 2
"""Further outputs with ``estimate_imu_bias``: the IMU's roll and pitch error (rad)."""
ESTIMATE_VX, ESTIMATE_PITCH_ERROR = 0, ESTIMATE_SIZE + 1
"""Where the forward velocity and the pitch error are in the estimate (and its target)."""
ESTIMATOR_TARGET_MIRROR_SIGN = (1.0, -1.0, 1.0, -1.0, 1.0)
"""The estimator targets of a mirrored state: lateral velocity and roll error flip."""


def _leg_mirror() -> tuple[np.ndarray, np.ndarray]:
    """(permutation, sign) over the 10 leg joints: swap legs, negate yaw and roll.

    In our model the left and right yaw / roll axes point the same way in the world, so a
    mirrored motion has the opposite angle; pitch axes mirror onto themselves
    (tests/test_mirror_physics.py checks this on the MuJoCo model)."""
    n = len(LEG_JOINT_KINDS)
    perm = np.concatenate([np.arange(n, 2 * n), np.arange(0, n)])
    sign_leg = np.array([-1.0 if k in ("hip_yaw", "hip_roll") else 1.0 for k in LEG_JOINT_KINDS])
    return perm, np.concatenate([sign_leg, sign_leg])


LEG_PERM, LEG_SIGN = _leg_mirror()


def _frame_mirror() -> tuple[np.ndarray, np.ndarray]:
    """(index, sign) with mirrored_frame = frame[index] * sign, for one policy frame."""
    index = np.arange(OBS_FRAME)
    sign = np.ones(OBS_FRAME)
    sign[SLICE_COMMAND] = (1.0, -1.0, -1.0)  # vy and yaw rate flip
    sign[SLICE_CLOCK] = (-1.0, -1.0)  # phase + pi
    for sl in (SLICE_Q, SLICE_QD, SLICE_LAST_ACTION):
        index[sl] = sl.start + LEG_PERM
        sign[sl] = LEG_SIGN
    sign[SLICE_ANG_VEL] = (-1.0, 1.0, -1.0)  # roll and yaw rates flip
    sign[SLICE_ROLL_PITCH] = (-1.0, 1.0)
    return index, sign


FRAME_INDEX, FRAME_SIGN = _frame_mirror()


@functools.lru_cache(maxsize=None)
def _stacked_mirror(frames: int) -> tuple[np.ndarray, np.ndarray]:
    return (np.concatenate([FRAME_INDEX + i * OBS_FRAME for i in range(frames)]), np.tile(FRAME_SIGN, frames))


def mirror_obs(obs: torch.Tensor | np.ndarray):
    """Psi_o on stacked policy observations (..., k * 40)."""
    index, sign = _stacked_mirror(obs.shape[-1] // OBS_FRAME)
    if isinstance(obs, torch.Tensor):  # index_select: 2.5x faster than advanced indexing on the update's batch
        return torch.index_select(obs, -1, torch.as_tensor(index)).mul_(torch.as_tensor(sign, dtype=obs.dtype))
    return obs[..., index] * sign


def mirror_action(action: torch.Tensor | np.ndarray):
    """Psi_a on leg actions (..., 10)."""
    if isinstance(action, torch.Tensor):
        return action[..., torch.as_tensor(LEG_PERM)] * torch.as_tensor(LEG_SIGN, dtype=action.dtype)
    return action[..., LEG_PERM] * LEG_SIGN


def policy_frame(command, phase, q_minus_nominal, qd, ang_vel, last_action, roll_pitch) -> np.ndarray:
    """The 40-value policy frame, (N, ...) arrays in, (N, 40) out; the one place that
    defines its layout and scales (training environment and deployed controller alike)."""
    sin_c, cos_c = gait_clock(np.asarray(phase))
    return np.concatenate([
        np.asarray(command) * np.array(OBS_SCALES["command"]), sin_c[:, None], cos_c[:, None], q_minus_nominal,
        np.asarray(qd) * OBS_SCALES["dof_vel"], np.asarray(ang_vel) * OBS_SCALES["ang_vel"], last_action, roll_pitch,
    ], axis=1)


def gait_clock(phase: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(sin, cos) of 2 pi phase; phase in cycles."""
    angle = 2.0 * np.pi * phase
    return np.sin(angle), np.cos(angle)


def stance_mask(phase: np.ndarray, double_support: float = 0.1) -> np.ndarray:
    """(..., 2) planned stance (right, left): left stands while sin >= 0, right while sin < 0,
    both near the crossings (|sin| < double_support), as in Humanoid-Gym's scheduler."""
    s = np.sin(2.0 * np.pi * phase)
    both = np.abs(s) < double_support
    return np.stack([(s < 0) | both, (s >= 0) | both], axis=-1)


def swing_weight(phase: np.ndarray) -> np.ndarray:
    """(..., 2) how far each foot (right, left) is into its planned swing, 0 at lift-off and touch-down
    and 1 at mid-swing: |sin| on the half cycle in which :func:`stance_mask` plans it in the air."""
    s = np.sin(2.0 * np.pi * phase)
    return np.stack([np.maximum(s, 0.0), np.maximum(-s, 0.0)], axis=-1)


REFERENCE_JOINTS = tuple(LEG_JOINT_KINDS.index(k) for k in ("hip_pitch", "knee_pitch", "ankle_pitch"))
"""Indices (per leg) of the joints the stepping reference drives, in the order of its amplitude."""
_PER_LEG = len(LEG_JOINT_KINDS)


def reference_amplitude(amplitude=(0.3, -0.6, 0.3)) -> np.ndarray:
    """(10,) full-swing offset of each leg joint (0 for joints the reference does not drive)."""
    out = np.zeros(ACTIONS)
    for j, amp in zip(REFERENCE_JOINTS, amplitude):
        out[j] = out[_PER_LEG + j] = amp
    return out


def bound_residual(residual_rad: np.ndarray, reference_weight: float, amplitude_rad: np.ndarray,
                   margin_rad: float) -> np.ndarray:
    """Clip the policy's residual (..., 10) on the joints the reference drives (amplitude != 0)
    to +-(margin + (1 - s) |amplitude|) while the reference is on (s > 0); unchanged at s = 0."""
    if reference_weight <= 0:
        return residual_rad
    amp = np.abs(np.asarray(amplitude_rad))
    bound = np.where(amp > 0, margin_rad + (1.0 - reference_weight) * amp, np.inf)
    return np.clip(residual_rad, -bound, bound)


def joint_targets(actions: np.ndarray, phase: np.ndarray, reference_weight: float, amplitude,
                  residual_margin_rad: float) -> np.ndarray:
    """PD targets (N, 10) from actions (N, 10): nominal + s * reference(phase) + residual, with
    the residual 0.25 * action bounded while the reference is on (training and deployment)."""
    residual = ACTION_SCALE * np.asarray(actions)
    if reference_weight <= 0:
        return NOMINAL_LEG_Q + residual
    residual = bound_residual(residual, reference_weight, reference_amplitude(amplitude), residual_margin_rad)
    return NOMINAL_LEG_Q + reference_weight * stepping_reference(phase, amplitude) + residual


def stepping_reference(phase: np.ndarray, amplitude=(0.3, -0.6, 0.3)) -> np.ndarray:
    """(..., 10) clock-driven stepping offsets: the swing leg bends hip pitch, knee, ankle
    by ``amplitude`` * |sin| during its swing half (left swings while sin < 0)."""
    s = np.sin(2.0 * np.pi * phase)
    ref = np.zeros(np.shape(phase) + (ACTIONS,))
    swing_r = np.clip(s, 0.0, None)
    swing_l = np.clip(-s, 0.0, None)
    for j, amp in zip(REFERENCE_JOINTS, amplitude):
        ref[..., j] = amp * swing_r
        ref[..., _PER_LEG + j] = amp * swing_l
    return ref
