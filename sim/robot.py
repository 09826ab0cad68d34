"""BRUCE: the one place that defines joint names and order, nominal pose, gains and limits.

Everything else (harness, training environment, Pinocchio model, mirror maps) reads
these constants or looks indices up from the compiled MuJoCo model through
:class:`RobotIndex`; no other module hard-codes a qpos offset.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import mujoco
import numpy as np

if TYPE_CHECKING:
    from sim.terrain import Terrain

MODEL_FILE = Path(__file__).resolve().parent / "assets" / "bruce.xml"

LEG_JOINT_KINDS = ("hip_yaw", "hip_roll", "hip_pitch", "knee_pitch", "ankle_pitch")
LEG_JOINTS = tuple(f"{k}_{side}" for side in ("r", "l") for k in LEG_JOINT_KINDS)
ARM_JOINTS = tuple(
    f"{k}_{side}" for side in ("r", "l") for k in ("shoulder_pitch", "shoulder_roll", "elbow_pitch")
)
FOOT_POINTS = ("toe_r", "heel_r", "toe_l", "heel_l")
"""Contact spheres (geoms and sites share these names), right foot first."""

# Nominal standing pose per leg (ECO authors' code: hip pitch 0.39, knee -0.64, ankle 0.30).
_NOMINAL_PER_LEG = {"hip_yaw": 0.0, "hip_roll": 0.0, "hip_pitch": 0.39, "knee_pitch": -0.64, "ankle_pitch": 0.30}
NOMINAL_LEG_Q = np.array([_NOMINAL_PER_LEG[k] for _ in ("r", "l") for k in LEG_JOINT_KINDS])
# Arms hang beside the torso (roll about +x on both sides, so the signs are opposite).
NOMINAL_ARM_Q = np.array([0.0, 1.3, 0.0, 0.0, -1.3, 0.0])

# Paper, "Robot Platform": Kp = diag(7, 10, 7, 10, 1.5), Kd = diag(0.2, 0.4, 0.2, 0.4, 0.08)
# for hip yaw, hip pitch, hip roll, knee pitch, ankle pitch; reordered to LEG_JOINT_KINDS.
_KP_PER_LEG = {"hip_yaw": 7.0, "hip_roll": 7.0, "hip_pitch": 10.0, "knee_pitch": 10.0, "ankle_pitch": 1.5}
_KD_PER_LEG = {"hip_yaw": 0.2, "hip_roll": 0.2, "hip_pitch": 0.4, "knee_pitch": 0.4, "ankle_pitch": 0.08}
KP_LEG = np.array([_KP_PER_LEG[k] for _ in ("r", "l") for k in LEG_JOINT_KINDS])
KD_LEG = np.array([_KD_PER_LEG[k] for _ in ("r", "l") for k in LEG_JOINT_KINDS])
TORQUE_LIMIT_NM = 10.5
"""Peak torque of BRUCE's leg actuators (paper); the model's forcerange clamps at this."""

NOMINAL_BASE_HEIGHT_M = 0.4512
"""Base-link height with the nominal leg pose and flat feet on the floor (see nominal_qpos)."""


def model_path() -> Path:
    """Path of the project's BRUCE MJCF."""
    return MODEL_FILE


def load_model(timestep_s: float = 0.001, without_sensors: tuple[str, ...] = (), terrain: "Terrain | None" = None) -> mujoco.MjModel:
    """Compile the BRUCE model, with the physics timestep (default 1 kHz).

    ``without_sensors``: names of sensors left out (the dynamics are the same; a caller that
    reads none of them saves their cost at every step, e.g. the accelerometer's extra pass).
    ``terrain``: the floor's shape (:mod:`sim.terrain`; None or flat: the level floor)."""
    if not timestep_s > 0:
        raise ValueError(f"timestep_s must be positive, got {timestep_s}")
    if without_sensors or (terrain is not None and not terrain.is_flat):
        spec = mujoco.MjSpec.from_file(str(MODEL_FILE))
        unknown = set(without_sensors) - {sensor.name for sensor in spec.sensors}
        if unknown:
            raise KeyError(f"no sensor named {', '.join(sorted(unknown))} in {MODEL_FILE.name}")
        for sensor in [x for x in spec.sensors if x.name in without_sensors]:
            spec.delete(sensor)
        if terrain is not None:
            from sim.terrain import apply_terrain

            apply_terrain(spec, terrain)
        model = spec.compile()
    else:
        model = mujoco.MjModel.from_xml_path(str(MODEL_FILE))
    model.opt.timestep = timestep_s
    return model


