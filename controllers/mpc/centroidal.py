"""Centroidal-dynamics MPC (CasADi, solved as a QP) over the whole-body QP: ``centroidal_mpc``.

The gait is ``mpc``'s: the same step state machine, DCM footstep plan, swing-foot, base and
posture tasks. What replaces the LIPM / centre-of-pressure law is a plan of the contact forces
over a horizon, on the centroidal dynamics of the whole robot (total mass m, CoM c, centroidal
angular momentum L about the CoM, world frame):

    c_{k+1} = c_k + dt cdot_k
    cdot_{k+1} = cdot_k + dt (sum_i f_ik / m + g)
    L_{k+1} = L_k + dt sum_i (p_ik - cbar_k) x f_ik
    theta_{k+1} = theta_k + dt (I_c^-1 L_k - omega_des)

f_ik: the force at contact point i (toe and heel of each line foot) at knot k, inside a
linearized friction cone |f_x|, |f_y| <= mu f_z, 0 <= f_z <= f_max when the point is in
contact in the schedule, zero otherwise. p_ik: where point i is at knot k (the stance foot's
measured points; after the current step ends, the planned footsteps). The moment arm uses the
previous plan's CoM cbar_k (the linearization that makes the problem a QP). theta: the base
orientation error (rotation vector, world frame, against upright at the commanded heading),
driven by L through the locked composite inertia I_c of the current posture (Pinocchio's ccrba,
a single-rigid-body approximation of the orientation only; L itself is the whole body's,
from Pinocchio's centroidal map). Costs: velocity tracking (heading frame x, y; vertical),
CoM height, base orientation, angular momentum, force magnitude. Before the first step the
weight shift onto the first stance foot is ``mpc``'s CoM PD (``mpc_while_standing``: the MPC
follows the same path, which held a standing robot but lost more first steps).

The QP is built once with CasADi symbols (decision variables: states at knots 0..N, forces
at knots 0..N-1; parameters: the measured state, the contact schedule, positions and the
linearization) into a ``casadi.conic`` solver (OSQP by default; qpOASES, PROXQP, HPIPM, DAQP,
HiGHS also ship with CasADi), warm-started from the last solution. Default: 20 knots of 20 ms
(0.4 s, about two steps), solved every 20 ms (with the footstep plan) and at every touchdown.

Between solves the whole-body QP tracks the plan: a CoM acceleration task (the plan's
acceleration plus PD on its CoM trajectory), a centroidal momentum task (the plan's
dL/dt = sum (p - c) x f, plus feedback on L) and a contact-force task (the plan's forces). A
failed solve falls back to ``mpc``'s DCM law for that tick (counted in the diagnostics).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import pinocchio as pin
import scipy.sparse as sp

from controllers.mpc.controller import MpcConfig, MpcController
from controllers.mpc.dcm import GRAVITY, omega
from controllers.wbc.inplace import OsqpFixedSparse
from controllers.wbc.qp import cross

N_POINTS = 4
STATE = 12
"""c (3), cdot (3), L (3), theta (3)."""


@dataclass(frozen=True)
class CentroidalConfig:
    """The centroidal MPC's horizon, solver, cost weights and the whole-body QP's tracking of it."""

    walking: MpcConfig = field(default_factory=MpcConfig)
    """Gait timing, footstep planning, swing, base-orientation and posture tasks (those of ``mpc``)."""
    knots: int = 20
    """Horizon knots (force intervals)."""
    knot_s: float = 0.02
    """Knot spacing (s); horizon = knots x knot_s."""
    solve_period_s: float | None = 0.01
    """The MPC is solved this often (s) and at every touchdown (None: with the footstep plan,
    ``walking.plan_period_s``)."""
    solver: str = "osqp"
    """CasADi conic plugin: osqp, qpoases, proxqp, hpipm, daqp, highs or qrqp."""
    in_place: bool = True
    """osqp: one OSQP workspace, updated in place and warm-started (False: CasADi's conic
    interface, which sets OSQP up anew at every solve: 2-3x slower, the same QP)."""
    tolerance: float = 1e-4
    """Absolute / relative tolerance of OSQP (polished) and PROXQP: at 1e-6 OSQP took 23 ms a solve, at 1e-4 5 ms."""
    max_normal_force_n: float = 150.0
    """Upper bound of each contact point's normal force (N)."""
    plan_friction_factor: float = 1.0
    """The plan's friction pyramids use this fraction of the whole-body QP's mu. At 0.7 (the
    pyramid's corners inside a 0.5 floor's cone) one of two runs on a 0.5 floor walked instead
    of none (seed 0 still fell, at 4.3 s instead of 3.5 s): kept at 1, untested on the
    comparison."""
    velocity_weight: tuple = (50.0, 5.0, 50.0)
    """Weights on the CoM velocity error: forward, lateral (heading frame), vertical (per knot).
    At these one run in 30 ran away in speed and fell (0.15 m/s, seed 8, at 7.3 s); at
    (200, 20, 50) that run walked but the first 0.2 m/s run fell."""
    height_weight: float = 500.0
    """Weight on the CoM height error (per knot)."""
    momentum_weight: float = 20.0
    """Weight on the centroidal angular momentum (per knot)."""
    orientation_weight: float = 200.0
    """Weight on the base orientation error (per knot)."""
    force_weight: float = 1e-4
    """Weight on the squared contact forces (per knot)."""
    terminal_factor: float = 5.0
    """The last knot's state weights are this many times larger."""
    mpc_while_standing: bool = False
    """Before the first step, the MPC (True) or ``mpc``'s CoM PD (False) shifts the weight onto
    the first stance foot. With the MPC, 4 of 4 seeds with 0.02 rad initial joint noise fell in
    their first steps at 0.1 m/s (weight 500) and 1 of 4 at weight 5000; with the PD none."""
    stand_position_weight: float = 5000.0
    """MPC while standing: weight pulling the CoM (xy) along the weight-shift path."""
    com_kp: float = 200.0
    """Whole-body QP: CoM stiffness (1/s^2) around the planned CoM trajectory (at 40 / 8, 7 of
    15 runs of 20 s fell, mostly after the speed ran away between two solves)."""
    com_kd: float = 30.0
    """Whole-body QP: CoM damping (1/s) around the planned CoM velocity."""
    momentum_kd: float = 10.0
    """Whole-body QP: feedback (1/s) of the angular momentum on the plan's."""
    momentum_task_weight: float = 1.0
    """Whole-body QP weight of the centroidal momentum task."""
    force_task_weight: float = 1e-3
    """Whole-body QP weight of the contact-force task."""
    dcm_guard: bool = True
    """Hand the CoM over to ``mpc``'s DCM law (footstep plan, CoP on the stance foot) while the
    capture point is outside the support region (``guard_along_m``, ``guard_across_m``), and
    for the rest of that step."""
    guard_along_m: float = 0.0
    """Support region along the stance foot: the DCM law's CoP (before its clamp to the foot)
    within the toe-heel segment extended by this much at either end [m]."""
    guard_across_m: float = 0.03
    """Support region across the stance foot: that CoP within this distance of the foot's line [m]."""


