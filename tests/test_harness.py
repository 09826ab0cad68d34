import json

import numpy as np
import pytest

from controllers.basic import StandController
from controllers.registry import available, make
from sim.harness import EpisodeConfig, VelocityCommand, run_episode
from sim.mujoco_engine import MujocoEngine
from sim.pushes import PushSpec
from sim.robot import NOMINAL_BASE_HEIGHT_M, NOMINAL_LEG_Q


def test_stand_stays_upright_for_10s():
    result = run_episode(make("stand"), EpisodeConfig(duration_s=10.0))
    assert not result.fell and not result.failed
    assert len(result.record.t) == 10000
    assert abs(result.record.base_pos[-1, 2] - NOMINAL_BASE_HEIGHT_M) < 0.02


def test_zero_torque_falls():
    result = run_episode(make("zero"), EpisodeConfig(duration_s=3.0))
    assert result.fell and result.fall_reason is not None
    assert result.fall_time_s < 3.0


class _Scripted(StandController):
    """Stand, then bend the left knee and hip from t_lift on (lifts the left foot)."""

    name = "scripted"

    def __init__(self, t_lift=0.5, bad_at=None):
        super().__init__()
        self.t_lift, self.bad_at = t_lift, bad_at

    def act(self, obs):
        if self.bad_at is not None and obs.t_s >= self.bad_at:
            return np.full(10, np.nan)
        q = NOMINAL_LEG_Q.copy()
        if obs.t_s >= self.t_lift:
            q[7] += 0.6  # hip pitch l
            q[8] -= 1.0  # knee l
        return q


def test_non_finite_controller_output_is_recorded_not_raised():
    result = run_episode(_Scripted(bad_at=0.2), EpisodeConfig(duration_s=1.0))
    assert result.failed and "non-finite" in result.error
    assert result.record.t[-1] < 0.21


def test_controller_exception_is_recorded():
    class Boom(StandController):
        def act(self, obs):
            raise RuntimeError("solver exploded")

    result = run_episode(Boom(), EpisodeConfig(duration_s=1.0))
    assert result.failed and "solver exploded" in result.error


def test_liftoff_triggered_push():
    push = PushSpec(force_n=5.0, direction_deg=90.0, duration_s=0.05, at_s=0.2, trigger="liftoff_left")
    result = run_episode(_Scripted(t_lift=0.5), EpisodeConfig(duration_s=1.0, pushes=(push,), stop_on_fall=False))
    start = result.push_start_s[0]
    assert start is not None and 0.5 <= start < 0.6
    i = int(round(start / 0.001))
    touch = result.record.foot_touch_n
    # the trigger reads the touch sensors of the previous physics step (1 ms detection lag)
    assert (touch[i - 2, 2:] > 1.0).any() and (touch[i - 2, :2] > 1.0).any()
    assert not (touch[i - 1, 2:] > 1.0).any()


def test_action_delay_shifts_the_applied_command():
    delayed = run_episode(_Scripted(t_lift=0.3), EpisodeConfig(duration_s=0.5, action_delay_s=0.008))
    prompt = run_episode(_Scripted(t_lift=0.3), EpisodeConfig(duration_s=0.5))
    knee_tau_prompt = prompt.record.tau[:, 8]
    knee_tau_delayed = delayed.record.tau[:, 8]
    first = lambda tau: 290 + int(np.argmax(np.abs(tau[290:] - tau[290]) > 0.5))
    assert first(knee_tau_delayed) - first(knee_tau_prompt) == 8


def test_piecewise_command_and_record_roundtrip(tmp_path):
    cmd = VelocityCommand(((0.0, 0.0, 0.0, 0.0), (0.5, 0.1, 0.0, 0.2)))
    assert np.allclose(cmd.at(0.49), 0.0) and np.allclose(cmd.at(0.5), [0.1, 0.0, 0.2])
    result = run_episode(make("stand"), EpisodeConfig(duration_s=1.0, command=cmd))
    assert np.allclose(result.record.command[400], 0.0) and np.allclose(result.record.command[600], [0.1, 0, 0.2])
    path = result.save(tmp_path / "episode.npz")
    with np.load(path) as f:
        assert f["qpos"].shape == result.record.qpos.shape
        assert np.array_equal(f["tau"], result.record.tau)
        assert bool(f["meta_fell"]) is False
        assert json.loads(str(f["meta_diagnostics_json"])) == json.loads(json.dumps(result.diagnostics))


def test_bad_config_values():
    with pytest.raises(ValueError):
        EpisodeConfig(duration_s=-1.0)
    with pytest.raises(ValueError):
        VelocityCommand(((0.5, 0.1, 0, 0),))


def test_every_registered_controller_runs_through_the_harness():
    from controllers.eco_policy.policy import CheckpointError

    sim = MujocoEngine()
    ran = []
    for name in available():
        try:
            controller = make(name)
        except CheckpointError:  # a learned controller whose checkpoint is not committed yet
            continue
        result = run_episode(controller, EpisodeConfig(duration_s=0.3), sim)
        assert len(result.record.t) > 0 and not result.failed, name
        ran.append(name)
    assert {"stand", "zero"} <= set(ran)


def test_a_link_on_the_floor_counts_as_fall():
    import mujoco

    from sim.harness import FallCriteria, detect_fall

    sim = MujocoEngine()
    sim.reset()
    d = sim.data
    d.qpos[2] = 0.15  # kneeling: shanks on the floor, base above the (lowered) height limit
    d.qpos[sim.index.leg_qpos[[2, 7]]] = 1.2
    d.qpos[sim.index.leg_qpos[[3, 8]]] = -2.4
    mujoco.mj_forward(sim.model, d)
    assert detect_fall(d, sim.index, FallCriteria(min_base_height_m=0.1)) == "non-foot body touched the floor"
