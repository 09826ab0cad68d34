"""Standing balance with the whole-body QP (torque mode): the low level of the MPC stack.

Tracks a CoM position over the support polygon, an upright base and the nominal leg
posture with all four foot points in stance. A failed solve falls back to a joint PD hold
of the nominal pose (a safe torque command), is counted and never raises.
"""

from __future__ import annotations

import mujoco
import numpy as np

from controllers.wbc.qp import WbcConfig, WholeBodyQP
from sim.controller import Observation
from sim.pinocchio_model import build_pinocchio, q_from_mujoco, v_from_mujoco
from sim.robot import (KD_LEG, KP_LEG, NOMINAL_ARM_Q, NOMINAL_LEG_Q, TORQUE_LIMIT_NM, RobotIndex,
                       load_model)


def arm_servo_torque(model: mujoco.MjModel, index: RobotIndex, qpos: np.ndarray, qvel: np.ndarray,
                     ctrl: np.ndarray) -> np.ndarray:
    """Generalized force of MuJoCo's arm position servos, (nv,) (zero outside the arm dofs)."""
    act = index.arm_act
    joints = model.actuator_trnid[act, 0]
    qa, da = model.jnt_qposadr[joints], model.jnt_dofadr[joints]
    kp, kv = model.actuator_gainprm[act, 0], -model.actuator_biasprm[act, 2]
    force = kp * (ctrl[act] - qpos[qa]) - kv * qvel[da]
    tau = np.zeros(model.nv)
    tau[da] = np.clip(force, model.actuator_forcerange[act, 0], model.actuator_forcerange[act, 1])
    return tau


def pd_hold_torque(q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """The safe command of the model-based controllers when a QP fails: a PD hold of the
    nominal leg pose with the paper's joint gains, clamped at the torque limit."""
    return np.clip(KP_LEG * (NOMINAL_LEG_Q - q) - KD_LEG * qd, -TORQUE_LIMIT_NM, TORQUE_LIMIT_NM)


def qp_diagnostics(solves: int, failures: int, solve_times_s: list) -> dict:
    """Counters and solve times of a QP-based controller (MPC and WBC report the same keys)."""
    times = np.array(solve_times_s) if solve_times_s else np.zeros(1)
    return {"qp_solves": solves, "qp_failures": failures, "qp_solve_time_mean_s": float(times.mean()),
            "qp_solve_time_p99_s": float(np.percentile(times, 99))}


class WbcBalanceController:
    name = "wbc_balance"
    command_mode = "torque"
    kp = None
    kd = None

    def __init__(self, control_period_s: float = 0.002, solver: str = WbcConfig.solver, com_kp: float = 60.0,
                 com_kd: float = 12.0, ori_kp: float = 80.0, ori_kd: float = 12.0, posture_kp: float = 40.0,
                 posture_kd: float = 4.0, com_weight: float = 100.0, ori_weight: float = 10.0,
                 posture_weight: float = 0.1):
        self.control_period_s = control_period_s
        self.mj = load_model()
        self.index = RobotIndex.of(self.mj)
        self.robot = build_pinocchio(self.mj)
        self.leg_v = self.index.leg_dof  # MuJoCo dof indices == Pinocchio v indices
        self.qp = WholeBodyQP(self.robot, self.leg_v, WbcConfig(solver=solver).resolved(self.mj), joint_damping=self.mj.dof_damping.copy())
        self.gains = dict(com_kp=com_kp, com_kd=com_kd, ori_kp=ori_kp, ori_kd=ori_kd, posture_kp=posture_kp,
                          posture_kd=posture_kd, com_weight=com_weight, ori_weight=ori_weight,
                          posture_weight=posture_weight)
        self.arm_ctrl = np.zeros(self.mj.nu)
        self.arm_ctrl[self.index.arm_act] = NOMINAL_ARM_Q
        self.stats = {"solves": 0, "failures": 0, "solve_time_s": []}

    def reset(self, obs: Observation) -> None:
        self.qp.reset_solver()
        priv = obs.privileged
        q, v = q_from_mujoco(priv.qpos), v_from_mujoco(priv.qpos, priv.qvel)
        self.qp.update(q, v)
        support = self.qp.p_points.mean(axis=0)
        self.com_target = np.array([support[0], support[1], self.qp.com[2]])
        self.stats = {"solves": 0, "failures": 0, "solve_time_s": []}

    def act(self, obs: Observation) -> np.ndarray:
        g = self.gains
        priv = obs.privileged
        q, v = q_from_mujoco(priv.qpos), v_from_mujoco(priv.qpos, priv.qvel)
        qp = self.qp
        qp.update(q, v)
        com_acc = g["com_kp"] * (self.com_target - qp.com) - g["com_kd"] * qp.com_vel
        posture = g["posture_kp"] * (NOMINAL_LEG_Q - obs.q) - g["posture_kd"] * obs.qd
        tasks = [qp.com_task(com_acc, g["com_weight"]), qp.upright_task(g["ori_kp"], g["ori_kd"], g["ori_weight"]),
                 qp.posture_task(self.leg_v, posture, g["posture_weight"])]
        tau_ext = arm_servo_torque(self.mj, self.index, priv.qpos, priv.qvel, self.arm_ctrl)
        sol = qp.solve_tasks(tasks, np.ones(4, dtype=bool), tau_ext)
        self.stats["solves"] += 1
        self.stats["solve_time_s"].append(sol.solve_time_s)
        if not sol.ok:
            self.stats["failures"] += 1
            return pd_hold_torque(obs.q, obs.qd)
        return np.clip(sol.tau[self.leg_v - 6], -TORQUE_LIMIT_NM, TORQUE_LIMIT_NM)

    def diagnostics(self) -> dict:
        return {**qp_diagnostics(self.stats["solves"], self.stats["failures"], self.stats["solve_time_s"]),
                "uses_privileged_state": True}
