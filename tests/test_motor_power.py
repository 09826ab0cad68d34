"""The per-joint / per-motor power and motor-limit report of evaluation.motor_power."""

import numpy as np
import pytest

from evaluation import motor_power as M
from sim.actuator import LEG_MOTORS, MOTOR_PEAK_TORQUE_NM
from sim.robot import LEG_JOINTS


def test_over_limit_fraction_counts_samples_per_motor():
    tau = np.zeros((4, len(LEG_JOINTS)))
    tau[:, LEG_JOINTS.index("knee_pitch_l")] = MOTOR_PEAK_TORQUE_NM  # the joint clamp's edge, every sample
    tau[:2, LEG_JOINTS.index("ankle_pitch_l")] = -1.0  # knee motor: tau_k - tau_a = 11.5 N m in two samples
    tau[:, LEG_JOINTS.index("hip_pitch_l")] = 12.0  # over the joint clamp, shared by two hip motors: 6 N m each
    fraction = M.over_limit_fraction(tau)
    assert fraction[LEG_MOTORS.index("knee_motor_l")] == 0.5 and fraction.sum() == 0.5


def test_stand_power_by_model_and_report():
    row = M.measure("stand", 0.0, duration_s=1.0, warmup_s=0.5)
    p = row["power"]
    assert not row["fell"] and len(p) == 3 * 2 * 2
    for where in ("joint", "motor"):
        assert p["low", where, False] < p["central", where, False] < p["high", where, False]  # copper losses dominate
    assert row["any_over"] == 0.0 and (row["max_motor_nm"] < MOTOR_PEAK_TORQUE_NM).all()
    table = M.power_table([row]).splitlines()
    assert len(table) == 2 + 3 and table[3].startswith("| `stand` | 2.45 (central) |")
    assert M.limit_table([row]).splitlines()[2].startswith("| `stand` | 0.00 % | 0.00 % |")
