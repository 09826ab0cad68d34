"""The MuJoCo engine: ``mj_step`` on the compiled model (:class:`sim.engine.Engine`)."""

from __future__ import annotations

import mujoco
import numpy as np

from sim.controller import Controller
from sim.physics import PhysicsVariation, apply_variation
from sim.robot import RobotIndex, load_model, reset_to_nominal, set_leg_actuation, stand_on
from sim.terrain import Terrain

STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION
"""What :meth:`MujocoEngine.get_state` holds: MuJoCo's full integration state."""


class MujocoEngine:
    """A BRUCE model and data with its indices, for one actuation mode, on one terrain."""

    name = "mujoco"
    extra_cpu_s_per_sim_s = 0.0

    def __init__(self, timestep_s: float = 0.001, terrain: Terrain | None = None):
        self.terrain = terrain or Terrain()
        self.model = load_model(timestep_s, terrain=self.terrain)
        self.data = mujoco.MjData(self.model)
        self.index = RobotIndex.of(self.model)

    @staticmethod
    def check_installed() -> None:
        """MuJoCo is a dependency of the project."""

    @staticmethod
    def check_variation(variation: PhysicsVariation) -> None:
        """MuJoCo simulates every physics variation."""

    @staticmethod
    def identity() -> None:
        """None: MuJoCo trials keep the identity they had before a second engine existed."""
        return None

    @staticmethod
    def describe() -> str:
        return "Physics engine: MuJoCo (`sim/mujoco_engine.py`)."

    def configure(self, controller: Controller) -> None:
        set_leg_actuation(self.model, controller.command_mode, controller.kp, controller.kd, self.index)

    def apply_variation(self, variation: PhysicsVariation) -> None:
        apply_variation(self.model, variation, self.index)

    def step(self) -> None:
        mujoco.mj_step(self.model, self.data)

    def get_state(self) -> np.ndarray:
        state = np.empty(mujoco.mj_stateSize(self.model, STATE_SPEC))
        mujoco.mj_getState(self.model, self.data, state, STATE_SPEC)
        return state

    def set_state(self, state: np.ndarray) -> None:
        mujoco.mj_setState(self.model, self.data, state, STATE_SPEC)  # no mj_forward: it would move the warm-start

    def add_base_velocity(self, dv_world_mps: np.ndarray) -> None:
        """Add (3,) to the base's linear velocity (world), as the engine's state."""
        self.data.qvel[self.index.base_linvel] += dv_world_mps

    def reset(self, rng: np.random.Generator | None = None, joint_noise_rad: float = 0.0) -> None:
        """The nominal pose, with its feet put on the terrain (:func:`sim.robot.stand_on`)."""
        reset_to_nominal(self.model, self.data, self.index)
        if joint_noise_rad > 0 and rng is not None:
            self.data.qpos[self.index.leg_qpos] += rng.uniform(-joint_noise_rad, joint_noise_rad, 10)
            mujoco.mj_forward(self.model, self.data)
        stand_on(self.model, self.data, self.index, self.terrain)