@dataclass
class CentroidalPlan:
    """One solved horizon and what it was solved with (for the residual tests and the trace)."""

    t_s: float
    states: np.ndarray  # (N + 1, 12)
    forces: np.ndarray  # (N, 4, 3)
    contact: np.ndarray  # (N, 4) bool
    points: np.ndarray  # (N, 4, 3)
    com_linearization: np.ndarray  # (N, 3)
    omega_des: np.ndarray  # (3,)
    inertia_inv: np.ndarray  # (3, 3)
    mass_kg: float
    knot_s: float
    solve_time_s: float
    status: str


def rollout_residuals(plan: CentroidalPlan) -> np.ndarray:
    """(N, 12) residuals of the plan's own discretized dynamics (zero for an exact solution)."""
    x, f, dt = plan.states, plan.forces, plan.knot_s
    g = np.array([0.0, 0.0, -GRAVITY])
    res = np.empty((len(f), STATE))
    for k in range(len(f)):
        c, cd, L, th = x[k, :3], x[k, 3:6], x[k, 6:9], x[k, 9:]
        moment = np.cross(plan.points[k] - plan.com_linearization[k], f[k]).sum(0)
        pred = np.concatenate([c + dt * cd, cd + dt * (f[k].sum(0) / plan.mass_kg + g), L + dt * moment,
                               th + dt * (plan.inertia_inv @ L - plan.omega_des)])
        res[k] = x[k + 1] - pred
    return res


