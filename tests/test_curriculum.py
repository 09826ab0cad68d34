"""The training-wheels curriculum: assist wrench, bounded residual, gate, resume, refusal."""

import csv
import dataclasses
import math

import numpy as np
import pytest

from controllers.eco_policy.training import curriculum as C
from controllers.eco_policy import spec
from controllers.eco_policy.training.env import BruceVecEnv, EnvConfig
from controllers.eco_policy.training.randomization import ObsNoise, Perturbations, Randomization
from sim.rotations import quat_from_euler_xyz
from controllers.eco_policy.policy import CheckpointError, PolicyController
from controllers.eco_policy.train import main as train_main
from sim.robot import NOMINAL_LEG_Q

QUIET = dict(randomization=Randomization.off(), perturbations=Perturbations.off(), noise=ObsNoise.off(), nthread=1)
SMALL = ["--num-envs", "32", "--steps-per-env", "8", "--actor-hidden", "16", "--critic-hidden", "16", "--no-progress",
         "--obs-frames", "3"]


def tilted_env(roll_pitch):
    env = BruceVecEnv(EnvConfig(num_envs=len(roll_pitch), **QUIET))
    env.reset()
    rpy = np.zeros((len(roll_pitch), 3))
    rpy[:, :2] = roll_pitch
    env.state[:, env.sl_base_quat] = quat_from_euler_xyz(rpy)
    return env


def test_assist_is_zero_at_zero_weight_and_restoring_for_a_tilted_base():
    tilt = np.array([[0.2, 0.0], [-0.2, 0.0], [0.0, 0.2], [0.0, -0.2], [0.1, 0.1]])
    env = tilted_env(tilt)
    assert C.assist_scale(1.0) == C.assist_scale(0.0) == 0.0
    env.assist_scale = 0.0
    force, torque = env.assist()
    assert not force.any() and not torque.any()
    env.assist_scale = 1.0
    force, torque = env.assist()
    # a roll / pitch by +angle about world x / y is undone by a torque of the opposite sign
    assert np.all(torque[:, :2] * tilt <= 0) and np.all(np.abs(torque[:, :2]).sum(1) > 0)
    np.testing.assert_allclose(np.linalg.norm(torque[:4, :2], axis=1), 30.0 * np.sin(0.2), rtol=1e-6)
    # at rest, commanded forward: the velocity assist pulls forward (heading = world x here)
    assert np.all(force[:, 0] > 0) and np.allclose(force[:, 1:], 0, atol=1e-9)
    # and in physics: with the assist on the robot falls far less often under random actions
    falls = {}
    for scale in (0.0, 1.0):
        env = BruceVecEnv(EnvConfig(num_envs=32, **QUIET), seed=1)
        env.reset()
        env.assist_scale = scale
        rng = np.random.default_rng(0)
        falls[scale] = sum(env.step(rng.normal(0, 0.5, (32, 10)))[4].sum() for _ in range(200))
    assert falls[1.0] < 0.2 * falls[0.0]


def test_velocity_assist_pushes_towards_the_command():
    force, _ = C.assist_wrench(np.zeros((2, 2)), np.zeros((2, 2)), np.array([[0.2, 0.0], [-0.1, 0.1]]),
                               np.array([5.0, 5.0]), 0.5, C.Assist(velocity_gain_per_s=2.0))
    np.testing.assert_allclose(force[:, :2], [[1.0, 0.0], [-0.5, 0.5]])


@pytest.mark.parametrize("weight", [1.0, 0.5, 0.01])
def test_residual_bound_holds_while_the_reference_is_on(weight):
    amplitude, margin = (0.3, -0.6, 0.3), 0.2
    rng = np.random.default_rng(0)
    actions = rng.uniform(-18, 18, (500, 10))
    phase = rng.uniform(0, 1, 500)
    residual = spec.joint_targets(actions, phase, weight, amplitude, margin) - NOMINAL_LEG_Q \
        - weight * spec.stepping_reference(phase, amplitude)
    amp = np.abs(spec.reference_amplitude(amplitude))
    driven = amp > 0
    assert driven.sum() == 6
    bound = margin + (1 - weight) * amp[driven]
    assert np.all(np.abs(residual[:, driven]) <= bound + 1e-12)
    assert np.abs(residual[:, driven]).max(axis=0) == pytest.approx(bound, rel=1e-3)  # the bound is reached
    np.testing.assert_allclose(residual[:, ~driven], spec.ACTION_SCALE * actions[:, ~driven])  # yaw / roll free


