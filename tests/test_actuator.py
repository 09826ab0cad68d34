"""BRUCE's transmission from joints to motors: hand-computed cases, power conservation, the sign."""

import mujoco
import numpy as np
import pytest

from sim import actuator as A
from sim.robot import LEG_JOINTS, RobotIndex, load_model, nominal_qpos


def joints(**values) -> np.ndarray:
    """A (10,) leg-joint array from joint names: joints(knee_pitch_r=1.0)."""
    out = np.zeros(len(LEG_JOINTS))
    for name, value in values.items():
        out[LEG_JOINTS.index(name)] = value
    return out


def motors(array: np.ndarray, **expected) -> dict:
    """The named motors' entries of a (10,) motor array."""
    return {name: float(array[A.LEG_MOTORS.index(name)]) for name in expected}


def test_the_transmission_by_hand():
    # hip: the differential splits roll and pitch onto two motors, half each
    tau = A.motor_torque_nm(joints(hip_roll_r=2.0, hip_pitch_r=2.0))
    assert motors(tau, hip_motor_a_r=0, hip_motor_b_r=0) == {"hip_motor_a_r": 0.0, "hip_motor_b_r": -2.0}
    # knee and ankle: the knee motor carries tau_ankle - tau_knee, the ankle motor tau_ankle
    for side, sign in (("r", 1.0), ("l", -1.0)):
        tau = A.motor_torque_nm(joints(**{f"knee_pitch_{side}": 1.0, f"ankle_pitch_{side}": 3.0}))
        assert motors(tau, **{f"knee_motor_{side}": 0, f"ankle_motor_{side}": 0}) == {
            f"knee_motor_{side}": sign * 2.0, f"ankle_motor_{side}": sign * 3.0}
    # a knee bend alone turns the ankle motor too: the linkage holds the foot's angle to the thigh
    b_dot = A.motor_velocity_radps(joints(knee_pitch_r=1.0))
    assert motors(b_dot, knee_motor_r=0, ankle_motor_r=0) == {"knee_motor_r": -1.0, "ankle_motor_r": 1.0}
    assert np.count_nonzero(b_dot) == 2


def test_the_differential_halves_and_the_linkage_changes_the_copper_loss():
    """Per leg c [tau_yaw^2 + (tau_roll^2 + tau_pitch^2) / 2 + (tau_ankle - tau_knee)^2 + tau_ankle^2]."""
    c = A.BEAR_KOALA.copper_loss_w_per_nm2
    at_rest = np.zeros(len(LEG_JOINTS))
    loss = lambda tau: float(A.motor_electrical_power_w(tau, at_rest).sum())
    per_joint = lambda tau: float(A.joint_electrical_power_w(tau, at_rest).sum())
    hip = joints(hip_roll_l=2.0, hip_pitch_l=2.0)
    assert per_joint(hip) == pytest.approx(8 * c) and loss(hip) == pytest.approx(4 * c)
    same = joints(knee_pitch_r=1.0, ankle_pitch_r=1.0)  # the knee motor idles
    opposed = joints(knee_pitch_r=1.0, ankle_pitch_r=-1.0)  # the knee motor carries 2 N m
    assert per_joint(same) == per_joint(opposed) == pytest.approx(2 * c)
    assert loss(same) == pytest.approx(1 * c) and loss(opposed) == pytest.approx(5 * c)
    assert loss(joints(hip_yaw_r=3.0)) == pytest.approx(9 * c)  # the yaw motor drives its joint alone

    rng = np.random.default_rng(0)
    tau = rng.normal(0, 3, (50, len(LEG_JOINTS)))
    by_hand = 0.0
    for side in ("r", "l"):
        t = {k: tau[:, LEG_JOINTS.index(f"{k}_{side}")] for k in ("hip_yaw", "hip_roll", "hip_pitch", "knee_pitch", "ankle_pitch")}
        by_hand = by_hand + c * (t["hip_yaw"] ** 2 + 0.5 * (t["hip_roll"] ** 2 + t["hip_pitch"] ** 2)
                                 + (t["ankle_pitch"] - t["knee_pitch"]) ** 2 + t["ankle_pitch"] ** 2)
    np.testing.assert_allclose(A.motor_electrical_power_w(tau, np.zeros_like(tau)).sum(axis=1), by_hand)


