import copy
import warnings

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from controllers.wbc.balance import WbcBalanceController, arm_servo_torque
from controllers.wbc.qp import N_POINTS, WbcConfig, WholeBodyQP
from sim.harness import EpisodeConfig, run_episode
from sim.pinocchio_model import build_pinocchio, q_from_mujoco, velocity_map
from sim.robot import TORQUE_LIMIT_NM, RobotIndex, load_model, nominal_qpos

warnings.filterwarnings("ignore")


@pytest.fixture(scope="module")
def setup():
    mj = load_model()
    idx = RobotIndex.of(mj)
    return mj, idx, build_pinocchio(mj)


def random_state(mj, idx, rng):
    qpos = nominal_qpos(mj, idx)
    qpos[idx.leg_qpos] += rng.uniform(-0.05, 0.05, 10)
    v = np.zeros(mj.nv)
    v[idx.leg_dof] = rng.uniform(-0.5, 0.5, 10)
    v[:6] = rng.uniform(-0.1, 0.1, 6)
    return qpos, v


@pytest.mark.parametrize("solver", ["osqp", "proxqp"])
def test_solution_satisfies_dynamics_and_bounds(setup, solver):
    mj, idx, robot = setup
    qp = WholeBodyQP(robot, idx.leg_dof, WbcConfig(solver=solver), joint_damping=mj.dof_damping.copy())
    rng = np.random.default_rng(0)
    solved = 0
    for _ in range(10):
        qpos, v = random_state(mj, idx, rng)
        q = q_from_mujoco(qpos)
        qp.update(q, v)
        tasks = [qp.com_task(rng.normal(0, 0.5, 3), 100.0), qp.posture_task(idx.leg_dof, rng.normal(0, 1, 10), 0.1)]
        tau_ext = arm_servo_torque(mj, idx, qpos, v, np.zeros(mj.nu))
        stance = np.ones(N_POINTS, dtype=bool)
        sol = qp.solve(qp.build(tasks, stance, tau_ext), tau_ext)
        if not sol.ok:
            continue
        solved += 1
        tau = np.zeros(mj.nv)
        tau[6:] = sol.tau
        jc_t = np.concatenate([qp.J_points[k].T for k in range(N_POINTS)], axis=1)
        residual = qp.M @ sol.qdd + qp.h - jc_t @ sol.forces.reshape(-1) - tau - tau_ext
        passive = np.setdiff1d(np.arange(mj.nv), idx.leg_dof)
        tau_passive_residual = residual[passive]
        assert np.abs(tau_passive_residual).max() < 1e-6
        assert np.abs(sol.tau[idx.leg_dof - 6]).max() <= TORQUE_LIMIT_NM + 1e-6
        f = sol.forces
        assert (f[:, 2] >= -1e-6).all()
        assert (np.abs(f[:, :2]) <= 0.5 * f[:, 2:3] + 1e-6).all()
        for k in range(N_POINTS):  # the toe of each foot is held exactly
            if k % 2 == 0:
                assert np.allclose(qp.J_points[k] @ sol.qdd + qp.Jdot_v_points[k], 0.0, atol=1e-6)
    assert solved >= 8


