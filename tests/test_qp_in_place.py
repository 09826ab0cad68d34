"""The fast QP paths solve the same problems as before: the whole-body QP's fixed-row assembly
against the per-tick ``qpsolvers`` assembly it replaced, the persistent OSQP / ProxQP workspaces
against fresh solves, their copies against the originals, the footstep planner and the
centroidal MPC in place against their fresh solves."""

import copy
import math
import warnings

import numpy as np
import pytest
import qpsolvers

from controllers.mpc.centroidal import CentroidalMpcController
from controllers.mpc.dcm import FootstepPlanner, StepConfig, plan_footsteps
from controllers.wbc.balance import arm_servo_torque
from controllers.wbc.qp import N_POINTS, WbcConfig, WholeBodyQP, contact_friction
from sim.harness import EpisodeConfig, VelocityCommand, run_episode
from sim.pinocchio_model import build_pinocchio, q_from_mujoco
from sim.physics import PhysicsVariation, apply_variation
from sim.robot import TORQUE_LIMIT_NM, RobotIndex, load_model, nominal_qpos

warnings.filterwarnings("ignore")


def reference_problem(qp: WholeBodyQP, tasks, stance, tau_ext) -> qpsolvers.Problem:
    """The whole-body QP as ``WholeBodyQP.build`` assembled it before the fixed-row form
    (commit d453755): task by task, an inequality per bound side, equalities per stance point."""
    nv, nx, cfg = qp.nv, qp.nx, qp.cfg
    P, c = np.zeros((nx, nx)), np.zeros(nx)
    for t in tasks:
        P += t.weight * t.A.T @ t.A
        c -= t.weight * t.A.T @ t.b
    P[nv:, nv:] += cfg.force_regularization * np.eye(3 * N_POINTS)
    P += 1e-9 * np.eye(nx)
    Jc_T = np.concatenate([qp.J_points[k].T for k in range(N_POINTS)], axis=1)
    dyn = np.concatenate([qp.M, -Jc_T], axis=1)
    rhs = tau_ext - qp.h
    legs = qp.leg_dofs
    passive = np.setdiff1d(np.arange(nv), legs)
    A_eq, b_eq = [dyn[passive]], [rhs[passive]]
    for k in np.flatnonzero(stance):
        partner = k - 1 if k % 2 else k + 1
        rows = np.eye(3)
        if k % 2 and stance[partner]:
            line = qp.p_points[partner] - qp.p_points[k]
            line /= np.linalg.norm(line)
            rows = np.linalg.svd(np.eye(3) - np.outer(line, line))[0][:, :2].T
        row = np.zeros((len(rows), nx))
        row[:, :nv] = rows @ qp.J_points[k]
        A_eq.append(row)
        b_eq.append(-rows @ qp.Jdot_v_points[k])
    G, h = [dyn[legs], -dyn[legs]], [TORQUE_LIMIT_NM + rhs[legs], TORQUE_LIMIT_NM - rhs[legs]]
    for k in range(N_POINTS):
        fx, fy, fz = nv + 3 * k, nv + 3 * k + 1, nv + 3 * k + 2
        for axis in (fx, fy):
            for sign in (1.0, -1.0):
                row = np.zeros(nx)
                row[axis], row[fz] = sign, -cfg.friction
                G.append(row[None])
                h.append(np.zeros(1))
    lb, ub = np.full(nx, -np.inf), np.full(nx, np.inf)
    for k in range(N_POINTS):
        if stance[k]:
            lb[nv + 3 * k + 2], ub[nv + 3 * k + 2] = 0.0, cfg.max_normal_force_n
        else:
            lb[nv + 3 * k: nv + 3 * k + 3] = ub[nv + 3 * k: nv + 3 * k + 3] = 0.0
    return qpsolvers.Problem(P, c, np.concatenate(G), np.concatenate(h), np.concatenate(A_eq), np.concatenate(b_eq), lb, ub)