def test_residual_is_unbounded_once_the_reference_is_off():
    actions = np.full((1, 10), 10.0)
    np.testing.assert_allclose(spec.joint_targets(actions, np.zeros(1), 0.0, (0.3, -0.6, 0.3), 0.2),
                               NOMINAL_LEG_Q + spec.ACTION_SCALE * actions)


def test_weight_maps_to_assist_then_reference():
    assert [C.assist_scale(w) for w in (2.0, 1.5, 1.0, 0.5, 0.0)] == [1.0, 0.5, 0.0, 0.0, 0.0]
    assert [C.reference_scale(w) for w in (2.0, 1.5, 1.0, 0.5, 0.0)] == [1.0, 1.0, 1.0, 0.5, 0.0]


def test_gate_trusts_no_fall_only_after_robots_could_have_lived_that_long_and_checks_every_condition():
    cfg = C.Curriculum()
    good = C.GateStats(robot_time_s=245.76, falls=2, run_time_s=30.0, contact_number=0.8, speed_ratio=0.9)
    assert good.time_between_falls_s == pytest.approx(122.88)
    assert C.gate_open(good, cfg)
    assert C.next_weight(1.0, good, cfg) == pytest.approx(0.98)
    assert C.next_weight(0.01, good, cfg) == 0.0
    early = C.GateStats(245.76, 0, 0.48, 0.9, 1.0)  # the second iteration: no fall yet says nothing
    assert math.isinf(early.time_between_falls_s) and not C.gate_open(early, cfg)
    for bad in (C.GateStats(245.76, 100, 30.0, 0.8, 0.9),  # a fall every 2.5 s
                C.GateStats(245.76, 2, 30.0, 0.5, 0.9),  # not stepping with the clock
                C.GateStats(245.76, 2, 30.0, 0.8, 0.1)):  # stepping in place
        assert not C.gate_open(bad, cfg)
        assert C.next_weight(1.5, bad, cfg) == 1.5


def rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


EASY_GATE = ["--gate-fall-s", "0", "--gate-contact", "0", "--gate-speed-ratio=-1e9",
             "--fade-step", "0.3"]


def test_fade_is_logged_and_resumes_exactly(tmp_path):
    full, part = tmp_path / "full", tmp_path / "part"
    assert train_main(["--algo", "ppo", "--iterations", "5", "--seed", "3", "--out", str(full), *SMALL, *EASY_GATE]) == 0
    assert train_main(["--algo", "ppo", "--iterations", "3", "--seed", "3", "--out", str(part), *SMALL, *EASY_GATE]) == 0
    assert train_main(["--resume", str(part), "--iterations", "5", "--no-progress"]) == 0
    a, b = rows(full / "progress.csv"), rows(part / "progress.csv")
    weights = [float(r["curriculum_weight"]) for r in a]
    assert weights == pytest.approx([2.0, 1.7, 1.4, 1.1, 0.8])
    assert [float(r["assist_scale"]) for r in a] == pytest.approx([1.0, 0.7, 0.4, 0.1, 0.0])
    assert [float(r["reference_scale"]) for r in a] == pytest.approx([1.0, 1.0, 1.0, 1.0, 0.8])
    for key in ("curriculum_weight", "reward_per_step", "energy_cost_w", "action_std"):
        assert [float(r[key]) for r in a] == pytest.approx([float(r[key]) for r in b], rel=1e-6), key