@dataclass(frozen=True)
class RobotIndex:
    """Index arrays into qpos / qvel / ctrl / sensordata, looked up once from the model."""

    leg_qpos: np.ndarray  # (10,)
    leg_dof: np.ndarray  # (10,)
    arm_qpos: np.ndarray  # (6,)
    leg_act: np.ndarray  # (10,)
    arm_act: np.ndarray  # (6,)
    foot_geoms: np.ndarray  # (4,) in FOOT_POINTS order
    foot_sites: np.ndarray  # (4,)
    floor_geom: int
    base_body: int
    sens_quat: slice | None  # None: compiled without it (load_model)
    sens_gyro: slice | None
    sens_acc: slice | None
    sens_pos: slice | None
    sens_linvel: slice | None
    sens_tau: slice
    sens_qd: slice
    sens_touch: slice
    sens_foot_pos: slice  # (12,) world positions of the 4 foot points
    sens_foot_vel: slice  # (12,) world linear velocities of the 4 foot points
    sens_floor_contact: slice  # (9,) contact counts floor vs non-foot links
    sens_self_contact: slice  # (1,) contact count right leg vs left leg
    base_pos: slice  # qpos of the base's free joint: world position (3,)
    base_quat: slice  # qpos: orientation, w x y z (4,)
    base_linvel: slice  # qvel: world linear velocity (3,)
    base_angvel: slice  # qvel: angular velocity in the base frame (3,)

    @staticmethod
    def of(model: mujoco.MjModel) -> "RobotIndex":
        def jid(name):
            return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)

        def aid(name):
            return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)

        def sensor_slice(first: str, count: int, optional: bool = False) -> slice | None:
            """``optional``: None if the model was compiled without the sensor (load_model)."""
            sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, first)
            if sid < 0:
                if optional:
                    return None
                raise KeyError(f"sensor {first!r} not in model")
            adr = int(model.sensor_adr[sid])
            width = int(sum(model.sensor_dim[sid : sid + count]))
            return slice(adr, adr + width)

        base_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "base_link")
        free = int(model.body_jntadr[base_body])
        if model.jnt_type[free] != mujoco.mjtJoint.mjJNT_FREE:
            raise KeyError("base_link has no free joint")
        qa, da = int(model.jnt_qposadr[free]), int(model.jnt_dofadr[free])
        foot_geoms = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in FOOT_POINTS])
        floor_geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        return RobotIndex(
            leg_qpos=np.array([model.jnt_qposadr[jid(n)] for n in LEG_JOINTS]),
            leg_dof=np.array([model.jnt_dofadr[jid(n)] for n in LEG_JOINTS]),
            arm_qpos=np.array([model.jnt_qposadr[jid(n)] for n in ARM_JOINTS]),
            leg_act=np.array([aid(n) for n in LEG_JOINTS]),
            arm_act=np.array([aid(n) for n in ARM_JOINTS]),
            foot_geoms=foot_geoms,
            foot_sites=np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, n) for n in FOOT_POINTS]),
            floor_geom=floor_geom,
            base_body=base_body,
            base_pos=slice(qa, qa + 3),
            base_quat=slice(qa + 3, qa + 7),
            base_linvel=slice(da, da + 3),
            base_angvel=slice(da + 3, da + 6),
            sens_quat=sensor_slice("base_quat", 1, optional=True),
            sens_gyro=sensor_slice("base_gyro", 1, optional=True),
            sens_acc=sensor_slice("base_acc", 1, optional=True),
            sens_pos=sensor_slice("base_pos", 1, optional=True),
            sens_linvel=sensor_slice("base_linvel", 1, optional=True),
            sens_tau=sensor_slice("tau_hip_yaw_r", 10),
            sens_qd=sensor_slice("qd_hip_yaw_r", 10),
            sens_touch=sensor_slice("touch_toe_r", 4),
            sens_foot_pos=sensor_slice("pos_toe_r", 4),
            sens_foot_vel=sensor_slice("vel_toe_r", 4),
            sens_floor_contact=sensor_slice("floor_torso", 9),
            sens_self_contact=sensor_slice("legs_touch", 1),
        )


