"""Pinocchio (built from the MJCF) and MuJoCo agree on M(q), CoM and foot Jacobians."""

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from sim.pinocchio_model import build_pinocchio, q_from_mujoco, v_from_mujoco, velocity_map
from sim.robot import RobotIndex, load_model, nominal_qpos


def rel_err(a, b):
    return np.abs(a - b).max() / max(np.abs(b).max(), 1e-12)


@pytest.fixture(scope="module")
def setup():
    mj = load_model()
    robot = build_pinocchio(mj)
    return mj, mujoco.MjData(mj), robot, robot.new_data(), RobotIndex.of(mj)


def random_qpos(mj, rng):
    q = nominal_qpos(mj)
    q[0:3] += rng.uniform(-0.5, 0.5, 3)
    quat = rng.normal(size=4)
    q[3:7] = quat / np.linalg.norm(quat)
    lo, hi = mj.jnt_range[1:, 0], mj.jnt_range[1:, 1]
    q[7:] = rng.uniform(lo, hi)
    return q


def test_twenty_random_configurations(setup):
    mj, d, robot, pd, idx = setup
    rng = np.random.default_rng(0)
    for _ in range(20):
        qpos = random_qpos(mj, rng)
        d.qpos[:] = qpos
        mujoco.mj_forward(mj, d)
        q = q_from_mujoco(qpos)
        t = velocity_map(qpos, mj.nv)

        m_mj = np.zeros((mj.nv, mj.nv))
        mujoco.mj_fullM(mj, d, m_mj)
        m_pin = pin.crba(robot.model, pd, q)
        m_pin = np.triu(m_pin) + np.triu(m_pin, 1).T
        assert rel_err(m_pin, t.T @ m_mj @ t) < 1e-6

        assert rel_err(pin.centerOfMass(robot.model, pd, q), d.subtree_com[0]) < 1e-6

        pin.computeJointJacobians(robot.model, pd, q)
        pin.updateFramePlacements(robot.model, pd)
        for site, frame in zip(idx.foot_sites, robot.foot_frames):
            jac_mj = np.zeros((3, mj.nv))
            mujoco.mj_jacSite(mj, d, jac_mj, None, site)
            jac_pin = pin.getFrameJacobian(robot.model, pd, frame, pin.LOCAL_WORLD_ALIGNED)[:3]
            assert rel_err(jac_pin, jac_mj @ t) < 1e-6
            assert np.allclose(pd.oMf[frame].translation, d.site_xpos[site], atol=1e-9)


def test_velocity_conversion_preserves_foot_velocity(setup):
    mj, d, robot, pd, idx = setup
    rng = np.random.default_rng(3)
    qpos = random_qpos(mj, rng)
    qvel = rng.normal(size=mj.nv)
    d.qpos[:], d.qvel[:] = qpos, qvel
    mujoco.mj_forward(mj, d)
    q, v = q_from_mujoco(qpos), v_from_mujoco(qpos, qvel)
    pin.forwardKinematics(robot.model, pd, q, v)
    pin.updateFramePlacements(robot.model, pd)
    vel6 = np.zeros(6)
    for site, frame in zip(idx.foot_sites, robot.foot_frames):
        mujoco.mj_objectVelocity(mj, d, mujoco.mjtObj.mjOBJ_SITE, site, vel6, 0)
        v_pin = pin.getFrameVelocity(robot.model, pd, frame, pin.LOCAL_WORLD_ALIGNED).linear
        assert np.allclose(v_pin, vel6[3:], atol=1e-9)
