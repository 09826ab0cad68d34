"""Base state from proprioception: a linear Kalman filter over base and foot-point positions.

The model-based walkers need the base's position and velocity; the robot measures neither.
Following the leg-kinematics filters of Bloesch et al. (RSS 2012) and the linear form of
MIT Cheetah 3 (Bledt et al., IROS 2018), the state is

    x = [p_world_base (3), v_world_base (3), p_world_point_i (4 x 3)]      (18,)

with the foot points (toe, heel per foot, ``FOOT_POINTS`` order) at rest while they touch.
Orientation R_world_base and angular velocity come from the IMU (quaternion, gyro) and are
not filtered here. Per tick, with r_i(q) the point's position in the base frame from the
joint encoders (Pinocchio forward kinematics) and J_i its Jacobian in the leg joints:

    predict:  p += v dt + a dt^2 / 2,  v += a dt      (a: an optional model acceleration, else 0)
    measure:  p_i - p = R r_i(q)                      (every point; a swinging point's state
                                                       follows it: large process noise)
              v = -(omega_world x R r_i + R J_i qd) + omega_foot x rho e_z
                                                      (touching points: the sphere's contact point
                                                       at rest, its centre rolling; rho its radius)

Without a foot-height measurement the base height is leg odometry from the first stance
(the feet start on the ground at height 0): no terrain is assumed. Contacts are estimated,
not sensed: a point touches when the walker's gait schedule has it in stance, or, while the
walker expects its touchdown, when its estimated height is within ``touch_margin_m`` of the
ground under it. Every touching point at rest measures the velocity: a point just landed
(``settle_s``) only its horizontal part, a point whose foot rolls off it (``lift_margin_m``) none.
The harness's observation has no accelerometer, so the velocity's process noise
(``accel_sigma_mps2``) stands for the unmodelled acceleration. What it cannot see: the feet
creeping on MuJoCo's soft contacts (``mpc_oracle``, 0.1 m/s: -5 mm/s on average while touching),
which the estimate takes for the base moving faster (docs/mpc.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from sim.pinocchio_model import PinRobot, q_from_mujoco
from sim.robot import FOOT_POINTS, NOMINAL_ARM_Q, RobotIndex

N_POINTS = len(FOOT_POINTS)
PARTNER = np.array([FOOT_POINTS.index(name.replace("toe", "#").replace("heel", "toe").replace("#", "heel"))
                    for name in FOOT_POINTS])
"""For each foot point the other point of its foot (toe <-> heel)."""
N_STATE = 6 + 3 * N_POINTS
POS, VEL, POINTS = slice(0, 3), slice(3, 6), slice(6, N_STATE)
"""The filter's state: base position, base velocity, the foot points (world)."""


