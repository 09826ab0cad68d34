"""The physics engine behind :func:`sim.harness.run_episode`: the :class:`Engine` protocol and
the registry that chooses an engine by name (the one place that does).

An engine simulates the robot of ``sim/assets/bruce.xml``. Its ``model`` is the compiled
MuJoCo model of it: the robot's description (array layout, masses, actuator gains and force
ranges), which the engine itself edits (``configure``, ``apply_variation``) and simulates; its
``data`` holds the state, inputs and sensors in that model's layout (:class:`EngineData`).
"""

from __future__ import annotations

from typing import ClassVar, Protocol

import mujoco
import numpy as np

from sim.controller import Controller
from sim.drake_engine import DrakeEngine
from sim.mujoco_engine import MujocoEngine
from sim.physics import PhysicsVariation
from sim.robot import RobotIndex
from sim.terrain import Terrain


class EngineData(Protocol):
    """An engine's state, inputs and sensors in the compiled model's layout (``mujoco.MjData`` has them)."""

    time: float
    qpos: np.ndarray  # (nq,) base position, base quaternion w x y z, joint angles
    qvel: np.ndarray  # (nv,) base linear velocity (world), angular velocity (base), joint velocities
    qacc: np.ndarray  # (nv,) of the last step: its finiteness tells a diverged simulation
    ctrl: np.ndarray  # (nu,) actuator inputs, held over the next step
    xfrc_applied: np.ndarray  # (nbody, 6) external force then torque on each body, at its CoM, world axes
    sensordata: np.ndarray
    """(nsensordata,) at least the harness's sensors (:class:`sim.robot.RobotIndex`): leg torque
    ``sens_tau`` and velocity ``sens_qd``, foot touch ``sens_touch`` [N] and the non-foot links'
    floor contacts ``sens_floor_contact`` (the contacts the pushes and the fall test read)."""


class Engine(Protocol):
    """What the harness uses of a physics engine."""

    name: ClassVar[str]
    """Its name in :data:`ENGINES` (``EpisodeConfig.engine``, ``--engine``)."""
    extra_cpu_s_per_sim_s: ClassVar[float]
    """CPU seconds it adds per simulated second over MuJoCo (for run-time estimates)."""
    model: mujoco.MjModel
    data: EngineData
    index: RobotIndex
    terrain: Terrain

    @staticmethod
    def check_installed() -> None:
        """Raise ImportError, in one line, when a package the engine needs is missing."""

    @staticmethod
    def check_variation(variation: PhysicsVariation) -> None:
        """Raise ValueError, in one line, for a physics variation the engine does not simulate."""

    @staticmethod
    def identity() -> dict | None:
        """The engine's part of a trial's identity; None leaves it out (MuJoCo: the identity
        results had before a second engine existed)."""

    @staticmethod
    def describe() -> str:
        """The report's line on the engine."""

    def configure(self, controller: Controller) -> None:
        """The leg actuators in the controller's command mode and gains."""

    def apply_variation(self, variation: PhysicsVariation) -> None:
        """Change the simulated physics (after :meth:`check_variation`), before :meth:`reset`."""

    def reset(self, rng: np.random.Generator | None = None, joint_noise_rad: float = 0.0) -> None:
        """The nominal standing pose, uniform +- ``joint_noise_rad`` on the leg joints."""

    def step(self) -> None:
        """One physics step of ``model.opt.timestep`` with ``data.ctrl`` and ``data.xfrc_applied``."""

    def get_state(self) -> np.ndarray:
        """Everything a continued episode needs to step on exactly as this one would."""

    def set_state(self, state: np.ndarray) -> None:
        """Back to a :meth:`get_state` of the same engine."""

    def add_base_velocity(self, dv_world_mps: np.ndarray) -> None:
        """Add (3,) to the base's linear velocity (world)."""


ENGINES: dict[str, type[Engine]] = {e.name: e for e in (MujocoEngine, DrakeEngine)}
"""The physics engines by name."""
DEFAULT_ENGINE = MujocoEngine.name


def engine_class(name: str) -> type[Engine]:
    """The engine called ``name``; a ValueError listing the names for any other."""
    try:
        return ENGINES[name]
    except KeyError:
        raise ValueError(f"unknown engine {name!r}; choose from {', '.join(ENGINES)}") from None


def make_engine(name: str, timestep_s: float = 0.001, terrain: Terrain | None = None) -> Engine:
    """The engine called ``name`` at ``timestep_s`` [s] on ``terrain`` (flat by default)."""
    return engine_class(name)(timestep_s, terrain)
