"""DAgger from the MPC: labels that give back the teacher's torque through the harness's PD,
the student's observation from the deployed controller's builder, a tiny run end to end."""

import dataclasses

import numpy as np
import pytest

from controllers.eco_policy import spec
from controllers.eco_policy.policy import PolicyController
from controllers.eco_policy.training import imitation as I
from sim.harness import EpisodeConfig, VelocityCommand, run_episode
from sim.robot import KD_LEG, KP_LEG


def test_the_pd_law_gives_back_the_teachers_torque_from_its_label():
    rng = np.random.default_rng(0)
    tau, q, qd, qdd = (rng.normal(size=10) * s for s in (2.0, 0.3, 2.0, 40.0))
    q_des = I.pd_label(tau, q, qd, qdd, hold_s=0.0)
    np.testing.assert_allclose(KP_LEG * (q_des - q) - KD_LEG * qd, tau, atol=1e-12)
    # held for 10 ms while the joints move with the planned acceleration, the mean PD torque is tau
    h = 0.01
    t = (np.arange(10_000) + 0.5) / 10_000 * h
    q_t, qd_t = q + np.outer(t, qd) + 0.5 * np.outer(t**2, qdd), qd + np.outer(t, qdd)
    q_des = I.pd_label(tau, q, qd, qdd, hold_s=h)
    np.testing.assert_allclose((KP_LEG * (q_des - q_t) - KD_LEG * qd_t).mean(0), tau, atol=1e-6)
    action = I.action_of_target(q_des, action_clip=1e9)
    np.testing.assert_allclose(I.target_of_action(action), q_des, atol=1e-12)
    assert np.abs(I.action_of_target(q_des + 100.0, action_clip=18.0)).max() == 18.0


def test_the_teacher_phase_follows_the_clock_while_standing_and_its_first_step_starts_at_phase_zero():
    teacher = I.PdTeacher()
    phases = []
    original = teacher.act

    def act(obs):
        out = original(obs)
        phases.append((obs.t_s, teacher.teacher_phase(obs.t_s), teacher.mpc.state.step_start_s))
        return out

    teacher.act = act
    run_episode(teacher, EpisodeConfig(duration_s=0.6, command=VelocityCommand.constant(0.1)))
    cycle = teacher.teacher_cfg.gait_cycle_s
    standing = [(t, p) for t, p, start in phases if start is None]
    assert standing and all(abs(I.circular_gap(p, t / cycle % 1.0)) < 1e-9 for t, p in standing)
    first_step = next(p for _, p, start in phases if start is not None)
    assert abs(I.circular_gap(first_step, 0.0)) < 0.02


def tiny_config(**overrides) -> I.ImitationConfig:
    small = dict(speeds_mps=(0.1,), rounds=2, episodes_per_speed=1, eval_episodes_per_speed=1, episode_s=0.6,
                 eval_episode_s=0.6, epochs=2, batch_size=64)
    return dataclasses.replace(I.ImitationConfig(), **{**small, **overrides})


def test_a_tiny_imitation_run_gives_a_checkpoint_that_runs_as_a_controller_and_resumes(tmp_path):
    cfg = tiny_config()
    info = I.run(cfg, tmp_path, workers=1, log=lambda *_: None)
    assert [r["round"] for r in info["rounds"]] == [0, 1]
    assert info["samples"] == sum(r["samples_round"] for r in info["rounds"]) > 100
    controller = PolicyController(checkpoint=tmp_path / "checkpoint.pt")
    result = run_episode(controller, EpisodeConfig(duration_s=0.3, command=VelocityCommand.constant(0.1)))
    assert len(result.record.t) == 300 and not result.failed
    assert controller.history.cycle_s == cfg.teacher.gait_cycle_s  # the shared clock travels with the checkpoint
    episodes = sorted((tmp_path / "round_1" / "episodes").glob("*.npz"))
    mtimes = [p.stat().st_mtime_ns for p in episodes]
    I.run(cfg, tmp_path, workers=1, log=lambda *_: None)  # finished: nothing runs again
    assert [p.stat().st_mtime_ns for p in episodes] == mtimes
    with pytest.raises(I.SettingsError, match="other settings"):
        I.run(tiny_config(epochs=3), tmp_path, workers=1, log=lambda *_: None)
    longer = I.run(tiny_config(rounds=3), tmp_path, workers=1, log=lambda *_: None)  # continues with a third round
    assert [r["round"] for r in longer["rounds"]] == [0, 1, 2] and [p.stat().st_mtime_ns for p in episodes] == mtimes
    packaged = I.package(tmp_path, "t0", "python -m controllers.eco_policy.imitate ...", root=tmp_path / "checkpoints")
    assert {p.name for p in packaged.iterdir()} == {"checkpoint.pt", "config.json", "rounds.json", "README.md"}
    assert PolicyController(checkpoint=packaged / "checkpoint.pt").candidates


def test_the_students_data_is_the_deployed_controllers_observation(tmp_path):
    """On the same physics (no noise, the student driving alone, while the teacher's phase is
    still the clock's), the collector records exactly what the deployed controller sees."""
    cfg = tiny_config(rounds=1)
    I.run(cfg, tmp_path, workers=1, log=lambda *_: None)
    student_path = tmp_path / "checkpoint.pt"
    deployed = PolicyController(checkpoint=student_path)
    seen = []
    original = deployed.act

    def act(obs):
        out = original(obs)
        seen.append(deployed.history.stack.reshape(-1).copy())
        return out

    deployed.act = act
    episode = EpisodeConfig(duration_s=0.4, command=VelocityCommand.constant(0.1))
    run_episode(deployed, episode)
    env = I.student_env_config(cfg)
    collector = I.DaggerCollector(cfg.teacher, deployed.policy, beta=0.0, seed=0, obs_frames=env.obs_frames,
                                  obs_clip=env.obs_clip)
    run_episode(collector, episode)
    assert collector.student_steps == len(seen) == 40
    np.testing.assert_array_equal(np.asarray(collector.observations), np.asarray(seen))
    assert np.asarray(seen).shape[1] == env.obs_frames * spec.OBS_FRAME


def test_liftoff_phases_measure_the_clock_error_of_each_liftoff():
    cycle, dt = 0.44, 0.001
    t = np.arange(0, 4.0, dt)
    phase = (t / cycle + 0.1) % 1.0  # the gait runs 0.1 cycles ahead of the clock
    touch = np.full((len(t), 4), 50.0)
    right_up = (phase > 0.02) & (phase < 0.45)  # right swings after phase 0, left after 0.5
    left_up = (phase > 0.52) & (phase < 0.95)
    touch[right_up, :2] = 0.0
    touch[left_up, 2:] = 0.0
    out = I.liftoff_phases(touch, t, cycle, warmup_s=1.0)
    assert out["liftoffs"] >= 12
    assert abs(out["phase_error_mean_cycles"] - (0.02 - 0.1)) < 2e-3
