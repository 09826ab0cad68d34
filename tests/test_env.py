"""The training environment shares the harness's physics, PD law, clamp and energy metric."""

import dataclasses

import numpy as np
import pytest

from controllers.eco_policy import spec
from controllers.eco_policy.training.env import BruceVecEnv, EnvConfig
from controllers.eco_policy.training.randomization import ObsNoise, Perturbations, Randomization
from sim.harness import EpisodeConfig, run_episode
from sim.metrics import motor_energy
from sim.robot import NOMINAL_LEG_Q

QUIET = dict(randomization=Randomization.off(), perturbations=Perturbations.off(), noise=ObsNoise.off())


class Replay:
    """Harness controller that replays a fixed action sequence at 100 Hz."""

    name, command_mode, kp, kd, control_period_s = "replay", "position", None, None, 0.01

    def __init__(self, actions):
        self.actions, self.k = actions, 0

    def reset(self, obs):
        self.k = 0

    def act(self, obs):
        a = self.actions[min(self.k, len(self.actions) - 1)]
        self.k += 1
        return NOMINAL_LEG_Q + spec.ACTION_SCALE * a

    def diagnostics(self):
        return {}


def test_one_env_matches_the_harness_trajectory_and_energy():
    steps = 30
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.5, 0.5, (steps, 10))
    env = BruceVecEnv(EnvConfig(num_envs=1, physics_dt_s=0.001, **QUIET), seed=0)
    env.reset()
    env_q, env_energy = [], 0.0
    for a in actions:
        _, _, _, cost_w, fallen, _, _ = env.step(a[None])
        assert not fallen[0]
        env_q.append(env.state[0, env.sl_qpos].copy())
        env_energy += float(cost_w[0]) * 0.01
    env.close()

    result = run_episode(Replay(actions), EpisodeConfig(duration_s=steps * 0.01 + 0.001))
    rec = result.record
    harness_q = rec.qpos[10::10][:steps]  # state at the start of step 10k = after k policy steps
    assert np.abs(np.array(env_q) - harness_q).max() < 1e-6
    harness_energy = motor_energy(rec.tau[: steps * 10], rec.qd_leg[: steps * 10], 0.001)
    assert env_energy == pytest.approx(harness_energy, abs=1e-6)


def test_vectorized_step_shapes_and_resets():
    cfg = EnvConfig(num_envs=8, episode_length_s=0.05)
    env = BruceVecEnv(cfg, seed=1)
    obs, critic = env.reset()
    assert obs.shape == (8, 15 * spec.OBS_FRAME) and critic.shape == (8, 3 * spec.CRITIC_FRAME)
    start = env.episode_step.copy()
    assert len(set(start)) > 1  # episode clocks start spread over the episode
    ends = np.zeros(8, dtype=int)
    for _ in range(5):
        obs, critic, reward, cost, fallen, timed_out, info = env.step(np.zeros((8, 10)))
        ends += timed_out
    assert (ends == 1).all()  # 5 steps of 10 ms = 0.05 s: every robot timed out (and reset) once
    assert (env.episode_step == start).all()
    lockstep = BruceVecEnv(dataclasses.replace(cfg, spread_episode_starts=False), seed=1)
    lockstep.reset()
    assert (lockstep.episode_step == 0).all()
    lockstep.close()
    assert np.isfinite(obs).all() and np.isfinite(reward).all() and (cost >= 0).all()
    assert set(info["terms"]) == set(cfg.reward_scales())
    env.close()


def test_exact_state_roundtrip():
    cfg = EnvConfig(num_envs=4)
    a, b = BruceVecEnv(cfg, seed=3), BruceVecEnv(cfg, seed=99)
    a.reset()
    b.reset()
    for _ in range(3):
        a.step(np.full((4, 10), 0.1))
    b.set_state(a.get_state())
    out_a, out_b = a.step(np.full((4, 10), -0.2)), b.step(np.full((4, 10), -0.2))
    for x, y in zip(out_a[:6], out_b[:6]):
        assert np.array_equal(x, y)
    a.close()
    b.close()


def test_exact_state_roundtrip_on_randomized_sloped_floors():
    """A resumed robust phase continues on each robot's own floor: the floor plane (and its gradient, read by the
    rewards and the fall check) is part of the state, with the other randomized model fields."""
    cfg = EnvConfig(num_envs=4, randomization=Randomization(slope_deg=(-8.0, 8.0), side_slope_deg=(-8.0, 8.0)))
    a, b = BruceVecEnv(cfg, seed=3), BruceVecEnv(cfg, seed=99)
    a.robust_scale = b.robust_scale = 1.0
    a.reset()
    b.reset()
    assert np.abs(a.ground_gradient).max() > 0.01
    for _ in range(3):
        a.step(np.full((4, 10), 0.1))
    b.set_state(a.get_state())
    for _ in range(3):
        out_a, out_b = a.step(np.full((4, 10), -0.2)), b.step(np.full((4, 10), -0.2))
        for x, y in zip(out_a[:6], out_b[:6]):
            assert np.array_equal(x, y)
    a.close()
    b.close()


