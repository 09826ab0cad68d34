"""Linear inverted pendulum / divergent component of motion (DCM) model and a footstep
MPC over the next steps, solved as a small QP with OSQP (through qpsolvers).

LIPM: c_ddot = w^2 (c - p) with w = sqrt(g / z0) and p the stance point (line feet: the
centre of pressure moves along the foot in x only). DCM xi = c + c_dot / w obeys
xi_dot = w (xi - p), so over a step of duration T from xi_0 with constant p:

    xi(T) = p + (xi_0 - p) e^{w T}      c(t) = p + A e^{w t} + B e^{-w t}

The planner chooses the next N footsteps p_1..p_N (x, y) so that the DCM offsets
xi_end,i - p_{i+1} (DCM at the end of step i relative to the next foot) stay at their
steady-walking values while step length and width track the command, within the
reachability box: offsets and steps are soft (weighted), reachability is hard.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.wbc.inplace import OsqpInPlace

GRAVITY = 9.81


def omega(z0_m: float) -> float:
    return math.sqrt(GRAVITY / z0_m)


def dcm(com: np.ndarray, com_vel: np.ndarray, w: float) -> np.ndarray:
    return com + com_vel / w


def dcm_at(t_s: float, xi0: np.ndarray, p: np.ndarray, w: float) -> np.ndarray:
    """DCM after t_s seconds with a constant stance point p."""
    return p + (xi0 - p) * math.exp(w * t_s)


def lipm_com(t_s: float, c0: np.ndarray, v0: np.ndarray, p: np.ndarray, w: float) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form LIPM CoM position and velocity after t_s seconds (stance point p)."""
    ch, sh = math.cosh(w * t_s), math.sinh(w * t_s)
    c = p + (c0 - p) * ch + v0 / w * sh
    v = (c0 - p) * w * sh + v0 * ch
    return c, v


@dataclass(frozen=True)
class StepConfig:
    """Gait and reachability (values of Westwood Robotics' public BRUCE-OP walking controller)."""

    z0_m: float = 0.39
    step_time_s: float = 0.22
    horizon_steps: int = 3
    max_step_length_m: float = 0.20
    lateral_min_m: float = 0.05
    lateral_max_m: float = 0.25
    nominal_width_m: float = 0.15
    w_offset: float = 100.0
    w_step: float = 1.0
    """Weights of the DCM-offset and the nominal-step terms of the footstep QP."""


@dataclass
class StepPlan:
    footsteps: np.ndarray  # (N, 2) world x, y of the next N footsteps
    dcm_end: np.ndarray  # (N + 1, 2) DCM at the end of the current and the planned steps
    status: str
    cost: float = math.inf
    """The weighted sum of squared offset and step errors at the solution."""


def plan_footsteps(xi: np.ndarray, stance: np.ndarray, stance_is_left: bool, t_remaining_s: float,
                   velocity_cmd: np.ndarray, yaw: float, cfg: StepConfig = StepConfig()) -> StepPlan:
    """Footstep QP solved from scratch (``FootstepPlanner.plan`` with a new workspace)."""
    return FootstepPlanner(cfg).plan(xi, stance, stance_is_left, t_remaining_s, velocity_cmd, yaw)


