"""Changed physics for robustness tests: what the harness simulates, never the controller's model.

A :class:`PhysicsVariation` is applied by :func:`sim.harness.run_episode` to the model it
steps (after the controller has set its actuation mode); the controller keeps planning with
its own nominal model. Its sensor faults (``SensorFaults``: IMU attitude and gyro biases, an
encoder offset) change only what every controller observes. The default instance is the
nominal robot and changes nothing.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from functools import cached_property

import mujoco
import numpy as np

from sim.robot import LEG_JOINTS, RobotIndex
from sim.rotations import compose, quat_from_euler_xyz
from sim.terrain import Terrain

PAPER_NOISE_1SIGMA = {"q_rad": 0.03, "qd_radps": 0.6, "ang_vel_radps": 0.06, "euler_rad": 0.018}
"""Observation noise of the ECO paper's randomization table (Gaussian, 1 sigma); the training
environment's defaults and sensor_noise_scale = 1 both read it."""

INTEGRATORS = {"euler": mujoco.mjtIntegrator.mjINT_EULER, "rk4": mujoco.mjtIntegrator.mjINT_RK4,
               "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT, "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST}


@dataclass(frozen=True)
class PhysicsVariation:
    """Changes to the simulated robot and world (defaults: nominal)."""

    payload_kg: float = 0.0
    """Mass added to the base link (its inertia scaled with its mass) [kg]."""
    com_shift_x_m: float = 0.0
    """Forward shift of the base link's centre of mass [m]."""
    friction: float | None = None
    """Sliding friction coefficient of every foot-floor contact (None: the model's 1.0). The
    floor geom gets a higher priority, so MuJoCo uses its friction instead of the larger of
    the two geoms' values."""
    floor_timeconst_s: float | None = None
    """Contact stiffness as MuJoCo's solref time constant [s] (model: 0.02; larger = softer)."""
    floor_dampratio: float | None = None
    """Contact damping ratio of solref (model: 1; below 1 = bouncier)."""
    motor_strength: float = 1.0
    """Factor on every leg actuator's force (the PD gains in position mode, the torque in torque mode)."""
    torque_limit_factor: float = 1.0
    """Factor on the leg actuators' torque limit (10.5 Nm nominal)."""
    joint_friction_nm: float | None = None
    """Friction loss of the leg joints [Nm] (model: 0.01)."""
    armature_kgm2: float | None = None
    """Armature (reflected rotor inertia) of the leg joints [kg m^2] (model: 0.01)."""
    action_latency_s: float = 0.0
    """Delay between a controller output and the actuators [s] (rounded to physics steps)."""
    sensor_latency_s: float = 0.0
    """Age of the state the controller observes [s] (rounded to physics steps)."""
    sensor_noise_scale: float = 0.0
    """Observation noise as a multiple of PAPER_NOISE_1SIGMA (joint angle, joint velocity,
    gyro; the Euler sigma is added to each quaternion component)."""
    timestep_s: float | None = None
    """Physics time step [s] (None: the harness's 0.001)."""
    integrator: str | None = None
    """MuJoCo integrator: euler (the model's), rk4, implicit or implicitfast."""
    wind_force_x_n: float = 0.0
    """Constant forward force on the base (negative: headwind) [N]."""
    wind_force_y_n: float = 0.0
    """Constant lateral force on the base [N]."""
    gust_amplitude: float = 0.0
    """Gusts: the wind force times (1 + amplitude * sin(2 pi t / gust_period_s))."""
    gust_period_s: float = 2.0
    slope_deg: float = 0.0
    """Terrain pitch: the floor rises along +x (uphill when walking forwards) [deg]."""
    side_slope_deg: float = 0.0
    """Terrain roll: the floor rises along +y (towards the robot's left) [deg]."""
    roughness_m: float = 0.0
    """Terrain: largest |height| of a smooth seeded rough field [m]."""
    roughness_wavelength_m: float = 0.3
    """Terrain: wavelength of the rough field [m]."""
    step_m: float = 0.0
    """Terrain: a step up (negative: down) of this height across the floor [m]."""
    step_distance_m: float = 1.0
    """Terrain: x of the step's edge, ahead of the start [m]."""
    terrain_seed: int = 0
    """Terrain: seed of the rough field."""
    imu_roll_bias_rad: float = 0.0
    """Sensor fault: the IMU's orientation is rolled by this about the base's x axis (a mounting
    or attitude error; what every controller reads as ``base_quat_wxyz``) [rad]."""
    imu_pitch_bias_rad: float = 0.0
    """Sensor fault: the IMU's orientation is pitched by this about the base's y axis [rad]."""
    gyro_bias_x_radps: float = 0.0
    """Sensor fault: constant offset of the gyro's x (roll rate) reading [rad/s]."""
    gyro_bias_y_radps: float = 0.0
    """Sensor fault: constant offset of the gyro's y (pitch rate) reading [rad/s]."""
    gyro_bias_z_radps: float = 0.0
    """Sensor fault: constant offset of the gyro's z (yaw rate) reading [rad/s]."""
    encoder_offset_rad: float = 0.0
    """Sensor fault: the encoder of ``encoder_offset_joint`` reads this much more than the joint's angle [rad]."""
    encoder_offset_joint: str = "knee_pitch_r"
    """The leg joint (``sim.robot.LEG_JOINTS``) whose encoder is offset by ``encoder_offset_rad``."""

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not math.isfinite(v):
                raise ValueError(f"physics variation {f.name} must be finite, got {v}")
        positive = ("motor_strength", "torque_limit_factor", "gust_period_s")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"physics variation {name} must be positive, got {getattr(self, name)}")
        for name in ("friction", "floor_timeconst_s", "floor_dampratio", "timestep_s"):
            v = getattr(self, name)
            if v is not None and not v > 0:
                raise ValueError(f"physics variation {name} must be positive, got {v}")
        for name in ("joint_friction_nm", "armature_kgm2", "action_latency_s", "sensor_latency_s", "sensor_noise_scale"):
            v = getattr(self, name)
            if v is not None and v < 0:
                raise ValueError(f"physics variation {name} must be >= 0, got {v}")
        if self.payload_kg <= -1.0:
            raise ValueError(f"physics variation payload_kg must be > -1 kg, got {self.payload_kg}")
        if self.encoder_offset_joint not in LEG_JOINTS:
            raise ValueError(f"physics variation encoder_offset_joint must be one of {', '.join(LEG_JOINTS)}, "
                             f"got {self.encoder_offset_joint!r}")
        if self.integrator is not None and self.integrator not in INTEGRATORS:
            raise ValueError(f"physics variation integrator must be one of {sorted(INTEGRATORS)}, got {self.integrator!r}")
        self.terrain  # validates the terrain fields

    @cached_property
    def terrain(self) -> Terrain:
        """The floor's shape (compiled into the model: :func:`sim.robot.load_model`); one instance
        per variation, so that its rough field's normalization is computed once."""
        return Terrain(slope_deg=self.slope_deg, side_slope_deg=self.side_slope_deg, roughness_m=self.roughness_m,
                       roughness_wavelength_m=self.roughness_wavelength_m, step_m=self.step_m,
                       step_distance_m=self.step_distance_m, seed=int(self.terrain_seed))

    @property
    def is_nominal(self) -> bool:
        return self == PhysicsVariation()

    def changes(self) -> dict:
        """The fields that differ from nominal (what a result records)."""
        nominal = PhysicsVariation()
        return {k: v for k, v in asdict(self).items() if v != getattr(nominal, k)}

    def external_force_n(self, t_s: float) -> np.ndarray:
        gust = 1.0 + self.gust_amplitude * math.sin(2 * math.pi * t_s / self.gust_period_s)
        return gust * np.array([self.wind_force_x_n, self.wind_force_y_n, 0.0])

    @property
    def has_wind(self) -> bool:
        return bool(self.wind_force_x_n or self.wind_force_y_n)

    @property
    def has_sensor_faults(self) -> bool:
        """Whether the IMU, the gyro or an encoder reads wrong (``SensorFaults``)."""
        return SensorFaults.of(self).active