def test_mean_velocity_follows_the_base_velocity_over_a_gait_cycle():
    """The state behind ``tracking_mean_vel``: an average of the heading-frame velocity with a
    gait cycle's time constant, zero after a reset."""
    cfg = EnvConfig(num_envs=2, reward_scales_override=(("tracking_mean_vel", 1.0),), spread_episode_starts=False,
                    **QUIET)
    env = BruceVecEnv(cfg, seed=0)
    env.reset()
    assert not env.mean_vel_xy.any()
    env.state[:, env.sl_base_linvel.start] = 0.3  # the base slides forward at 0.3 m/s
    env.step(np.zeros((2, 10)))
    alpha = cfg.policy_dt_s / cfg.gait_cycle_s
    assert env.mean_vel_xy[:, 0] == pytest.approx(alpha * 0.3, rel=0.2)
    env._reset_envs(np.array([1]))
    assert env.mean_vel_xy[1].tolist() == [0.0, 0.0] and env.mean_vel_xy[0, 0] > 0
    env.close()


def test_the_swing_height_term_pays_a_lifted_robot_on_its_planned_swing():
    """``swing_height`` reads the env's foot heights and gait clock: a robot held 5 cm above the floor gets the
    full floor on the foot the clock has in the air, one standing on it almost nothing."""
    cfg = EnvConfig(num_envs=2, reward_scales_override=(("swing_height", 1.0),), spread_episode_starts=False, **QUIET)
    env = BruceVecEnv(cfg, seed=0)
    env.reset()
    env.episode_step[:] = round(0.25 * cfg.gait_cycle_s / cfg.policy_dt_s) - 1  # the next step is at mid-swing
    env.state[0, env.sl_qpos.start + env.index.base_pos.start + 2] += 0.05
    info = env.step(np.zeros((2, 10)))[-1]
    expected = spec.swing_weight(env.phase()).sum(axis=-1)
    assert expected[0] == pytest.approx(1.0, abs=0.05)
    assert info["terms"]["swing_height"] == pytest.approx(0.5 * expected[0], abs=0.1)
    env.close()


def test_the_training_model_without_the_imu_sensors_steps_the_same_robot():
    """The environment compiles the model without the sensors it never reads: every state and every
    sensor it does read must match the full model's, step for step, bit for bit."""
    import mujoco

    from controllers.eco_policy.training.env import UNREAD_SENSORS
    from sim.robot import RobotIndex, load_model, nominal_qpos, set_leg_actuation

    models = [load_model(0.002), load_model(0.002, without_sensors=UNREAD_SENSORS)]
    assert models[1].nsensordata < models[0].nsensordata
    rng = np.random.default_rng(0)
    targets = NOMINAL_LEG_Q + 0.3 * rng.standard_normal((300, len(NOMINAL_LEG_Q)))
    read = ("sens_tau", "sens_qd", "sens_touch", "sens_foot_pos", "sens_foot_vel", "sens_floor_contact",
            "sens_self_contact")
    runs = []
    for model in models:
        index = RobotIndex.of(model)
        set_leg_actuation(model, "position", index=index)
        data = mujoco.MjData(model)
        data.qpos[:] = nominal_qpos(model)
        states, sensors = [], []
        for target in targets:
            data.ctrl[index.leg_act] = target
            mujoco.mj_step(model, data)
            states.append(np.concatenate([data.qpos, data.qvel]))
            sensors.append(np.concatenate([data.sensordata[getattr(index, f)] for f in read]))
        runs.append((np.array(states), np.array(sensors)))
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])
    assert RobotIndex.of(models[1]).sens_acc is None
    with pytest.raises(KeyError, match="no sensor named imu_typo"):
        load_model(0.002, without_sensors=("imu_typo",))


def test_a_push_longer_than_a_policy_step_is_held_with_its_impulse():
    """A 0.1 s push lasts 10 policy steps at the drawn force; a 1 ms push at 2 ms physics keeps
    its impulse F * 1 ms in one physics step."""
    for duration_s, held_steps, impulse_per_step_ns in ((0.1, 10, 0.01), (0.001, 1, 0.001)):
        pert = Perturbations(push_interval_s=0.2, push_force_n=20.0, push_duration_s=duration_s, impulse_interval_s=None)
        env = BruceVecEnv(EnvConfig(num_envs=3, **{**QUIET, "perturbations": pert}), seed=4)
        env.reset()
        pushed, forces = [], []
        for _ in range(60):
            env.step(np.zeros((3, 10)))
            pushed.append(bool(np.abs(env.push_force).max() > 0))
            forces.append(env.push_force.copy())
        starts = [k for k in range(1, 60) if pushed[k] and not pushed[k - 1]]
        assert len(starts) == 2 and all(sum(pushed[s:s + held_steps + 1]) == held_steps for s in starts)
        np.testing.assert_array_equal(forces[starts[0]], forces[starts[0] + held_steps - 1])  # one force, held
        col = env.model.nu + 6 * env.base_body
        env.push_force[:, :2], env.push_left_s = 7.0, duration_s
        ctrl = env._controls(env.joint_targets(np.zeros((3, 10))), True, False)
        np.testing.assert_allclose(ctrl[:, :, col : col + 2].sum(axis=1) * env.cfg.physics_dt_s, 7.0 * impulse_per_step_ns)
        env.close()


