"""Pinocchio model of BRUCE built from the compiled MuJoCo model: one source of truth.

The kinematic tree, inertias, armature and the four foot contact points are read from
``mujoco.MjModel`` (compiled from ``sim/assets/bruce.xml``), so the whole-body QP and
the simulator cannot drift apart. Pinocchio's joint order equals MuJoCo's.

Conventions that differ between the two and are converted here:
- base quaternion: MuJoCo (w, x, y, z), Pinocchio (x, y, z, w);
- base linear velocity: MuJoCo world frame, Pinocchio base frame. With R the base
  orientation, ``v_mj = T v_pin`` where ``T = blkdiag(R, I)`` (see :func:`velocity_map`).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import pinocchio as pin

from sim.robot import FOOT_POINTS


@dataclass(frozen=True)
class PinRobot:
    model: pin.Model
    foot_frames: tuple[int, ...]  # frame ids, FOOT_POINTS order

    def new_data(self) -> pin.Data:
        return self.model.createData()


def _se3(pos: np.ndarray, quat_wxyz: np.ndarray) -> pin.SE3:
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, quat_wxyz)
    return pin.SE3(rot.reshape(3, 3), np.asarray(pos, dtype=float).copy())


def _inertia(mj: mujoco.MjModel, body: int) -> pin.Inertia:
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, mj.body_iquat[body])
    rot = rot.reshape(3, 3)
    inertia_body = rot @ np.diag(mj.body_inertia[body]) @ rot.T
    return pin.Inertia(float(mj.body_mass[body]), mj.body_ipos[body].copy(), inertia_body)


def build_pinocchio(mj: mujoco.MjModel) -> PinRobot:
    """Pinocchio model with a free-flyer base and one revolute joint per MuJoCo hinge."""
    if mj.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE or mj.jnt_qposadr[0] != 0 or mj.jnt_dofadr[0] != 0:
        raise ValueError("the model's first joint must be the base's free joint (qpos 0..6, qvel 0..5)")
    model = pin.Model()
    model.name = "bruce"
    body_joint = {0: 0}  # mujoco body id -> pinocchio joint id it hangs on
    for body in range(1, mj.nbody):
        parent = int(mj.body_parentid[body])
        njnt = int(mj.body_jntnum[body])
        if njnt != 1:
            raise ValueError(f"body {mj.body(body).name!r} has {njnt} joints; expected exactly 1")
        jnt = int(mj.body_jntadr[body])
        jtype = mj.jnt_type[jnt]
        if jtype == mujoco.mjtJoint.mjJNT_FREE:
            placement = pin.SE3.Identity()
            joint_model = pin.JointModelFreeFlyer()
        elif jtype == mujoco.mjtJoint.mjJNT_HINGE:
            if np.any(mj.jnt_pos[jnt] != 0):
                raise ValueError(f"joint {mj.joint(jnt).name!r}: only joints at the body origin are supported")
            placement = _se3(mj.body_pos[body], mj.body_quat[body])
            joint_model = pin.JointModelRevoluteUnaligned(mj.jnt_axis[jnt].copy())
        else:
            raise ValueError(f"joint {mj.joint(jnt).name!r}: unsupported joint type {jtype}")
        jid = model.addJoint(body_joint[parent], joint_model, placement, mj.joint(jnt).name)
        model.appendBodyToJoint(jid, _inertia(mj, body), pin.SE3.Identity())
        joint_frame = model.addJointFrame(jid, -1)
        model.addBodyFrame(mj.body(body).name, jid, pin.SE3.Identity(), joint_frame)
        body_joint[body] = jid

    armature = np.array(mj.dof_armature, dtype=float)
    model.armature = armature
    model.lowerPositionLimit[7:] = mj.jnt_range[1:, 0]
    model.upperPositionLimit[7:] = mj.jnt_range[1:, 1]

    foot_frames = []
    for name in FOOT_POINTS:
        site = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_SITE, name)
        parent_joint = body_joint[int(mj.site_bodyid[site])]
        frame = pin.Frame(name, parent_joint, _se3(mj.site_pos[site], mj.site_quat[site]), pin.FrameType.OP_FRAME)
        foot_frames.append(model.addFrame(frame))
    return PinRobot(model=model, foot_frames=tuple(foot_frames))


BASE_QUAT_Q = slice(3, 7)
"""The base quaternion in qpos: the free joint is the model's first joint (position, then
quaternion; checked by ``build_pinocchio``), in MuJoCo as in Pinocchio's free flyer."""
BASE_LINVEL_V = slice(0, 3)
"""The base linear velocity in qvel / v (the free joint's first three dofs)."""
BASE_ANGVEL_V = slice(3, 6)
"""The base angular velocity in qvel / v (base frame in both; the free joint's last three dofs)."""
_WXYZ_TO_XYZW = [1, 2, 3, 0]


def q_from_mujoco(qpos: np.ndarray) -> np.ndarray:
    """MuJoCo qpos -> Pinocchio q (base quaternion reordered to x, y, z, w)."""
    q = np.array(qpos, dtype=float, copy=True)
    q[BASE_QUAT_Q] = np.asarray(qpos)[BASE_QUAT_Q][_WXYZ_TO_XYZW]
    return q


def velocity_map(qpos: np.ndarray, nv: int) -> np.ndarray:
    """T with v_mujoco = T v_pinocchio, (nv, nv)."""
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.asarray(qpos[BASE_QUAT_Q], dtype=float))
    t = np.eye(nv)
    t[BASE_LINVEL_V, BASE_LINVEL_V] = rot.reshape(3, 3)
    return t


def v_from_mujoco(qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    """MuJoCo qvel -> Pinocchio v (base linear velocity rotated into the base frame)."""
    v = np.array(qvel, dtype=float, copy=True)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.asarray(qpos[BASE_QUAT_Q], dtype=float))
    v[BASE_LINVEL_V] = rot.reshape(3, 3).T @ np.asarray(qvel)[BASE_LINVEL_V]
    return v