@pytest.fixture(scope="module")
def robot():
    mj = load_model()
    idx = RobotIndex.of(mj)
    return mj, idx, build_pinocchio(mj)


def walking_like_qps(robot, qp: WholeBodyQP, n: int, seed: int = 0):
    """(tasks, stance, tau_ext) at n random states near the nominal pose: double support, either
    single support, toe only; ``qp`` is updated to each state before it is yielded."""
    mj, idx, _ = robot
    rng = np.random.default_rng(seed)
    stances = [np.ones(4, bool), np.array([1, 1, 0, 0], bool), np.array([0, 0, 1, 1], bool), np.array([1, 0, 1, 1], bool)]
    for i in range(n):
        qpos = nominal_qpos(mj, idx)
        qpos[idx.leg_qpos] += rng.uniform(-0.05, 0.05, 10)
        v = np.zeros(mj.nv)
        v[idx.leg_dof] = rng.uniform(-0.5, 0.5, 10)
        v[:6] = rng.uniform(-0.1, 0.1, 6)
        qp.update(q_from_mujoco(qpos), v)
        stance = stances[i % len(stances)]
        tasks = [qp.com_task(rng.normal(0, 0.5, 3), 300.0), qp.upright_task(100.0, 20.0, 10.0),
                 qp.posture_task(idx.leg_dof, rng.normal(0, 1, 10), 0.05),
                 qp.force_task(rng.normal(0, 2, (4, 3)) + [0, 0, 12], stance, 1e-3)]
        tasks += [qp.point_task(k, rng.normal(0, 1, 3), 10.0) for k in np.flatnonzero(~stance)]
        yield tasks, stance, arm_servo_torque(mj, idx, qpos, v, np.zeros(mj.nu))


def test_fixed_row_assembly_is_the_reference_qp(robot):
    """Same cost (to rounding) and the same solution as the reference assembly, both solved
    tightly by the same solver (the stance rows of a heel span the same plane, by another basis)."""
    mj, idx, pin_robot = robot
    qp = WholeBodyQP(pin_robot, idx.leg_dof, WbcConfig(), joint_damping=mj.dof_damping.copy())
    for tasks, stance, tau_ext in walking_like_qps(robot, qp, 12):
        ref, new = reference_problem(qp, tasks, stance, tau_ext), qp.build(tasks, stance, tau_ext)
        assert np.allclose(new.P, ref.P, rtol=1e-12, atol=1e-12 * np.abs(ref.P).max())
        assert np.allclose(new.q, ref.q, rtol=1e-12, atol=1e-12 * np.abs(ref.q).max())
        x_ref = qpsolvers.solve_problem(ref, solver="proxqp", eps_abs=1e-10, eps_rel=0.0).x
        x_new = qpsolvers.solve_problem(new, solver="proxqp", eps_abs=1e-10, eps_rel=0.0).x
        assert np.abs(x_new - x_ref).max() < 1e-7 * (1.0 + np.abs(x_ref).max())