def test_a_steady_force_is_drawn_per_episode_held_and_moves_the_robot_its_way():
    pert = Perturbations(push_interval_s=None, impulse_interval_s=None, steady_force_n=4.0)
    env = BruceVecEnv(EnvConfig(num_envs=4, **{**QUIET, "perturbations": pert}), seed=2)
    env.perturbation_scale = 0.5
    env.reset()
    drawn = env.steady_force.copy()
    assert np.all(np.abs(drawn) <= 2.0) and np.all(drawn != 0)  # within +-scale x steady_force_n per axis
    env.steady_force[:] = [[3.0, 0.0], [-3.0, 0.0], [0.0, 3.0], [0.0, -3.0]]
    col = env.model.nu + 6 * env.base_body
    ctrl = env._controls(env.joint_targets(np.zeros((4, 10))), False, False, env.steady_force_now())
    np.testing.assert_allclose(ctrl[:, :, col : col + 2], np.repeat(env.steady_force[:, None], env.cfg.substeps, 1))
    for _ in range(30):
        env.step(np.zeros((4, 10)))
    vel = env.state[:, env.sl_qvel][:, env.index.base_linvel][:, :2]
    assert vel[0, 0] > 0.02 and vel[1, 0] < -0.02 and vel[2, 1] > 0.02 and vel[3, 1] < -0.02
    np.testing.assert_array_equal(env.steady_force[:, 0], [3.0, -3.0, 0.0, 0.0])  # held through the episode
    env.close()


def test_a_start_force_acts_only_over_the_episodes_first_seconds():
    pert = Perturbations(push_interval_s=None, impulse_interval_s=None, steady_force_n=4.0, steady_force_duration_s=0.05)
    env = BruceVecEnv(EnvConfig(num_envs=2, **{**QUIET, "perturbations": pert, "spread_episode_starts": False}), seed=2)
    env.reset()
    drawn = env.steady_force.copy()
    col = env.model.nu + 6 * env.base_body
    acting = []
    for _ in range(8):
        acting.append(env.steady_force_now().copy())
        ctrl = env._controls(env.joint_targets(np.zeros((2, 10))), False, False, env.steady_force_now())
        np.testing.assert_allclose(ctrl[:, 0, col : col + 2], acting[-1])
        env.step(np.zeros((2, 10)))
    steps = round(0.05 / env.cfg.policy_dt_s)
    np.testing.assert_array_equal(acting[:steps], np.repeat(drawn[None], steps, 0))
    assert not np.any(acting[steps:])
    np.testing.assert_array_equal(env.steady_force, drawn)  # drawn once per episode
    env.close()


def test_an_initial_drift_is_drawn_per_episode_within_the_ramped_range_and_off_by_default():
    quiet = dict(QUIET, randomization=dataclasses.replace(Randomization.off(), init_base_velocity_mps=0.2))
    env = BruceVecEnv(EnvConfig(num_envs=64, **quiet), seed=3)
    env.robust_scale = 0.5
    env.reset()
    drift = env.state[:, env.sl_qvel][:, env.index.base_linvel]
    assert np.all(np.abs(drift[:, :2]) <= 0.1) and np.abs(drift[:, :2]).max() > 0.08 and np.all(drift[:, 2] == 0)
    assert (drift[:, 0] < 0).any() and (drift[:, 0] > 0).any()
    env.robust_scale = 0.0
    env.reset()
    assert np.all(env.state[:, env.sl_qvel][:, env.index.base_linvel] == 0)
    env.close()
    plain = BruceVecEnv(EnvConfig(num_envs=4, **QUIET), seed=3)
    plain.reset()
    assert np.all(plain.state[:, plain.sl_qvel] == 0)
    plain.close()


def test_the_electrical_energy_model_costs_what_the_metrics_say():
    from controllers.eco_policy.training.env import step_energy_cost_w
    from sim.metrics import electrical_power, motor_power

    rng = np.random.default_rng(0)
    tau, qd = rng.normal(0, 2, (3, 5, 10)), rng.normal(0, 3, (3, 5, 10))
    mech = step_energy_cost_w(tau, qd, "mechanical")
    elec = step_energy_cost_w(tau, qd, "electrical")
    for i in range(3):
        assert mech[i] == pytest.approx(motor_power(tau[i], qd[i]).mean())
        assert elec[i] == pytest.approx(electrical_power(tau[i], qd[i], regeneration=False).mean())
    assert (elec > 0).all() and not np.allclose(elec, mech)
    with pytest.raises(ValueError, match="energy model"):
        EnvConfig(energy_model="chemical")
    env = BruceVecEnv(EnvConfig(num_envs=2, energy_model="electrical", **QUIET), seed=0)
    env.reset()
    for _ in range(3):  # the first step's settling onto the feet: every motor may give energy back (cost 0)
        _, _, _, cost, _, _, _ = env.step(np.zeros((2, 10)))
    assert (cost > 0).all()  # standing still: copper losses, no mechanical work to speak of
    env.close()
