"""Leg odometry and the speed loop: an estimate from proprioception only, and a command it corrects."""

import numpy as np
import pytest

from controllers.registry import is_known, make, resolve
from controllers.speed_loop import LegOdometry, SpeedLoop
from sim.harness import EpisodeConfig, VelocityCommand, run_episode
from sim.metrics import metrics_of
from sim.physics import PhysicsVariation


def test_odometry_follows_the_stance_foot_not_the_swinging_one(monkeypatch):
    """Base at v over a resting right foot while the left foot swings forwards at 3 v: the
    estimate is v, whichever foot is lower."""
    odo = LegOdometry(average_s=0.05)
    v = np.array([0.15, 0.02, 0.0])
    offsets = {}

    def fake(q, quat):
        t = offsets["t"]
        right = np.array([0.0, -0.05, -0.45]) - v * t  # at rest: moves backwards relative to the base
        left = np.array([-0.1, 0.05, -0.44 - 0.02 * np.sin(20 * t)]) + 2 * v * t  # swinging, and lower at times
        return np.stack([right, left])

    monkeypatch.setattr(odo, "foot_offsets", fake)
    for k in range(100):
        offsets["t"] = 0.01 * k
        estimate = odo.update(0.01 * k, np.zeros(10), np.array([1.0, 0, 0, 0]))
    np.testing.assert_allclose(estimate, v, atol=1e-6)


def test_odometry_matches_the_walked_speed():
    result = run_episode(make("ppo+speed"), EpisodeConfig(duration_s=6.0, command=VelocityCommand.constant(0.15)))
    assert not result.fell
    measured = metrics_of(result, 3.0)["speed_mean_mps"]
    assert result.diagnostics["odometry_speed_mps"] == pytest.approx(measured, abs=0.01)


def test_speed_loop_is_a_controller_by_name():
    assert is_known("eco+speed") and is_known("mpc+speed") and not is_known("nothing+speed")
    loop = resolve("eco+speed")
    assert isinstance(loop, SpeedLoop) and loop.name == "eco+speed" and loop.command_mode == "position"
    assert loop.fingerprint()[:-1] == make("eco").fingerprint()


@pytest.mark.parametrize("slope_deg", [-3.0])
def test_speed_loop_brings_the_speed_towards_the_command_on_a_slope(slope_deg):
    cfg = EpisodeConfig(duration_s=10.0, command=VelocityCommand.constant(0.15), physics=PhysicsVariation(slope_deg=slope_deg))
    plain = metrics_of(run_episode(make("ppo"), cfg), 2.0)["speed_mean_mps"]
    looped_result = run_episode(make("ppo+speed"), cfg)
    looped = metrics_of(looped_result, 2.0)["speed_mean_mps"]
    assert not looped_result.fell
    assert abs(looped - 0.15) < 0.5 * abs(plain - 0.15)
    assert looped_result.diagnostics["odometry_speed_mps"] == pytest.approx(looped, abs=0.03)