@pytest.mark.parametrize("solver, tol", [("osqp", 1e-2), ("proxqp", 1e-3)])
def test_in_place_solves_equal_fresh_solves(robot, solver, tol):
    """A persistent, warm-started workspace gives the fresh ``qpsolvers`` solution of each QP to the
    solver's tolerance (torques within tol Nm, net contact force within 10 tol N, cost to 1e-5),
    through a sequence of different QPs. The split of a foot's force between toe and heel along
    the foot is barely determined (only the force regularization prices it): within 0.2 N."""
    mj, idx, pin_robot = robot
    fast = WholeBodyQP(pin_robot, idx.leg_dof, WbcConfig(solver=solver), joint_damping=mj.dof_damping.copy())
    fresh = WholeBodyQP(pin_robot, idx.leg_dof, WbcConfig(solver=solver, in_place=False), joint_damping=mj.dof_damping.copy())
    assert fast._in_place is not None and fresh._in_place is None
    solved = 0
    for (tasks, stance, tau_ext), _ in zip(walking_like_qps(robot, fast, 16), walking_like_qps(robot, fresh, 16)):
        a, b = fast.solve_tasks(tasks, stance, tau_ext), fresh.solve_tasks(tasks, stance, tau_ext)
        assert a.ok == b.ok
        if a.ok:
            solved += 1
            problem = fresh.build(tasks, stance, tau_ext)
            cost = [0.5 * x @ problem.P @ x + problem.q @ x for x in (np.r_[s.qdd, s.forces.ravel()] for s in (a, b))]
            assert abs(cost[0] - cost[1]) < 1e-5 * (1.0 + abs(cost[1]))
            assert np.abs(a.tau - b.tau).max() < tol
            assert np.abs(a.forces.sum(0) - b.forces.sum(0)).max() < 10 * tol
            assert np.abs(a.forces - b.forces).max() < 0.2
    assert solved >= 12


@pytest.mark.parametrize("solver", ["osqp", "proxqp"])
def test_a_copied_workspace_solves_like_the_original(robot, solver):
    """A deep copy (a push sweep's snapshot) sets up its own workspace warm-started from the
    original's last solution, and two copies of one state solve the next QP alike."""
    mj, idx, pin_robot = robot
    qp = WholeBodyQP(pin_robot, idx.leg_dof, WbcConfig(solver=solver), joint_damping=mj.dof_damping.copy())
    qps = list(walking_like_qps(robot, qp, 5, seed=3))
    for tasks, stance, tau_ext in qps[:4]:  # qp stands at the last state: solve the first 4 there
        assert qp.solve_tasks(tasks, stance, tau_ext).ok
    one, two = copy.deepcopy(qp), copy.deepcopy(qp)
    tasks, stance, tau_ext = qps[4]
    a, b, c = (x.solve_tasks(tasks, stance, tau_ext) for x in (one, two, qp))
    assert a.ok and b.ok and c.ok
    assert np.array_equal(a.tau, b.tau)
    assert np.abs(a.tau - c.tau).max() < 1e-3


def test_in_place_footstep_plans_equal_fresh_plans():
    cfg = StepConfig()
    planner = FootstepPlanner(cfg)
    rng = np.random.default_rng(2)
    for i in range(20):
        args = (rng.normal(0, 0.05, 2), rng.normal(0, 0.05, 2), bool(i % 2), rng.uniform(0.0, 0.22),
                rng.uniform(-0.2, 0.3, 2), rng.uniform(-0.5, 0.5))
        a, b = planner.plan(*args), plan_footsteps(*args, cfg)
        assert a.status == b.status == "solved"
        assert np.abs(a.footsteps - b.footsteps).max() < 1e-6
        assert abs(a.cost - b.cost) < 1e-6 * (1.0 + b.cost)


def test_in_place_centroidal_plans_equal_casadis_conic_plans():
    """The centroidal MPC's QP solved by the persistent OSQP and by CasADi's conic OSQP interface
    (a new set-up per solve), both at a tight tolerance, from the same states while walking: the
    same state trajectory; the forces within 0.2 N (of ~45 N: the toe / heel split is priced only
    by the tiny force weight)."""
    controller = CentroidalMpcController(tolerance=1e-8)
    conic = CentroidalMpcController(tolerance=1e-8, in_place=False).centroidal
    assert controller.centroidal._in_place is not None and conic._in_place is None
    compared = []
    original = controller.centroidal.solve

    def solve(*args):
        out = original(*args)
        reference = conic.solve(*args)
        if out[0] is not None and reference[0] is not None:
            compared.append((np.abs(out[1] - reference[1]).max(), np.abs(out[0] - reference[0]).max()))
        return out

    controller.centroidal.solve = solve
    result = run_episode(controller, EpisodeConfig(duration_s=1.2, command=VelocityCommand.constant(0.15)))
    assert not result.fell and len(compared) > 20
    force_err, state_err = np.max(compared, axis=0)
    assert force_err < 0.2 and state_err < 1e-4, (force_err, state_err)


