"""The MPCs' state estimator: leg-kinematics Kalman filter, checked against hand-built motions
and the simulator's truth; the estimator-based MPC never reads the truth."""

import numpy as np
import pytest

from controllers.mpc.controller import MpcController
from controllers.mpc.estimator import EstimatorConfig, LegKinematicsFilter
from controllers.registry import make
from sim.harness import EpisodeConfig, VelocityCommand, run_episode
from sim.pinocchio_model import build_pinocchio
from sim.robot import NOMINAL_LEG_Q, RobotIndex, load_model

RIGHT_FOOT = np.array([True, True, False, False])


@pytest.fixture(scope="module")
def parts():
    mj = load_model()
    index = RobotIndex.of(mj)
    return mj, index, build_pinocchio(mj)


def new_filter(parts, config=None):
    mj, index, robot = parts
    return LegKinematicsFilter(robot, index, mj.nq, mj.nv, mj.geom_size[index.foot_geoms, 0], config)


def test_a_robot_standing_still_is_estimated_at_rest_on_its_feet(parts):
    f = new_filter(parts)
    quat = np.array([1.0, 0.0, 0.0, 0.0])
    start = f.reset(0.0, NOMINAL_LEG_Q, quat)
    for k in range(1, 200):
        est = f.update(0.002 * k, NOMINAL_LEG_Q, np.zeros(10), quat, np.zeros(3), np.ones(4, bool))
    assert np.abs(est.base_linvel_mps).max() < 1e-9
    np.testing.assert_allclose(est.base_pos_m, start.base_pos_m, atol=1e-9)
    # the spheres' bottoms on the floor: the base at the nominal standing height
    assert est.base_pos_m[2] == pytest.approx(0.4512, abs=0.002)
    assert est.contact.all()


def test_the_base_moving_over_a_planted_foot_is_tracked(parts):
    """The right toe's sphere rests on the floor while the right leg's joints move (the base
    unrotated): the base must move by minus the toe's motion relative to it, the sphere rolling
    as the foot turns (worked out here with the filter's own kinematics). Only the toe is in
    stance: the foot turns with the joints."""
    f = new_filter(parts)
    quat = np.array([1.0, 0.0, 0.0, 0.0])
    f.reset(0.0, NOMINAL_LEG_Q, quat)
    r0 = f.kinematics.points(NOMINAL_LEG_Q)[0]  # (4, 3) base frame = world here
    p0 = f.x[:3].copy()
    amplitude, w = np.r_[0.0, 0.05, 0.15, -0.2, 0.1, np.zeros(5)], 2 * np.pi * 1.5
    dt = 0.002
    for k in range(1, 500):
        t = k * dt
        q = NOMINAL_LEG_Q + amplitude * np.sin(w * t)
        qd = amplitude * w * np.cos(w * t)
        est = f.update(t, q, qd, quat, np.zeros(3), np.array([True, False, False, False]))
    r, J, J_rot = f.kinematics.points(q)
    true_pos = p0 + r0[0] - r[0]  # the toe held where it was (to the sphere's rolling, 0.4 mm here)
    true_vel = -J[0] @ qd + np.cross(J_rot[0] @ qd, [0.0, 0.0, f.radius_m[0]])  # its contact point at rest
    np.testing.assert_allclose(est.base_pos_m, true_pos, atol=1e-3)
    np.testing.assert_allclose(est.base_linvel_mps, true_vel, atol=5e-3)


def test_a_landing_point_touches_only_at_the_floor_and_a_new_stance_point_sinks(parts):
    cfg = EstimatorConfig()
    f = new_filter(parts, cfg)
    quat = np.array([1.0, 0.0, 0.0, 0.0])
    f.reset(0.0, NOMINAL_LEG_Q, quat)
    stance, landing = RIGHT_FOOT, ~RIGHT_FOOT
    # the nominal pose: the heels on the floor, the toes 4 mm up; lifted by the hip and knee: neither
    est = f.update(0.002, NOMINAL_LEG_Q, np.zeros(10), quat, np.zeros(3), stance, landing)
    assert est.contact.tolist() == [True, True, False, True]
    z_before = f.points_m[2:, 2].copy()
    f.update(0.004, NOMINAL_LEG_Q, np.zeros(10), quat, np.zeros(3), np.ones(4, bool))
    # entering stance, the left toe (4 mm above the stance heels) is expected to sink, the left heel
    # (at their level) not (the unchanged kinematics pull the toe part of the way back)
    toe, heel = f.points_m[2:, 2] - z_before
    assert toe < -0.3 * cfg.stance_sink_m and abs(heel) < 0.2 * cfg.stance_sink_m
    f.reset(0.0, NOMINAL_LEG_Q, quat)
    lifted = NOMINAL_LEG_Q.copy()
    lifted[7], lifted[8] = NOMINAL_LEG_Q[7] + 0.3, NOMINAL_LEG_Q[8] - 0.5  # left hip pitch and knee: the foot up
    est = f.update(0.002, lifted, np.zeros(10), quat, np.zeros(3), stance, landing)
    assert est.contact.tolist() == [True, True, False, False]


