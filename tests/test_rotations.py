"""sim.rotations against MuJoCo's own frames."""

import mujoco
import numpy as np

from sim import rotations as R
from sim.robot import RobotIndex, load_model, nominal_qpos


def test_rotations_match_mujoco_frames():
    model = load_model()
    data = mujoco.MjData(model)
    idx = RobotIndex.of(model)
    rng = np.random.default_rng(0)
    rpy = rng.uniform(-1.2, 1.2, (20, 3))
    quats = R.quat_from_euler_xyz(rpy)
    np.testing.assert_allclose(R.euler_xyz(quats), rpy, atol=1e-12)
    for q, (roll, pitch, yaw) in zip(quats, rpy):
        data.qpos[:] = nominal_qpos(model, idx)
        data.qpos[idx.base_quat] = q
        mujoco.mj_kinematics(model, data)
        frame = data.xmat[idx.base_body].reshape(3, 3)  # base-to-world rotation
        expected = np.zeros(4)
        mujoco.mju_euler2Quat(expected, np.array([roll, pitch, yaw]), "XYZ")  # fixed (extrinsic) x, y, z axes
        assert min(np.abs(expected - q).max(), np.abs(expected + q).max()) < 1e-12
        v = rng.normal(size=3)
        np.testing.assert_allclose(R.rotate(q[None], v[None])[0], frame @ v, atol=1e-12)
        np.testing.assert_allclose(R.rotate_inverse(q[None], v[None])[0], frame.T @ v, atol=1e-12)
        assert abs(R.cos_tilt(q) - frame[2, 2]) < 1e-12
        assert abs(R.yaw(q) - np.arctan2(frame[1, 0], frame[0, 0])) < 1e-12


def test_heading_frame_round_trip_and_direction():
    yaw = np.array([0.0, np.pi / 2, -0.3])
    v = np.array([[1.0, 0.0, 0.5], [1.0, 0.0, 0.0], [0.2, -0.1, 0.0]])
    assert np.allclose(R.from_heading_frame(yaw, R.to_heading_frame(yaw, v)), v)
    assert np.allclose(R.to_heading_frame(yaw[1:2], v[1:2]), [[0.0, -1.0, 0.0]])  # facing +y, world +x is to the right


def test_compose_is_the_rotation_a_then_b_in_as_frame():
    from sim.rotations import compose, quat_from_euler_xyz, rotate

    a = quat_from_euler_xyz([0.0, 0.0, np.pi / 2])  # a quarter turn about z
    b = quat_from_euler_xyz([0.0, 0.1, 0.0])  # pitch in a's frame: about a's y, the world's -x
    ab = compose(a, b)
    v = np.array([[0.0, 0.0, 1.0]])
    np.testing.assert_allclose(rotate(ab, v), rotate(a[None], rotate(b[None], v)), atol=1e-12)
    np.testing.assert_allclose(rotate(ab, v)[0], [0.0, np.sin(0.1), np.cos(0.1)], atol=1e-12)
    np.testing.assert_allclose(compose(np.tile(a, (3, 1)), b), np.tile(ab, (3, 1)), atol=1e-12)