def test_friction_is_read_from_the_model_and_kept_with_a_margin():
    mj = load_model()
    assert contact_friction(mj) == 1.0
    cfg = WbcConfig().resolved(mj)
    assert cfg.floor_friction == 1.0 and cfg.friction == pytest.approx(0.5)
    slippery = load_model()
    apply_variation(slippery, PhysicsVariation(friction=0.3))
    assert contact_friction(slippery) == pytest.approx(0.3)
    assert WbcConfig(friction_margin=0.6).resolved(slippery).friction == pytest.approx(0.18)
    with pytest.raises(ValueError):
        WbcConfig(friction_margin=0.8)


def test_vectorized_swing_tasks_equal_the_per_point_loop():
    """The swing references of toe and heel computed together equal the former per-point,
    per-axis loop (commit d453755) bit for bit."""
    from controllers.mpc.controller import MpcController
    from controllers.mpc.swing import hermite

    controller = MpcController()
    checked = []
    original = controller._swing_tasks

    def reference(swing, elapsed, T):
        st, cfg = controller.state, controller.cfg
        start_center = 0.5 * (st.swing_start[0] + st.swing_start[1])
        turn = st.yaw_des_rad - st.swing_start_yaw_rad
        c, sn = math.cos(turn), math.sin(turn)
        t_left = max(T - elapsed, cfg.swing_min_replan_s)
        out = []
        for j, k in enumerate(controller.foot_points(swing)):
            goal = st.target + np.array([[c, -sn], [sn, c]]) @ (st.swing_start[j][:2] - start_center[:2])
            p_ref, v_ref, a_ref = np.empty(3), np.empty(3), np.empty(3)
            for ax in range(2):
                p_ref[ax], v_ref[ax], a_ref[ax] = hermite(st.swing_ref[j][0][ax], st.swing_ref[j][1][ax], goal[ax], 0.0,
                                                          t_left, controller.control_period_s)
            p_ref[2], v_ref[2], a_ref[2] = controller._swing_height(st.swing_start[j][2], elapsed, T)
            vel = controller.qp.J_points[k] @ controller.v
            out.append(a_ref + cfg.swing_kp * (p_ref - controller.qp.p_points[k]) + cfg.swing_kd * (v_ref - vel))
        return out

    def swing_tasks(swing, elapsed, T):
        expected = reference(swing, elapsed, T)
        tasks = original(swing, elapsed, T)
        checked.append(max(np.abs(t.b + controller.qp.Jdot_v_points[k] - e).max()
                           for t, e, k in zip(tasks, expected, controller.foot_points(swing))))
        return tasks

    controller._swing_tasks = swing_tasks
    run_episode(controller, EpisodeConfig(duration_s=1.5, command=VelocityCommand.constant(vx=0.15, yaw_rate=0.3)))
    assert len(checked) > 100 and max(checked) < 1e-12


def test_both_walkers_plan_with_the_floor_friction_they_are_given():
    from controllers.mpc.controller import MpcConfig, MpcController

    default = CentroidalMpcController()
    assert default.qp.cfg.friction == default.centroidal.friction == pytest.approx(0.5)
    told = CentroidalMpcController(walking=MpcConfig(floor_friction=0.3, friction_margin=0.6))
    assert told.qp.cfg.friction == told.centroidal.friction == pytest.approx(0.18)
    rows = told.qp.rows.friction
    assert (np.isclose(told.qp._C[rows], -0.18).sum(axis=1) == 1).all()  # every pyramid row: -mu f_z
    assert MpcController(floor_friction=0.7).qp.cfg.friction == pytest.approx(0.35)
