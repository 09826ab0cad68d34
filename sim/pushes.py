"""Horizontal pushes at the base-link frame origin, triggered at a time or at a gait event."""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from sim.robot import RobotIndex
from sim.rotations import yaw

TRIGGERS = ("time", "liftoff_left", "liftoff_right")
"""liftoff_left: the step at which, after double support, the left foot leaves the floor
while the right stays; liftoff_right the mirror event. Contacts come from foot touch sensors."""


@dataclass(frozen=True)
class PushSpec:
    """A force of ``force_n`` N in direction ``direction_deg`` (0 = the robot's forward
    heading at onset, counter-clockwise seen from above) for ``duration_s`` seconds.

    trigger "time" starts at ``at_s``; a gait-event trigger starts at the first such event
    at or after ``at_s``.
    """

    force_n: float
    direction_deg: float
    duration_s: float
    at_s: float = 0.0
    trigger: str = "time"

    def __post_init__(self):
        if self.trigger not in TRIGGERS:
            raise ValueError(f"unknown push trigger {self.trigger!r}; choose from {', '.join(TRIGGERS)}")
        if self.force_n < 0 or self.duration_s <= 0 or self.at_s < 0:
            raise ValueError("push needs force_n >= 0, duration_s > 0 and at_s >= 0")

    @property
    def impulse_ns(self) -> float:
        return self.force_n * self.duration_s


def foot_in_contact(touch: np.ndarray, threshold_n: float = 1.0) -> tuple[bool, bool]:
    """(right, left) foot contact from the four touch sensors (toe_r, heel_r, toe_l, heel_l)."""
    return bool(touch[0] > threshold_n or touch[1] > threshold_n), bool(touch[2] > threshold_n or touch[3] > threshold_n)


def is_liftoff(prev: tuple[bool, bool], now: tuple[bool, bool], side: str) -> bool:
    """True at the step where double support ends by lifting ``side`` ("left"/"right")."""
    if not (prev[0] and prev[1]):
        return False
    right, left = now
    return (not left and right) if side == "left" else (not right and left)


class PushApplier:
    """Applies one :class:`PushSpec` during an episode through ``data.xfrc_applied``."""

    def __init__(self, spec: PushSpec, index: RobotIndex):
        self.spec = spec
        self.index = index
        self.base_body = index.base_body
        self.start_s: float | None = None
        self.force_world = np.zeros(3)
        self._prev_contact = (False, False)

    @property
    def done(self) -> bool:
        return self.start_s is not None and self._t >= self.start_s + self.spec.duration_s - 1e-12

    def step(self, model: mujoco.MjModel, data: mujoco.MjData, contact: tuple[bool, bool], on_fire=None) -> None:
        """Call before each physics step; sets or clears the push wrench for that step.
        ``on_fire()`` is called once, just before the push starts (to snapshot the state)."""
        self._t = t = data.time
        spec = self.spec
        if self.start_s is None:
            fire = t >= spec.at_s - 1e-12 and (
                spec.trigger == "time" or is_liftoff(self._prev_contact, contact, spec.trigger.split("_")[1])
            )
            self._prev_contact = contact
            if not fire:
                return
            if on_fire is not None:
                on_fire()
            self.start_s = t
            angle = float(yaw(data.qpos[self.index.base_quat])) + math.radians(spec.direction_deg)
            self.force_world = spec.force_n * np.array([math.cos(angle), math.sin(angle), 0.0])
        wrench = data.xfrc_applied[self.base_body]
        if t < self.start_s + spec.duration_s - 1e-12:
            # xfrc_applied acts at the body CoM: shift the force to the base-link frame origin.
            # (lever from the current base orientation, not from data.xpos, which lags a step)
            lever = np.zeros(3)
            mujoco.mju_rotVecQuat(lever, -model.body_ipos[self.base_body], data.qpos[self.index.base_quat])
            wrench[:3] = self.force_world
            wrench[3:] = np.cross(lever, self.force_world)
        else:
            wrench[:] = 0.0
