"""Speed feedback around any walking controller, from leg odometry (IMU and joint encoders only).

A learned policy sees no body velocity: on a slope the ground's pull shifts its speed and
nothing in its observation says so. :class:`LegOdometry` estimates the base's velocity the
way a real robot can: with the stance foot at rest on the ground, the base moves by minus
the change of the foot's position relative to the base, which forward kinematics gives
from the measured joint angles and the IMU's orientation (no simulator state is read).
:class:`SpeedLoop` feeds the mean forward speed back: a PI law moves the forward command the
inner controller is given until the estimated speed meets the user's command.

Use it on any controller by name: ``eco+speed``, ``ppo+speed`` (see :mod:`controllers.registry`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import mujoco
import numpy as np

from sim.controller import Controller, Observation
from sim.robot import NOMINAL_ARM_Q, RobotIndex, load_model
from sim.rotations import yaw


@dataclass(frozen=True)
class SpeedLoopConfig:
    """Odometry filter and PI gains of the speed loop."""

    average_s: float = 0.55
    """Time constant of the estimate's exponential average [s] (one gait cycle: the mean speed,
    not the speed's swing within a step)."""
    kp: float = 0.5
    """Command change per m/s of speed error (proportional)."""
    ki_per_s: float = 0.4
    """Command change per m/s of speed error and second (integral)."""
    min_command_mps: float = 0.0
    """Lowest forward command given to the inner controller [m/s]."""
    max_command_mps: float = 0.3
    """Highest forward command given to the inner controller [m/s]."""
    start_after_s: float = 1.0
    """The loop acts after this long (the estimate settles over the first steps) [s]."""


class LegOdometry:
    """Base velocity (world frame) from the stance foot's kinematics, exponentially averaged."""

    def __init__(self, average_s: float):
        self.model = load_model()
        self.data = mujoco.MjData(self.model)
        self.index = RobotIndex.of(self.model)
        self.data.qpos[self.index.arm_qpos] = NOMINAL_ARM_Q
        self.average_s = average_s
        self.reset()

    def reset(self) -> None:
        self.velocity_mps = np.zeros(3)
        self._rel_prev: np.ndarray | None = None
        self._t_prev: float | None = None

    def foot_offsets(self, q: np.ndarray, quat_wxyz: np.ndarray) -> np.ndarray:
        """(2, 3) world-frame vectors from the base to the right and left foot centres."""
        d, idx = self.data, self.index
        d.qpos[idx.base_pos] = 0.0
        d.qpos[idx.base_quat] = quat_wxyz / np.linalg.norm(quat_wxyz)
        d.qpos[idx.leg_qpos] = q
        mujoco.mj_kinematics(self.model, d)
        return d.site_xpos[idx.foot_sites].reshape(2, 2, 3).mean(axis=1)

    def update(self, t_s: float, q: np.ndarray, quat_wxyz: np.ndarray) -> np.ndarray:
        """The averaged base velocity after this measurement (world frame, m/s).

        Each foot, if it were at rest, implies a base velocity; the stance foot is the one whose
        implied velocity agrees with the estimate so far (a swing foot moves at several times
        the body's speed). Not the lower foot: walking downhill, the swinging foot is the lower
        one before it lands."""
        rel = self.foot_offsets(q, quat_wxyz)
        if self._rel_prev is not None and t_s > self._t_prev:
            dt = t_s - self._t_prev
            implied = -(rel - self._rel_prev) / dt  # (2, 3)
            sample = implied[np.argmin(np.linalg.norm(implied - self.velocity_mps, axis=1))]
            self.velocity_mps += min(1.0, dt / self.average_s) * (sample - self.velocity_mps)
        self._rel_prev, self._t_prev = rel.copy(), t_s
        return self.velocity_mps


class SpeedLoop:
    """``inner`` walking at the user's forward speed, its command corrected by leg odometry."""

    def __init__(self, inner: Controller, config: SpeedLoopConfig | None = None):
        self.inner = inner
        self.cfg = config or SpeedLoopConfig()
        self.name = inner.name + "+speed"
        self.control_period_s = inner.control_period_s
        self.command_mode = inner.command_mode
        self.kp, self.kd = inner.kp, inner.kd
        self.odometry = LegOdometry(self.cfg.average_s)

    def reset(self, obs: Observation) -> None:
        self.odometry.reset()
        self.t0_s = obs.t_s
        self.integral_mps = 0.0
        self.estimates: list[float] = []
        self.command_offsets: list[float] = []
        self.inner.reset(obs)

    def act(self, obs: Observation) -> np.ndarray:
        cfg = self.cfg
        v_world = self.odometry.update(obs.t_s, obs.q, obs.base_quat_wxyz)
        heading = float(yaw(obs.base_quat_wxyz[None])[0])
        v_forward = math.cos(heading) * v_world[0] + math.sin(heading) * v_world[1]
        command = np.array(obs.command, dtype=float)
        if obs.t_s - self.t0_s >= cfg.start_after_s:
            error = command[0] - v_forward
            self.integral_mps += cfg.ki_per_s * error * self.control_period_s
            lo, hi = cfg.min_command_mps - command[0], cfg.max_command_mps - command[0]
            self.integral_mps = float(np.clip(self.integral_mps, lo, hi))  # no wind-up past the limits
            command[0] = np.clip(command[0] + cfg.kp * error + self.integral_mps, cfg.min_command_mps, cfg.max_command_mps)
        self.estimates.append(v_forward)
        self.command_offsets.append(command[0] - obs.command[0])
        return self.inner.act(dataclasses.replace(obs, command=command))

    def fingerprint(self) -> list[str]:
        """The inner controller's identity and this loop's settings (trial identities)."""
        inner = self.inner.fingerprint() if hasattr(self.inner, "fingerprint") else [self.inner.name]
        return [*inner, "speed_loop:" + repr(dataclasses.astuple(self.cfg))]

    def diagnostics(self) -> dict:
        half = len(self.estimates) // 2  # the second half: after the loop has settled
        mean = lambda xs: float(np.mean(xs[half:])) if xs[half:] else math.nan
        return {**self.inner.diagnostics(), "odometry_speed_mps": mean(self.estimates),
                "command_offset_mps": mean(self.command_offsets)}
