"""The loop delay the model-based walkers expect: estimated from their own torques' effect,
the state predicted over it with Pinocchio, and walking at 10 / 20 ms of action latency."""

import warnings

import mujoco
import numpy as np
import pytest

from controllers.mpc.centroidal import CentroidalMpcController
from controllers.mpc.controller import MpcConfig, MpcController
from controllers.mpc.latency import CommandHistory, contact_rows, mujoco_from_pinocchio, predict_state
from controllers.wbc.balance import arm_servo_torque
from sim.harness import EpisodeConfig, VelocityCommand, run_episode
from sim.mujoco_engine import MujocoEngine
from sim.physics import PhysicsVariation
from sim.pinocchio_model import q_from_mujoco, v_from_mujoco
from sim.robot import NOMINAL_LEG_Q

warnings.filterwarnings("ignore")


def test_applied_torque_is_the_latest_command_returned_a_delay_earlier():
    h = CommandHistory(2, keep_s=0.01)
    h.record(0.000, [1.0, 1.0], trim=False)
    h.record(0.002, [2.0, 2.0], trim=False)
    h.record(0.004, [3.0, 3.0], trim=False)
    u = h.applied(np.array([0.0005, 0.0025, 0.0045, 0.0065]), np.array([0.0, 0.002, 0.003]))
    assert u[0, :, 0].tolist() == [1.0, 2.0, 3.0, 3.0]  # no delay
    assert u[1, :, 0].tolist() == [0.0, 1.0, 2.0, 3.0]  # 2 ms: zero before the first command acts
    assert u[2, :, 0].tolist() == [0.0, 0.0, 1.0, 2.0]  # 3 ms
    h.record(0.050, [4.0, 4.0], trim=True)  # keeps the last command older than keep_s before now
    assert len(h.times_s) == 2 and h.applied(np.array([0.01]), np.array([0.0]))[0, 0, 0] == 3.0


def test_mujoco_and_pinocchio_states_convert_both_ways():
    rng = np.random.default_rng(0)
    qpos, qvel = rng.normal(size=23), rng.normal(size=22)
    qpos[3:7] /= np.linalg.norm(qpos[3:7])
    back = mujoco_from_pinocchio(q_from_mujoco(qpos), v_from_mujoco(qpos, qvel))
    np.testing.assert_allclose(back[0], qpos, atol=1e-15)
    np.testing.assert_allclose(back[1], qvel, atol=1e-14)


def test_prediction_matches_mujoco_over_20_ms_of_known_torques():
    """From a standing state, 20 ms of recorded torques: Pinocchio's rigid-contact prediction
    against MuJoCo's own steps of the same torques (soft contacts, the real thing)."""
    controller = MpcController()
    sim = MujocoEngine()
    sim.configure(controller)
    sim.reset()
    m, d, idx = sim.model, sim.data, sim.index
    for _ in range(300):  # settle on the floor under a PD hold
        d.ctrl[idx.leg_act] = 30.0 * (NOMINAL_LEG_Q - d.qpos[idx.leg_qpos]) - 1.0 * d.qvel[idx.leg_dof]
        mujoco.mj_step(m, d)
    q0, v0 = q_from_mujoco(d.qpos), v_from_mujoco(d.qpos, d.qvel)
    qp = controller.qp
    qp.update(q0, v0)
    contact = d.sensordata[idx.sens_touch] > 1.0
    assert contact.all()
    rng = np.random.default_rng(1)
    hold = 30.0 * (NOMINAL_LEG_Q - d.qpos[idx.leg_qpos]) - 1.0 * d.qvel[idx.leg_dof]
    torques = hold + rng.uniform(-1.0, 1.0, (20, 10))  # 20 steps of 1 ms around the holding torques
    C, Cdot_v = contact_rows(qp.J_points, qp.Jdot_v_points, qp.p_points, contact)
    tau_ext = arm_servo_torque(controller.mj, controller.index, d.qpos, d.qvel, controller.arm_ctrl)
    q, v = predict_state(qp.robot.model, q0, v0, qp.M, qp.h, C, Cdot_v, tau_ext, controller.leg_v, torques, 0.001)
    for u in torques:
        d.ctrl[idx.leg_act] = u
        mujoco.mj_step(m, d)
    qpos, qvel = mujoco_from_pinocchio(q, v)
    # the legs' joint velocities change by ~0.1 rad/s over the window; the rigid-contact prediction
    # is closer than assuming no change (measured: 0.079 against 0.094 rad/s; MuJoCo's contacts
    # are soft, solref 0.02 s, as long as the window)
    change = np.abs(d.qvel[idx.leg_dof] - mujoco_from_pinocchio(q0, v0)[1][idx.leg_dof]).max()
    err = np.abs(qvel[idx.leg_dof] - d.qvel[idx.leg_dof]).max()
    assert change > 0.05 and err < change
    assert np.abs(qpos[idx.leg_qpos] - d.qpos[idx.leg_qpos]).max() < 1e-3
    assert np.abs(qpos[:3] - d.qpos[:3]).max() < 1e-3


