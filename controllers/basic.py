"""Built-in reference controllers: hold the nominal pose, or apply no torque at all."""

from __future__ import annotations

import numpy as np

from sim.controller import Observation
from sim.robot import NOMINAL_LEG_Q

# The paper's gains are too soft for a passive stand: the ankle stiffness must exceed
# about m g h ~ 20 Nm/rad for the robot not to topple about its ankles. These stiffer
# gains hold the nominal pose statically.
STAND_KP = np.tile([21.0, 21.0, 30.0, 30.0, 30.0], 2)
STAND_KD = np.tile([0.4, 0.4, 0.8, 0.8, 0.4], 2)


class StandController:
    """PD holding the nominal standing pose (stiffer than the paper's walking gains)."""

    name = "stand"
    command_mode = "position"

    def __init__(self, control_period_s: float = 0.01):
        self.control_period_s = control_period_s
        self.kp = STAND_KP
        self.kd = STAND_KD

    def reset(self, obs: Observation) -> None:
        pass

    def act(self, obs: Observation) -> np.ndarray:
        return NOMINAL_LEG_Q.copy()

    def diagnostics(self) -> dict:
        return {}


class ZeroTorqueController:
    """Zero joint torque: the robot collapses (a check that falls are detected)."""

    name = "zero"
    command_mode = "torque"
    kp = None
    kd = None

    def __init__(self, control_period_s: float = 0.01):
        self.control_period_s = control_period_s

    def reset(self, obs: Observation) -> None:
        pass

    def act(self, obs: Observation) -> np.ndarray:
        return np.zeros(10)

    def diagnostics(self) -> dict:
        return {}