def test_solution_satisfies_mujocos_own_inverse_dynamics(setup):
    """MuJoCo's mj_inverse of the QP's accelerations gives the QP's torques plus its contact forces
    (applied at MuJoCo's foot sites, through MuJoCo's Jacobians); the arms get their servo torque."""
    mj, idx, robot = setup
    model = copy.copy(mj)
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT  # the QP's forces stand in for the contacts
    data = mujoco.MjData(model)
    qp = WholeBodyQP(robot, idx.leg_dof, WbcConfig(), joint_damping=mj.dof_damping.copy())
    rng = np.random.default_rng(4)
    passive = np.setdiff1d(np.arange(mj.nv), idx.leg_dof)
    arm_dof = np.setdiff1d(passive, np.arange(6))
    checked = 0
    for _ in range(8):
        qpos, v = random_state(mj, idx, rng)
        v[:3] = 0.0  # no base translation: MuJoCo's qacc is then T qdd exactly (no dT/dt v term)
        qp.update(q_from_mujoco(qpos), v)
        tasks = [qp.com_task(rng.normal(0, 0.5, 3), 100.0), qp.posture_task(idx.leg_dof, rng.normal(0, 1, 10), 0.1)]
        t = velocity_map(qpos, mj.nv)
        tau_ext = arm_servo_torque(mj, idx, qpos, t @ v, np.zeros(mj.nu))
        sol = qp.solve(qp.build(tasks, np.ones(N_POINTS, dtype=bool), tau_ext), tau_ext)
        if not sol.ok:
            continue
        data.qpos[:], data.qvel[:], data.qacc[:] = qpos, t @ v, t @ sol.qdd
        mujoco.mj_inverse(model, data)
        expected = tau_ext.copy()
        expected[6:] += sol.tau
        jac = np.zeros((3, mj.nv))
        for site, force in zip(idx.foot_sites, sol.forces):
            mujoco.mj_jacSite(model, data, jac, None, site)
            expected += jac.T @ force
        assert np.allclose(data.qfrc_inverse, expected, atol=1e-6, rtol=1e-6)
        assert np.allclose(sol.tau[arm_dof - 6], 0.0)  # the QP does not drive the arms ...
        assert np.allclose(data.qfrc_inverse[arm_dof], tau_ext[arm_dof], atol=1e-6)  # ... their servos do
        assert np.abs(sol.tau).max() > 0.1  # the legs carry the robot: a real check, not zeros
        checked += 1
    assert checked >= 6


def test_task_jacobians_match_finite_differences(setup):
    mj, idx, robot = setup
    qp = WholeBodyQP(robot, idx.leg_dof)
    rng = np.random.default_rng(1)
    qpos, _ = random_state(mj, idx, rng)
    q = q_from_mujoco(qpos)
    qp.update(q, np.zeros(mj.nv))
    eps = 1e-7
    jac_com = np.zeros((3, mj.nv))
    jac_pts = np.zeros((N_POINTS, 3, mj.nv))
    data = robot.new_data()
    for i in range(mj.nv):
        dv = np.zeros(mj.nv)
        dv[i] = eps
        qp_plus, qp_minus = pin.integrate(robot.model, q, dv), pin.integrate(robot.model, q, -dv)
        c_plus = pin.centerOfMass(robot.model, data, qp_plus)
        pin.framesForwardKinematics(robot.model, data, qp_plus)
        p_plus = np.stack([data.oMf[f].translation.copy() for f in robot.foot_frames])
        c_minus = pin.centerOfMass(robot.model, data, qp_minus)
        pin.framesForwardKinematics(robot.model, data, qp_minus)
        p_minus = np.stack([data.oMf[f].translation.copy() for f in robot.foot_frames])
        jac_com[:, i] = (c_plus - c_minus) / (2 * eps)
        jac_pts[:, :, i] = (p_plus - p_minus) / (2 * eps)
    assert np.allclose(qp.com_task(np.zeros(3), 1.0).A[:, : mj.nv], jac_com, atol=1e-6)
    for k in range(N_POINTS):
        assert np.allclose(qp.point_task(k, np.zeros(3), 1.0).A[:, : mj.nv], jac_pts[k], atol=1e-6)


def test_infeasible_qp_takes_the_fallback_path():
    controller = WbcBalanceController()
    controller.qp.cfg = WbcConfig(max_normal_force_n=-1.0)  # empty force bounds: no solution exists
    result = run_episode(controller, EpisodeConfig(duration_s=0.05))
    assert not result.failed
    diag = result.diagnostics
    assert diag["qp_failures"] == diag["qp_solves"] > 0


def test_wbc_balance_stands():
    result = run_episode(WbcBalanceController(), EpisodeConfig(duration_s=1.5))
    assert not result.fell and not result.failed
    assert result.diagnostics["qp_failures"] == 0
    assert abs(result.record.base_pos[-1, 2] - 0.45) < 0.02