def test_the_estimate_follows_the_truth_of_a_walking_episode(parts):
    """Fed the observations of ``mpc_oracle`` walking (the true contacts as the schedule), the
    filter's velocity and height stay close to the simulator's."""
    f = new_filter(parts)
    errors = []

    class Recorder:
        def __init__(self):
            self.inner = make("mpc_oracle")
            self.name, self.command_mode, self.control_period_s = "rec", "torque", self.inner.control_period_s
            self.kp = self.kd = None

        def reset(self, obs):
            self.inner.reset(obs)
            f.reset(obs.t_s, obs.q, obs.base_quat_wxyz)
            self.z0 = obs.privileged.base_pos_m[2] - f.x[2]

        def act(self, obs):
            truth = obs.privileged
            est = f.update(obs.t_s, obs.q, obs.qd, obs.base_quat_wxyz, obs.base_gyro, truth.foot_contact)
            errors.append(np.r_[est.base_linvel_mps - truth.base_linvel_mps, est.base_pos_m[2] + self.z0 - truth.base_pos_m[2]])
            return self.inner.act(obs)

        def diagnostics(self):
            return {}

    result = run_episode(Recorder(), EpisodeConfig(duration_s=3.0, command=VelocityCommand.constant(0.15)))
    assert not result.fell
    e = np.array(errors)[100:]
    assert np.sqrt(np.mean(np.sum(e[:, :2] ** 2, axis=1))) < 0.03  # horizontal velocity [m/s]
    assert np.abs(e[:, 3]).max() < 0.01  # height [m]


class _Blind:
    """An observation whose ``privileged`` field raises: what proprioception alone may read."""

    def __init__(self, obs):
        self._obs = obs

    def __getattr__(self, name):
        if name == "privileged":
            raise AssertionError("the controller read Observation.privileged")
        return getattr(self._obs, name)


class _BlindController:
    def __init__(self, inner):
        self.inner = inner
        self.name, self.command_mode, self.control_period_s = inner.name, inner.command_mode, inner.control_period_s
        self.kp, self.kd = inner.kp, inner.kd

    def reset(self, obs):
        self.inner.reset(_Blind(obs))

    def act(self, obs):
        return self.inner.act(_Blind(obs))

    def diagnostics(self):
        return self.inner.diagnostics()


@pytest.mark.parametrize("name", ["mpc", "centroidal_mpc"])
def test_the_estimator_based_mpcs_never_read_the_truth(name):
    cfg = EpisodeConfig(duration_s=1.2, command=VelocityCommand.constant(0.15), init_joint_noise_rad=0.02, seed=2)
    result = run_episode(_BlindController(make(name)), cfg)
    assert result.error is None and not result.fell
    assert result.diagnostics["steps"] >= 2 and result.diagnostics["uses_privileged_state"] is False


def test_the_oracle_reads_the_truth_and_says_so():
    oracle = make("mpc_oracle")
    assert oracle.name == "mpc_oracle"
    with pytest.raises(AssertionError, match="privileged"):
        run_episode(_BlindController(oracle), EpisodeConfig(duration_s=0.1))
    result = run_episode(make("mpc_oracle"), EpisodeConfig(duration_s=0.1))
    assert result.diagnostics["uses_privileged_state"] is True
    assert not any(k.startswith("estimate_") for k in result.diagnostics)


def test_the_harness_records_the_estimators_error():
    result = run_episode(MpcController(), EpisodeConfig(duration_s=0.5))
    d = result.diagnostics
    assert d["uses_privileged_state"] is False
    assert 0 <= d["estimate_velocity_xy_rms_mps"] < 0.02 and 0 <= d["estimate_height_rms_m"] < 0.005
    assert d["estimate_contact_agreement"] > 0.8  # standing: all four in the schedule, the toes start 4 mm up


def test_bad_estimator_settings_are_refused():
    with pytest.raises(ValueError, match="accel_sigma_mps2"):
        EstimatorConfig(accel_sigma_mps2=0.0)
    with pytest.raises(ValueError, match="stance_sink_m"):
        EstimatorConfig(stance_sink_m=-0.001)
