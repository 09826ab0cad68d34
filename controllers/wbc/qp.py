"""Weighted whole-body QP on Pinocchio's dynamics of BRUCE, solved in place or through qpsolvers.

Decision variables x = [qdd (nv), f (4 x 3 contact forces at toe_r, heel_r, toe_l, heel_l)].
Leg torques follow from the joint rows of the dynamics, so they satisfy them exactly:

    M qdd + h = S^T tau + J_c^T f + tau_ext          (h: Coriolis, gravity, joint damping;
                                                      tau_ext: the arm servos' torques)
    floating-base and arm rows:  M_b qdd + h_b - J_cb^T f - tau_ext_b = 0     (equality)
    stance points:            J_i qdd + Jdot_i qd = 0  (per foot: toe 3 rows,
                              heel 2 rows across the toe-heel line)           (equality)
    leg joint rows:  -10.5 <= tau = M_j qdd + h_j - J_cj^T f - tau_ext_j <= 10.5  (inequality)
    friction pyramids |f_x|, |f_y| <= mu f_z, 0 <= f_z <= f_max; swing points f = 0.

mu = friction_margin x floor_friction: the pyramid lies inside the true cone for any margin
below 1 / sqrt(2), and the margin is the slack for a floor more slippery than assumed.

Tasks (weighted least squares, ``Task`` = (name, A, b, weight) meaning ||A x - b||^2):
CoM acceleration, base angular acceleration, centroidal angular momentum rate, contact forces,
swing-foot point accelerations, joint posture, and a small force regularization. Velocities follow Pinocchio (base linear velocity in the
base frame); joint-space quantities are the same as MuJoCo's.

Every tick's QP has the same rows (``QpRows``; a stance row of a swinging point is free), so
OSQP and ProxQP keep one workspace and get only new values (``controllers.wbc.inplace``);
any other ``qpsolvers`` solver gets the same QP through ``build``.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, replace
from typing import NamedTuple

import mujoco
import numpy as np
import pinocchio as pin
import qpsolvers

from controllers.wbc.inplace import QpResult, make_in_place
from sim.pinocchio_model import PinRobot
from sim.robot import TORQUE_LIMIT_NM, RobotIndex, load_model

N_POINTS = 4
_EYE3 = np.eye(3)


class Task(NamedTuple):
    name: str
    A: np.ndarray  # (k, nx)
    b: np.ndarray  # (k,)
    weight: float


class RowQP(NamedTuple):
    """minimize 1/2 x^T P x + q^T x subject to l <= C x <= u (equalities: l = u)."""

    P: np.ndarray  # (nx, nx)
    q: np.ndarray  # (nx,)
    C: np.ndarray  # (m, nx)
    l: np.ndarray  # (m,)
    u: np.ndarray  # (m,)


@dataclass(frozen=True)
class QpRows:
    """Row blocks of ``RowQP.C``, in order."""

    passive: slice
    """Floating-base and arm rows of the dynamics (equalities)."""
    stance: slice
    """3 per contact point: its acceleration held at zero in stance (free otherwise)."""
    legs: slice
    """Leg joint rows of the dynamics: the torque limits."""
    friction: slice
    """4 per contact point: the friction pyramid."""
    force: slice
    """3 per contact point: bounds of its force (zero in swing)."""

    @staticmethod
    def layout(n_passive: int, n_legs: int) -> "QpRows":
        sizes = {"passive": n_passive, "stance": 3 * N_POINTS, "legs": n_legs, "friction": 4 * N_POINTS, "force": 3 * N_POINTS}
        ends = np.cumsum(list(sizes.values()))
        return QpRows(*(slice(int(e - n), int(e)) for n, e in zip(sizes.values(), ends)))

    @property
    def count(self) -> int:
        return self.force.stop


def contact_friction(model: mujoco.MjModel) -> float:
    """Sliding friction of the foot-floor contacts as MuJoCo resolves it: the geom of higher
    priority, the larger of the two at equal priority."""
    idx = RobotIndex.of(model)
    floor, feet = idx.floor_geom, list(idx.foot_geoms)
    if model.geom_priority[floor] > model.geom_priority[feet].max():
        return float(model.geom_friction[floor, 0])
    return float(max(model.geom_friction[floor, 0], model.geom_friction[feet, 0].max()))


@dataclass(frozen=True)
class WbcConfig:
    floor_friction: float | None = None
    """Friction coefficient of the floor (None: the simulation model's foot-floor contact, 1.0)."""
    friction_margin: float = 0.5
    """The friction pyramids use this fraction of ``floor_friction`` (0.5: mu 0.5 on the nominal
    floor, the BRUCE walking controller's value)."""
    max_normal_force_n: float = 150.0
    solver: str = "proxqp"
    """Any qpsolvers solver; "proxqp" (proxsuite, the default: in place 4-5x faster than OSQP on
    this QP) and "osqp" are dependencies of the project."""
    in_place: bool = True
    """OSQP and ProxQP: one persistent workspace updated in place (False: a new ``qpsolvers``
    problem per tick, the same QP, about 3x slower)."""
    eps: float = 1e-6
    """Solver tolerance. OSQP (first-order, then polished to the active set) often stalls short
    of 1e-8 on this problem; 1e-6 converges in a few hundred iterations."""
    force_regularization: float = 1e-4

    def __post_init__(self):
        if self.floor_friction is not None and not self.floor_friction > 0:
            raise ValueError(f"floor_friction must be > 0, got {self.floor_friction}")
        if not 0 < self.friction_margin < 2 ** -0.5:
            raise ValueError(f"friction_margin must be in (0, 1/sqrt(2)) so the pyramid stays inside the cone, got {self.friction_margin}")

    @property
    def friction(self) -> float:
        """mu of the friction pyramids."""
        if self.floor_friction is None:
            raise ValueError("floor_friction is not resolved: use WbcConfig.resolved(model)")
        return self.friction_margin * self.floor_friction

    def resolved(self, model: mujoco.MjModel | None = None) -> "WbcConfig":
        """This config with ``floor_friction`` read from ``model`` (the simulation model by default) if None."""
        if self.floor_friction is not None:
            return self
        return replace(self, floor_friction=contact_friction(model if model is not None else load_model()))


@dataclass
class WbcSolution:
    ok: bool
    status: str
    qdd: np.ndarray
    forces: np.ndarray  # (4, 3) world frame
    tau: np.ndarray  # (nv - 6,) all actuated rows (legs and arms), Pinocchio joint order
    solve_time_s: float


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis (3,): ``np.cross`` without its axis handling (10x faster on (3,))."""
    a, b = np.asarray(a), np.asarray(b)
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1], a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def _across(line: np.ndarray) -> np.ndarray:
    """(2, 3) orthonormal rows spanning the plane normal to ``line`` (in floats: called every tick)."""
    x, y, z = (float(c) for c in line)
    n = math.sqrt(x * x + y * y + z * z)
    x, y, z = x / n, y / n, z / n
    if abs(z) < 0.9:  # a = line x e_z, normalized
        s = math.sqrt(x * x + y * y)
        a = (y / s, -x / s, 0.0)
    else:  # a = line x e_x, normalized
        s = math.sqrt(y * y + z * z)
        a = (0.0, z / s, -y / s)
    return np.array([a, (y * a[2] - z * a[1], z * a[0] - x * a[2], x * a[1] - y * a[0])])


def _point_dofs(robot: PinRobot) -> list[np.ndarray]:
    """Per contact point, the velocity indices its Jacobian can depend on (its supporting joints)."""
    m, out = robot.model, []
    for f in robot.foot_frames:
        joints = [j for j in m.supports[m.frames[f].parentJoint] if j > 0]
        out.append(np.concatenate([np.arange(m.joints[j].idx_v, m.joints[j].idx_v + m.joints[j].nv) for j in joints]))
    return out


class WholeBodyQP:
    """Builds and solves the QP; keeps the last solution to warm-start the next solve."""

    def __init__(self, robot: PinRobot, leg_dofs: np.ndarray, config: WbcConfig = WbcConfig(),
                 joint_damping: np.ndarray | None = None):
        self.robot, self.cfg = robot, config.resolved()
        self.model = robot.model
        self.data = robot.new_data()
        self.nv = self.model.nv
        self.nx = self.nv + 3 * N_POINTS
        self.leg_dofs = np.asarray(leg_dofs)  # indices into v of the torque-controlled joints
        self.passive = np.setdiff1d(np.arange(self.nv), self.leg_dofs)  # floating base and servo-driven arms
        self.damping = np.zeros(self.nv) if joint_damping is None else np.asarray(joint_damping, float)
        self._warm = None
        self._lower = np.tril_indices(self.nv, -1)
        self._P_diagonal = np.full(self.nx, 1e-9)
        self._P_diagonal[self.nv:] += self.cfg.force_regularization
        self.rows = rows = QpRows.layout(len(self.passive), len(self.leg_dofs))
        nv, m = self.nv, rows.count
        self._C, self._l, self._u = np.zeros((m, self.nx)), np.full(m, -np.inf), np.full(m, np.inf)
        pattern = np.zeros((m, self.nx), bool)
        pattern[rows.passive] = pattern[rows.legs] = True
        for k, dofs in enumerate(_point_dofs(robot)):
            pattern[rows.stance.start + 3 * k: rows.stance.start + 3 * k + 3, dofs] = True
        mu = self.cfg.friction
        for k in range(N_POINTS):
            fx = nv + 3 * k
            for j, (axis, sign) in enumerate(((0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0))):
                r = rows.friction.start + 4 * k + j
                self._C[r, fx + axis], self._C[r, fx + 2] = sign, -mu
                self._u[r] = 0.0
                pattern[r, [fx + axis, fx + 2]] = True
        self._C[rows.force, nv:] = np.eye(3 * N_POINTS)
        pattern[rows.force, nv:] = np.eye(3 * N_POINTS, dtype=bool)
        self.pattern = pattern
        """(m, nx) every entry of C that can be non-zero."""
        P_pattern = np.zeros((self.nx, self.nx), bool)
        P_pattern[:nv, :nv] = True
        P_pattern[nv:, nv:] = np.eye(3 * N_POINTS, dtype=bool)
        eq_rows = np.r_[rows.passive, rows.stance]
        self._in_place = make_in_place(self.cfg.solver, pattern, self.cfg.eps, P_pattern, eq_rows) if self.cfg.in_place else None

    def reset_solver(self) -> None:
        """Forget the warm start (at an episode's start: every episode solves alike)."""
        self._warm = None
        if self._in_place is not None:
            self._in_place.reset()

    # ---------------------------------------------------------------- kinematics / dynamics
    def update(self, q: np.ndarray, v: np.ndarray) -> None:
        """Compute M, h and contact Jacobians at (q, v) (Pinocchio conventions)."""
        m, d = self.model, self.data
        self.q, self.v = q, v
        self.M = pin.crba(m, d, q).copy()  # upper triangle
        self.M[self._lower] = self.M.T[self._lower]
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
    def assemble(self, tasks: list[Task], stance: np.ndarray, tau_ext: np.ndarray) -> RowQP:
        """The QP at the last ``update`` in its fixed-row form. stance: (4,) bool per contact
        point; tau_ext: (nv,) known generalized forces. ``C`` is a buffer of this QP object,
        valid until the next ``assemble``."""
        nv, cfg, rows = self.nv, self.cfg, self.rows
        A = np.concatenate([t.A for t in tasks])
        b = np.concatenate([t.b for t in tasks])
        Aw = A * np.repeat([t.weight for t in tasks], [len(t.b) for t in tasks])[:, None]
        P = A.T @ Aw  # sum_t w_t A_t^T A_t
        c = -(Aw.T @ b)
        P.flat[:: self.nx + 1] += self._P_diagonal  # force regularization, and 1e-9 on every variable

        C, l, u = self._C, self._l.copy(), self._u.copy()
        Jc_T = self.J_points.transpose(2, 0, 1).reshape(nv, 3 * N_POINTS)  # (nv, 12): columns f_0x, f_0y, ...
        rhs = tau_ext - self.h  # rows: M qdd - Jc^T f = tau + tau_ext - h
        for r, dofs in ((rows.passive, self.passive), (rows.legs, self.leg_dofs)):
            C[r, :nv] = self.M[dofs]
            C[r, nv:] = -Jc_T[dofs]
        l[rows.passive] = u[rows.passive] = rhs[self.passive]
        l[rows.legs] = rhs[self.leg_dofs] - TORQUE_LIMIT_NM
        u[rows.legs] = rhs[self.leg_dofs] + TORQUE_LIMIT_NM
        C[rows.stance] = 0.0
        for k in np.flatnonzero(stance):
            # Toe and heel are on one rigid foot: of their 6 acceleration rows only 5 are
            # independent, and the 6th (along the foot) is inconsistent while the foot turns.
            # The second point of a foot is therefore held only across the toe-heel line
            # (its third row stays free).
            partner = k - 1 if k % 2 else k + 1
            held = _EYE3
            if k % 2 and stance[partner]:
                held = _across(self.p_points[partner] - self.p_points[k])
            r = rows.stance.start + 3 * k + np.arange(len(held))
            C[r, :nv] = held @ self.J_points[k]
            l[r] = u[r] = -held @ self.Jdot_v_points[k]
        fz = rows.force.start + 3 * np.arange(N_POINTS) + 2
        l[fz[stance]], u[fz[stance]] = 0.0, cfg.max_normal_force_n
        swing = (rows.force.start + 3 * np.flatnonzero(~stance)[:, None] + np.arange(3)).ravel()
        l[swing] = u[swing] = 0.0
        return RowQP(P, c, C, l, u)

    def build(self, tasks: list[Task], stance: np.ndarray, tau_ext: np.ndarray) -> qpsolvers.Problem:
        """The same QP for any ``qpsolvers`` solver: rows with l = u as equalities, the rest as
        one-sided inequalities, the force rows as bounds."""
        qp, rows = self.assemble(tasks, stance, tau_ext), self.rows
        general = np.arange(rows.force.start)
        eq = general[(qp.l[general] == qp.u[general])]
        ineq = general[(qp.l[general] != qp.u[general])]
        upper, lower = ineq[np.isfinite(qp.u[ineq])], ineq[np.isfinite(qp.l[ineq])]
        G = np.concatenate([qp.C[upper], -qp.C[lower]])
        h = np.concatenate([qp.u[upper], -qp.l[lower]])
        lb, ub = np.full(self.nx, -np.inf), np.full(self.nx, np.inf)
        lb[self.nv:], ub[self.nv:] = qp.l[rows.force], qp.u[rows.force]
        return qpsolvers.Problem(qp.P, qp.q, G, h, qp.C[eq], qp.l[eq], lb, ub)

    def solve(self, problem: qpsolvers.Problem, tau_ext: np.ndarray) -> WbcSolution:
        """Solve a ``build`` problem with ``qpsolvers`` (a new solver workspace per call)."""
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
        return self._solution(x, found, status, tau_ext, time.perf_counter() - start)

    def solve_tasks(self, tasks: list[Task], stance: np.ndarray, tau_ext: np.ndarray) -> WbcSolution:
        """Assemble and solve: in place in one persistent workspace where the solver has one
        (``cfg.in_place`` and osqp / proxqp), else through ``build`` and ``solve``."""
        if self._in_place is None:
            return self.solve(self.build(tasks, stance, tau_ext), tau_ext)
        start = time.perf_counter()
        qp = self.assemble(tasks, stance, tau_ext)
        try:
            res = self._in_place.solve(qp.P, qp.q, qp.C, qp.l, qp.u)
        except Exception as exc:  # solver crash counts as a failed solve
            res = QpResult(None, False, f"solver error: {exc}")
        if not res.found:
            self._in_place.reset()
        return self._solution(res.x, res.found, res.status, tau_ext, time.perf_counter() - start)

    def _solution(self, x: np.ndarray | None, found: bool, status: str, tau_ext: np.ndarray,
                  elapsed: float) -> WbcSolution:
        if not found or x is None or not np.all(np.isfinite(x)):
            self._warm = None
            return WbcSolution(False, status if not found else "infeasible or not solved", np.zeros(self.nv),
                               np.zeros((N_POINTS, 3)), np.zeros(self.nv - 6), elapsed)
        self._warm = x
        qdd, f = x[: self.nv], x[self.nv :]
        Jc_T = self.J_points.transpose(2, 0, 1).reshape(self.nv, 3 * N_POINTS)
        tau_full = self.M @ qdd + self.h - Jc_T @ f - tau_ext
        return WbcSolution(True, "solved", qdd, f.reshape(N_POINTS, 3), tau_full[6:], elapsed)