def set_leg_actuation(
    model: mujoco.MjModel,
    mode: str,
    kp: np.ndarray | None = None,
    kd: np.ndarray | None = None,
    index: RobotIndex | None = None,
) -> None:
    """Configure the 10 leg actuators in place.

    mode "torque": ctrl is the joint torque (Nm). mode "position": ctrl is q_des and the
    actuator applies tau = kp (q_des - q) - kd qdot (defaults: the paper's gains). In both
    modes the actuator forcerange clamps tau at +-TORQUE_LIMIT_NM, at every physics step.
    kp / kd may be (10,) arrays (per joint) for gain randomization.
    """
    index = index or RobotIndex.of(model)
    act = index.leg_act
    model.actuator_gainprm[act, :] = 0.0
    model.actuator_biasprm[act, :] = 0.0
    if mode == "torque":
        model.actuator_gainprm[act, 0] = 1.0
    elif mode == "position":
        kp = KP_LEG if kp is None else np.asarray(kp, dtype=float)
        kd = KD_LEG if kd is None else np.asarray(kd, dtype=float)
        model.actuator_gainprm[act, 0] = kp
        model.actuator_biasprm[act, 1] = -kp
        model.actuator_biasprm[act, 2] = -kd
    else:
        raise ValueError(f"unknown actuation mode {mode!r}; use 'torque' or 'position'")


def nominal_qpos(model: mujoco.MjModel, index: RobotIndex | None = None) -> np.ndarray:
    """qpos of the nominal standing pose, base upright at NOMINAL_BASE_HEIGHT_M, x = y = 0."""
    index = index or RobotIndex.of(model)
    qpos = model.qpos0.copy()
    qpos[index.base_pos] = (0.0, 0.0, NOMINAL_BASE_HEIGHT_M)
    qpos[index.base_quat] = (1.0, 0.0, 0.0, 0.0)
    qpos[index.leg_qpos] = NOMINAL_LEG_Q
    qpos[index.arm_qpos] = NOMINAL_ARM_Q
    return qpos


def reset_to_nominal(model: mujoco.MjModel, data: mujoco.MjData, index: RobotIndex | None = None) -> None:
    """Put the robot in the nominal pose at rest, arm servos and leg PD targets at nominal."""
    index = index or RobotIndex.of(model)
    mujoco.mj_resetData(model, data)
    data.qpos[:] = nominal_qpos(model, index)
    data.ctrl[index.arm_act] = NOMINAL_ARM_Q
    data.ctrl[index.leg_act] = NOMINAL_LEG_Q
    mujoco.mj_forward(model, data)


def stand_on(model: mujoco.MjModel, data: mujoco.MjData, index: "RobotIndex", terrain: "Terrain", iterations: int = 8) -> None:
    """Put a robot standing in a pose on a level floor (``data``, kinematics computed) onto the
    terrain: the base rises by the mean ground height under the feet, and each leg's hip pitch,
    knee and ankle bring its toe and heel onto the ground (x of the toe kept), so that no foot
    starts in the air or in the ground. ``index``: the model's :class:`RobotIndex`."""
    if terrain.is_flat:
        return
    sites = index.foot_sites  # toe_r, heel_r, toe_l, heel_l
    above_floor = data.site_xpos[sites, 2].copy()  # each point's height over the level floor
    ground = lambda: terrain.height_m(data.site_xpos[sites, 0], data.site_xpos[sites, 1])
    data.qpos[index.base_pos.start + 2] += ground().mean()
    mujoco.mj_forward(model, data)
    toe_x = data.site_xpos[sites, 0].copy()
    kinds = [LEG_JOINT_KINDS.index(k) for k in ("hip_pitch", "knee_pitch", "ankle_pitch")]
    jac = np.zeros((3, model.nv))
    for leg in range(2):
        toe, heel = 2 * leg, 2 * leg + 1
        joints = np.array(kinds) + leg * len(LEG_JOINT_KINDS)
        dofs, qadr = index.leg_dof[joints], index.leg_qpos[joints]
        for _ in range(iterations):
            error = np.array([toe_x[toe] - data.site_xpos[sites[toe], 0],
                              *(ground()[[toe, heel]] + above_floor[[toe, heel]] - data.site_xpos[sites[[toe, heel]], 2])])
            rows = []
            for k, axis in ((toe, 0), (toe, 2), (heel, 2)):
                mujoco.mj_jacSite(model, data, jac, None, int(sites[k]))
                rows.append(jac[axis, dofs].copy())
            data.qpos[qadr] += np.linalg.solve(np.array(rows), error)
            mujoco.mj_forward(model, data)