def test_the_transmission_conserves_power():
    rng = np.random.default_rng(1)
    tau, qd = rng.normal(0, 3, (200, len(LEG_JOINTS))), rng.normal(0, 5, (200, len(LEG_JOINTS)))
    np.testing.assert_allclose((A.motor_torque_nm(tau) * A.motor_velocity_radps(qd)).sum(axis=1), (tau * qd).sum(axis=1))
    np.testing.assert_allclose(A.JOINT_FROM_MOTOR @ A.MOTOR_FROM_JOINT, np.eye(len(LEG_JOINTS)), atol=1e-12)
    ideal = A.ActuatorElectrics("ideal", 0.35, 0.0, 9.0, False, "")
    np.testing.assert_allclose(A.motor_electrical_power_w(tau, qd, ideal).sum(axis=1), (tau * qd).sum(axis=1))
    assert A.motor_torque_nm(tau.reshape(4, 50, 10)).shape == (4, 50, 10)  # any leading shape
    with pytest.raises(ValueError, match="tau_joint_nm"):
        A.motor_torque_nm(np.zeros((3, 5)))


def test_the_per_motor_limit():
    """The joint clamp (+-10.5 N m each) can overload the knee motor, never a hip motor; the
    hip differential gives hip pitch twice the clamp's torque when roll is idle."""
    peak = A.MOTOR_PEAK_TORQUE_NM
    assert not A.motor_over_limit(joints(hip_roll_r=peak, hip_pitch_r=-peak, hip_yaw_r=peak)).any()
    assert not A.motor_over_limit(joints(hip_pitch_l=2 * peak)).any()
    over = A.motor_over_limit(joints(knee_pitch_r=peak, ankle_pitch_r=-1.0))
    assert [A.LEG_MOTORS[i] for i in np.flatnonzero(over)] == ["knee_motor_r"]
    assert not A.motor_over_limit(joints(knee_pitch_r=peak, ankle_pitch_r=1.0)).any()


def test_the_knee_and_ankle_turn_about_one_axis_in_one_sense():
    """The sign of tau_ankle - tau_knee (sim/actuator.py) holds because our knee and ankle
    hinges share their axis and sense, as in Westwood's kinematics: checked on the MJCF."""
    model = load_model()
    data, index = mujoco.MjData(model), RobotIndex.of(model)
    rng = np.random.default_rng(2)
    axis = lambda name: data.xaxis[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)]
    for _ in range(5):
        data.qpos[:] = nominal_qpos(model, index)
        data.qpos[index.leg_qpos] += rng.uniform(-0.5, 0.5, len(LEG_JOINTS))
        mujoco.mj_forward(model, data)
        for side in ("r", "l"):
            np.testing.assert_allclose(axis(f"knee_pitch_{side}"), axis(f"ankle_pitch_{side}"), atol=1e-9)
    lo, hi = (model.jnt_range[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "knee_pitch_r")])
    assert lo < 0 < hi < -lo  # the knee bends negative, as in Westwood's (range -2.5 .. 0.25 rad)


def test_the_band_of_the_copper_loss_coefficient():
    c = {level: a.copper_loss_w_per_nm2 for level, a in A.COPPER_LOSS_BAND.items()}
    assert c["low"] == pytest.approx(1.22, abs=0.01) and c["high"] == pytest.approx(4.90, abs=0.01)
    assert A.BEAR_KOALA.copper_loss_w_per_nm2 == pytest.approx(2.45, abs=0.01)
    assert all(a.torque_constant_nm_per_a == A.BEAR_KOALA.torque_constant_nm_per_a for a in A.COPPER_LOSS_BAND.values())
