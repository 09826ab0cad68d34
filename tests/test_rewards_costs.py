import math

import numpy as np
import pytest
import torch

from controllers.eco_policy.training import rewards as R
from controllers.eco_policy import spec


def test_phi_kernel():
    assert R.phi(np.array([[0.0, 0.0]]), 10)[0] == 1.0
    assert R.phi(np.array([[0.1, 0.2]]), 10)[0] == pytest.approx(math.exp(-10 * 0.05))
    assert R.phi(np.array([0.3]), 100)[0] == pytest.approx(math.exp(-9.0))


def test_tracking_terms():
    cmd = np.array([[0.1, 0.0]])
    assert R.tracking_lin_vel(cmd, np.array([[0.1, 0.0]]))[0] == 1.0
    assert R.tracking_lin_vel(cmd, np.array([[0.0, 0.0]]))[0] == pytest.approx(math.exp(-0.1))
    assert R.tracking_ang_vel(np.array([0.5]), np.array([0.0]))[0] == pytest.approx(math.exp(-2.5))
    # the mean-speed kernel: standing still at 0.1 m/s earns 14 %, 15 % off the command 96 %
    assert R.tracking_mean_vel(cmd, np.array([[0.0, 0.0]]))[0] == pytest.approx(math.exp(-2.0))
    assert R.tracking_mean_vel(cmd, np.array([[0.085, 0.0]]))[0] > 0.95
    # a sharper kernel (env.tracking_mean_vel_weight) tells 15 % off from on the command
    ctx = {"cmd": np.array([[0.1, 0.0, 0.0]]), "mean_vel_xy": np.array([[0.085, 0.0]])}
    sharp = R.compute_terms(ctx, ["tracking_mean_vel"], mean_vel_weight=1000.0)["tracking_mean_vel"][0]
    assert sharp == pytest.approx(math.exp(-1000.0 * 0.015 ** 2)) and sharp < 0.8


def test_foot_terms():
    air = np.array([[0.3, 0.7]])
    first = np.array([[True, True]])
    assert R.foot_air_time(air, first)[0] == pytest.approx(0.8)
    assert R.foot_air_time(air, ~first)[0] == 0.0
    vel = np.array([[[0.04, 0.0], [0.0, 0.0]]])
    assert R.foot_contact_velocity(vel, np.array([[True, True]]))[0] == pytest.approx(0.2)
    heights = np.array([[0.031, 0.0]])
    swing = np.array([[True, False]])
    assert R.foot_clearance(heights, swing)[0] == 1.0
    assert R.foot_clearance(np.array([[0.05, 0.03]]), swing)[0] == 0.0
    contact, stance = np.array([[True, False]]), np.array([[True, True]])
    assert R.foot_contact_number(contact, stance)[0] == 0.5
    assert R.foot_contact_forces(np.array([[60.0, 40.0]]))[0] == pytest.approx(10.0)


def test_posture_terms():
    assert R.base_orientation(np.zeros((1, 2)), np.zeros((1, 2)))[0] == 1.0
    assert R.default_joint_pos(np.array([[0.1, 0, 0, 0]]), np.zeros(4))[0] == pytest.approx(math.exp(-1.0))
    assert R.base_height(np.array([0.45]))[0] == 1.0
    assert R.base_height(np.array([0.35]))[0] == pytest.approx(math.exp(-1.0))
    assert R.self_collision(np.array([0.0, 2.0])).tolist() == [0.0, 1.0]
    a, a1, a2 = np.ones((1, 10)), np.zeros((1, 10)), np.zeros((1, 10))
    assert R.action_smoothness(a, a1, a2)[0] == pytest.approx(10 + 10 + 0.5)


def test_total_reward_scaling_and_clipping():
    terms = {"a": np.array([1.0, 1.0]), "b": np.array([0.0, 3.0])}
    scales = {"a": 1.0, "b": -1.0}
    assert R.total_reward(terms, scales, 0.01, only_positive=False).tolist() == pytest.approx([0.01, -0.02])
    assert R.total_reward(terms, scales, 0.01, only_positive=True).tolist() == pytest.approx([0.01, 0.0])