@dataclass(frozen=True)
class SensorFaults:
    """The systematic sensor errors of a variation, applied by the harness to what every
    controller observes (the simulated physics and the ``privileged`` truth stay as they are)."""

    imu_bias_quat_wxyz: np.ndarray  # (4,) R_true_measured: the measured frame in the true base frame
    gyro_bias_radps: np.ndarray  # (3,) base frame
    encoder_offset_rad: np.ndarray  # (10,) LEG_JOINTS order

    @staticmethod
    def of(v: "PhysicsVariation") -> "SensorFaults":
        offset = np.zeros(len(LEG_JOINTS))
        offset[LEG_JOINTS.index(v.encoder_offset_joint)] = v.encoder_offset_rad
        return SensorFaults(imu_bias_quat_wxyz=quat_from_euler_xyz([v.imu_roll_bias_rad, v.imu_pitch_bias_rad, 0.0]),
                            gyro_bias_radps=np.array([v.gyro_bias_x_radps, v.gyro_bias_y_radps, v.gyro_bias_z_radps]),
                            encoder_offset_rad=offset)

    @property
    def active(self) -> bool:
        return bool(np.any(self.imu_bias_quat_wxyz[1:]) or np.any(self.gyro_bias_radps) or np.any(self.encoder_offset_rad))

    def apply(self, q: np.ndarray, quat_wxyz: np.ndarray, gyro_radps: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(encoders, IMU quaternion, gyro) as the faulty sensors report them."""
        return q + self.encoder_offset_rad, compose(quat_wxyz, self.imu_bias_quat_wxyz), gyro_radps + self.gyro_bias_radps


def parse_variation(text: str) -> tuple[str, list]:
    """``name=v1,v2,...`` -> (field name, values), with a one-line error for anything else."""
    if "=" not in text:
        raise ValueError(f"--vary {text!r}: expected NAME=V1,V2,... (names: {', '.join(variation_names())})")
    name, _, values = text.partition("=")
    name = name.strip()
    if name not in variation_names():
        raise ValueError(f"--vary: unknown physics variation {name!r}; known: {', '.join(variation_names())}")
    parsed = []
    for v in values.split(","):
        v = v.strip()
        if name in STRING_FIELDS:
            parsed.append(v)
        elif v.lower() in ("none", "nominal"):
            parsed.append(None)
        else:
            try:
                parsed.append(float(v))
            except ValueError:
                raise ValueError(f"--vary {name}: {v!r} is not a number") from None
    if not parsed or any(p == "" for p in parsed):
        raise ValueError(f"--vary {name}: give at least one value")
    PhysicsVariation(**{name: parsed[0]})  # validates the first value; the others when built
    return name, parsed


SENSOR_FAULT_FIELDS = frozenset({"imu_roll_bias_rad", "imu_pitch_bias_rad", "gyro_bias_x_radps", "gyro_bias_y_radps",
                                  "gyro_bias_z_radps", "encoder_offset_rad", "encoder_offset_joint"})
"""Variations of what the controller observes, not of the physics (the harness applies them, in any engine)."""
STRING_FIELDS = ("integrator", "encoder_offset_joint")
"""Variations whose values are names, not numbers."""


def variation_names() -> list[str]:
    return [f.name for f in fields(PhysicsVariation)]


def apply_variation(model: mujoco.MjModel, variation: PhysicsVariation, index: RobotIndex | None = None) -> None:
    """Change ``model`` in place (a model whose actuation mode is already set)."""
    v, idx = variation, index or RobotIndex.of(model)
    b = idx.base_body
    if v.payload_kg:
        mass = model.body_mass[b]
        model.body_inertia[b] *= (mass + v.payload_kg) / mass
        model.body_mass[b] = mass + v.payload_kg
    if v.com_shift_x_m:
        model.body_ipos[b, 0] += v.com_shift_x_m
    contact_geoms = [idx.floor_geom, *idx.foot_geoms]
    if v.friction is not None:
        model.geom_friction[contact_geoms, 0] = v.friction
        model.geom_priority[idx.floor_geom] = model.geom_priority[list(idx.foot_geoms)].max() + 1
    if v.floor_timeconst_s is not None:
        model.geom_solref[contact_geoms, 0] = v.floor_timeconst_s
    if v.floor_dampratio is not None:
        model.geom_solref[contact_geoms, 1] = v.floor_dampratio
    act = idx.leg_act
    if v.motor_strength != 1.0:
        model.actuator_gainprm[act, :] *= v.motor_strength
        model.actuator_biasprm[act, :] *= v.motor_strength
    if v.torque_limit_factor != 1.0:
        model.actuator_forcerange[act] *= v.torque_limit_factor
    if v.joint_friction_nm is not None:
        model.dof_frictionloss[idx.leg_dof] = v.joint_friction_nm
    if v.armature_kgm2 is not None:
        model.dof_armature[idx.leg_dof] = v.armature_kgm2
    if v.integrator is not None:
        model.opt.integrator = INTEGRATORS[v.integrator]
    if v.payload_kg or v.com_shift_x_m:
        data = mujoco.MjData(model)
        mujoco.mj_setConst(model, data)  # body_subtreemass and friends follow the new masses
