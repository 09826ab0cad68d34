import math

import numpy as np
import pytest

from sim import metrics


def test_power_and_energy_known_values():
    tau = np.array([[1.0, -2.0], [0.5, 0.5]])
    qd = np.array([[3.0, 1.0], [-2.0, 0.0]])
    assert np.allclose(metrics.motor_power(tau, qd), [5.0, 1.0])
    assert metrics.mean_motor_power(tau, qd) == pytest.approx(3.0)
    assert metrics.motor_energy(tau, qd, 0.5) == pytest.approx(3.0)
    assert np.allclose(metrics.cumulative_energy(tau, qd, 0.5), [2.5, 3.0])


def test_constant_power_over_a_window():
    n, dt = 1000, 0.001
    tau = np.full((n, 10), 0.5)
    qd = np.full((n, 10), -0.4)  # 10 joints x 0.2 W = 2 W
    assert metrics.mean_motor_power(tau, qd) == pytest.approx(2.0)
    assert metrics.motor_energy(tau, qd, dt) == pytest.approx(2.0)


def test_steady_window_and_speed():
    t = np.arange(0, 4, 0.001)
    win = metrics.steady_window(t, 1.0)
    assert win.sum() == 3000
    yaw = np.full(len(t), math.pi / 2)  # heading along +y
    v = np.zeros((len(t), 3))
    v[:, 1] = 0.1
    v_h = metrics.heading_velocity(v, yaw)
    assert np.allclose(v_h[:, 0], 0.1) and np.allclose(v_h[:, 1], 0.0, atol=1e-12)
    assert metrics.mean_forward_speed(v_h[win, 0]) == pytest.approx(0.1)
    assert metrics.speed_tracking_error(0.09, 0.1) == pytest.approx(0.01)


def test_yaw_from_quat():
    half = 0.3
    quat = np.array([[math.cos(half), 0, 0, math.sin(half)]])
    assert metrics.yaw_from_quat(quat)[0] == pytest.approx(0.6)


def test_height_cot_length():
    z = np.array([0.4, 0.5])
    assert metrics.body_height_stats(z) == pytest.approx((0.45, 0.05))
    assert metrics.cost_of_transport(9.81, 2.0, 0.5) == pytest.approx(1.0)
    assert math.isnan(metrics.cost_of_transport(1.0, 2.0, 0.0))
    assert metrics.episode_length_s(np.zeros(250), 0.002) == pytest.approx(0.5)


def test_episode_metrics_on_a_synthetic_walk():
    dt, n = 0.001, 5000
    t = np.arange(n) * dt
    pos = np.zeros((n, 3))
    pos[:, 0] = 0.2 * t
    pos[:, 2] = 0.44 + 0.01 * np.sin(2 * np.pi * t)
    quat = np.tile([1.0, 0, 0, 0], (n, 1))
    vel = np.zeros((n, 3))
    vel[:, 0] = 0.2
    tau = np.full((n, 10), 1.0)
    qd = np.full((n, 10), 0.3)
    out = metrics.episode_metrics(t_s=t, base_pos=pos, base_quat=quat, base_linvel=vel, tau=tau, qd=qd,
                                  dt_s=dt, mass_kg=5.0, command_vx_mps=0.25, warmup_s=1.0)
    assert out["speed_mean_mps"] == pytest.approx(0.2)
    assert out["speed_error_mps"] == pytest.approx(0.05)
    assert out["power_mean_w"] == pytest.approx(3.0)
    assert out["energy_j"] == pytest.approx(12.0)
    assert out["body_height_mean_m"] == pytest.approx(0.44, abs=1e-4)
    assert out["body_height_std_m"] == pytest.approx(0.01 / math.sqrt(2), rel=1e-2)
    assert out["cost_of_transport"] == pytest.approx(12.0 / (5.0 * 9.81 * 0.8))
    assert out["duration_s"] == pytest.approx(5.0) and out["measured_s"] == pytest.approx(4.0)


