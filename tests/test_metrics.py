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