def test_controller_refuses_a_checkpoint_with_training_wheels_on(tmp_path):
    out = tmp_path / "run"
    assert train_main(["--algo", "ppo", "--iterations", "1", "--out", str(out), *SMALL]) == 0
    with pytest.raises(CheckpointError, match="training wheels"):
        PolicyController("ppo", checkpoint=out / "checkpoint.pt")
    controller = PolicyController("ppo", checkpoint=out / "checkpoint.pt", allow_assisted=True)
    assert controller.diagnostics()["assist_scale"] == 1.0 and controller.diagnostics()["reference_scale"] == 1.0
    no_wheels = tmp_path / "plain"
    assert train_main(["--algo", "ppo", "--iterations", "1", "--no-curriculum", "--out", str(no_wheels), *SMALL]) == 0
    PolicyController("ppo", checkpoint=no_wheels / "checkpoint.pt")


def test_eco_multipliers_hold_while_the_training_wheels_are_on(tmp_path):
    held, free = tmp_path / "held", tmp_path / "free"
    assert train_main(["--algo", "eco", "--iterations", "2", "--out", str(held), *SMALL]) == 0
    assert train_main(["--algo", "eco", "--iterations", "2", "--no-curriculum", "--out", str(free), *SMALL]) == 0
    assert all(float(r["lambda_mirror"]) == 0.0 and float(r["lambda_energy"]) == 0.0 for r in rows(held / "progress.csv"))
    last = rows(free / "progress.csv")[-1]
    assert float(last["lambda_energy"]) + float(last["lambda_mirror"]) > 0.0


def robust_env(scale):
    env = BruceVecEnv(EnvConfig(num_envs=6, nthread=1), seed=5)
    env.robust_scale = scale
    env.reset()
    return env


def test_robustness_at_scale_zero_is_the_nominal_robot_and_grows_to_the_configured_ranges():
    nominal = robust_env(0.0)
    for m in nominal.models:
        for field in BruceVecEnv._MODEL_FIELDS:
            np.testing.assert_allclose(getattr(m, field), getattr(nominal.model, field), atol=1e-12, err_msg=field)
    assert not nominal.euler_bias.any() and not nominal.delay_substeps.any()
    clean = spec.policy_frame(nominal.commands, nominal.phase(), np.zeros((6, 10)), np.zeros((6, 10)), np.zeros((6, 3)),
                              np.zeros((6, 10)), np.zeros((6, 2)))
    obs, _ = nominal._observe(np.arange(6), fill_history=True)
    np.testing.assert_allclose(obs[:, -spec.OBS_FRAME:], clean, atol=1e-6)  # no noise on the nominal standing robot

    cfg = Randomization()
    for scale in (0.5, 1.0):
        env = robust_env(scale)
        friction = env.friction
        nominal_f = float(env.model.geom_friction[env.index.floor_geom, 0])
        lo, hi = nominal_f + scale * (cfg.floor_friction[0] - nominal_f), nominal_f + scale * (cfg.floor_friction[1] - nominal_f)
        assert np.all((friction >= lo - 1e-12) & (friction <= hi + 1e-12))
        payload = np.array([m.body_mass[env.base_body] for m in env.models]) - env.model.body_mass[env.base_body]
        assert np.all(np.abs(payload) <= scale * cfg.payload_kg[1] + 1e-12) and np.abs(payload).max() > 0
        assert np.abs(env.euler_bias).max() <= scale * ObsNoise().euler_bias_rad


def test_robustness_ramp_gate():
    cfg = C.RobustRamp(step=0.1, min_time_between_falls_s=10.0, min_speed_ratio=0.7)
    good = C.GateStats(245.76, 20, 1e3, 0.5, 0.9)
    assert C.next_robust_scale(0.3, good, cfg) == pytest.approx(0.4)
    assert C.next_robust_scale(0.95, good, cfg) == 1.0
    for bad in (C.GateStats(245.76, 30, 1e3, 0.5, 0.9), C.GateStats(245.76, 0, 1e3, 0.5, 0.5)):
        assert C.next_robust_scale(0.3, bad, cfg) == 0.3
    falling = C.GateStats(245.76, 100, 1e3, 0.5, 0.9)  # a fall every 2.5 s: back off
    assert C.next_robust_scale(0.3, falling, cfg) == pytest.approx(0.2)
    assert C.next_robust_scale(0.05, falling, cfg) == 0.0