def test_mean_yaw_rate_unwraps_the_heading():
    t = np.arange(0.0, 20.0, 0.001)
    yaw = np.angle(np.exp(1j * 0.3 * t))  # 6 rad in 20 s: wraps past +pi once
    assert abs(metrics.mean_yaw_rate(yaw, t[-1] - t[0]) - 0.3) < 1e-6
    assert math.isnan(metrics.mean_yaw_rate(yaw[:1], 0.0))


def test_energy_models_on_values_worked_out_by_hand():
    from dataclasses import replace

    from sim.actuator import BEAR_KOALA

    actuator = replace(BEAR_KOALA, torque_constant_nm_per_a=0.5, winding_resistance_ohm=0.5)  # R / k_t^2 = 2 W/(N m)^2
    tau = np.array([[1.0, -2.0], [0.5, 0.5]])
    qd = np.array([[3.0, 1.0], [-2.0, 0.0]])
    # joint powers tau qd: [[3, -2], [-1, 0]]; copper 2 tau^2: [[2, 8], [0.5, 0.5]]
    assert np.allclose(metrics.joint_power(tau, qd), [[3.0, -2.0], [-1.0, 0.0]])
    assert np.allclose(metrics.positive_mechanical_power(tau, qd), [3.0, 0.0])
    per_joint = lambda regen: metrics.electrical_power(tau, qd, actuator, regeneration=regen, per_motor=False)
    assert np.allclose(per_joint(True), [3 - 2 + 2 + 8, -1 + 0.5 + 0.5])
    assert np.allclose(per_joint(False), [5 + 6, 0 + 0.5])
    assert np.allclose(metrics.motor_power(tau, qd), [5.0, 1.0])  # the paper's, unchanged


def test_electrical_power_per_motor_by_hand():
    """Sample 0, right hip: roll and pitch 1 N m, roll at 1 rad/s. The differential's motors carry
    0 and -1 N m at 1 and -1 rad/s: 0 W and 1 + 2 * 1 = 3 W, where one actuator per joint would
    draw (1 + 2) + 2 = 5 W. Sample 1, right knee 1 N m at 1 rad/s and ankle 1 N m at -4 rad/s: the
    knee motor carries tau_a - tau_k = 0, the ankle motor 1 N m at qd_k + qd_a = -3 rad/s, so it
    generates 3 - 2 = 1 W: 0 W without regeneration, -1 W with it (per joint: 3 W and 1 W)."""
    from dataclasses import replace

    from sim.actuator import BEAR_KOALA
    from sim.robot import LEG_JOINTS

    actuator = replace(BEAR_KOALA, torque_constant_nm_per_a=0.5, winding_resistance_ohm=0.5)  # c = 2 W/(N m)^2
    tau, qd = np.zeros((2, len(LEG_JOINTS))), np.zeros((2, len(LEG_JOINTS)))
    j = LEG_JOINTS.index
    tau[0, [j("hip_roll_r"), j("hip_pitch_r")]] = 1.0
    qd[0, j("hip_roll_r")] = 1.0
    tau[1, [j("knee_pitch_r"), j("ankle_pitch_r")]] = 1.0
    qd[1, [j("knee_pitch_r"), j("ankle_pitch_r")]] = (1.0, -4.0)
    power = lambda regen, per_motor: metrics.electrical_power(tau, qd, actuator, regeneration=regen, per_motor=per_motor)
    assert np.allclose(power(False, True), [3.0, 0.0]) and np.allclose(power(True, True), [3.0, -1.0])
    assert np.allclose(power(False, False), [5.0, 3.0]) and np.allclose(power(True, False), [5.0, 1.0])
    assert np.allclose(metrics.electrical_power(tau, qd, actuator, regeneration=True), power(True, True))  # the default