class FootstepPlanner:
    """The footstep QP with one persistent OSQP workspace: every plan has the same structure, so
    only its values change and the last solution warm-starts the next (a new ``qpsolvers``
    problem per plan cost 2-4 ms, mostly its set-up)."""

    def __init__(self, cfg: StepConfig = StepConfig()):
        self.cfg = cfg
        n = cfg.horizon_steps
        pattern = np.zeros((4 * n, 2 * n), bool)
        for i in range(n):
            pattern[4 * i: 4 * i + 4, max(0, 2 * (i - 1)): 2 * i + 2] = True
        self._solver = OsqpInPlace(pattern, eps=1e-9, polish=False)

    def reset(self) -> None:
        """Forget the warm start."""
        self._solver.reset()

    def plan(self, xi: np.ndarray, stance: np.ndarray, stance_is_left: bool, t_remaining_s: float,
             velocity_cmd: np.ndarray, yaw: float) -> StepPlan:
        """Footstep QP. xi, stance: (2,) world; velocity_cmd: (vx, vy) in the heading frame.

        Decision variables: the N footsteps (2N). The DCM at the end of each step is linear in
        them: xi_end,0 = p0 + (xi - p0) e^{w t_rem}; xi_end,i = p_i + (xi_end,i-1 - p_i) e^{w T}.
        The nominal offset b_i = xi_end,i - p_i (steady walking at the commanded speed, with
        the step width alternating) is tracked; step length and width around nominal too.
        """
        cfg = self.cfg
        w, n, T = omega(cfg.z0_m), cfg.horizon_steps, cfg.step_time_s
        e_T, e_rem = math.exp(w * T), math.exp(w * max(t_remaining_s, 0.0))
        R = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
        step = R @ (np.asarray(velocity_cmd[:2]) * T)
        side = np.array([-math.sin(yaw), math.cos(yaw)])  # heading-frame +y (left) in the world

        # xi_end,i = a_i + sum_j B[i, j] p_j (per axis), with p_0 the current stance point.
        nx = 2 * n
        a = np.zeros((n + 1, 2))
        B = np.zeros((n + 1, n, 2, nx))
        a[0] = stance + (xi - stance) * e_rem
        for i in range(1, n + 1):
            a[i] = a[i - 1] * e_T
            B[i] = B[i - 1] * e_T
            for ax in range(2):
                B[i, i - 1, ax, 2 * (i - 1) + ax] += 1.0 - e_T
        # Offsets b_i = xi_end,i - p_{i+1} of steady walking: forward s / (e^{wT} - 1); lateral
        # Delta / (e^{wT} + 1) with Delta the (alternating) lateral step that follows p_{i+1}.
        P = np.zeros((nx, nx))
        q = np.zeros(nx)
        c0 = 0.0
        prev_is_left = stance_is_left
        for i in range(n):
            is_left = not prev_is_left
            width = cfg.nominal_width_m
            lateral_to = (1.0 if is_left else -1.0) * width  # lateral step onto p_{i+1}
            b = step / (e_T - 1.0) - side * lateral_to / (e_T + 1.0)
            sel = np.zeros((2, nx))
            sel[:, 2 * i : 2 * i + 2] = np.eye(2)
            A_off = B[i].sum(axis=0) - sel  # xi_end,i - p_{i+1}, linear part
            r_off = a[i] - b
            P += cfg.w_offset * A_off.T @ A_off
            q += cfg.w_offset * A_off.T @ r_off
            c0 += cfg.w_offset * r_off @ r_off
            A_step = sel.copy()
            if i > 0:
                A_step[:, 2 * (i - 1) : 2 * i] -= np.eye(2)
                r_step = -(step + side * lateral_to)
            else:
                r_step = -(stance + step + side * lateral_to)
            P += cfg.w_step * A_step.T @ A_step
            q += cfg.w_step * A_step.T @ r_step
            c0 += cfg.w_step * r_step @ r_step
            prev_is_left = is_left
        P += 1e-8 * np.eye(nx)

        # reachability in the heading frame relative to the previous foot: |dx| <= max, lateral in [min, max]
        G, h = [], []
        prev_foot_is_left = stance_is_left
        fwd = R[:, 0]
        for i in range(n):
            next_is_left = not prev_foot_is_left
            sgn = 1.0 if next_is_left else -1.0
            for vec, lo, hi in ((fwd, -cfg.max_step_length_m, cfg.max_step_length_m),
                                (sgn * side, cfg.lateral_min_m, cfg.lateral_max_m)):
                row = np.zeros(nx)
                row[2 * i : 2 * i + 2] = vec
                const = 0.0
                if i > 0:
                    row[2 * (i - 1) : 2 * i] = -vec
                else:
                    const = float(vec @ stance)
                G += [row, -row]
                h += [hi + const, -(lo + const)]
            prev_foot_is_left = next_is_left
        res = self._solver.solve(P, q, np.array(G), np.full(len(h), -np.inf), np.array(h))
        sol = res.x
        if sol is None:
            self._solver.reset()
            return StepPlan(np.tile(stance, (n, 1)), np.tile(a[0], (n + 1, 1)), "infeasible")
        feet = sol.reshape(n, 2)
        dcm_end = np.array([a[i] + B[i].sum(axis=0) @ sol for i in range(n + 1)])
        return StepPlan(feet, dcm_end, "solved", float(sol @ P @ sol + 2 * q @ sol + c0))
