"""Terrain: the compiled floor equals the height function; falls, height and speed relative to it."""

import dataclasses

import mujoco
import numpy as np
import pytest

from sim.harness import EpisodeConfig, FallCriteria, VelocityCommand, detect_fall, run_episode
from sim.mujoco_engine import MujocoEngine
from sim.metrics import episode_metrics
from sim.physics import PhysicsVariation, parse_variation
from sim.robot import load_model, RobotIndex
from sim.terrain import Terrain


def floor_height_by_ray(model, data, floor_geom, x, y):
    """Height of the compiled floor at (x, y), by a ray cast straight down onto it."""
    geomid = np.zeros(1, dtype=np.int32)
    dist = mujoco.mj_ray(model, data, np.array([x, y, 1.0]), np.array([0.0, 0.0, -1.0]), None, 1, -1, geomid)
    assert geomid[0] == floor_geom
    return 1.0 - dist


@pytest.mark.parametrize("terrain", [
    Terrain(slope_deg=5.0), Terrain(side_slope_deg=-3.0), Terrain(slope_deg=4.0, side_slope_deg=2.0),
    Terrain(roughness_m=0.02, seed=3), Terrain(step_m=0.03), Terrain(step_m=-0.02, slope_deg=2.0, roughness_m=0.01),
])
def test_compiled_floor_is_the_height_function(terrain):
    model = load_model(terrain=terrain)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    floor = RobotIndex.of(model).floor_geom
    rng = np.random.default_rng(0)
    for x, y in rng.uniform([-1.0, -1.5], [5.0, 1.5], (40, 2)):
        if terrain.step_m and abs(x - terrain.step_distance_m) < 0.02:
            continue  # the step is a ramp over one height-field cell
        tol = 1e-9 if not terrain.needs_height_field else 2e-4  # height field: triangles between 1 cm samples
        assert floor_height_by_ray(model, data, floor, x, y) == pytest.approx(float(terrain.height_m(x, y)), abs=tol)


def test_rough_field_amplitude_and_seed():
    a, b = Terrain(roughness_m=0.01, seed=1), Terrain(roughness_m=0.01, seed=2)
    x, y = np.meshgrid(np.linspace(-2, 6, 400), np.linspace(-2, 2, 200))
    ha, hb = a.height_m(x, y), b.height_m(x, y)
    assert np.abs(ha).max() <= 0.01 + 1e-12 and np.abs(ha).max() > 0.008
    assert not np.allclose(ha, hb)
    np.testing.assert_array_equal(ha, Terrain(roughness_m=0.01, seed=1).height_m(x, y))


def test_flat_terrain_leaves_the_model_unchanged():
    flat, default = load_model(terrain=Terrain()), load_model()
    assert flat.nhfield == 0 and np.array_equal(flat.geom_quat, default.geom_quat)


def test_start_pose_stands_on_the_terrain():
    """Each foot's toe and heel start on the ground: none in the air, none in the ground."""
    level = MujocoEngine()
    level.reset()
    on_level_floor = level.data.site_xpos[level.index.foot_sites, 2]
    for terrain in (Terrain(slope_deg=5.0), Terrain(side_slope_deg=-5.0), Terrain(roughness_m=0.02)):
        sim = MujocoEngine(terrain=terrain)
        sim.reset()
        feet = sim.data.site_xpos[sim.index.foot_sites]
        ground = terrain.height_m(feet[:, 0], feet[:, 1])
        np.testing.assert_allclose(feet[:, 2] - ground, on_level_floor, atol=2e-4)  # as on the level floor


def test_fall_height_is_measured_above_the_terrain():
    terrain = Terrain(slope_deg=-10.0)
    sim = MujocoEngine(terrain=terrain)
    sim.reset()
    idx = sim.index
    sim.data.qpos[idx.base_pos] = (3.0, 0.0, terrain.height_m(3.0, 0.0) + 0.45)  # standing height, 0.5 m below z = 0
    mujoco.mj_forward(sim.model, sim.data)
    assert sim.data.qpos[idx.base_pos.start + 2] < FallCriteria().min_base_height_m
    assert detect_fall(sim.data, idx, FallCriteria(), terrain) is None
    assert detect_fall(sim.data, idx, FallCriteria()) == "base too low"