def test_energy_models_order_and_zero_resistance():
    """Every motor: max(p, 0) >= p, so regen <= no regen; copper losses only add; without copper
    loss the regenerating model is the mechanical power (the transmission conserves power)."""
    from dataclasses import replace

    from sim.actuator import BEAR_KOALA, motor_torque_nm, motor_velocity_radps

    rng = np.random.default_rng(3)
    tau, qd = rng.normal(size=(200, 10)), rng.normal(size=(200, 10))
    positive, paper = metrics.positive_mechanical_power(tau, qd), metrics.motor_power(tau, qd)
    regen = metrics.electrical_power(tau, qd, regeneration=True)
    plain = metrics.electrical_power(tau, qd, regeneration=False)
    assert np.all(positive <= paper + 1e-12) and np.all(regen <= plain + 1e-12)
    ideal = replace(BEAR_KOALA, winding_resistance_ohm=0.0)
    motor_positive = np.maximum(motor_torque_nm(tau) * motor_velocity_radps(qd), 0.0).sum(axis=1)
    assert np.allclose(metrics.electrical_power(tau, qd, ideal, regeneration=False), motor_positive)
    assert np.all(plain >= motor_positive - 1e-12)
    assert np.allclose(metrics.electrical_power(tau, qd, ideal, regeneration=True), (tau * qd).sum(axis=1))
    per_joint = metrics.electrical_power(tau, qd, ideal, regeneration=False, per_motor=False)
    assert np.allclose(per_joint, positive) and not np.allclose(per_joint, motor_positive)


def test_actuator_constants_and_checks():
    from sim.actuator import BEAR_KOALA, ActuatorElectrics

    assert BEAR_KOALA.torque_constant_nm_per_a * 30.0 == pytest.approx(10.5)  # 30 A peak current: 10.5 N m
    assert BEAR_KOALA.copper_loss_w_per_nm2 == pytest.approx(0.3 / 0.35 ** 2)
    assert BEAR_KOALA.motor_torque_constant_nm_per_a == pytest.approx(0.35 / 9.0)
    assert "estimate" in BEAR_KOALA.describe() and "source" not in BEAR_KOALA.identity()
    with pytest.raises(ValueError, match="torque_constant_nm_per_a"):
        ActuatorElectrics("x", 0.0, 0.3, 9.0, True, "")
    with pytest.raises(ValueError, match="winding_resistance_ohm"):
        ActuatorElectrics("x", 0.35, -1.0, 9.0, True, "")


def test_episode_metrics_report_every_energy_model_from_the_same_record():
    from sim.actuator import BEAR_KOALA, COPPER_LOSS_BAND

    dt, n = 0.001, 3000
    t = np.arange(n) * dt
    tau = np.tile([1.0, -1.0], (n, 5))
    qd = np.tile([0.5, 0.5], (n, 5))  # five joints at +0.5 W, five at -0.5 W
    out = metrics.episode_metrics(t_s=t, base_pos=np.zeros((n, 3)) + [0, 0, 0.44], base_quat=np.tile([1.0, 0, 0, 0], (n, 1)),
                                  base_linvel=np.zeros((n, 3)), tau=tau, qd=qd, dt_s=dt, mass_kg=5.0,
                                  command_vx_mps=0.0, warmup_s=1.0)
    assert out["power_mean_w"] == pytest.approx(5.0) and out["positive_power_w"] == pytest.approx(2.5)
    # per leg the motors carry torques (1, 1, 0, 2, 1) N m: copper loss 7 c, where one actuator per
    # joint would lose 5 c; each motor's mechanical power (at most 1 W) is below its copper loss,
    # so no motor generates and both electrical models give the same 14 c
    for level, constants in (("", BEAR_KOALA), *((f"_{k}", a) for k, a in COPPER_LOSS_BAND.items())):
        c = constants.copper_loss_w_per_nm2
        assert out[f"electrical_regen_power{level}_w"] == pytest.approx(14 * c)
        assert out[f"electrical_power{level}_w"] == pytest.approx(14 * c)
    assert out["electrical_power_low_w"] < out["electrical_power_w"] < out["electrical_power_high_w"]


def test_band_metric_names_and_the_identity_of_stored_metrics():
    from sim.actuator import COPPER_LOSS_BAND

    assert metrics.band_metric("electrical_regen_power_w", "high") == "electrical_regen_power_high_w"
    with pytest.raises(ValueError, match="power_mean_w"):
        metrics.band_metric("power_mean_w", "low")
    identity = metrics.metrics_identity()
    assert identity["version"] >= 3 and set(identity["band"]) == set(COPPER_LOSS_BAND)