def test_robustness_ramp_waits_for_the_wheels_is_logged_and_resumes_exactly(tmp_path):
    easy = [*EASY_GATE, "--robust", "--robust-step", "0.25", "--robust-gate-fall-s", "0", "--robust-gate-speed-ratio=-1e9"]
    full, part = tmp_path / "full", tmp_path / "part"
    args = ["--algo", "ppo", "--seed", "2", "--start-weight", "0.3", *SMALL, *easy]
    assert train_main([*args, "--iterations", "5", "--out", str(full)]) == 0
    assert train_main([*args, "--iterations", "3", "--out", str(part)]) == 0
    assert train_main(["--resume", str(part), "--iterations", "5", "--no-progress"]) == 0
    a, b = rows(full / "progress.csv"), rows(part / "progress.csv")
    assert [float(r["curriculum_weight"]) for r in a] == pytest.approx([0.3, 0.0, 0.0, 0.0, 0.0])
    for key in ("robust_scale", "reward_per_step", "energy_cost_w"):
        assert [float(r[key]) for r in a] == pytest.approx([float(r[key]) for r in b], rel=1e-6), key
    assert [float(r["robust_scale"]) for r in a] == pytest.approx([0.0, 0.0, 0.25, 0.5, 0.75])


def test_robustness_ramp_stops_at_its_ceiling_and_pushes_reach_full_size_there():
    cfg = C.RobustRamp(step=0.1, max_scale=0.5, min_time_between_falls_s=10.0, min_speed_ratio=0.7)
    good = C.GateStats(245.76, 0, 1e3, 0.5, 0.9)
    assert C.next_robust_scale(0.45, good, cfg) == pytest.approx(0.5)
    assert C.next_robust_scale(0.5, good, cfg) == pytest.approx(0.5)
    assert C.perturbation_scale(0.25, cfg) == pytest.approx(0.5)
    assert C.perturbation_scale(0.5, cfg) == 1.0
    assert C.perturbation_scale(0.3, C.RobustRamp()) == pytest.approx(0.3)  # max_scale 1: pushes follow r


def test_past_the_ceiling_of_r_only_the_pushes_and_impulses_go_on_growing_and_back_off_first():
    cfg = C.RobustRamp(step=0.1, max_scale=0.5, perturbation_max_scale=2.0, min_time_between_falls_s=10.0,
                       min_speed_ratio=0.7, backoff_below_s=5.0)
    good, falling = C.GateStats(245.76, 0, 1e3, 0.5, 0.9), C.GateStats(245.76, 100, 1e3, 0.5, 0.9)
    level, levels = 0.3, []
    for _ in range(10):
        level = C.next_robust_scale(level, good, cfg)
        levels.append(level)
    assert levels[-1] == pytest.approx(1.0)  # r 0.5 with the perturbations at 2 x
    assert [C.robust_scale(v, cfg) for v in levels] == pytest.approx([0.4] + [0.5] * 9)
    assert [C.perturbation_scale(v, cfg) for v in levels[:4]] == pytest.approx([0.8, 1.0, 1.2, 1.4])
    assert C.perturbation_scale(levels[-1], cfg) == pytest.approx(2.0)
    level = C.next_robust_scale(0.7, falling, cfg)  # falls: the extra push size goes before r does
    assert (C.robust_scale(level, cfg), C.perturbation_scale(level, cfg)) == pytest.approx((0.5, 1.2))


