"""Sensor faults as physics variations: they change what every controller sees, and nothing else."""

import numpy as np
import pytest

from controllers.basic import StandController
from sim.harness import EpisodeConfig, run_episode
from sim.physics import PhysicsVariation, SensorFaults, parse_variation
from sim.robot import LEG_JOINTS
from sim.rotations import compose, euler_xyz, quat_from_euler_xyz


class _Watcher(StandController):
    """Holds the nominal pose (it reads no sensor) and keeps what it was shown and the truth."""

    def __init__(self):
        super().__init__()
        self.seen = []

    def act(self, obs):
        self.seen.append((obs.q.copy(), obs.base_quat_wxyz.copy(), obs.base_gyro.copy(), obs.privileged.qpos.copy(),
                          obs.privileged.qvel.copy()))
        return super().act(obs)


def _run(**faults):
    watcher = _Watcher()
    result = run_episode(watcher, EpisodeConfig(duration_s=0.3, init_joint_noise_rad=0.03, seed=4,
                                                physics=PhysicsVariation(**faults)))
    return watcher, result


def test_faults_move_what_the_controller_sees_by_exactly_the_fault():
    nominal, _ = _run()
    watcher, result = _run(imu_pitch_bias_rad=0.05, imu_roll_bias_rad=-0.02, gyro_bias_y_radps=0.1,
                           encoder_offset_rad=0.04, encoder_offset_joint="hip_pitch_l")
    idx, quat_index = result.record.leg_qpos_index, result.record.base_qpos_index[3:]
    for (q, quat, gyro, qpos, qvel), (q0, quat0, gyro0, _, _) in zip(watcher.seen, nominal.seen):
        offset = np.zeros(10)
        offset[LEG_JOINTS.index("hip_pitch_l")] = 0.04
        np.testing.assert_allclose(q - qpos[idx], offset, atol=1e-12)
        true_quat = qpos[quat_index]
        expected = compose(true_quat, quat_from_euler_xyz([-0.02, 0.05, 0.0]))
        np.testing.assert_allclose(np.abs(quat @ expected), 1.0, atol=1e-12)  # the same rotation
        np.testing.assert_allclose(gyro - gyro0, [0.0, 0.1, 0.0], atol=1e-12)
    # a base standing upright is reported pitched by the bias
    assert euler_xyz(watcher.seen[0][1])[1] == pytest.approx(0.05, abs=0.01)


def test_a_controller_that_reads_no_sensor_moves_exactly_as_without_the_faults():
    _, nominal = _run()
    _, faulty = _run(imu_pitch_bias_rad=0.05, gyro_bias_z_radps=0.2, encoder_offset_rad=0.1)
    np.testing.assert_array_equal(faulty.record.qpos, nominal.record.qpos)
    np.testing.assert_array_equal(faulty.record.tau, nominal.record.tau)


def test_a_controller_that_reads_the_imu_responds_to_its_bias():
    """The physics differ only through the controller: the estimator-based mpc reads the IMU."""
    from controllers.registry import make

    runs = [run_episode(make("mpc"), EpisodeConfig(duration_s=0.3, physics=PhysicsVariation(imu_pitch_bias_rad=b)))
            for b in (0.0, 0.05)]
    assert not np.array_equal(runs[0].record.tau, runs[1].record.tau)
    np.testing.assert_array_equal(runs[0].record.qpos[0], runs[1].record.qpos[0])  # the same start


def test_fault_variations_parse_and_are_checked():
    assert parse_variation("imu_pitch_bias_rad=-0.05,0.05") == ("imu_pitch_bias_rad", [-0.05, 0.05])
    assert parse_variation("encoder_offset_joint=knee_pitch_l") == ("encoder_offset_joint", ["knee_pitch_l"])
    with pytest.raises(ValueError, match="encoder_offset_joint"):
        PhysicsVariation(encoder_offset_joint="elbow")
    assert not PhysicsVariation().has_sensor_faults and PhysicsVariation(gyro_bias_x_radps=0.01).has_sensor_faults
    assert not SensorFaults.of(PhysicsVariation(encoder_offset_joint="knee_pitch_l")).active


def test_the_drake_engine_accepts_sensor_faults():
    pytest.importorskip("pydrake")
    from sim.drake_engine import check_supported

    check_supported(PhysicsVariation(imu_roll_bias_rad=0.05, encoder_offset_rad=0.02))


def test_the_comparison_takes_one_value_per_variation():
    from evaluation.compare import parse_vary

    assert parse_vary(["imu_pitch_bias_rad=0.05", "encoder_offset_joint=hip_roll_r"]) == {
        "imu_pitch_bias_rad": 0.05, "encoder_offset_joint": "hip_roll_r"}
    assert parse_vary([]) == {}
    with pytest.raises(ValueError, match="one value"):
        parse_vary(["imu_pitch_bias_rad=-0.05,0.05"])
