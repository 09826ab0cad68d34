"""The MPC's ground estimate, and the MPC walking on slopes."""

import numpy as np
import pytest

from controllers.mpc.terrain import GroundPlane
from sim.harness import EpisodeConfig, VelocityCommand, run_episode
from sim.metrics import metrics_of
from sim.physics import PhysicsVariation
from sim.terrain import Terrain


def test_ground_plane_recovers_a_slope_from_foot_points():
    terrain = Terrain(slope_deg=4.0, side_slope_deg=-2.0)
    rng = np.random.default_rng(0)
    xy = np.c_[rng.uniform(0.0, 0.3, 40), rng.choice([-0.05, 0.05], 40) + rng.normal(0, 0.005, 40)]
    points = np.c_[xy, terrain.height_m(xy[:, 0], xy[:, 1]) + 0.015]  # sphere centres above the surface
    plane = GroundPlane(samples=40)
    plane.reset(points[:4])
    plane.add(points[4:])
    np.testing.assert_allclose(np.degrees(np.arctan(plane.gradient)), [4.0, -2.0], atol=0.05)
    assert plane.height_m([1.0, 0.2]) == pytest.approx(float(terrain.height_m(1.0, 0.2)) + 0.015, abs=1e-3)


def test_ground_plane_of_level_feet_in_a_line_is_level():
    plane = GroundPlane()
    plane.reset(np.array([[0.0, 0.0, 0.015], [0.05, 0.0, 0.015], [0.1, 0.0, 0.015]]))  # ill-posed across
    np.testing.assert_allclose(plane.gradient, 0.0, atol=1e-9)


@pytest.mark.parametrize("physics", [dict(slope_deg=-3.0), dict(side_slope_deg=3.0)])
def test_mpc_walks_on_a_slope(physics):
    from controllers.registry import make

    cfg = EpisodeConfig(duration_s=8.0, command=VelocityCommand.constant(0.15), physics=PhysicsVariation(**physics))
    result = run_episode(make("mpc"), cfg)
    assert not result.fell
    assert metrics_of(result, 2.0)["speed_mean_mps"] == pytest.approx(0.15, rel=0.1)
    slope = np.array([physics.get("slope_deg", 0.0), physics.get("side_slope_deg", 0.0)])
    estimate = np.array([result.diagnostics["ground_pitch_deg"], result.diagnostics["ground_roll_deg"]])
    np.testing.assert_allclose(estimate, slope, atol=0.6)