def test_a_lead_brings_the_pushes_past_the_paper_while_r_still_ramps():
    cfg = C.RobustRamp(step=0.1, max_scale=0.5, perturbation_max_scale=2.5, perturbation_lead=2.5)
    assert C.perturbation_scale(0.2, cfg) == pytest.approx(1.0)  # the paper's size at r = 0.2
    assert C.perturbation_scale(0.4, cfg) == pytest.approx(2.0)
    assert C.perturbation_scale(0.5, cfg) == pytest.approx(2.5)
    assert C.ramp_ceiling(cfg) == pytest.approx(0.5)  # nothing left to ramp once r is at its ceiling
    good = C.GateStats(245.76, 0, 1e3, 0.5, 0.9)
    assert C.next_robust_scale(0.5, good, cfg) == pytest.approx(0.5)
    half = dataclasses.replace(cfg, perturbation_lead=1.25)
    assert C.ramp_ceiling(half) == pytest.approx(1.0) and C.perturbation_scale(1.0, half) == pytest.approx(2.5)
    with pytest.raises(ValueError, match="perturbation_lead"):
        C.RobustRamp(perturbation_lead=0.5)


def test_above_the_speed_ceiling_only_the_extra_push_size_backs_off():
    cfg = C.RobustRamp(step=0.1, max_scale=0.5, perturbation_max_scale=2.0, min_time_between_falls_s=10.0,
                       min_speed_ratio=0.7, max_speed_ratio=1.1)
    fast, on_command = C.GateStats(245.76, 0, 1e3, 0.5, 1.2), C.GateStats(245.76, 0, 1e3, 0.5, 1.05)
    assert C.next_robust_scale(0.8, fast, cfg) == pytest.approx(0.7)
    assert C.next_robust_scale(0.55, fast, cfg) == pytest.approx(0.5)  # r itself stays
    assert C.next_robust_scale(0.3, fast, cfg) == pytest.approx(0.3)  # below the ceiling of r: holds
    assert C.next_robust_scale(0.8, on_command, cfg) == pytest.approx(0.9)
    assert C.next_robust_scale(0.8, fast, C.RobustRamp(step=0.1, max_scale=0.5, perturbation_max_scale=2.0,
                                                       min_time_between_falls_s=10.0)) == pytest.approx(0.9)


def test_the_swing_floor_guard_integrates_the_relative_shortfall_and_lets_go_above_the_floor():
    assert C.next_floor_guard(0.0, 0.1, 0.4, 0.2, 10.0) == pytest.approx(0.15)  # 0.2 x (1 - 0.1 / 0.4)
    assert C.next_floor_guard(9.9, 0.0, 0.4, 0.2, 10.0) == 10.0  # at most its max
    assert C.next_floor_guard(0.1, 0.8, 0.4, 0.2, 10.0) == 0.0  # above the floor it falls, to 0 at the lowest
    assert C.next_floor_guard(0.3, 0.0, 0.0, 0.2, 10.0) == 0.3  # floor 0: off
    assert C.next_floor_guard(0.3, float("nan"), 0.4, 0.2, 10.0) == 0.3  # no term measured


def test_the_speed_guard_integrates_the_excess_over_the_ceiling_and_lets_go_below_it():
    cfg = C.RobustRamp(max_speed_ratio=1.1, speed_guard_gain=0.5, speed_guard_max=0.3)
    assert C.next_speed_guard(0.0, 1.3, cfg) == pytest.approx(0.1)
    assert C.next_speed_guard(0.1, 1.2, cfg) == pytest.approx(0.15)
    assert C.next_speed_guard(0.25, 1.5, cfg) == pytest.approx(0.3)  # at most speed_guard_max
    assert C.next_speed_guard(0.15, 1.0, cfg) == pytest.approx(0.1)  # below the ceiling it falls again ...
    assert C.next_speed_guard(0.02, 0.8, cfg) == 0.0  # ... to 0 at the lowest
    assert C.next_speed_guard(0.2, 1.5, C.RobustRamp(speed_guard_gain=0.5)) == 0.2  # no ceiling: nothing to guard
    assert C.next_speed_guard(0.2, 1.5, C.RobustRamp(max_speed_ratio=1.1)) == 0.2  # off
    with pytest.raises(ValueError, match="speed_guard"):
        C.RobustRamp(speed_guard_gain=-1.0)
