import mujoco
import numpy as np
import pytest

from sim.robot import (
    ARM_JOINTS, KD_LEG, KP_LEG, LEG_JOINTS, NOMINAL_BASE_HEIGHT_M, NOMINAL_LEG_Q, TORQUE_LIMIT_NM,
    RobotIndex, load_model, model_path, nominal_qpos, set_leg_actuation,
)


@pytest.fixture(scope="module")
def model():
    return load_model()


def test_model_file_and_structure(model):
    assert model_path().exists()
    assert model.opt.timestep == pytest.approx(0.001)
    assert model.njnt == 17 and model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    names = [model.joint(j).name for j in range(1, model.njnt)]
    assert set(names) == set(LEG_JOINTS) | set(ARM_JOINTS)
    # the sum of the link masses of the BRUCE-OP public robot description
    assert model.body_subtreemass[0] == pytest.approx(4.646, abs=2e-3)


def test_leg_torque_limits_and_joint_properties(model):
    idx = RobotIndex.of(model)
    assert np.allclose(model.actuator_forcerange[idx.leg_act], [-TORQUE_LIMIT_NM, TORQUE_LIMIT_NM])
    assert model.actuator_forcelimited[idx.leg_act].all()
    assert np.allclose(model.dof_damping[idx.leg_dof], 0.01)
    assert np.allclose(model.dof_armature[idx.leg_dof], 0.01)
    assert np.allclose(model.dof_frictionloss[idx.leg_dof], 0.01)


def test_nominal_pose_stands_on_the_feet(model):
    data = mujoco.MjData(model)
    idx = RobotIndex.of(model)
    data.qpos[:] = nominal_qpos(model)
    mujoco.mj_kinematics(model, data)
    lowest = data.site_xpos[idx.foot_sites][:, 2].min() - model.geom_size[idx.foot_geoms[0], 0]
    assert abs(lowest) < 1e-3
    assert data.qpos[2] == NOMINAL_BASE_HEIGHT_M
    # both feet at the same height and mirror images across the sagittal plane
    feet = data.site_xpos[idx.foot_sites]
    assert np.allclose(feet[0:2, [0, 2]], feet[2:4, [0, 2]], atol=1e-9)
    assert np.allclose(feet[0:2, 1], -feet[2:4, 1], atol=1e-9)


@pytest.mark.parametrize("mode", ["position", "torque"])
def test_actuators_apply_pd_law_and_clamp(model, mode):
    m = load_model()
    idx = RobotIndex.of(m)
    set_leg_actuation(m, mode, index=idx)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(1)
    d.qpos[:] = nominal_qpos(m)
    d.qpos[idx.leg_qpos] += rng.uniform(-0.2, 0.2, 10)
    d.qvel[idx.leg_dof] = rng.uniform(-3, 3, 10)
    ctrl = rng.uniform(-12, 12, 10) if mode == "torque" else NOMINAL_LEG_Q + rng.uniform(-1.5, 1.5, 10)
    d.ctrl[idx.leg_act] = ctrl
    mujoco.mj_forward(m, d)
    q, qd = d.qpos[idx.leg_qpos], d.qvel[idx.leg_dof]
    expected = ctrl if mode == "torque" else KP_LEG * (ctrl - q) - KD_LEG * qd
    expected = np.clip(expected, -TORQUE_LIMIT_NM, TORQUE_LIMIT_NM)
    assert np.allclose(d.actuator_force[idx.leg_act], expected, atol=1e-12)
    assert np.allclose(d.sensordata[idx.sens_tau], expected, atol=1e-12)
    assert np.allclose(d.sensordata[idx.sens_qd], qd)


def test_unknown_actuation_mode(model):
    with pytest.raises(ValueError, match="unknown actuation mode"):
        set_leg_actuation(load_model(), "velocity")
