"""Weighted whole-body QP on Pinocchio's dynamics of BRUCE, solved through qpsolvers.

Decision variables x = [qdd (nv), f (4 x 3 contact forces at toe_r, heel_r, toe_l, heel_l)].
Leg torques follow from the joint rows of the dynamics, so they satisfy them exactly:

    M qdd + h = S^T tau + J_c^T f + tau_ext          (h: Coriolis, gravity, joint damping;
                                                      tau_ext: the arm servos' torques)
    floating-base and arm rows:  M_b qdd + h_b - J_cb^T f - tau_ext_b = 0     (equality)
    stance points:            J_i qdd + Jdot_i qd = 0  (per foot: toe 3 rows,
                              heel 2 rows across the toe-heel line)           (equality)
    leg joint rows:  -10.5 <= tau = M_j qdd + h_j - J_cj^T f - tau_ext_j <= 10.5  (inequality)
    friction pyramids |f_x|, |f_y| <= mu f_z, 0 <= f_z <= f_max; swing points f = 0.

Tasks (weighted least squares, ``Task`` = (name, A, b, weight) meaning ||A x - b||^2):
CoM acceleration, base angular acceleration, centroidal angular momentum rate, contact forces,
swing-foot point accelerations, joint posture, and a small force regularization. Velocities follow Pinocchio (base linear velocity in the
base frame); joint-space quantities are the same as MuJoCo's.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pinocchio as pin
import qpsolvers

from sim.pinocchio_model import PinRobot
from sim.robot import TORQUE_LIMIT_NM

N_POINTS = 4


class Task(NamedTuple):
    name: str
    A: np.ndarray  # (k, nx)
    b: np.ndarray  # (k,)
    weight: float


@dataclass(frozen=True)
class WbcConfig:
    friction: float = 0.5
    max_normal_force_n: float = 150.0
    solver: str = "osqp"
    """Any qpsolvers solver; "osqp" (default) and "proxqp" (proxsuite) are dependencies of the project."""
    eps: float = 1e-6
    """Solver tolerance. OSQP (first-order, then polished to the active set) often stalls short
    of 1e-8 on this problem; 1e-6 converges in a few hundred iterations."""
    force_regularization: float = 1e-4


@dataclass
class WbcSolution:
    ok: bool
    status: str
    qdd: np.ndarray
    forces: np.ndarray  # (4, 3) world frame
    tau: np.ndarray  # (nv - 6,) all actuated rows (legs and arms), Pinocchio joint order
    solve_time_s: float


class WholeBodyQP:
    """Builds and solves the QP; keeps the last solution to warm-start the next solve."""

    def __init__(self, robot: PinRobot, leg_dofs: np.ndarray, config: WbcConfig = WbcConfig(),
                 joint_damping: np.ndarray | None = None):
        self.robot, self.cfg = robot, config
        self.model = robot.model
        self.data = robot.new_data()
        self.nv = self.model.nv
        self.nx = self.nv + 3 * N_POINTS
        self.leg_dofs = np.asarray(leg_dofs)  # indices into v of the torque-controlled joints
        self.damping = np.zeros(self.nv) if joint_damping is None else np.asarray(joint_damping, float)
        self._warm = None

    # ---------------------------------------------------------------- kinematics / dynamics
    def update(self, q: np.ndarray, v: np.ndarray) -> None:
        """Compute M, h and contact Jacobians at (q, v) (Pinocchio conventions)."""
        m, d = self.model, self.data
        self.q, self.v = q, v
        self.M = pin.crba(m, d, q)
        self.M = np.triu(self.M) + np.triu(self.M, 1).T
        self.h = pin.nonLinearEffects(m, d, q, v) + self.damping * v
        pin.forwardKinematics(m, d, q, v, np.zeros(self.nv))
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        self.J_points = np.stack([pin.getFrameJacobian(m, d, f, pin.LOCAL_WORLD_ALIGNED)[:3] for f in self.robot.foot_frames])
        self.Jdot_v_points = np.stack([pin.getFrameClassicalAcceleration(m, d, f, pin.LOCAL_WORLD_ALIGNED).linear
                                       for f in self.robot.foot_frames])
        self.p_points = np.stack([d.oMf[f].translation.copy() for f in self.robot.foot_frames])
        self.com = pin.centerOfMass(m, d, q, v, np.zeros(self.nv))
        self.com_vel = d.vcom[0].copy()
        self.com_drift = d.acom[0].copy()  # Jdot_com v
        self.J_com = pin.jacobianCenterOfMass(m, d, q)
        self.R_base = d.oMi[1].rotation.copy()

    # ---------------------------------------------------------------- task builders
    def com_task(self, acc_des: np.ndarray, weight: float) -> Task:
        A = np.zeros((3, self.nx))
        A[:, : self.nv] = self.J_com
        return Task("com", A, acc_des - self.com_drift, weight)

    def base_orientation_task(self, ang_acc_des_world: np.ndarray, weight: float) -> Task:
        """Base angular acceleration (world frame); Pinocchio's v[3:6] is in the base frame."""
        A = np.zeros((3, self.nx))
        A[:, 3:6] = self.R_base
        return Task("base_orientation", A, ang_acc_des_world, weight)

    def upright_task(self, kp: float, kd: float, weight: float, yaw: float = 0.0, yaw_rate: float = 0.0) -> Task:
        """Base orientation PD towards upright with heading ``yaw`` (uses the last ``update``)."""
        c, s = np.cos(yaw), np.sin(yaw)
        R_des = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        rot_err = pin.log3(R_des @ self.R_base.T)  # world-frame rotation vector to the target
        ang_vel_world = self.R_base @ self.v[3:6]
        return self.base_orientation_task(kp * rot_err - kd * (ang_vel_world - [0.0, 0.0, yaw_rate]), weight)

    def point_task(self, k: int, acc_des: np.ndarray, weight: float, name: str = "swing") -> Task:
        A = np.zeros((3, self.nx))
        A[:, : self.nv] = self.J_points[k]
        return Task(f"{name}_{k}", A, acc_des - self.Jdot_v_points[k], weight)

    def momentum_task(self, ldot_des: np.ndarray, weight: float) -> Task:
        """Rate of the centroidal angular momentum (about the CoM, world axes): A_g,ang qdd + dA_g,ang v."""
        m, d = self.model, self.data
        pin.computeCentroidalMapTimeVariation(m, d, self.q, self.v)
        A = np.zeros((3, self.nx))
        A[:, : self.nv] = d.Ag[3:6]
        return Task("momentum", A, ldot_des - d.dAg[3:6] @ self.v, weight)

    def force_task(self, forces_des: np.ndarray, points: np.ndarray, weight: float) -> Task:
        """Contact forces (4, 3) world frame at the points flagged in ``points`` (4,) bool."""
        rows = [3 * k + i for k in np.flatnonzero(points) for i in range(3)]
        A = np.zeros((len(rows), self.nx))
        A[np.arange(len(rows)), self.nv + np.asarray(rows, dtype=int)] = 1.0
        return Task("force", A, np.asarray(forces_des).reshape(-1)[rows], weight)

    def posture_task(self, joint_dofs: np.ndarray, qdd_des: np.ndarray, weight: float) -> Task:
        A = np.zeros((len(joint_dofs), self.nx))
        A[np.arange(len(joint_dofs)), joint_dofs] = 1.0
        return Task("posture", A, qdd_des, weight)

    # ---------------------------------------------------------------- the QP
    def build(self, tasks: list[Task], stance: np.ndarray, tau_ext: np.ndarray) -> qpsolvers.Problem:
        """stance: (4,) bool per contact point; tau_ext: (nv,) known generalized forces."""
        nv, nx, cfg = self.nv, self.nx, self.cfg
        P = np.zeros((nx, nx))
        c = np.zeros(nx)
        for t in tasks:
            P += t.weight * t.A.T @ t.A
            c -= t.weight * t.A.T @ t.b
        P[nv:, nv:] += cfg.force_regularization * np.eye(3 * N_POINTS)
        P += 1e-9 * np.eye(nx)

        Jc_T = np.concatenate([self.J_points[k].T for k in range(N_POINTS)], axis=1)  # (nv, 12)
        dyn = np.concatenate([self.M, -Jc_T], axis=1)  # rows: M qdd - Jc^T f = tau + tau_ext - h
        rhs = tau_ext - self.h
        legs = self.leg_dofs
        passive = np.setdiff1d(np.arange(nv), legs)  # floating base and servo-driven arms
        A_eq = [dyn[passive]]
        b_eq = [rhs[passive]]
        for k in np.flatnonzero(stance):
            # Toe and heel are on one rigid foot: of their 6 acceleration rows only 5 are
            # independent, and the 6th (along the foot) is inconsistent while the foot turns.
            # The second point of a foot is therefore held only across the toe-heel line.
            partner = k - 1 if k % 2 else k + 1
            rows = np.eye(3)
            if k % 2 and stance[partner]:
                line = self.p_points[partner] - self.p_points[k]
                line /= np.linalg.norm(line)
                rows = np.linalg.svd(np.eye(3) - np.outer(line, line))[0][:, :2].T  # (2, 3) across the line
            row = np.zeros((len(rows), nx))
            row[:, :nv] = rows @ self.J_points[k]
            A_eq.append(row)
            b_eq.append(-rows @ self.Jdot_v_points[k])

        # torque limits on the leg rows: tau = dyn_j x - rhs_j
        G = [dyn[legs], -dyn[legs]]
        h = [TORQUE_LIMIT_NM + rhs[legs], TORQUE_LIMIT_NM - rhs[legs]]
        mu = cfg.friction
        for k in range(N_POINTS):
            fx, fy, fz = nv + 3 * k, nv + 3 * k + 1, nv + 3 * k + 2
            for axis in (fx, fy):
                for sign in (1.0, -1.0):
                    row = np.zeros(nx)
                    row[axis], row[fz] = sign, -mu
                    G.append(row[None])
                    h.append(np.zeros(1))
        lb = np.full(nx, -np.inf)
        ub = np.full(nx, np.inf)
        for k in range(N_POINTS):
            sl = slice(nv + 3 * k, nv + 3 * k + 3)
            if stance[k]:
                lb[nv + 3 * k + 2], ub[nv + 3 * k + 2] = 0.0, cfg.max_normal_force_n
            else:
                lb[sl], ub[sl] = 0.0, 0.0
        return qpsolvers.Problem(P, c, np.concatenate(G), np.concatenate(h), np.concatenate(A_eq),
                                 np.concatenate(b_eq), lb, ub)

    def solve(self, problem: qpsolvers.Problem, tau_ext: np.ndarray) -> WbcSolution:
        import time

        cfg = self.cfg
        start = time.perf_counter()
        kwargs = {"eps_abs": cfg.eps, "eps_rel": cfg.eps, "polish": True, "verbose": False} if cfg.solver == "osqp" else {"eps_abs": cfg.eps}
        status = "infeasible or not solved"
        try:
            with warnings.catch_warnings():  # dense-to-sparse conversion notes and solver status warnings
                warnings.simplefilter("ignore")
                sol = qpsolvers.solve_problem(problem, solver=cfg.solver, initvals=self._warm, **kwargs)
            x, found = sol.x, sol.found
        except Exception as exc:  # solver crash counts as a failed solve
            x, found = None, False
            status = f"solver error: {exc}"
        elapsed = time.perf_counter() - start
        if not found or x is None or not np.all(np.isfinite(x)):
            self._warm = None
            return WbcSolution(False, status, np.zeros(self.nv),
                               np.zeros((N_POINTS, 3)), np.zeros(self.nv - 6), elapsed)
        self._warm = x
        qdd, f = x[: self.nv], x[self.nv :]
        Jc_T = np.concatenate([self.J_points[k].T for k in range(N_POINTS)], axis=1)
        tau_full = self.M @ qdd + self.h - Jc_T @ f - tau_ext
        return WbcSolution(True, "solved", qdd, f.reshape(N_POINTS, 3), tau_full[6:], elapsed)
