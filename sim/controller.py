"""The one interface every controller implements, and what it sees each control tick."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Protocol, runtime_checkable

import numpy as np

CommandMode = Literal["torque", "position"]


@dataclass(frozen=True)
class Privileged:
    """Simulator ground truth. A controller that reads it says so: it is not proprioception."""

    base_pos_m: np.ndarray  # (3,) world
    base_linvel_mps: np.ndarray  # (3,) world
    foot_contact: np.ndarray  # (4,) bool, FOOT_POINTS order (toe_r, heel_r, toe_l, heel_l)
    qpos: np.ndarray  # (nq,) full MuJoCo state (base pose w-x-y-z quaternion, all joints)
    qvel: np.ndarray  # (nv,) base linear velocity in world, angular in base frame


@dataclass(frozen=True)
class Observation:
    """Proprioception at one control tick (noise and delay applied by the harness)."""

    t_s: float
    q: np.ndarray  # (10,) leg joint positions, LEG_JOINTS order
    qd: np.ndarray  # (10,) leg joint velocities
    base_quat_wxyz: np.ndarray  # (4,) IMU orientation
    base_gyro: np.ndarray  # (3,) IMU angular velocity, base frame
    last_command: np.ndarray  # (10,) what this controller returned last tick
    command: np.ndarray  # (3,) vx [m/s], vy [m/s], yaw rate [rad/s], in the heading frame
    privileged: Privileged


@runtime_checkable
class Controller(Protocol):
    """A walking controller run by :func:`sim.harness.run_episode`.

    ``command_mode`` says what ``act`` returns for the 10 leg joints: "torque" (Nm) or
    "position" (q_des, rad) which the harness turns into tau = kp (q_des - q) - kd qdot.
    ``kp`` / ``kd`` (10,) override the paper's gains for position mode (None: paper gains).
    The harness clamps the torque at +-10.5 Nm in both modes. Optional: ``state_estimate()``
    returning what the controller believes of the base this tick (``base_pos_m``,
    ``base_linvel_mps``, ``contact`` (4,)), or None; the harness adds its error against the
    truth to the episode's diagnostics (``sim.harness.EstimateErrors``).
    """

    name: str
    control_period_s: float
    command_mode: CommandMode
    kp: np.ndarray | None
    kd: np.ndarray | None

    def reset(self, obs: Observation) -> None: ...

    def act(self, obs: Observation) -> np.ndarray: ...

    def diagnostics(self) -> dict:
        """Counters and timings to store with the episode (e.g. QP failures)."""
        ...
