"""BRUCE's leg actuators as the battery sees them: torque constant, winding resistance, gear.

BRUCE's legs are driven by ten Westwood Robotics BEAR actuators ("Koala BEAR", 10.5 Nm
peak), five per leg, through the transmission below: each a brushless motor with
field-oriented current control behind a planetary gear. Its output torque is ``tau = k_t * i_q`` (BEAR Operation and SDK Manual v0.2.6, Westwood
Robotics 2020, section 2.3 "Torque Mode", Eq. 1), and the current heats the winding with
``R * i_q**2``. For an output torque ``tau`` and output speed ``qd`` the electrical power
an actuator draws is therefore (e.g. Seok et al., "Design principles for energy-efficient
legged locomotion and implementation on the MIT Cheetah robot", IEEE/ASME Trans.
Mechatronics 20(3), 2015: Joule heating ``tau**2 / K_m**2`` with the motor constant
``K_m = k_t / sqrt(R)``)::

    p_elec = tau * qd + (R / k_t**2) * tau**2          [W]

with ``k_t`` and ``R`` seen from the joint (output) side. Gear friction, driver (MOSFET)
losses, iron losses and the electronics' idle draw are not modelled.

Sources of the numbers (:data:`BEAR_KOALA`):

- torque constant 0.35 N m / A at the output, gear ratio 9: Westwood Robotics' public BRUCE
  software, ``Settings/BRUCE_macros.py`` (v0.0.5, 2024: ``REDUCTION = 9.0``,
  ``IQ2TORQUE = 0.35``, ``TORQUE_MAX = 10.5  # for Koala BEAR``, ``IQ_MAX = 30.``; 10.5 Nm /
  30 A = 0.35 N m / A).
- winding resistance: **not public** (neither the BEAR manual nor the BRUCE software gives
  it). The 0.3 ohm used here is an estimate, a setting: an assumed motor constant of
  0.07 N m / sqrt(W) at the motor shaft (our assumption for a brushless outrunner of this
  size, not a measurement) with the motor-side torque constant 0.35 / 9 = 0.039 N m / A
  gives R = (0.039 / 0.07)^2 = 0.3 ohm, i.e. R / k_t^2 = 2.4 W per (N m)^2 at the joint. Replace it with a measured value
  (``dataclasses.replace(BEAR_KOALA, winding_resistance_ohm=...)``); a phase resistance
  ``R_phase`` measured with an ohmmeter (half the line-to-line value of a wye winding) gives
  ``winding_resistance_ohm = 1.5 * R_phase`` with the amplitude-invariant Park transform
  (copper loss ``3/2 R_phase i_q**2``).
- winding-resistance band (:data:`COPPER_LOSS_BAND`): 0.15 / 0.3 / 0.6 ohm, i.e. R / k_t^2 =
  1.22 / 2.45 / 4.90 W per (N m)^2 at the joint, a factor 2 either side of the estimate. It
  brackets a comparable motor: maxon EC 45 flat (maxon catalogue: 40 mN m / A, 0.57 ohm line
  to line), effective R = 0.75 x 0.57 = 0.43 ohm, with the BEAR's 0.35 N m / A: 3.5 W / (N m)^2.

**Motors, not joints.** BRUCE has five BEARs per leg but its hip roll and hip pitch are driven
by two of them through a differential, and its knee and ankle through a linkage (Westwood
Robotics' public BRUCE software, ``Westwood-Robotics-General/THEMIS_kinematics``,
``Library/ROBOT_MODEL/BRUCE_KINEMATICS_AOT.py`` v0.0.7, 2024: ``T_bj_r`` / ``T_bj_l``, joint
angles ``q = T_bj b`` from BEAR angles ``b``; ``joint2bear`` option 2: currents
``i = (1 / k_t) T_bj^T tau``). With :data:`JOINT_FROM_MOTOR` (T, both legs) the motors'
torques are ``tau_m = T^T tau`` and their speeds ``b_dot = T^-1 qd``, so that
``tau_m . b_dot = tau . qd`` (the transmission neither makes nor loses power); each motor
draws ``tau_m b_dot + (R / k_t^2) tau_m^2`` (:func:`motor_electrical_power_w`). Per leg the
copper loss is ``c [tau_yaw^2 + (tau_roll^2 + tau_pitch^2) / 2 + (tau_ankle - tau_knee)^2 +
tau_ankle^2]`` instead of ``c sum tau^2``.

Sign of ``tau_ankle - tau_knee`` for this project's joints: our MJCF (sim/assets/bruce.xml)
takes its joint frames and axes from the public BRUCE description, whose joint angles
Westwood's Gazebo bridge (``Startups/run_simulation.py``) feeds unchanged into the kinematics
that define ``T_bj``; there, as in our model, the knee and ankle turn about the same axis in
the same sense (``T_45 = Rz(q_ankle)``, no fixed rotation; in ours both hinge about the shank
frame's z, tested in tests/test_actuator.py) and the knee bends negative (range -2.5..0.25 rad
in both). The linkage holds the foot's angle to the thigh, ``q_knee + q_ankle``, at one motor:
so the knee motor carries ``tau_ankle - tau_knee``. Signs of hip yaw, roll or pitch would not
matter: flipping one swaps or negates motors, which changes no motor's |torque|, loss or power.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from sim.robot import LEG_JOINT_KINDS, LEG_JOINTS


@dataclass(frozen=True)
class ActuatorElectrics:
    """Electrical constants of one actuator, seen from its output (joint) side.

    ``winding_resistance_ohm`` is the resistance R in the copper loss ``R * i_q**2`` of the
    q-axis current ``i_q``; ``torque_constant_nm_per_a`` is k_t in ``tau = k_t * i_q``
    (gear included). ``gear_ratio`` is recorded for the motor-side constant only: the
    model needs just ``R / k_t**2``.
    """

    name: str
    torque_constant_nm_per_a: float
    winding_resistance_ohm: float
    gear_ratio: float
    resistance_is_estimate: bool
    source: str

    def __post_init__(self):
        for field in ("torque_constant_nm_per_a", "gear_ratio"):
            value = getattr(self, field)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{field} must be a positive number, got {value!r}")
        if not (math.isfinite(self.winding_resistance_ohm) and self.winding_resistance_ohm >= 0):
            raise ValueError(f"winding_resistance_ohm must be a non-negative number, got {self.winding_resistance_ohm!r}")

    @property
    def copper_loss_w_per_nm2(self) -> float:
        """R / k_t^2: winding heat [W] per squared output torque [(N m)^2]."""
        return self.winding_resistance_ohm / self.torque_constant_nm_per_a ** 2

    @property
    def motor_torque_constant_nm_per_a(self) -> float:
        """k_t at the motor shaft (output k_t over the gear ratio)."""
        return self.torque_constant_nm_per_a / self.gear_ratio

    def identity(self) -> dict:
        """What changes the electrical metrics (for stored results' identity)."""
        return {k: v for k, v in asdict(self).items() if k != "source"}

    def describe(self) -> str:
        estimate = " (an estimate: not public)" if self.resistance_is_estimate else ""
        return (f"{self.name}: k_t = {self.torque_constant_nm_per_a:g} N m/A at the joint (gear {self.gear_ratio:g}:1), "
                f"R = {self.winding_resistance_ohm:g} ohm{estimate}, R / k_t^2 = {self.copper_loss_w_per_nm2:.2f} W/(N m)^2")


BEAR_KOALA = ActuatorElectrics(
    name="Westwood Robotics Koala BEAR",
    torque_constant_nm_per_a=0.35,
    winding_resistance_ohm=0.3,
    gear_ratio=9.0,
    resistance_is_estimate=True,
    source="k_t, gear: Westwood Robotics BRUCE software Settings/BRUCE_macros.py (IQ2TORQUE, REDUCTION); "
           "R: estimate (see sim/actuator.py)",
)
"""The actuator of every BRUCE leg motor (sources and the estimate in the module docstring)."""


COPPER_LOSS_BAND: dict[str, ActuatorElectrics] = {
    "low": replace(BEAR_KOALA, winding_resistance_ohm=0.15),
    "high": replace(BEAR_KOALA, winding_resistance_ohm=0.6),
}
"""The ends of the winding-resistance band around :data:`BEAR_KOALA` (the central value);
its source in the module docstring."""

MOTOR_PEAK_TORQUE_NM = 10.5
"""Peak torque of one Koala BEAR at its output (Westwood's ``Settings/BRUCE_macros.py``:
``TORQUE_MAX = 10.5``; ``IQ_MAX = 30`` A x 0.35 N m / A). The simulation clamps each joint at
this (sim/robot.py ``TORQUE_LIMIT_NM``); the robot clamps each motor's current."""

LEG_MOTOR_KINDS = ("hip_yaw_motor", "hip_motor_a", "hip_motor_b", "knee_motor", "ankle_motor")
"""The five BEARs of a leg, in the column order of Westwood's ``T_bj`` (motors 1-5)."""
LEG_MOTORS = tuple(f"{k}_{side}" for side in ("r", "l") for k in LEG_MOTOR_KINDS)
"""The ten leg motors, right leg first (as :data:`sim.robot.LEG_JOINTS`)."""

_JOINT_FROM_MOTOR_PER_SIDE: dict[str, dict[str, dict[str, float]]] = {
    # q_joint = sum over motors of coefficient * b_motor: the rows of Westwood's T_bj_r / T_bj_l
    # (BRUCE_KINEMATICS_AOT.py, module docstring), keyed by our joint and motor names.
    "r": {"hip_yaw": {"hip_yaw_motor": -1.0},
          "hip_roll": {"hip_motor_a": 0.5, "hip_motor_b": -0.5},
          "hip_pitch": {"hip_motor_a": -0.5, "hip_motor_b": -0.5},
          "knee_pitch": {"knee_motor": -1.0},
          "ankle_pitch": {"knee_motor": 1.0, "ankle_motor": 1.0}},
    "l": {"hip_yaw": {"hip_yaw_motor": -1.0},
          "hip_roll": {"hip_motor_a": 0.5, "hip_motor_b": -0.5},
          "hip_pitch": {"hip_motor_a": -0.5, "hip_motor_b": -0.5},
          "knee_pitch": {"knee_motor": 1.0},
          "ankle_pitch": {"knee_motor": -1.0, "ankle_motor": -1.0}},
}


def _joint_from_motor() -> np.ndarray:
    """T (10, 10): rows :data:`sim.robot.LEG_JOINTS`, columns :data:`LEG_MOTORS`, q = T b."""
    matrix = np.zeros((len(LEG_JOINTS), len(LEG_MOTORS)))
    for side, rows in _JOINT_FROM_MOTOR_PER_SIDE.items():
        if set(rows) != set(LEG_JOINT_KINDS):
            raise ValueError(f"transmission of side {side!r} must name every joint kind {LEG_JOINT_KINDS}")
        for kind, row in rows.items():
            for motor, coefficient in row.items():
                matrix[LEG_JOINTS.index(f"{kind}_{side}"), LEG_MOTORS.index(f"{motor}_{side}")] = coefficient
    matrix.flags.writeable = False
    return matrix


JOINT_FROM_MOTOR = _joint_from_motor()
"""T: leg joint angles from motor (output-side) angles, q = T b, (10 joints, 10 motors)."""
MOTOR_FROM_JOINT = np.linalg.inv(JOINT_FROM_MOTOR)
MOTOR_FROM_JOINT.flags.writeable = False
"""T^-1: motor angles (and speeds) from joint angles (speeds), b = T^-1 q."""


def _leg_array(name: str, value) -> np.ndarray:
    """``value`` as an array whose last axis is the 10 leg joints; ValueError naming ``name`` otherwise."""
    array = np.asarray(value, dtype=float)
    if array.ndim == 0 or array.shape[-1] != len(LEG_JOINTS):
        raise ValueError(f"{name} must have the {len(LEG_JOINTS)} leg joints (sim.robot.LEG_JOINTS) on its last "
                         f"axis, got shape {array.shape}")
    return array


def motor_torque_nm(tau_joint_nm) -> np.ndarray:
    """Torque of each motor at its output (N m), tau_m = T^T tau: (..., 10 joints) -> (..., 10 motors)."""
    return _leg_array("tau_joint_nm", tau_joint_nm) @ JOINT_FROM_MOTOR


def motor_velocity_radps(qd_joint_radps) -> np.ndarray:
    """Speed of each motor at its output (rad/s), b_dot = T^-1 qd: (..., 10 joints) -> (..., 10 motors)."""
    return _leg_array("qd_joint_radps", qd_joint_radps) @ MOTOR_FROM_JOINT.T


def joint_electrical_power_w(tau_nm, qd_radps, actuator: ActuatorElectrics = BEAR_KOALA) -> np.ndarray:
    """Electrical power (W) as if every joint had its own actuator: tau qd + (R / k_t^2) tau^2,
    elementwise (any shape). The model before the transmission; kept for comparison."""
    tau = np.asarray(tau_nm, dtype=float)
    return tau * np.asarray(qd_radps, dtype=float) + actuator.copper_loss_w_per_nm2 * tau ** 2


def motor_electrical_power_w(tau_joint_nm, qd_joint_radps, actuator: ActuatorElectrics = BEAR_KOALA) -> np.ndarray:
    """Electrical power (W) each motor draws, tau_m b_dot + (R / k_t^2) tau_m^2, from joint
    torques and speeds: (..., 10 joints) -> (..., 10 motors). Negative: that motor generates."""
    return joint_electrical_power_w(motor_torque_nm(tau_joint_nm), motor_velocity_radps(qd_joint_radps), actuator)


def motor_over_limit(tau_joint_nm, limit_nm: float = MOTOR_PEAK_TORQUE_NM) -> np.ndarray:
    """Whether each motor's torque exceeds +-``limit_nm`` (bool, (..., 10 motors)): what the
    robot's per-motor current limit would clip of torques the simulation clamps per joint."""
    return np.abs(motor_torque_nm(tau_joint_nm)) > limit_nm + 1e-9
