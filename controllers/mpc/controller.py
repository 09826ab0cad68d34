"""Model-based walking: DCM footstep MPC (50 Hz) over a whole-body QP (500 Hz), torque mode.

Single support of ``step_time_s`` alternates between the feet; at each replanning the
footstep QP (``controllers.mpc.dcm``) places the swing foot from the measured DCM, so a
push moves the next footstep. The swing foot follows a parabola of apex ``swing_apex_m``
towards the latest plan; touchdown ends the step early (after half the swing) or late
(the swing keeps descending up to ``max_step_time_s``). The stance foot's centre of
pressure is set by DCM feedback within the foot's length; the whole-body QP turns CoM,
base orientation, swing-foot and posture tasks into joint torques. Uses privileged base
state (position, velocity): documented in ``diagnostics``.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.mpc.dcm import StepConfig, omega, plan_footsteps
from controllers.wbc.balance import arm_servo_torque
from controllers.wbc.qp import WbcConfig, WholeBodyQP
from sim.controller import Observation
from sim.pinocchio_model import build_pinocchio, q_from_mujoco, v_from_mujoco
from sim.robot import KD_LEG, KP_LEG, NOMINAL_ARM_Q, NOMINAL_LEG_Q, TORQUE_LIMIT_NM, RobotIndex, load_model

RIGHT, LEFT = 0, 1


class MpcController:
    name = "mpc"
    command_mode = "torque"
    kp = None
    kd = None

    def __init__(self, control_period_s: float = 0.002, plan_period_s: float = 0.02, solver: str = "osqp",
                 step_time_s: float = 0.22, max_step_time_s: float = 0.30, swing_apex_m: float = 0.035,
                 stand_before_s: float = 0.6, dcm_gain: float = 2.0):
        self.control_period_s = control_period_s
        self.plan_every = max(1, int(round(plan_period_s / control_period_s)))
        self.mj = load_model()
        self.index = RobotIndex.of(self.mj)
        self.robot = build_pinocchio(self.mj)
        self.leg_v = self.index.leg_dof
        self.qp = WholeBodyQP(self.robot, self.leg_v, WbcConfig(solver=solver), joint_damping=self.mj.dof_damping.copy())
        self.step_cfg = StepConfig(step_time_s=step_time_s)
        self.max_step_time_s, self.apex, self.stand_before_s, self.dcm_gain = max_step_time_s, swing_apex_m, stand_before_s, dcm_gain
        self.arm_ctrl = np.zeros(self.mj.nu)
        self.arm_ctrl[self.index.arm_act] = NOMINAL_ARM_Q

    # ------------------------------------------------------------------ state
    def reset(self, obs: Observation) -> None:
        self._update(obs)
        self.t0 = obs.t_s
        self.z_com = self.qp.com[2]
        self.stance = LEFT  # the right foot swings first
        self.step_start = None
        self.swing_start_xy = None
        self.target = None
        self.ticks = 0
        self.yaw_des = 0.0
        self.stats = {"solves": 0, "failures": 0, "plan_failures": 0, "steps": 0, "early_touchdowns": 0,
                      "late_touchdowns": 0, "solve_time_s": []}

    def _update(self, obs: Observation):
        priv = obs.privileged
        self.qpos, self.qvel = priv.qpos, priv.qvel
        self.q, self.v = q_from_mujoco(priv.qpos), v_from_mujoco(priv.qpos, priv.qvel)
        self.qp.update(self.q, self.v)
        self.contact = priv.foot_contact  # (4,) toe_r, heel_r, toe_l, heel_l

    def foot_points(self, foot: int) -> tuple[int, int]:
        return (0, 1) if foot == RIGHT else (2, 3)

    def foot_center(self, foot: int) -> np.ndarray:
        a, b = self.foot_points(foot)
        return 0.5 * (self.qp.p_points[a] + self.qp.p_points[b])

    # ------------------------------------------------------------------ control
    def act(self, obs: Observation) -> np.ndarray:
        self._update(obs)
        t = obs.t_s - self.t0
        qp = self.qp
        w = omega(self.step_cfg.z0_m)
        com, com_vel = qp.com, qp.com_vel
        xi = com[:2] + com_vel[:2] / w
        stance_pts = np.ones(4, dtype=bool)
        tasks = []
        cop = None
        if t < self.stand_before_s:
            # shift the weight towards the first stance foot: the DCM must start on the
            # inner side of it by the steady lateral offset before the other foot lifts
            centre = 0.5 * (self.foot_center(RIGHT) + self.foot_center(LEFT))[:2]
            first = self.foot_center(self.stance)[:2]
            b_lat = self.step_cfg.nominal_width_m / (math.exp(w * self.step_cfg.step_time_s) + 1.0)
            shift = min(1.0, t / (0.7 * self.stand_before_s))
            goal = first + (centre - first) * (b_lat / max(np.linalg.norm(centre - first), 1e-6))
            cop = centre + (goal - centre) * (3 * shift**2 - 2 * shift**3)
        else:
            if self.step_start is None:
                self._start_step(t)
            swing = 1 - self.stance
            elapsed = t - self.step_start
            T = self.step_cfg.step_time_s
            touching = self.contact[list(self.foot_points(swing))].any()
            if (touching and elapsed > 0.5 * T) or elapsed > self.max_step_time_s:
                if elapsed < T:
                    self.stats["early_touchdowns"] += 1
                elif elapsed > T + 0.01:
                    self.stats["late_touchdowns"] += 1
                self.stance = swing
                self._start_step(t)
                swing, elapsed = 1 - self.stance, 0.0
            if self.ticks % self.plan_every == 0 or self.target is None:
                self._plan(xi, T - elapsed, obs.command)
            for k in self.foot_points(swing):
                stance_pts[k] = False
            tasks += self._swing_tasks(swing, elapsed, T)
            # DCM feedback on the CoP: xi_ref is where the DCM must be for the planned step
            xi_ref = self.plan_dcm_end - (self.plan_dcm_end - self.foot_center(self.stance)[:2]) * (
                1.0 - math.exp(-w * max(T - elapsed, 0.0)))
            cop = self.foot_center(self.stance)[:2] + self.dcm_gain * (xi - xi_ref)
            cop = self._clamp_to_foot(cop, self.stance)
        com_acc = np.zeros(3)
        com_acc[:2] = w * w * (com[:2] - cop)
        if t < self.stand_before_s:
            com_acc[:2] = 40.0 * (cop - com[:2]) - 10.0 * com_vel[:2]
        com_acc[2] = 100.0 * (self.z_com - com[2]) - 20.0 * com_vel[2]
        tasks.append(qp.com_task(com_acc, 100.0))
        yaw_rate = float(obs.command[2]) if t >= self.stand_before_s else 0.0
        self.yaw_des += yaw_rate * self.control_period_s
        tasks.append(qp.upright_task(100.0, 20.0, 10.0, self.yaw_des, yaw_rate))
        posture = 40.0 * (NOMINAL_LEG_Q - obs.q) - 4.0 * obs.qd
        tasks.append(qp.posture_task(self.leg_v, posture, 0.05))
        tau_ext = arm_servo_torque(self.mj, self.index, self.qpos, self.qvel, self.arm_ctrl)
        sol = qp.solve(qp.build(tasks, stance_pts, tau_ext), tau_ext)
        self.ticks += 1
        self.stats["solves"] += 1
        self.stats["solve_time_s"].append(sol.solve_time_s)
        if not sol.ok:
            self.stats["failures"] += 1
            return np.clip(KP_LEG * (NOMINAL_LEG_Q - obs.q) - KD_LEG * obs.qd, -TORQUE_LIMIT_NM, TORQUE_LIMIT_NM)
        return np.clip(sol.tau[self.leg_v - 6], -TORQUE_LIMIT_NM, TORQUE_LIMIT_NM)

    def _start_step(self, t: float) -> None:
        swing = 1 - self.stance
        self.step_start = t
        self.swing_start = [self.qp.p_points[k].copy() for k in self.foot_points(swing)]
        self.swing_start_yaw = self.yaw_des
        self.target = None
        self.stats["steps"] += 1

    def _plan(self, xi: np.ndarray, t_remaining: float, command: np.ndarray) -> None:
        yaw = self.yaw_des
        plan = plan_footsteps(xi, self.foot_center(self.stance)[:2], self.stance == LEFT, t_remaining,
                              command[:2], yaw, self.step_cfg)
        if plan.status != "solved":
            self.stats["plan_failures"] += 1
            if self.target is not None:
                return
        self.target = plan.footsteps[0]
        self.plan_dcm_end = plan.dcm_end[0]

    def _clamp_to_foot(self, cop: np.ndarray, foot: int) -> np.ndarray:
        toe, heel = (self.qp.p_points[k][:2] for k in self.foot_points(foot))
        d = toe - heel
        s = np.clip(np.dot(cop - heel, d) / np.dot(d, d), 0.0, 1.0)
        return heel + s * d  # line foot: the CoP lies on the toe-heel segment

    def _swing_tasks(self, swing: int, elapsed: float, T: float) -> list:
        s = min(elapsed / T, 1.0)
        ds = 1.0 / T if elapsed < T else 0.0
        blend, dblend = 3 * s * s - 2 * s ** 3, (6 * s - 6 * s * s) * ds
        ddblend = (6 - 12 * s) * ds * ds
        start_center = 0.5 * (self.swing_start[0] + self.swing_start[1])
        tasks = []
        for j, k in enumerate(self.foot_points(swing)):
            turn = self.yaw_des - self.swing_start_yaw  # the swing foot turns with the heading
            c, sn = math.cos(turn), math.sin(turn)
            offset = np.array([[c, -sn], [sn, c]]) @ (self.swing_start[j][:2] - start_center[:2])
            goal = self.target + offset
            p_ref = np.empty(3)
            v_ref = np.empty(3)
            a_ref = np.empty(3)
            p_ref[:2] = self.swing_start[j][:2] + (goal - self.swing_start[j][:2]) * blend
            v_ref[:2] = (goal - self.swing_start[j][:2]) * dblend
            a_ref[:2] = (goal - self.swing_start[j][:2]) * ddblend
            z0 = self.swing_start[j][2]
            if elapsed < T:
                p_ref[2] = z0 + self.apex * 4 * s * (1 - s)
                v_ref[2] = self.apex * 4 * (1 - 2 * s) * ds
                a_ref[2] = -8 * self.apex * ds * ds
            else:  # late: keep descending
                p_ref[2], v_ref[2], a_ref[2] = z0 - 0.2 * (elapsed - T), -0.2, 0.0
            p = self.qp.p_points[k]
            vel = self.qp.J_points[k] @ self.v
            acc = a_ref + 400.0 * (p_ref - p) + 40.0 * (v_ref - vel)
            tasks.append(self.qp.point_task(k, acc, 10.0))
        return tasks

    def diagnostics(self) -> dict:
        times = np.array(self.stats["solve_time_s"]) if self.stats["solve_time_s"] else np.zeros(1)
        return {"qp_solves": self.stats["solves"], "qp_failures": self.stats["failures"],
                "plan_failures": self.stats["plan_failures"], "steps": self.stats["steps"],
                "early_touchdowns": self.stats["early_touchdowns"], "late_touchdowns": self.stats["late_touchdowns"],
                "qp_solve_time_mean_s": float(times.mean()), "qp_solve_time_p99_s": float(np.percentile(times, 99)),
                "uses_privileged_state": True}
