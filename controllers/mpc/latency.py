"""The loop delay of a torque-controlled walker: estimated from the robot's response to its own
torques, and the state predicted over it with Pinocchio's rigid-contact dynamics.

A command computed at controller time t acts from t + d_a (actuation delay); the state observed
at t is that of t - d_s (sensing delay). What matters to the controller is the loop delay
D = d_a + d_s: between the observed state and the moment the new command starts to act, the
robot is driven by the commands of the last D seconds, all of them known. So the controller
predicts the state D ahead of the observation and plans for that state:

    M a + h = S^T u(s - D) + tau_ext + C^T lambda,     C a + Cdot v = 0   (points in contact)

with M, h (Coriolis, gravity, joint damping) and the contact rows C frozen at the observed
state (over 10-20 ms the joints move by hundredths of a radian), integrated in steps of
``step_s`` (semi-implicit Euler, the configuration through ``pin.integrate``).

Estimating D (:class:`DelayEstimator`): while standing, every observed acceleration
a_k = (v_k - v_{k-1}) / dt obeys M a + h - S^T u(t - D) - tau_ext = J_c^T f for some contact
forces f, so its projection onto the null space of J_c (where no contact force acts) is a
residual in Nm that vanishes at the true D. Summed over the ticks, the candidate with the
least residual is the estimate. The torque step at the start of an episode (zero torque until
the first command arrives, then the controller's holding torques) makes it sharp to the
millisecond.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from sim.pinocchio_model import PinRobot

_AXES = np.eye(3)


class CommandHistory:
    """The leg torques a controller returned, with the controller time it returned them at.
    Before the first command the actuators hold zero torque (the harness's torque mode)."""

    def __init__(self, n_joints: int, keep_s: float):
        self.n_joints, self.keep_s = n_joints, keep_s
        self.times_s: list[float] = []
        self.torques: list[np.ndarray] = []

    def record(self, t_s: float, tau: np.ndarray, *, trim: bool) -> None:
        """Store the command of time ``t_s``; ``trim``: forget what is older than ``keep_s``."""
        self.times_s.append(float(t_s))
        self.torques.append(np.asarray(tau, float).copy())
        if trim:
            while len(self.times_s) > 2 and self.times_s[1] < t_s - self.keep_s:
                del self.times_s[0], self.torques[0]

    def applied(self, times_s: np.ndarray, delays_s: np.ndarray) -> np.ndarray:
        """(len(delays), len(times), n_joints): the torque acting at each of ``times_s`` if
        commands act ``delay`` after they were returned (the latest one returned by then)."""
        if not self.times_s:
            return np.zeros((len(delays_s), len(times_s), self.n_joints))
        issued = np.asarray(self.times_s)
        query = np.asarray(times_s)[None, :] - np.asarray(delays_s)[:, None] + 1e-9
        k = np.searchsorted(issued, query, side="right") - 1
        table = np.vstack([np.zeros(self.n_joints), np.asarray(self.torques)])  # row 0: before the first
        return table[k + 1]


def contact_rows(J_points: np.ndarray, Jdot_v_points: np.ndarray, p_points: np.ndarray,
                 contact: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rigid-contact rows (C (m, nv), Cdot v (m,)) of the points flagged in ``contact`` (4,),
    in ``FOOT_POINTS`` order (toe, heel per foot): a foot's toe 3 rows, its heel only the 2
    across the toe-heel line (the third is implied by the rigid foot), as in the whole-body QP."""
    rows, drift = [], []
    for k in np.flatnonzero(contact):
        held = _AXES
        partner = k - 1 if k % 2 else k + 1
        if k % 2 and contact[partner]:
            line = p_points[partner] - p_points[k]
            line = line / np.linalg.norm(line)
            a = np.cross(line, [0.0, 0.0, 1.0]) if abs(line[2]) < 0.9 else np.cross(line, [1.0, 0.0, 0.0])
            a /= np.linalg.norm(a)
            held = np.array([a, np.cross(line, a)])
        rows.append(held @ J_points[k])
        drift.append(held @ Jdot_v_points[k])
    if not rows:
        return np.zeros((0, J_points.shape[2])), np.zeros(0)
    return np.concatenate(rows), np.concatenate(drift)


def predict_state(model: pin.Model, q: np.ndarray, v: np.ndarray, M: np.ndarray, h: np.ndarray,
                  C: np.ndarray, Cdot_v: np.ndarray, tau_ext: np.ndarray, leg_v: np.ndarray,
                  leg_torques: np.ndarray, step_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(q, v) after ``len(leg_torques)`` steps of ``step_s``, step i driven by the leg torques
    ``leg_torques[i]`` (k, n_legs) on the dofs ``leg_v``, with the contact rows C held rigid
    (bilateral) and M, h (nv,), tau_ext (nv,) frozen: every step's acceleration comes from one
    factorization of the contact KKT system."""
    nv, m = len(v), len(C)
    K = np.zeros((nv + m, nv + m))
    K[:nv, :nv], K[:nv, nv:], K[nv:, :nv] = M, -C.T, C
    rhs = np.zeros((nv + m, len(leg_torques)))
    rhs[:nv] = (tau_ext - h)[:, None]
    rhs[leg_v] += np.asarray(leg_torques).T
    rhs[nv:] = -Cdot_v[:, None]
    acc = np.linalg.solve(K, rhs)[:nv]  # (nv, k)
    q, v = q.copy(), v.copy()
    for i in range(acc.shape[1]):
        v = v + step_s * acc[:, i]
        q = pin.integrate(model, q, step_s * v)
    return q, v


class DelayEstimator:
    """Least-squares loop delay from the observed accelerations and the commands (module doc)."""

    def __init__(self, robot: PinRobot, leg_v: np.ndarray, joint_damping: np.ndarray, candidates_s: np.ndarray):
        self.robot, self.leg_v = robot, np.asarray(leg_v)
        self.data = robot.new_data()
        self.damping = np.asarray(joint_damping, float)
        self.candidates_s = np.asarray(candidates_s, float)
        self.cost = np.zeros(len(self.candidates_s))
        """Summed squared null-space residual [N^2 m^2] per candidate delay."""
        self.samples = 0
        self._prev = None

    def observe(self, t_s: float, q: np.ndarray, v: np.ndarray, contact: np.ndarray, tau_ext: np.ndarray,
                history: CommandHistory) -> None:
        """Add the interval from the last observation to this one (``contact``: (4,) bool of the
        last observation's points on the floor; ``tau_ext``: (nv,) the arm servos' torques)."""
        model, data = self.robot.model, self.data
        prev = self._prev
        if prev is not None and np.array_equal(q, prev[1]) and np.array_equal(v, prev[2]):
            return  # the same observed state again (a sensing delay at the episode's start)
        M = pin.crba(model, data, q).copy()
        M = np.triu(M) + np.triu(M, 1).T
        h = pin.nonLinearEffects(model, data, q, v) + self.damping * v
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        J = np.concatenate([pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED)[:3]
                            for k, f in enumerate(self.robot.foot_frames) if contact[k]] or [np.zeros((0, len(v)))])
        self._prev = (t_s, q.copy(), v.copy(), M, h, J, np.asarray(tau_ext, float).copy())
        if prev is None:
            return
        t0, _, v0, M0, h0, J0, ext0 = prev
        dt = t_s - t0
        if not dt > 0:
            return
        null = _null_space(J0)  # (nv, r)
        samples = t0 + (np.arange(4) + 0.5) * dt / 4
        u = history.applied(samples, self.candidates_s).mean(axis=1)  # (n_candidates, n_legs)
        base = null.T @ (M0 @ ((v - v0) / dt) + h0 - ext0)  # (r,)
        residual = base[None, :] - u @ null[self.leg_v]  # (n_candidates, r)
        self.cost += np.einsum("ij,ij->i", residual, residual)
        self.samples += 1

    @property
    def estimate_s(self) -> float:
        """The candidate delay of least residual (0 before any interval was observed)."""
        return float(self.candidates_s[int(np.argmin(self.cost))]) if self.samples else 0.0


def _null_space(J: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Orthonormal basis (n, r) of the null space of J (m, n)."""
    if len(J) == 0:
        return np.eye(J.shape[1])
    _, s, vt = np.linalg.svd(J)
    rank = int((s > tol * max(s[0], 1.0)).sum())
    return vt[rank:].T


def mujoco_from_pinocchio(q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pinocchio (q, v) -> MuJoCo (qpos, qvel): the inverse of ``sim.pinocchio_model``'s maps
    (base quaternion back to w, x, y, z; base linear velocity back to the world frame)."""
    qpos, qvel = np.array(q, float), np.array(v, float)
    qpos[3:7] = q[[6, 3, 4, 5]]
    qvel[:3] = pin.Quaternion(q[6], q[3], q[4], q[5]).toRotationMatrix() @ v[:3]
    return qpos, qvel