def test_speed_and_height_metrics_follow_the_slope():
    slope = Terrain(slope_deg=10.0)
    n = 1000
    t = np.arange(n) * 0.001
    v_horizontal = 0.15
    pos = np.stack([v_horizontal * t, np.zeros(n), slope.height_m(v_horizontal * t, 0.0) + 0.45], axis=1)
    vel = np.tile([v_horizontal, 0.0, v_horizontal * slope.gradient[0]], (n, 1))
    quat = np.tile([1.0, 0, 0, 0], (n, 1))
    zeros = np.zeros((n, 10))
    kw = dict(t_s=t, base_pos=pos, base_quat=quat, base_linvel=vel, tau=zeros, qd=zeros, dt_s=0.001, mass_kg=4.6,
              command_vx_mps=0.15, warmup_s=0.0)
    on_slope = episode_metrics(**kw, terrain=slope)
    assert on_slope["speed_mean_mps"] == pytest.approx(v_horizontal / np.cos(np.radians(10.0)))
    assert on_slope["body_height_mean_m"] == pytest.approx(0.45)
    assert episode_metrics(**kw)["speed_mean_mps"] == pytest.approx(v_horizontal)


def test_terrain_is_a_physics_variation_and_refuses_bad_values():
    name, values = parse_variation("slope_deg=-5,3")
    assert name == "slope_deg" and values == [-5.0, 3.0]
    assert PhysicsVariation(roughness_m=0.01).terrain == Terrain(roughness_m=0.01)
    with pytest.raises(ValueError, match="roughness_m"):
        PhysicsVariation(roughness_m=-0.01)
    with pytest.raises(ValueError, match="slope_deg"):
        parse_variation("slope_deg=60")


def test_episode_on_terrain_and_a_mismatched_simulation():
    from controllers.basic import StandController

    cfg = EpisodeConfig(duration_s=0.5, command=VelocityCommand.constant(0.0), physics=PhysicsVariation(slope_deg=3.0))
    result = run_episode(StandController(), cfg)
    assert not result.fell and result.error is None
    with pytest.raises(ValueError, match="terrain"):
        run_episode(StandController(), cfg, MujocoEngine())


def test_training_env_floor_plane_per_robot():
    from controllers.eco_policy.training.env import BruceVecEnv, EnvConfig
    from controllers.eco_policy.training.randomization import Perturbations, Randomization

    dr = dataclasses.replace(Randomization.off(), slope_deg=(-6.0, 6.0), side_slope_deg=(-4.0, 4.0))
    env = BruceVecEnv(EnvConfig(num_envs=6, nthread=1, randomization=dr, perturbations=Perturbations.off()), seed=1)
    env.reset()
    slopes = np.degrees(np.arctan(env.ground_gradient))
    assert np.abs(slopes[:, 0]).max() <= 6.0 and np.abs(slopes[:, 1]).max() <= 4.0 and np.ptp(slopes[:, 0]) > 1.0
    for i in range(env.num_envs):  # each robot's floor plane is its terrain's
        model, data = env.models[i], mujoco.MjData(env.models[i])
        mujoco.mj_forward(model, data)
        terrain = Terrain(*slopes[i])
        assert floor_height_by_ray(model, data, env.index.floor_geom, 1.0, 0.5) == pytest.approx(
            float(terrain.height_m(1.0, 0.5)), abs=1e-9)
    for _ in range(20):
        *_, fallen, _, info = env.step(np.zeros((env.num_envs, 10), dtype=np.float32))
    qpos = env.state[:, env.sl_qpos]
    height = qpos[:, env.index.base_pos][:, 2] - env.ground_height(qpos[:, env.index.base_pos][:, :2])
    assert np.all(np.abs(height - 0.45) < 0.03)


def test_viewer_draws_the_terrain():
    from sim.view import _geom_object

    terrain = Terrain(roughness_m=0.02, step_m=0.03)
    sim = MujocoEngine(terrain=terrain)
    (mesh, local, _), = _geom_object(sim.model, sim.index.floor_geom)
    world = mesh.vertices @ local[:3, :3].T + local[:3, 3]
    away_from_step = np.abs(world[:, 0] - terrain.step_distance_m) > 0.05
    expected = terrain.height_m(world[:, 0], world[:, 1])
    np.testing.assert_allclose(world[away_from_step, 2], expected[away_from_step], atol=1e-6)
    (box, floor, _), = _geom_object(MujocoEngine(terrain=Terrain(slope_deg=5.0)).model, sim.index.floor_geom)
    assert floor[:3, 2] @ np.array([np.sin(np.radians(-5.0)), 0.0, np.cos(np.radians(5.0))]) == pytest.approx(1.0)
