import warnings

import numpy as np
import pytest

from controllers.mpc.dcm import StepConfig, dcm, dcm_at, lipm_com, omega, plan_footsteps

warnings.filterwarnings("ignore")


def test_dcm_prediction_matches_integrated_lipm():
    w = omega(0.39)
    c0, v0, p = np.array([0.01, 0.02]), np.array([0.1, -0.05]), np.array([0.0, 0.0])
    c, v, dt = c0.copy(), v0.copy(), 1e-5
    for _ in range(int(0.2 / dt)):
        a = w * w * (c - p)
        c, v = c + v * dt + 0.5 * a * dt * dt, v + a * dt
    c_closed, v_closed = lipm_com(0.2, c0, v0, p, w)
    assert np.allclose(c, c_closed, atol=1e-6) and np.allclose(v, v_closed, atol=1e-5)
    assert np.allclose(dcm(c_closed, v_closed, w), dcm_at(0.2, dcm(c0, v0, w), p, w), atol=1e-9)


def test_plan_dcm_ends_follow_the_closed_form():
    cfg = StepConfig()
    w = omega(cfg.z0_m)
    xi, stance = np.array([0.02, 0.03]), np.array([0.0, 0.075])
    plan = plan_footsteps(xi, stance, True, 0.1, np.array([0.1, 0.0]), 0.0, cfg)
    assert plan.status == "solved"
    assert np.allclose(plan.dcm_end[0], dcm_at(0.1, xi, stance, w))
    for i in range(cfg.horizon_steps):
        assert np.allclose(plan.dcm_end[i + 1], dcm_at(cfg.step_time_s, plan.dcm_end[i], plan.footsteps[i], w), atol=1e-9)
    # alternating sides, within reachability
    assert plan.footsteps[0][1] < stance[1] - cfg.lateral_min_m + 1e-9
    assert np.all(np.abs(np.diff(np.vstack([stance, plan.footsteps])[:, 0])) <= cfg.max_step_length_m + 1e-9)


def test_a_push_moves_the_next_footstep():
    cfg = StepConfig()
    stance = np.array([0.0, 0.075])
    calm = plan_footsteps(np.array([0.0, 0.04]), stance, True, 0.1, np.zeros(2), 0.0, cfg)
    pushed = plan_footsteps(np.array([0.0, 0.0]), stance, True, 0.1, np.zeros(2), 0.0, cfg)  # DCM pushed right
    assert pushed.footsteps[0][1] < calm.footsteps[0][1] - 0.02


def test_mpc_walks_at_the_commanded_speed():
    from controllers.registry import make
    from sim.harness import EpisodeConfig, VelocityCommand, run_episode
    from sim.metrics import metrics_of

    result = run_episode(make("mpc"), EpisodeConfig(duration_s=6.0, command=VelocityCommand.constant(0.15)))
    assert not result.fell and not result.failed
    d = result.diagnostics
    assert d["steps"] >= 20 and d["qp_failures"] <= 0.01 * d["qp_solves"]
    m = metrics_of(result, warmup_s=3.0)
    assert abs(m["speed_mean_mps"] - 0.15) < 0.25 * 0.15 and abs(m["lateral_speed_mean_mps"]) < 0.02


@pytest.mark.parametrize("vy, yaw_rate", [(0.05, 0.0), (0.0, 0.3)])
def test_mpc_tracks_lateral_and_turning_commands(vy, yaw_rate):
    from controllers.registry import make
    from sim.harness import EpisodeConfig, VelocityCommand, run_episode
    from sim.metrics import metrics_of

    result = run_episode(make("mpc"), EpisodeConfig(duration_s=6.0, command=VelocityCommand.constant(0.0, vy, yaw_rate)))
    assert not result.fell and not result.failed
    m = metrics_of(result, warmup_s=3.0)
    if vy:
        assert abs(m["lateral_speed_mean_mps"] - vy) < 0.25 * vy and abs(m["yaw_rate_mean_radps"]) < 0.05
    else:
        assert abs(m["yaw_rate_mean_radps"] - yaw_rate) < 0.25 * yaw_rate


def test_mpc_steps_out_of_a_forward_push_at_liftoff():
    from controllers.registry import make
    from sim.harness import EpisodeConfig, VelocityCommand, run_episode
    from sim.pushes import PushSpec

    push = PushSpec(force_n=10.0, direction_deg=0.0, duration_s=0.1, at_s=2.0, trigger="liftoff_left")
    result = run_episode(make("mpc"), EpisodeConfig(duration_s=5.0, command=VelocityCommand.constant(0.1), pushes=(push,)))
    assert result.push_start_s[0] is not None and result.push_start_s[0] < 2.5
    assert not result.fell and not result.failed


def test_hermite_segment_meets_its_end_conditions():
    from controllers.mpc.swing import hermite

    p0, v0, p1, v1, T = 0.01, 0.0, 0.035, -0.1, 0.11
    assert np.allclose(hermite(p0, v0, p1, v1, T, 0.0)[:2], (p0, v0))
    assert np.allclose(hermite(p0, v0, p1, v1, T, T)[:2], (p1, v1))
    h = 1e-6  # velocity and acceleration are the derivatives of position and velocity
    for t in (0.02, 0.05, 0.09):
        p_a, v_a, a_a = hermite(p0, v0, p1, v1, T, t)
        p_b, v_b, _ = hermite(p0, v0, p1, v1, T, t + h)
        assert abs((p_b - p_a) / h - v_a) < 1e-4 and abs((v_b - v_a) / h - a_a) < 1e-2


def test_plan_cost_is_its_weighted_residual_and_favours_an_early_step_after_a_push():
    cfg = StepConfig()
    stance = np.array([0.0, 0.075])
    calm = plan_footsteps(np.array([0.01, 0.04]), stance, True, 0.1, np.array([0.1, 0.0]), 0.0, cfg)
    assert calm.cost >= 0.0
    w, T = omega(cfg.z0_m), cfg.step_time_s
    # recompute the first offset term by hand: it is part of the cost
    b0 = np.array([0.1 * T / (np.exp(w * T) - 1.0), cfg.nominal_width_m / (np.exp(w * T) + 1.0)])
    assert cfg.w_offset * np.sum((calm.dcm_end[0] - calm.footsteps[0] - b0) ** 2) <= calm.cost + 1e-12
    # DCM pushed far to the left of the left stance foot: the right foot cannot cross over,
    # so the plan with less time left (an earlier touchdown) has the lower cost
    pushed = np.array([0.0, 0.16])
    late = plan_footsteps(pushed, stance, True, 0.15, np.zeros(2), 0.0, cfg)
    early = plan_footsteps(pushed, stance, True, 0.05, np.zeros(2), 0.0, cfg)
    assert early.cost < late.cost