@pytest.mark.parametrize("action_s, sensor_s", [(0.0, 0.0), (0.01, 0.0), (0.02, 0.0), (0.01, 0.005)])
@pytest.mark.parametrize("privileged, tolerance_s", [(True, 1e-9), (False, 0.005)])
def test_the_loop_delay_is_estimated_from_the_torques_effect(action_s, sensor_s, privileged, tolerance_s):
    """Exact on the true state; on the estimator's, within 5 ms (it reads 7 ms at 10, 16 at 20: the
    leg kinematics miss the feet settling into the floor)."""
    controller = MpcController(privileged_state=privileged)
    run_episode(controller, EpisodeConfig(duration_s=0.4, init_joint_noise_rad=0.02, seed=3, physics=PhysicsVariation(
        action_latency_s=action_s, sensor_latency_s=sensor_s)))
    assert controller.diagnostics()["loop_delay_s"] == pytest.approx(action_s + sensor_s, abs=tolerance_s)


def test_a_told_delay_is_not_estimated():
    controller = MpcController(loop_delay_s=0.015)
    run_episode(controller, EpisodeConfig(duration_s=0.2))
    assert controller.delay_estimator is None and controller.diagnostics()["loop_delay_s"] == 0.015
    with pytest.raises(ValueError, match="loop_delay_s"):
        MpcConfig(loop_delay_s=-0.01)


def _walk(controller, latency_s: float, seconds: float = 5.0, speed: float = 0.15, seed: int = 1):
    result = run_episode(controller, EpisodeConfig(duration_s=seconds, command=VelocityCommand.constant(speed),
                                                   init_joint_noise_rad=0.02, seed=seed,
                                                   physics=PhysicsVariation(action_latency_s=latency_s)))
    rec = result.record
    start = int(2.0 / 0.001)
    speed_mps = (rec.base_pos[-1, 0] - rec.base_pos[start, 0]) / (rec.t[-1] - rec.t[start])
    return result, speed_mps


def test_mpc_walks_at_20_ms_of_action_latency():
    result, speed = _walk(MpcController(), 0.02)
    assert not result.fell and abs(speed - 0.15) < 0.03
    assert result.diagnostics["loop_delay_s"] == pytest.approx(0.02, abs=0.005)


@pytest.mark.parametrize("privileged", [True, pytest.param(False, marks=pytest.mark.xfail(
    reason="issue 43, open: on the estimator the delay reads 6 ms of 10 and it fell at 3.5 s (seed 1)", strict=False))])
def test_centroidal_mpc_walks_at_10_ms_of_action_latency(privileged):
    result, speed = _walk(CentroidalMpcController(walking=MpcConfig(privileged_state=privileged)), 0.01)
    assert not result.fell and abs(speed - 0.15) < 0.03
    assert result.diagnostics["loop_delay_s"] == pytest.approx(0.01, abs=0.005)