def skew(w: np.ndarray) -> np.ndarray:
    """(3, 3) matrix of the cross product w x ."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


@dataclass(frozen=True)
class EstimatorConfig:
    """Noise densities of the filter (its only tuning) and the touchdown test."""

    accel_sigma_mps2: float = 4.0
    """Process noise of the base velocity: the acceleration the prediction does not know [m/s^2]."""
    model_accel_sigma_mps2: float = 1.5
    """The same when the walker gives the acceleration its torques command (``update(accel=...)``)."""
    stance_point_sigma_mps: float = 0.005
    """Random walk of a touching point (slip, rolling of the sphere) [m / sqrt s]."""
    swing_point_sigma_mps: float = 10.0
    """Random walk of a point in the air: its state follows the kinematics [m / sqrt s]."""
    settle_s: float = 0.03
    """A point that entered stance this recently is still settling (its impact, its sphere sinking
    into the floor): its height moves with ``settling_point_sigma_mps`` and it measures only the
    horizontal velocity (counted at touchdown, the implied vertical velocity was off by up to 0.3 m/s)."""
    settling_point_sigma_mps: float = 0.05
    """Random walk of a settling point's height [m / sqrt s]."""
    kinematics_sigma_m: float = 0.003
    """Noise of a point's position relative to the base from the encoders [m]."""
    leg_velocity_sigma_mps: float = 0.08
    """Noise of the base velocity implied by a touching point [m/s] (encoder velocities are noisy)."""
    lift_margin_m: float = 0.002
    """A settled stance point whose kinematic height over its anchor exceeds that of its foot's
    other point by more than this has lifted [m] (toe-heel consistency; no terrain needed)."""
    velocity_gate: float = 3.0
    """A stance point measures the velocity only if its implied velocity lies within this many
    standard deviations (of the prediction and the measurement together) of the prediction."""
    touch_margin_m: float = -0.0015
    """A landing point counts as touching when its sphere's bottom is at most this above the
    floor's surface [m]; negative: pressed into it. ``mpc`` at 0.1 m/s with 0: the other foot lifted
    before this one touched (double support in 0.1 % of the time, the oracle's 1.1 %; no lift-off
    event for the push sweep), velocity error 2.0 cm/s RMS, bias +4.5 mm/s; with -1.5 mm: 3.9 %,
    1.3 cm/s, +1.6 mm/s; with -2 mm late touchdowns (8 in 5 s). With +2 mm all touchdowns were early."""
    stance_sink_m: float = 0.0018
    """How far a point's sphere sinks into the floor once it carries the robot's weight [m]: a point
    entering stance is moved down to the other stance spheres' level (by at most this), and the
    floor's surface lies this above the stance spheres' bottoms. Nominal MuJoCo floor (``mpc_oracle``, 0.15 m/s): a toe's centre at 7.7 mm at
    first touch, 6.0 mm in single support (8 mm sphere). Unmodelled, the height climbed 2.5 mm per step."""
    initial_velocity_sigma_mps: float = 0.05

    def __post_init__(self):
        for name in ("accel_sigma_mps2", "model_accel_sigma_mps2", "stance_point_sigma_mps", "swing_point_sigma_mps",
                     "settling_point_sigma_mps", "velocity_gate",
                     "kinematics_sigma_m", "leg_velocity_sigma_mps", "initial_velocity_sigma_mps"):
            if not getattr(self, name) > 0:
                raise ValueError(f"EstimatorConfig.{name} must be positive, got {getattr(self, name)}")
        for name in ("stance_sink_m", "settle_s", "lift_margin_m"):
            if getattr(self, name) < 0:
                raise ValueError(f"EstimatorConfig.{name} must be >= 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class BaseState:
    """One tick's estimate, in MuJoCo's layout (what ``Privileged`` holds as truth)."""

    base_pos_m: np.ndarray  # (3,) world
    base_linvel_mps: np.ndarray  # (3,) world
    qpos: np.ndarray  # (nq,) base position, IMU quaternion w x y z, leg encoders, arms at their servo targets
    qvel: np.ndarray  # (nv,) base linear velocity (world), gyro (base frame), leg encoder velocities, arms 0
    contact: np.ndarray  # (4,) bool, FOOT_POINTS order


def rotation_matrix(quat_wxyz: np.ndarray) -> np.ndarray:
    """R_world_base (3, 3) of a w-x-y-z quaternion (Pinocchio's, normalized)."""
    q = np.asarray(quat_wxyz, dtype=float)
    return pin.Quaternion(q[0], q[1], q[2], q[3]).normalized().toRotationMatrix()


class LegKinematics:
    """Foot points relative to the base, in the base frame, and their Jacobians in the leg joints."""

    def __init__(self, robot: PinRobot, index: RobotIndex, nq: int):
        self.robot, self.index = robot, index
        self.data = robot.new_data()
        qpos = np.zeros(nq)
        qpos[index.base_quat] = (1.0, 0.0, 0.0, 0.0)  # base at the origin, unrotated: world = base frame
        qpos[index.arm_qpos] = NOMINAL_ARM_Q
        self._qpos = qpos

    def points(self, q_leg: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(r (4, 3) [m], J (4, 3, 10) [m/rad], J_rot (4, 3, 10) [rad/rad]) for leg joint angles
        ``q_leg`` (LEG_JOINTS order): each point's position, its linear Jacobian and its foot's
        angular Jacobian in the leg joints."""
        m, d, idx = self.robot.model, self.data, self.index
        self._qpos[idx.leg_qpos] = q_leg
        q = q_from_mujoco(self._qpos)
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        r = np.stack([d.oMf[f].translation for f in self.robot.foot_frames])
        J6 = np.stack([pin.getFrameJacobian(m, d, f, pin.LOCAL_WORLD_ALIGNED)[:, idx.leg_dof] for f in self.robot.foot_frames])
        return r, J6[:, :3], J6[:, 3:]


class LegKinematicsFilter:
    """The Kalman filter of the module docstring; ``reset`` then ``update`` once per control tick."""

    def __init__(self, robot: PinRobot, index: RobotIndex, nq: int, nv: int, point_radius_m: np.ndarray,
                 config: EstimatorConfig | None = None):
        """``point_radius_m`` (4,): radius of each foot point's contact sphere (its centre is the point)."""
        self.cfg = config or EstimatorConfig()
        self.index, self.nq, self.nv = index, nq, nv
        self.radius_m = np.asarray(point_radius_m, dtype=float)
        self.kinematics = LegKinematics(robot, index, nq)
        self.x = np.zeros(N_STATE)
        self.P = np.eye(N_STATE)
        self.t_s: float | None = None
        self.contact = np.ones(N_POINTS, dtype=bool)
        self._stance = np.ones(N_POINTS, dtype=bool)
        self._stance_since_s = np.full(N_POINTS, -np.inf)
        self.lifted = np.zeros(N_POINTS, dtype=bool)
        self.rejected = 0
        self.implied_mps = np.zeros((N_POINTS, 3))
        self.leg_velocity_mps = np.zeros(3)
        self._diag = np.diag_indices(N_STATE)
        self._H_points = np.zeros((3 * N_POINTS, N_STATE))  # p_i - p
        self._H_points[:, POS] = np.tile(-np.eye(3), (N_POINTS, 1))
        self._H_points[:, POINTS] = np.eye(3 * N_POINTS)
        self._H_velocity = np.zeros((3, N_STATE))  # v
        self._H_velocity[:, VEL] = np.eye(3)

    def reset(self, t_s: float, q_leg: np.ndarray, quat_wxyz: np.ndarray) -> BaseState:
        """Standing start: the lowest sphere on the ground at height 0, the base at rest above it
        (in the nominal pose the toes are 4 mm higher than the heels)."""
        r_world = self._relative(q_leg, quat_wxyz)[0]
        p_base = np.array([0.0, 0.0, np.max(self.radius_m - r_world[:, 2])])
        self.x = np.concatenate([p_base, np.zeros(3), (p_base + r_world).ravel()])
        P = np.zeros(N_STATE)
        P[POS] = 1e-6
        P[VEL] = self.cfg.initial_velocity_sigma_mps ** 2
        P[POINTS] = self.cfg.kinematics_sigma_m ** 2
        self.P = np.diag(P)
        self.t_s = t_s
        self.contact = np.ones(N_POINTS, dtype=bool)
        self._stance = np.ones(N_POINTS, dtype=bool)
        self._stance_since_s = np.full(N_POINTS, -np.inf)
        self.lifted = np.zeros(N_POINTS, dtype=bool)
        return self._state(q_leg, np.zeros(10), quat_wxyz, np.zeros(3))

    def _relative(self, q_leg: np.ndarray, quat_wxyz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(R r_i (4, 3), R J_i (4, 3, 10), R J_rot_i (4, 3, 10), R) in the world's axes."""
        R = rotation_matrix(quat_wxyz)
        r, J, J_rot = self.kinematics.points(q_leg)
        return r @ R.T, np.einsum("ab,kbj->kaj", R, J), np.einsum("ab,kbj->kaj", R, J_rot), R

    def update(self, t_s: float, q_leg: np.ndarray, qd_leg: np.ndarray, quat_wxyz: np.ndarray, gyro_radps: np.ndarray,
               stance: np.ndarray, landing: np.ndarray | None = None, ground_z_m: np.ndarray | None = None,
               accel_mps2: np.ndarray | None = None) -> BaseState:
        """The estimate after one tick's measurements.

        ``stance`` (4,) bool: the points the gait schedule has on the ground; ``landing`` (4,) bool:
        points in the air whose touchdown the walker expects now (None: none); ``ground_z_m`` (4,):
        the height of the stance spheres' bottoms, continued under each point (None: their mean);
        ``accel_mps2`` (3,): the base acceleration the walker's model expects (world), or None."""
        cfg = self.cfg
        dt = max(t_s - self.t_s, 0.0) if self.t_s is not None else 0.0
        self.t_s = t_s
        r_w, J_w, J_rot_w, R = self._relative(q_leg, quat_wxyz)
        stance = np.asarray(stance, dtype=bool)
        # contacts: the schedule's stance points, and landing points down at the ground's height
        bottom_z = self.x[POS][2] + r_w[:, 2] - self.radius_m  # (4,) lowest point of each sphere
        if ground_z_m is None:
            ground_z_m = np.full(N_POINTS, bottom_z[stance].mean() if stance.any() else bottom_z.min())
        ground_z_m = np.asarray(ground_z_m, dtype=float)
        landed = np.zeros(N_POINTS, bool) if landing is None else np.asarray(landing, bool)
        self.contact = stance | (landed & (bottom_z <= np.asarray(ground_z_m) + cfg.stance_sink_m + cfg.touch_margin_m))
        entering = stance & ~self._stance  # sinks to the other stance spheres' level, by at most the sink
        self.points_m[entering, 2] -= np.clip(bottom_z - ground_z_m, 0.0, cfg.stance_sink_m)[entering]
        self._stance_since_s = np.where(entering, t_s, self._stance_since_s)
        self._stance = stance.copy()
        settled = stance & (t_s - self._stance_since_s >= cfg.settle_s)
        # a settled point the kinematics put higher above its anchor than the foot's other point has
        # lifted (a heel rolling up at the end of stance): it is in the air until it comes back
        rise = self.x[POS][2] + r_w[:, 2] - self.points_m[:, 2]  # (4,) kinematic height over the anchor
        self.lifted = settled & settled[PARTNER] & (rise - rise[PARTNER] > cfg.lift_margin_m)
        """The stance points that lifted off this tick (toe or heel)."""
        settled &= ~self.lifted
        self.contact &= ~self.lifted

        # predict (F = I with dt in the position-velocity block, written out)
        a = np.zeros(3) if accel_mps2 is None else np.asarray(accel_mps2, dtype=float)
        x, P = self.x, self.P
        x[POS] += x[VEL] * dt + 0.5 * a * dt * dt
        x[VEL] += a * dt
        P[POS, :] += dt * P[VEL, :]
        P[:, POS] += dt * P[:, VEL]
        sigma_a = cfg.accel_sigma_mps2 if accel_mps2 is None else cfg.model_accel_sigma_mps2
        settling = self.contact & ~settled
        point_sigma = np.repeat(np.where(self.contact, cfg.stance_point_sigma_mps, cfg.swing_point_sigma_mps)[:, None], 3, axis=1)
        point_sigma[settling, 2] = cfg.settling_point_sigma_mps  # a settling point sinks; it does not slide
        q_diag = np.concatenate([np.full(3, sigma_a ** 2 * dt ** 3 / 3.0), np.full(3, sigma_a ** 2 * dt),
                                 (point_sigma ** 2 * dt).ravel()])
        P[self._diag] += q_diag

        # measure: every point's offset from the base, and the base velocity each settled stance point implies
        omega_world = R @ np.asarray(gyro_radps, dtype=float)
        qd = np.asarray(qd_leg, dtype=float)
        # the sphere rolls: its contact point rests, its centre moves by omega_foot x (radius e_z)
        omega_foot = omega_world + np.einsum("kaj,j->ka", J_rot_w, qd)  # (4, 3)
        rolling = np.cross(omega_foot, self.radius_m[:, None] * np.array([0.0, 0.0, 1.0]))
        implied = rolling - (r_w @ skew(omega_world).T + np.einsum("kaj,j->ka", J_w, qd))  # (4, 3)
        self.implied_mps = implied
        """(4, 3) the base velocity each point would imply if it were at rest, this tick [m/s]."""
        # a point that disagrees with the prediction by more than the gate is not at rest (slipping,
        # lifting): it measures nothing this tick
        spread = np.sqrt(np.trace(P[VEL, VEL]) + 3 * cfg.leg_velocity_sigma_mps ** 2)
        at_rest = np.linalg.norm(implied - x[VEL], axis=1) <= cfg.velocity_gate * spread
        self.rejected = int((self.contact & ~at_rest).sum())
        """How many stance points the velocity gate rejected this tick."""
        # settled points measure all three components, settling ones only the horizontal (they sink)
        rows = (self.contact & at_rest)[:, None] & np.array([True, True, False]) | (settled & at_rest)[:, None]  # (4, 3)
        measured = implied[rows]
        n_vel = len(measured)
        H = np.vstack([self._H_points, np.tile(np.eye(3), (N_POINTS, 1))[rows.ravel()] @ self._H_velocity])
        touching = np.flatnonzero(settled & at_rest)
        self.leg_velocity_mps = implied[touching].mean(axis=0) if len(touching) else x[VEL].copy()
        """The base velocity the settled stance points imply this tick, unfiltered (world) [m/s]."""
        y = np.concatenate([r_w.ravel(), measured])
        r_diag = np.concatenate([np.full(3 * N_POINTS, cfg.kinematics_sigma_m ** 2), np.full(n_vel, cfg.leg_velocity_sigma_mps ** 2)])
        PHt = P @ H.T
        S = H @ PHt
        S[np.diag_indices_from(S)] += r_diag
        K = np.linalg.solve(S, PHt.T).T  # P H^T S^-1 (S symmetric)
        self.x = x + K @ (y - H @ x)
        P = P - K @ PHt.T
        self.P = 0.5 * (P + P.T)
        return self._state(q_leg, qd_leg, quat_wxyz, gyro_radps)

    def _state(self, q_leg, qd_leg, quat_wxyz, gyro_radps) -> BaseState:
        idx = self.index
        qpos, qvel = np.zeros(self.nq), np.zeros(self.nv)
        qpos[idx.base_pos] = self.x[POS]
        qpos[idx.base_quat] = np.asarray(quat_wxyz, dtype=float) / np.linalg.norm(quat_wxyz)
        qpos[idx.leg_qpos] = q_leg
        qpos[idx.arm_qpos] = NOMINAL_ARM_Q
        qvel[idx.base_linvel] = self.x[VEL]
        qvel[idx.base_angvel] = gyro_radps
        qvel[idx.leg_dof] = qd_leg
        return BaseState(base_pos_m=self.x[POS].copy(), base_linvel_mps=self.x[VEL].copy(), qpos=qpos, qvel=qvel,
                         contact=self.contact.copy())

    @property
    def points_m(self) -> np.ndarray:
        """(4, 3) estimated world positions of the foot points."""
        return self.x[POINTS].reshape(N_POINTS, 3)  # a view: writes move the state