def test_reward_sets_prefer_tracking_the_command_to_standing_still():
    """With every other term equal, walking at the commanded 0.1 m/s earns more than standing
    still, and more than walking at twice the command, in both reward sets."""
    cmd = np.array([[0.1, 0.0]])
    for rset in (R.PAPER, R.AUTHORS):
        def tracking_reward(vx):
            vel = np.array([[vx, 0.0]])
            terms = {"tracking_lin_vel": R.tracking_lin_vel(cmd, vel)}
            if "low_speed" in rset.scales:
                terms["low_speed"] = R.low_speed(cmd[:, 0], vel[:, 0])
                terms["track_vel_hard"] = R.track_vel_hard(cmd, vel, np.zeros(1), np.zeros(1))
            return R.total_reward(terms, {k: rset.scales[k] for k in terms}, 0.01, only_positive=False)[0]
        assert tracking_reward(0.1) > tracking_reward(0.0) and tracking_reward(0.1) > tracking_reward(0.2), rset.name
    assert set(R.PAPER.scales) <= set(R.AUTHORS.scales)  # the authors' set extends the paper's table


def test_mirror_maps_are_involutions():
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(5, 15 * spec.OBS_FRAME))
    act = rng.normal(size=(5, 10))
    assert np.allclose(spec.mirror_obs(spec.mirror_obs(obs)), obs)
    assert np.allclose(spec.mirror_action(spec.mirror_action(act)), act)
    t = torch.as_tensor(obs)
    assert torch.allclose(spec.mirror_obs(t), torch.as_tensor(spec.mirror_obs(obs)))


def test_symmetric_policy_has_zero_mirror_cost():
    """pi(s) = f(s) + Psi_a(f(Psi_o(s))) is symmetric by construction for any f."""
    torch.manual_seed(0)
    f = torch.nn.Linear(spec.OBS_FRAME * 2, 10)
    sym = lambda s: f(s) + spec.mirror_action(f(spec.mirror_obs(s)))
    s = torch.randn(64, spec.OBS_FRAME * 2)
    cost = ((sym(s) - spec.mirror_action(sym(spec.mirror_obs(s)))) ** 2).sum(-1).mean()
    assert float(cost.detach()) < 1e-10
    asym = ((f(s) - spec.mirror_action(f(spec.mirror_obs(s)))) ** 2).sum(-1).mean()
    assert float(asym.detach()) > 1e-3


def test_swing_height_pays_up_to_its_floor_only_for_a_foot_the_clock_has_in_the_air():
    phase = np.linspace(0, 1, 200, endpoint=False)
    w = spec.swing_weight(phase)
    stance = spec.stance_mask(phase)
    assert np.all(w[stance] < 0.11) and np.all(w[~stance] > 0.0) and w.max() == pytest.approx(1.0, abs=1e-3)
    lean, high, higher = (R.swing_height(np.full((200, 2), h), w) for h in (0.012, 0.03, 0.06))
    assert np.allclose(higher, high) and np.allclose(lean, 0.4 * high)
    # the floor is a term of its own, switched on by its scale; the lean gait earns nothing from the band
    assert "swing_height" in R.OPTIONAL_TERMS and R.foot_clearance(np.full((1, 2), 0.012), np.ones((1, 2), bool))[0] == 0.0


def test_stance_and_reference_are_mirror_images_half_a_cycle_apart():
    phase = np.linspace(0, 1, 50, endpoint=False)
    assert np.array_equal(spec.stance_mask(phase + 0.5)[:, ::-1], spec.stance_mask(phase))
    ref, ref_half = spec.stepping_reference(phase), spec.stepping_reference(phase + 0.5)
    assert np.allclose(spec.mirror_action(ref_half), ref)