class CentroidalQP:
    """The MPC's QP, built once with CasADi; ``solve`` fills in the parameters."""

    def __init__(self, cfg: CentroidalConfig, mass_kg: float, friction: float):
        """friction: mu of the linearized cones (the whole-body QP's, ``WbcConfig.friction``)."""
        self.cfg, self.mass, self.friction = cfg, mass_kg, friction
        N, dt = cfg.knots, cfg.knot_s
        X = ca.SX.sym("X", STATE, N + 1)
        F = ca.SX.sym("F", 3 * N_POINTS, N)
        x0 = ca.SX.sym("x0", STATE)
        cbar = ca.SX.sym("cbar", 3, N)
        P = ca.SX.sym("P", 3 * N_POINTS, N)
        vref = ca.SX.sym("vref", 3, N + 1)  # world frame
        zref = ca.SX.sym("zref")
        omega_des = ca.SX.sym("omega_des", 3)
        Iinv = ca.SX.sym("Iinv", 3, 3)
        heading = ca.SX.sym("heading", 2)  # cos, sin of the commanded yaw
        stand = ca.SX.sym("stand")  # weight of the weight-shift pull (0 while walking)
        goal = ca.SX.sym("goal", 2, N + 1)  # weight-shift CoM path at the knots (standing)
        params = [x0, ca.vec(cbar), ca.vec(P), ca.vec(vref), zref, omega_des, ca.vec(Iinv), heading, stand, ca.vec(goal)]
        g = ca.DM([0.0, 0.0, -GRAVITY])

        eq = [X[:, 0] - x0]
        for k in range(N):
            c, cd, L, th = X[0:3, k], X[3:6, k], X[6:9, k], X[9:12, k]
            f = [F[3 * i:3 * i + 3, k] for i in range(N_POINTS)]
            moment = sum(ca.cross(P[3 * i:3 * i + 3, k] - cbar[:, k], f[i]) for i in range(N_POINTS))
            nxt = ca.vertcat(c + dt * cd, cd + dt * (sum(f) / mass_kg + g), L + dt * moment,
                             th + dt * (ca.mtimes(Iinv, L) - omega_des))
            eq.append(X[:, k + 1] - nxt)
        cone = []
        mu = friction
        for k in range(N):
            for i in range(N_POINTS):
                fx, fy, fz = F[3 * i, k], F[3 * i + 1, k], F[3 * i + 2, k]
                cone += [fx - mu * fz, -fx - mu * fz, fy - mu * fz, -fy - mu * fz]

        wv = cfg.velocity_weight
        J = 0
        for k in range(1, N + 1):
            scale = cfg.terminal_factor if k == N else 1.0
            c, cd, L, th = X[0:3, k], X[3:6, k], X[6:9, k], X[9:12, k]
            err = cd - vref[:, k]
            fwd = heading[0] * err[0] + heading[1] * err[1]
            lat = -heading[1] * err[0] + heading[0] * err[1]
            J += scale * (wv[0] * fwd**2 + wv[1] * lat**2 + wv[2] * err[2]**2 + cfg.height_weight * (c[2] - zref)**2
                          + cfg.momentum_weight * ca.sumsqr(L) + cfg.orientation_weight * ca.sumsqr(th)
                          + stand * ca.sumsqr(c[0:2] - goal[:, k]))
        J += cfg.force_weight * ca.sumsqr(F)

        w = ca.vertcat(ca.vec(X), ca.vec(F))
        cons = ca.vertcat(*eq, *cone)
        p = ca.vertcat(*params)
        H, grad = ca.hessian(J, w)
        zero = ca.DM.zeros(w.shape[0])
        g0 = ca.substitute(grad, w, zero)
        A = ca.jacobian(cons, w)
        c0 = ca.substitute(cons, w, zero)
        self.n_eq, self.n_cone = int(ca.vertcat(*eq).shape[0]), len(cone)
        self.n_w = int(w.shape[0])
        self.qp_data = ca.Function("centroidal_qp", [p], [H, g0, A, c0])
        self.solver = ca.conic("centroidal", cfg.solver, {"h": H.sparsity(), "a": A.sparsity()}, _solver_options(cfg.solver, cfg.tolerance))
        self.n_x = STATE * (N + 1)
        self.fz = (self.n_x + np.arange(N)[:, None] * 3 * N_POINTS + 3 * np.arange(N_POINTS)[None, :] + 2).ravel()
        """Indices of the normal forces in w, knot-major (N x 4)."""
        self._warm = None
        self._in_place = None
        if cfg.in_place and cfg.solver == "osqp":
            self.qp_values = ca.Function("centroidal_qp_values", [p], [ca.vertcat(*H.nonzeros()), g0,
                                                                      ca.vertcat(*A.nonzeros()), c0])
            self._in_place = self._osqp_in_place(H.sparsity(), A.sparsity())

    def reset(self) -> None:
        """Forget the warm start."""
        self._warm = None
        if self._in_place is not None:
            self._in_place.reset()

    def _osqp_in_place(self, H_sparsity: ca.Sparsity, A_sparsity: ca.Sparsity) -> OsqpFixedSparse:
        """OSQP on the upper triangle of H and on A with one bound row per normal force (the
        only bounded variables): the index maps from CasADi's nonzeros to OSQP's data."""
        def csc(sparsity: ca.Sparsity, data: np.ndarray) -> sp.csc_matrix:
            return sp.csc_matrix((data, np.asarray(sparsity.row()), np.asarray(sparsity.colind())), shape=sparsity.shape)

        H = csc(H_sparsity, np.arange(1.0, H_sparsity.nnz() + 1.0))
        H_upper = sp.triu(H, format="csc")
        self._H_upper = H_upper.data.astype(int) - 1  # positions in H's nonzeros
        n_a = A_sparsity.nnz()
        bounds = sp.csc_matrix((n_a + 1.0 + np.arange(len(self.fz)), (np.arange(len(self.fz)), self.fz)),
                               shape=(len(self.fz), self.n_w))
        A = sp.vstack([csc(A_sparsity, np.arange(1.0, n_a + 1.0)), bounds], format="csc")
        self._A_rows = A.data.astype(int) - 1  # positions in [A's nonzeros, 1 per bound row]
        return OsqpFixedSparse(H_upper, A, self.cfg.tolerance)

    def solve(self, x0, cbar, points, contact, vref, zref, omega_des, inertia_inv, heading_rad, stand_weight,
              goal) -> tuple[np.ndarray | None, np.ndarray | None, str, float]:
        """(states (N+1, 12), forces (N, 4, 3), status, solve time) from the measured state
        ``x0`` (12,), linearization ``cbar`` (N, 3), points (N, 4, 3), contact (N, 4) bool,
        velocity reference ``vref`` (N+1, 3) world, heading of the command."""
        cfg, N = self.cfg, self.cfg.knots
        p = np.concatenate([x0, cbar.T.ravel(order="F"), points.reshape(N, -1).T.ravel(order="F"),
                            vref.T.ravel(order="F"), [zref], omega_des, inertia_inv.ravel(order="F"),
                            [np.cos(heading_rad), np.sin(heading_rad)], [stand_weight], goal.T.ravel(order="F")])
        start = time.perf_counter()
        f_max = np.where(contact, cfg.max_normal_force_n, 0.0).ravel()
        if self._in_place is not None:
            return self._solve_in_place(p, f_max, start)
        H, g, A, c0 = self.qp_data(p)
        c0 = np.asarray(c0).ravel()
        lba = np.concatenate([-c0[:self.n_eq], np.full(self.n_cone, -np.inf)])
        uba = np.concatenate([-c0[:self.n_eq], np.zeros(self.n_cone)])
        lbx = np.full(self.n_w, -np.inf)
        ubx = np.full(self.n_w, np.inf)
        lbx[self.fz] = 0.0
        ubx[self.fz] = f_max
        args = dict(h=H, g=g, a=A, lba=lba, uba=uba, lbx=lbx, ubx=ubx)
        if self._warm is not None:
            args.update(x0=self._warm[0], lam_a0=self._warm[1], lam_x0=self._warm[2])
        try:
            sol = self.solver(**args)
            stats = self.solver.stats()
            ok = bool(stats.get("success", False))
            status = str(stats.get("return_status", "solved" if ok else "failed"))
        except RuntimeError as exc:
            sol, ok, status = None, False, f"solver error: {str(exc).splitlines()[0]}"
        elapsed = time.perf_counter() - start
        if not ok or sol is None or not np.all(np.isfinite(np.asarray(sol["x"]))):
            self._warm = None
            return None, None, status, elapsed
        self._warm = (sol["x"], sol["lam_a"], sol["lam_x"])
        return (*self._unpack(np.asarray(sol["x"]).ravel()), "solved", elapsed)

    def _solve_in_place(self, p: np.ndarray, f_max: np.ndarray, start: float):
        H, g, A, c0 = (np.asarray(v).ravel() for v in self.qp_values(p))
        n_f = len(self.fz)
        l = np.concatenate([-c0[:self.n_eq], np.full(self.n_cone, -np.inf), np.zeros(n_f)])
        u = np.concatenate([-c0[:self.n_eq], np.zeros(self.n_cone), f_max])
        res = self._in_place.solve(H[self._H_upper], g, np.concatenate([A, np.ones(n_f)])[self._A_rows], l, u)
        elapsed = time.perf_counter() - start
        if not res.found or not np.all(np.isfinite(res.x)):
            self._in_place.reset()
            return None, None, res.status, elapsed
        return (*self._unpack(res.x), "solved", elapsed)

    def _unpack(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        N = self.cfg.knots
        return x[:self.n_x].reshape(N + 1, STATE), x[self.n_x:].reshape(N, N_POINTS, 3)


def _solver_options(plugin: str, tolerance: float) -> dict:
    common = {"error_on_fail": False}
    if plugin == "osqp":  # polishing makes the loose tolerance exact on the active set (without it, falls)
        return {**common, "warm_start_primal": True, "warm_start_dual": True,
                "osqp": {"verbose": False, "eps_abs": tolerance, "eps_rel": tolerance, "polish": True, "max_iter": 4000}}
    if plugin == "qpoases":
        return {**common, "printLevel": "none", "sparse": True}
    if plugin == "proxqp":
        return {**common, "proxqp": {"eps_abs": tolerance}}
    if plugin == "hpipm":
        return {**common, "hpipm": {"print_level": 0}}
    return common


class CentroidalMpcController(MpcController):
    name = "centroidal_mpc"
    predicts_touchdown = False
    """Touchdown from the observed contacts only: with the predicted ones (``mpc``'s), its 10 ms
    runs fell (1.0 floor, seed 0, at 3.9 s; without: no fall), the plan re-solved onto a foot
    that was not yet on the floor."""

    def __init__(self, config: CentroidalConfig | None = None, **overrides):
        """``overrides``: CentroidalConfig fields (``walking`` for the gait's MpcConfig)."""
        self.ccfg = cfg = dataclasses.replace(config or CentroidalConfig(), **overrides)
        super().__init__(cfg.walking)
        self.mass_kg = float(pin.computeTotalMass(self.robot.model))
        self.centroidal = CentroidalQP(cfg, self.mass_kg, cfg.plan_friction_factor * self.qp.cfg.friction)
        self.pin_data = self.robot.new_data()
        period = cfg.walking.plan_period_s if cfg.solve_period_s is None else cfg.solve_period_s
        self.solve_every = max(1, int(round(period / cfg.walking.control_period_s)))

    def reset(self, obs) -> None:
        super().reset(obs)
        self.centroidal.reset()
        self.plan: CentroidalPlan | None = None
        self._solved_step: float | None = -1.0
        self.cstats = {"mpc_solves": 0, "mpc_failures": 0, "mpc_solve_time_s": [], "guard_steps": 0, "guard_ticks": 0}
        self._guard_step: float | None = None
        """Start of the step in which the DCM law took over (None: not yet)."""
        self._guard_trace = (np.nan, np.nan)

    # ---------------------------------------------------------------- the horizon
    def _schedule(self, elapsed: float | None) -> tuple[np.ndarray, np.ndarray]:
        """Contact flags (N, 4) and point positions (N, 4, 3) at the knots: the stance foot until
        the current step ends, then the planned footsteps in turn (each foot keeps its measured
        toe / heel offsets about its centre)."""
        cfg, st, qp = self.ccfg, self.state, self.qp
        N = cfg.knots
        contact = np.ones((N, N_POINTS), dtype=bool)
        points = np.repeat(qp.p_points[None], N, axis=0)
        if elapsed is None or st.footsteps is None:
            return contact, points
        T, T_nom = st.step_duration_s, self.step_cfg.step_time_s
        remaining = max(T - elapsed, 0.0)
        offsets = {foot: qp.p_points[list(self.foot_points(foot))] - self.foot_center(foot) for foot in (0, 1)}
        ground = float(np.mean(qp.p_points[list(self.foot_points(st.stance)), 2]))
        for k in range(N):
            tau = k * cfg.knot_s
            if tau < remaining:
                stance, centre = st.stance, None
            else:
                j = min(int((tau - remaining) // T_nom), len(st.footsteps) - 1)
                stance = (1 - st.stance) if j % 2 == 0 else st.stance
                centre = np.array([*st.footsteps[j], ground])
            a, b = self.foot_points(stance)
            contact[k] = False
            contact[k, [a, b]] = True
            if centre is not None:
                points[k, [a, b]] = centre + offsets[stance]
        return contact, points

    def _solve(self, t: float, elapsed: float | None) -> None:
        cfg, qp, st = self.ccfg, self.qp, self.state
        N, dt = cfg.knots, cfg.knot_s
        data = self.pin_data
        pin.ccrba(self.robot.model, data, self.q, self.v)
        L = data.hg.angular.copy()
        inertia_inv = np.linalg.inv(data.Ig.inertia)
        yaw, yaw_rate = st.yaw_des_rad, float(st.command[2])
        c_, s_ = np.cos(yaw), np.sin(yaw)
        R_des = np.array([[c_, -s_, 0.0], [s_, c_, 0.0], [0.0, 0.0, 1.0]])
        theta = pin.log3(qp.R_base @ R_des.T)
        x0 = np.concatenate([qp.com, qp.com_vel, L, theta])
        knot_times = np.arange(N + 1) * dt
        vxy = (st.command[:2] + st.speed_correction) if elapsed is not None else np.zeros(2)
        vref = np.zeros((N + 1, 3))
        for k, tk in enumerate(knot_times):
            yk = yaw + yaw_rate * tk
            vref[k, :2] = [np.cos(yk) * vxy[0] - np.sin(yk) * vxy[1], np.sin(yk) * vxy[0] + np.cos(yk) * vxy[1]]
        if self.plan is not None and self.plan.status == "solved":
            cbar = self._plan_at(t + knot_times[:N])[0]
        else:
            cbar = qp.com[None] + np.outer(knot_times[:N], qp.com_vel)
        contact, points = self._schedule(elapsed)
        standing = elapsed is None
        goal = np.array([self._weight_shift_goal(t + tk) for tk in knot_times]) if standing else np.zeros((N + 1, 2))
        if standing:  # follow the weight-shift path: its velocity is the reference
            vref[:, :2] = np.gradient(goal, dt, axis=0)
        states, forces, status, solve_s = self.centroidal.solve(
            x0, cbar, points, contact, vref, st.z_com_m, np.array([0.0, 0.0, yaw_rate]), inertia_inv, yaw,
            cfg.stand_position_weight if standing else 0.0, goal)
        self.cstats["mpc_solves"] += 1
        self.cstats["mpc_solve_time_s"].append(solve_s)
        if states is None:
            self.cstats["mpc_failures"] += 1
            self.plan = None
            return
        self.plan = CentroidalPlan(t, states, forces, contact, points, cbar, np.array([0.0, 0.0, yaw_rate]),
                                   inertia_inv, self.mass_kg, dt, solve_s, status)

    def _plan_at(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The plan's CoM, CoM velocity and angular momentum at ``times`` (controller time), linearly
        interpolated between knots (held after the horizon)."""
        plan = self.plan
        s = np.clip((np.asarray(times) - plan.t_s) / plan.knot_s, 0.0, len(plan.states) - 1)
        k = np.minimum(s.astype(int), len(plan.states) - 2)
        a = (s - k)[:, None]
        x = plan.states[k] * (1 - a) + plan.states[k + 1] * a
        return x[:, :3], x[:, 3:6], x[:, 6:9]

    # ---------------------------------------------------------------- the whole-body QP's tasks
    def _balance_tasks(self, t: float, elapsed: float | None, stance_pts: np.ndarray) -> list:
        st, cfg, qp = self.state, self.ccfg, self.qp
        if elapsed is None and not cfg.mpc_while_standing:
            return super()._balance_tasks(t, elapsed, stance_pts)
        step_key = st.step_start_s
        if self.plan is None or st.ticks % self.solve_every == 0 or step_key != self._solved_step:
            self._solve(t, elapsed)
            self._solved_step = step_key
        if self.plan is None:  # the MPC failed: the DCM law for this tick
            return super()._balance_tasks(t, elapsed, stance_pts)
        if elapsed is not None:
            self._guard_trace = self.support_margin(elapsed)
        if elapsed is not None and cfg.dcm_guard and self._guarded():
            tasks = super()._balance_tasks(t, elapsed, stance_pts)
            self._balance_trace.update(support=self._guard_trace, guarded=True)
            return tasks
        plan = self.plan
        k = min(int((t - plan.t_s) / plan.knot_s), len(plan.forces) - 1)
        forces = plan.forces[k] * stance_pts[:, None]  # a point that left the floor carries nothing
        c_ref, v_ref, L_ref = (x[0] for x in self._plan_at(np.array([t])))
        com_acc = forces.sum(0) / self.mass_kg + np.array([0.0, 0.0, -GRAVITY])
        com_acc += cfg.com_kp * (c_ref - qp.com) + cfg.com_kd * (v_ref - qp.com_vel)
        moment = cross(qp.p_points - qp.com, forces).sum(0)
        L_now = self._momentum()
        ldot = moment + cfg.momentum_kd * (L_ref - L_now)
        self._balance_trace = dict(xi=None, cop=None, com_acc_des=com_acc.copy(), force_plan=forces.copy(),
                                   support=self._guard_trace, guarded=False)
        return [qp.com_task(com_acc, cfg.walking.com_weight), qp.momentum_task(ldot, cfg.momentum_task_weight),
                qp.force_task(forces, stance_pts, cfg.force_task_weight)]

    def support_margin(self, elapsed: float) -> tuple[float, float]:
        """How far the DCM law's centre of pressure lies outside the stance foot [m]: (along
        the foot beyond toe or heel, across its line); <= 0 along: on the foot."""
        qp = self.qp
        xi = qp.com[:2] + qp.com_vel[:2] / omega(self.step_cfg.z0_m)
        cop = self.dcm_cop(elapsed, xi)
        toe, heel = (qp.p_points[k][:2] for k in self.foot_points(self.state.stance))
        d = toe - heel
        length = float(np.hypot(*d))
        along = float(np.dot(cop - heel, d)) / length
        across = abs(float(d[0] * (cop - heel)[1] - d[1] * (cop - heel)[0])) / length
        return max(-along, along - length), across

    def _guarded(self) -> bool:
        """Whether the DCM law has the CoM now: the capture point left the support region in
        this step (``support_margin`` of this tick; it keeps the CoM until the next touchdown)."""
        cfg, st = self.ccfg, self.state
        along, across = self._guard_trace
        if along > cfg.guard_along_m or across > cfg.guard_across_m:
            if self._guard_step != st.step_start_s:
                self.cstats["guard_steps"] += 1
            self._guard_step = st.step_start_s
        guarded = self._guard_step == st.step_start_s
        self.cstats["guard_ticks"] += int(guarded)
        return guarded

    def _momentum(self) -> np.ndarray:
        pin.computeCentroidalMomentum(self.robot.model, self.pin_data, self.q, self.v)
        return self.pin_data.hg.angular.copy()

    def diagnostics(self) -> dict:
        times = np.asarray(self.cstats["mpc_solve_time_s"]) if self.cstats["mpc_solve_time_s"] else np.zeros(1)
        return {**super().diagnostics(), "mpc_solves": self.cstats["mpc_solves"],
                "mpc_failures": self.cstats["mpc_failures"], "mpc_solve_ms_mean": float(times.mean() * 1e3),
                "mpc_solve_ms_p99": float(np.percentile(times, 99) * 1e3), "mpc_solver": self.ccfg.solver,
                "guard_steps": self.cstats["guard_steps"], "guard_ticks": self.cstats["guard_ticks"]}
