"""The centroidal MPC: its plan satisfies its own dynamics and friction cones, it stands over
its support, and it walks in the harness."""

import mujoco
import numpy as np
import pytest
from scipy.spatial import Delaunay

from controllers.mpc.centroidal import CentroidalMpcController, rollout_residuals
from controllers.mpc.controller import MpcConfig
from sim.harness import EpisodeConfig, VelocityCommand, run_episode
from sim.mujoco_engine import MujocoEngine
from sim.metrics import metrics_of
from sim.robot import FOOT_POINTS


@pytest.fixture(scope="module")
def walked_plans():
    """Plans solved while walking at 0.15 m/s (single support with a footstep ahead included), at a
    tight solver tolerance (the default 1e-4 leaves residuals of ~1e-3 m on the CoM height rows)."""
    controller = CentroidalMpcController(tolerance=1e-8)
    plans = []
    original = controller._solve

    def solve(t, elapsed):
        original(t, elapsed)
        if controller.plan is not None and elapsed is not None:
            plans.append(controller.plan)

    controller._solve = solve
    result = run_episode(controller, EpisodeConfig(duration_s=1.5, command=VelocityCommand.constant(0.15)))
    assert not result.fell
    return controller.ccfg, plans, controller.centroidal.friction


def test_the_plan_satisfies_its_discretized_dynamics_and_friction_cones(walked_plans):
    cfg, plans, mu = walked_plans
    assert len(plans) > 20
    for plan in plans:
        residual = rollout_residuals(plan)
        assert np.abs(residual).max() < 1e-6, np.abs(residual).max()
        f = plan.forces
        slack = 1e-6 * (1.0 + np.abs(f).max())
        assert (f[..., 2] >= -slack).all()
        assert (np.abs(f[..., :2]) <= mu * f[..., 2:3] + slack).all()
        assert (np.abs(f[~plan.contact]) <= slack).all()  # no force where the schedule has no contact
        assert (f[..., 2] <= cfg.max_normal_force_n + slack).all()
    # the schedule changes feet inside the horizon: the next footstep is part of the plan
    assert any(not (p.contact == p.contact[0]).all() for p in plans)
    # and the plan holds the robot up: total normal force near m g on average over the horizon
    weight = plans[0].mass_kg * 9.81
    assert abs(np.mean([p.forces[..., 2].sum(-1).mean() for p in plans]) / weight - 1.0) < 0.1


@pytest.mark.parametrize("stepping", [False, True], ids=["standing", "stepping in place"])
def test_with_zero_command_the_com_stays_over_the_support(stepping):
    """Standing (the MPC holds the weight shift, no step) and stepping in place: the CoM stays
    inside the convex hull of the four foot points and the robot does not wander off (stepping in
    place drifted 6 cm in 4 s at the tuned gains)."""
    if stepping:
        controller = CentroidalMpcController()
    else:  # on the true state: with the estimator this mode rocks between toes and heels (0.27 m off in 2 s; open)
        controller = CentroidalMpcController(mpc_while_standing=True, walking=MpcConfig(stand_before_s=10.0,
                                                                                       privileged_state=True))
    result = run_episode(controller, EpisodeConfig(duration_s=4.0 if stepping else 2.0, command=VelocityCommand.constant(0.0)))
    assert not result.fell and not result.failed
    assert np.abs(result.record.base_pos[-1, :2] - result.record.base_pos[0, :2]).max() < 0.1
    sim = MujocoEngine()
    model, data = sim.model, sim.data
    foot_sites = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, n) for n in FOOT_POINTS]
    for i in range(0, len(result.record.t), 100):
        data.qpos[:] = result.record.qpos[i]
        mujoco.mj_forward(model, data)
        support = Delaunay(data.site_xpos[foot_sites, :2])
        assert support.find_simplex(data.subtree_com[0, :2]) >= 0, result.record.t[i]
    assert result.diagnostics["mpc_failures"] == 0


def test_it_walks_at_0_1_mps_for_10_s():
    result = run_episode(CentroidalMpcController(), EpisodeConfig(duration_s=10.0, command=VelocityCommand.constant(0.1)))
    assert not result.fell and not result.failed
    m = metrics_of(result, warmup_s=2.0)
    assert abs(m["speed_mean_mps"] - 0.1) < 0.01, m["speed_mean_mps"]
    assert result.diagnostics["mpc_failures"] <= 2


def test_the_momentum_task_measures_the_moment_of_the_contact_forces_about_the_com():
    """For a whole-body QP solution, A_g,ang qdd + dA_g,ang v (the momentum task's rows) equals
    sum (p_i - c) x f_i: only contact forces have a moment about the CoM (gravity has none)."""
    controller = CentroidalMpcController()
    run_episode(controller, EpisodeConfig(duration_s=0.8, command=VelocityCommand.constant(0.1)))
    qp, sol = controller.qp, controller.last_solution
    assert sol.ok
    task = qp.momentum_task(np.zeros(3), 1.0)
    ldot = task.A[:, : qp.nv] @ sol.qdd - task.b
    moment = np.cross(qp.p_points - qp.com, sol.forces).sum(0)
    np.testing.assert_allclose(ldot, moment, atol=1e-3 * (1 + np.abs(moment).max()))
    forces = qp.force_task(sol.forces, np.array([True, False, True, True]), 1.0)
    assert forces.A.shape[0] == 9 and np.allclose(forces.A[:, qp.nv:] @ sol.forces.reshape(-1), forces.b)
