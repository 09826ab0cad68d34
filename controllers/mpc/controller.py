"""Model-based walking: DCM footstep MPC (50 Hz) over a whole-body QP (500 Hz), torque mode.

Single support of ``step_time_s`` alternates between the feet. At each replanning the
footstep QP (``controllers.mpc.dcm``) places the next footsteps from the measured DCM, so a
push moves the next footstep, and may end the current step sooner (``adapt_step_time``).
The swing foot's horizontal reference is re-planned every
tick towards the latest footstep; its height rises to ``swing_apex_m`` and ends slightly
below the floor. Touchdown ends the step early (after half the swing) or late (the swing
keeps descending up to ``max_step_time_s``). The stance foot's centre of pressure is set by
DCM feedback within the foot's length; the whole-body QP turns CoM, base orientation,
swing-foot and posture tasks into joint torques. The command reaches the planner through
an acceleration limit, plus a slow integral correction of the walking speed. The base
state (position, velocity) and the foot contacts come from proprioception
(``controllers.mpc.estimator``: IMU, encoders, the gait schedule); ``privileged_state``
makes it read the simulator's truth instead (the ``mpc_oracle``), said in ``diagnostics``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from controllers.mpc.dcm import FootstepPlanner, StepConfig, omega
from controllers.mpc.estimator import BaseState, EstimatorConfig, LegKinematicsFilter
from controllers.mpc.latency import CommandHistory, DelayEstimator, contact_rows, mujoco_from_pinocchio, predict_state
from controllers.mpc.swing import hermite, swing_height
from controllers.mpc.terrain import GROUND_SAMPLE_TICKS, GroundPlane
from controllers.wbc.balance import arm_servo_torque, pd_hold_torque, qp_diagnostics
from controllers.wbc.qp import WbcConfig, WholeBodyQP
from sim.controller import Observation
from sim.pinocchio_model import BASE_ANGVEL_V, BASE_LINVEL_V, build_pinocchio, q_from_mujoco, v_from_mujoco
from sim.robot import NOMINAL_ARM_Q, NOMINAL_LEG_Q, TORQUE_LIMIT_NM, RobotIndex, load_model

RIGHT, LEFT = 0, 1
TOUCHDOWN_AFTER = 0.5
"""A touchdown of the swing foot ends the step only after this fraction of the step."""


@dataclass(frozen=True)
class MpcConfig:
    """Rates, gait timing and the whole-body QP's task gains and weights."""

    control_period_s: float = 0.002
    plan_period_s: float = 0.02
    solver: str = WbcConfig.solver
    """The whole-body QP's solver (``WbcConfig.solver``)."""
    floor_friction: float | None = None
    """Friction coefficient of the floor assumed by the whole-body QP (None: the simulation
    model's foot-floor contact)."""
    friction_margin: float = 0.5
    """The friction pyramids use this fraction of ``floor_friction`` (``WbcConfig``)."""
    step_time_s: float = 0.22
    step_width_m: float = StepConfig.nominal_width_m
    """Nominal lateral distance between the feet [m] (the footstep plan's ``StepConfig.nominal_width_m``)."""
    max_step_time_s: float = 0.30
    swing_apex_m: float = 0.035
    swing_apex_time_s: float = 0.11
    """The apex is reached this long into the swing. The BRUCE walking controller reaches it at
    0.08 s (public BRUCE-OP walking controller); with that, most steps here touched down early."""
    touchdown_depth_m: float = 0.005
    """The swing height profile ends this far below the stance foot, so touchdown is not late."""
    touchdown_speed_mps: float = 0.1
    swing_min_replan_s: float = 0.04
    """The swing reference is re-planned over at least this long (bounds its acceleration)."""
    adapt_step_time: bool = True
    min_step_time_s: float = 0.18
    """Shortest single support (BRUCE walking controller: 0.18 to 0.30 s, public BRUCE-OP code)."""
    step_time_weight: float = 5.0
    """Cost per s^2 of ending a step before ``step_time_s`` (footstep-plan cost units)."""
    stand_before_s: float = 0.6
    """Standing time before the first step, while the weight shifts to the first stance foot."""
    stand_com_kp: float = 40.0
    """CoM stiffness (1/s^2) of the weight shift before the first step."""
    stand_com_kd: float = 10.0
    """CoM damping (1/s) of the weight shift before the first step."""
    dcm_gain: float = 2.0
    com_weight: float = 300.0
    com_height_kp: float = 100.0
    com_height_kd: float = 20.0
    base_kp: float = 100.0
    base_kd: float = 20.0
    base_weight: float = 10.0
    swing_kp: float = 400.0
    swing_kd: float = 40.0
    swing_weight: float = 10.0
    posture_kp: float = 40.0
    posture_kd: float = 4.0
    posture_weight: float = 0.05
    max_accel_mps2: float = 0.5
    """The commanded (vx, vy) reaches the planner through this acceleration limit."""
    max_yaw_accel_radps2: float = 2.0
    speed_feedback_gain: float = 0.25
    """Integral feedback on the walking speed: at each step the (vx, vy) given to the planner
    moves by this fraction of the command minus the CoM speed over the last two steps."""
    max_speed_correction_mps: float = 0.15
    fallback_hold_s: float = 0.01
    """A failed QP solve repeats the last torques if they are this recent, else holds the
    nominal pose with the joint PD gains."""
    loop_delay_s: float | None = None
    """Actuation plus sensing delay [s] over which the state is predicted before planning
    (``controllers.mpc.latency``). None: estimated while standing before the first step from
    the robot's response to the controller's own torques, so the controller expects the delay
    of the condition it runs in (0 under the harness's default: no prediction, unchanged)."""
    max_loop_delay_s: float = 0.04
    """Largest delay the estimate considers [s] (candidates every ``delay_resolution_s``)."""
    delay_resolution_s: float = 0.001
    """Spacing of the candidate delays and integration step of the prediction [s]."""
    delay_min_data_s: float = 0.1
    """The estimate is used after this long of standing (until then: no prediction) [s]."""
    delay_damping_s: float = 0.02
    """With a loop delay D the task's damping gains (base, CoM height, swing, posture, weight
    shift) are divided by 1 + D / this: the predicted velocities are the noisiest part of the
    prediction (``mpc`` at 20 ms on a 0.7 floor, seed 1: full gains fell at 2.3 s, halved walked)."""
    predicted_touch_margin_m: float = 0.001
    """With a delay, a point off the floor counts as touching (touchdown) when its predicted
    height is within this of the touching points' observed height [m] (``predicts_touchdown``)."""

    privileged_state: bool = False
    """Read the simulator's true base pose, velocity and foot contacts (``Observation.privileged``:
    the oracle) instead of estimating them from the IMU, the encoders and the gait schedule."""
    estimator: EstimatorConfig = EstimatorConfig()
    """The state estimator's noise model and touchdown test (unused with ``privileged_state``)."""
    estimator_delay_skip_s: float = 0.05
    """With the estimator, the loop-delay estimate ignores this first part of the standing phase [s]:
    the robot settles onto its feet (the joint noise of a trial's start leaves it on one heel),
    and the leg kinematics misread its velocity (0.07 m/s): read as 8 ms of delay in the nominal
    condition, 1 ms under 20 ms (without the skip; with it 0, and 18 ms under 20 ms)."""
    estimator_model_accel: bool = False
    """Give the estimator the base acceleration of the last whole-body QP solution as its
    prediction's input (else: a constant-velocity prediction). ``mpc`` at 0.15 m/s, 6 s: velocity
    error 1.2 instead of 1.6 cm/s RMS, but 9.7 instead of 9.0 W (the oracle: 8.7 W); off."""

    def __post_init__(self):
        if self.loop_delay_s is not None and self.loop_delay_s < 0:
            raise ValueError(f"loop_delay_s must be >= 0 or None, got {self.loop_delay_s}")
        if not self.delay_resolution_s > 0 or self.max_loop_delay_s < 0 or not self.delay_damping_s > 0:
            raise ValueError("delay_resolution_s and delay_damping_s must be > 0 and max_loop_delay_s >= 0")


@dataclass
class WalkingState:
    """Everything the walking controller remembers between ticks; made anew by ``reset``."""

    t0_s: float
    """Episode time of the reset (the controller's clock starts here)."""
    z_com_m: float
    """CoM height held while walking (the height at reset)."""
    yaw_des_rad: float
    """Heading reference, integrated from the yaw-rate command."""
    stance: int = 1
    """Foot in stance (RIGHT 0 / LEFT 1); the right foot swings first."""
    ticks: int = 0
    command: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """(vx, vy, yaw rate) after the acceleration limit."""
    speed_correction: np.ndarray = field(default_factory=lambda: np.zeros(2))
    """Integral correction added to the planner's (vx, vy)."""
    step_history: list = field(default_factory=list)
    """(t, CoM xy, command xy) at the last three step starts."""
    step_start_s: float | None = None
    """Start of the current step (None: still standing before the first)."""
    step_duration_s: float = 0.0
    target: np.ndarray | None = None
    """The current footstep target (xy) of the swing foot; None until planned."""
    plan_dcm_end: np.ndarray | None = None
    """DCM at the end of the current step in the plan."""
    footsteps: np.ndarray | None = None
    """(N, 2) the planned next footsteps (world xy); footsteps[0] is ``target``."""
    swing_start: list = field(default_factory=list)
    """Toe and heel positions of the swing foot at lift-off."""
    swing_start_yaw_rad: float = 0.0
    swing_ref: list = field(default_factory=list)
    """Horizontal (position, velocity) reference of the swing toe and heel, re-planned every tick."""
    last_tau: np.ndarray | None = None
    last_tau_t_s: float = -math.inf
    stats: dict = field(default_factory=lambda: {
        "solves": 0, "failures": 0, "plan_failures": 0, "steps": 0, "early_touchdowns": 0, "late_touchdowns": 0,
        "shortened_steps": 0, "solve_time_s": []})


class MpcController:
    name = "mpc"
    command_mode = "torque"
    kp = None
    kd = None

    def __init__(self, config: MpcConfig | None = None, **overrides):
        """``overrides``: MpcConfig fields, e.g. ``MpcController(solver="proxqp")``."""
        self.cfg = cfg = replace(config or MpcConfig(), **overrides)
        self.control_period_s = cfg.control_period_s
        self.plan_every = max(1, int(round(cfg.plan_period_s / cfg.control_period_s)))
        self.mj = load_model()
        self.index = RobotIndex.of(self.mj)
        self.robot = build_pinocchio(self.mj)
        self.leg_v = self.index.leg_dof
        self.qp = WholeBodyQP(self.robot, self.leg_v, self.wbc_config(), joint_damping=self.mj.dof_damping.copy())
        self.step_cfg = StepConfig(step_time_s=cfg.step_time_s, nominal_width_m=cfg.step_width_m)
        self.planner = FootstepPlanner(self.step_cfg)
        self.arm_ctrl = np.zeros(self.mj.nu)
        self.arm_ctrl[self.index.arm_act] = NOMINAL_ARM_Q
        self.trace: list[dict] | None = None
        """Set to a list to record, per control tick, the planner's and the WBC's internals."""
        self.last_solution = None
        """The whole-body QP's solution of the last tick (torques, accelerations, forces)."""

    predicts_touchdown = True
    """With a delay, touchdown is also detected on the predicted state (``predicted_touch_margin_m``):
    at 20 ms the observed contacts are 20 ms old (``mpc``: mean speed 0.180 -> 0.148 m/s at a
    command of 0.15, seed 0)."""

    def wbc_config(self) -> WbcConfig:
        """The whole-body QP's configuration: solver and friction from ``MpcConfig``, the
        floor's friction from the model when not given."""
        cfg = self.cfg
        return WbcConfig(solver=cfg.solver, floor_friction=cfg.floor_friction,
                         friction_margin=cfg.friction_margin).resolved(self.mj)

    # ------------------------------------------------------------------ state
    def reset(self, obs: Observation) -> None:
        self.qp.reset_solver()
        self.planner.reset()
        cfg = self.cfg
        self.commands = CommandHistory(len(self.leg_v), keep_s=cfg.max_loop_delay_s + 0.01)
        """The torques returned so far (the ones still in flight are the prediction's input)."""
        candidates = np.arange(0.0, cfg.max_loop_delay_s + 1e-9, cfg.delay_resolution_s)
        self.delay_estimator = None if cfg.loop_delay_s is not None else DelayEstimator(
            self.robot, self.leg_v, self.mj.dof_damping, candidates)
        self._t0_s = obs.t_s
        self.estimator = None if cfg.privileged_state else LegKinematicsFilter(
            self.robot, self.index, self.mj.nq, self.mj.nv, self.mj.geom_size[self.index.foot_geoms, 0], cfg.estimator)
        self.estimate: BaseState | None = None
        """The estimator's state of the last tick, before any delay prediction (None: oracle)."""
        self._stance_points = np.ones(4, dtype=bool)
        """The gait schedule's stance points of the last tick (the estimator's contact prior)."""
        self._landing_points = np.zeros(4, dtype=bool)
        """The swing points whose touchdown the gait accepted at the last tick (past half the step)."""
        if self.estimator is not None:
            self.estimator.reset(obs.t_s, obs.q, obs.base_quat_wxyz)
        self.ground: GroundPlane | None = None  # set once the first tick has placed the feet
        self.last_solution = None
        self._update(obs)
        self.state = WalkingState(t0_s=obs.t_s, z_com_m=self.qp.com[2],
                                  yaw_des_rad=math.atan2(self.qp.R_base[1, 0], self.qp.R_base[0, 0]), stance=LEFT)
        self.ground = GroundPlane()
        """The ground under the feet (controllers.mpc.terrain): landing height and CoM height."""
        self.ground.reset(self.qp.p_points)  # standing: all four foot points are on the ground
        self.com_above_ground_m = self.qp.com[2] - self.ground.height_m(self.qp.com)

    def _update(self, obs: Observation):
        """The state the next torques will act on: the observed one, predicted over the loop
        delay when there is one (``loop_delay``); ``q_leg`` / ``qd_leg`` follow it."""
        if self.estimator is None:
            priv = obs.privileged
            self.qpos, self.qvel, self.contact = priv.qpos, priv.qvel, priv.foot_contact  # contact: (4,) toe_r, heel_r, toe_l, heel_l
        else:
            self.estimate = self._estimate(obs)
            self.qpos, self.qvel, self.contact = self.estimate.qpos, self.estimate.qvel, self.estimate.contact
        self.q, self.v = q_from_mujoco(self.qpos), v_from_mujoco(self.qpos, self.qvel)
        self.q_leg, self.qd_leg = obs.q, obs.qd
        delay = self.loop_delay(obs)
        self.damping_scale = 1.0 / (1.0 + delay / self.cfg.delay_damping_s)
        """Factor on the tasks' damping gains at this tick (1 without a delay)."""
        self.qp.update(self.q, self.v)
        if delay > 0:
            self._predict(obs.t_s, delay)

    def _estimate(self, obs: Observation) -> BaseState:
        """The estimator's update from this tick's IMU and encoders, with the gait schedule of the
        last tick (stance and landing points) and the ground under each point: the stance points'
        height and the ground plane's slope from there (as the swing foot's landing height)."""
        est = self.estimator
        ground, stance = self.ground, self._stance_points
        ground_z = None
        if ground is not None and stance.any():
            bottom = est.points_m[stance] - np.c_[np.zeros((stance.sum(), 2)), est.radius_m[stance]]
            ground_z = bottom[:, 2].mean() + (est.points_m[:, :2] - bottom[:, :2].mean(axis=0)) @ ground.gradient
        accel = None
        sol = self.last_solution
        if self.cfg.estimator_model_accel and sol is not None and sol.ok:
            R, v_b = self.qp.R_base, self.v[BASE_LINVEL_V]
            accel = R @ (sol.qdd[BASE_LINVEL_V] + np.cross(self.v[BASE_ANGVEL_V], v_b))  # classical acceleration of the base origin, world
        return est.update(obs.t_s, obs.q, obs.qd, obs.base_quat_wxyz, obs.base_gyro, stance, self._landing_points,
                          ground_z, accel)

    def state_estimate(self) -> BaseState | None:
        """What the controller believes of the base this tick (None: it reads the truth); the
        harness records its error against the simulator."""
        return self.estimate

    def loop_delay(self, obs: Observation) -> float:
        """The delay predicted over at this tick [s]: ``MpcConfig.loop_delay_s``, or the running
        estimate (fed while standing before the first step, then fixed)."""
        cfg, est = self.cfg, self.delay_estimator
        if est is None:
            return cfg.loop_delay_s
        standing = obs.t_s - self._t0_s
        skip = 0.0 if self.estimator is None else cfg.estimator_delay_skip_s
        if skip <= standing < cfg.stand_before_s:
            tau_ext = arm_servo_torque(self.mj, self.index, self.qpos, self.qvel, self.arm_ctrl)
            est.observe(obs.t_s, self.q, self.v, self.contact, tau_ext, self.commands)
        return est.estimate_s if standing >= cfg.delay_min_data_s else 0.0

    def _predict(self, t_s: float, delay_s: float) -> None:
        """Replace the observed state by its prediction ``delay_s`` ahead under the commands in
        flight (Pinocchio's dynamics at the observed state, the touching points held)."""
        qp, step = self.qp, self.cfg.delay_resolution_s
        n = max(1, int(round(delay_s / step)))
        step = delay_s / n
        times = t_s + (np.arange(n) + 0.5) * step
        torques = self.commands.applied(times, np.array([delay_s]))[0]
        # the touching points are held: the commands in flight were made for the contacts of
        # their time (at a lift-off the foot leaves the floor only when its torques arrive)
        C, Cdot_v = contact_rows(qp.J_points, qp.Jdot_v_points, qp.p_points, self.contact)
        tau_ext = arm_servo_torque(self.mj, self.index, self.qpos, self.qvel, self.arm_ctrl)
        q, v = predict_state(self.robot.model, self.q, self.v, qp.M, qp.h, C, Cdot_v, tau_ext, self.leg_v, torques, step)
        qpos, qvel = mujoco_from_pinocchio(q, v)
        legs_q, legs_v = self.index.leg_qpos, self.leg_v
        self.q_leg = self.q_leg + (qpos[legs_q] - self.qpos[legs_q])
        self.qd_leg = self.qd_leg + (qvel[legs_v] - self.qvel[legs_v])
        touching_z = qp.p_points[self.contact, 2]
        self.q, self.v, self.qpos, self.qvel = q, v, qpos, qvel
        qp.update(q, v)
        if len(touching_z) and self.predicts_touchdown:  # touchdowns within the delay: the observed contacts are that old
            self.contact = self.contact | (qp.p_points[:, 2] <= touching_z.mean() + self.cfg.predicted_touch_margin_m)

    def foot_points(self, foot: int) -> tuple[int, int]:
        return (0, 1) if foot == RIGHT else (2, 3)

    def foot_center(self, foot: int) -> np.ndarray:
        a, b = self.foot_points(foot)
        return 0.5 * (self.qp.p_points[a] + self.qp.p_points[b])

    # ------------------------------------------------------------------ control
    def act(self, obs: Observation) -> np.ndarray:
        tau = self._act(obs)
        standing = obs.t_s - self._t0_s < self.cfg.stand_before_s
        self.commands.record(obs.t_s, tau, trim=not (standing and self.delay_estimator is not None))
        return tau

    def _act(self, obs: Observation) -> np.ndarray:
        self._update(obs)
        self._follow_ground()
        t = obs.t_s - self.state.t0_s
        qp, cfg = self.qp, self.cfg
        if t >= cfg.stand_before_s:
            limit = np.array([cfg.max_accel_mps2, cfg.max_accel_mps2, cfg.max_yaw_accel_radps2]) * self.control_period_s
            self.state.command += np.clip(np.asarray(obs.command, float) - self.state.command, -limit, limit)
        stance_pts, tasks, elapsed = self._gait(t)
        self._stance_points = stance_pts
        self._landing_points = ~stance_pts & (elapsed is not None and elapsed > TOUCHDOWN_AFTER * self.state.step_duration_s)
        tasks += self._balance_tasks(t, elapsed, stance_pts)
        yaw_rate = float(self.state.command[2])
        self.state.yaw_des_rad += yaw_rate * self.control_period_s
        tasks.append(qp.upright_task(cfg.base_kp, cfg.base_kd * self.damping_scale, cfg.base_weight, self.state.yaw_des_rad, yaw_rate))
        posture = cfg.posture_kp * (NOMINAL_LEG_Q - self.q_leg) - cfg.posture_kd * self.damping_scale * self.qd_leg
        tasks.append(qp.posture_task(self.leg_v, posture, cfg.posture_weight))
        tau_ext = arm_servo_torque(self.mj, self.index, self.qpos, self.qvel, self.arm_ctrl)
        sol = self.last_solution = qp.solve_tasks(tasks, stance_pts, tau_ext)
        if self.trace is not None:
            self.trace.append(dict(t=t, stance=self.state.stance, **self._trace_balance(), com=qp.com.copy(),
                                   com_vel=qp.com_vel.copy(), target=None if self.state.target is None else self.state.target.copy(),
                                   points=qp.p_points.copy(), contact=self.contact.copy(), ok=sol.ok,
                                   com_acc=qp.J_com @ sol.qdd + qp.com_drift, forces=sol.forces.copy(),
                                   tau=sol.tau[self.leg_v - 6].copy()))
        self.state.ticks += 1
        self.state.stats["solves"] += 1
        self.state.stats["solve_time_s"].append(sol.solve_time_s)
        if not sol.ok:
            self.state.stats["failures"] += 1
            if self.state.last_tau is not None and obs.t_s - self.state.last_tau_t_s < cfg.fallback_hold_s:
                return self.state.last_tau  # a single failed solve: keep the last torques
            return pd_hold_torque(self.q_leg, self.qd_leg)
        self.state.last_tau, self.state.last_tau_t_s = np.clip(sol.tau[self.leg_v - 6], -TORQUE_LIMIT_NM, TORQUE_LIMIT_NM), obs.t_s
        return self.state.last_tau

    def _gait(self, t: float) -> tuple[np.ndarray, list, float | None]:
        """The step state machine at controller time ``t``: (stance points (4,) bool, swing-foot
        tasks, time into the current step or None while standing before the first)."""
        if t < self.cfg.stand_before_s:
            return np.ones(4, dtype=bool), [], None
        qp, cfg = self.qp, self.cfg
        if self.state.step_start_s is None:
            self._start_step(t)
        swing = 1 - self.state.stance
        elapsed = t - self.state.step_start_s
        T = self.state.step_duration_s
        touching = self.contact[list(self.foot_points(swing))].any()
        if (touching and elapsed > TOUCHDOWN_AFTER * T) or elapsed > cfg.max_step_time_s:
            if elapsed < T:
                self.state.stats["early_touchdowns"] += 1
            elif elapsed > T + 0.02:
                self.state.stats["late_touchdowns"] += 1
            self.state.stance = swing
            self._start_step(t)
            swing, elapsed = 1 - self.state.stance, 0.0
        if self.state.ticks % self.plan_every == 0 or self.state.target is None:
            w = omega(self.step_cfg.z0_m)
            self._plan(qp.com[:2] + qp.com_vel[:2] / w, elapsed, self.state.command)
        stance_pts = np.ones(4, dtype=bool)
        for k in self.foot_points(swing):
            stance_pts[k] = False
        return stance_pts, self._swing_tasks(swing, elapsed, self.state.step_duration_s), elapsed

    def _balance_tasks(self, t: float, elapsed: float | None, stance_pts: np.ndarray) -> list:
        """CoM task of the DCM walker: while standing, a weight shift towards the first stance
        foot; while walking, the LIPM acceleration about a centre of pressure placed by DCM
        feedback on the stance foot (a line foot: on its toe-heel segment)."""
        qp, cfg = self.qp, self.cfg
        w = omega(self.step_cfg.z0_m)
        com, com_vel = qp.com, qp.com_vel
        xi = com[:2] + com_vel[:2] / w
        com_acc = np.zeros(3)
        if elapsed is None:
            cop = self._weight_shift_goal(t)
            com_acc[:2] = cfg.stand_com_kp * (cop - com[:2]) - cfg.stand_com_kd * self.damping_scale * com_vel[:2]
        else:
            cop = self._clamp_to_foot(self.dcm_cop(elapsed, xi), self.state.stance)
            com_acc[:2] = w * w * (com[:2] - cop)
        com_acc[2] = cfg.com_height_kp * (self.state.z_com_m - com[2]) - cfg.com_height_kd * self.damping_scale * com_vel[2]
        self._balance_trace = dict(xi=xi.copy(), cop=cop.copy(), com_acc_des=com_acc.copy())
        return [qp.com_task(com_acc, cfg.com_weight)]

    def dcm_cop(self, elapsed: float, xi: np.ndarray) -> np.ndarray:
        """The centre of pressure (xy, before the clamp to the foot) of the DCM law: the stance
        foot's centre plus ``dcm_gain`` times the DCM's lead on ``xi_ref``, where the DCM must be
        now for the planned step."""
        w = omega(self.step_cfg.z0_m)
        T, stance_center = self.state.step_duration_s, self.foot_center(self.state.stance)[:2]
        xi_ref = self.state.plan_dcm_end - (self.state.plan_dcm_end - stance_center) * (
            1.0 - math.exp(-w * max(T - elapsed, 0.0)))
        return stance_center + self.cfg.dcm_gain * (xi - xi_ref)

    def _trace_balance(self) -> dict:
        return self._balance_trace

    def _weight_shift_goal(self, t: float) -> np.ndarray:
        """Before the first step, the weight moves towards the first stance foot: the DCM must
        start on the inner side of it by the steady lateral offset before the other foot lifts."""
        w = omega(self.step_cfg.z0_m)
        centre = 0.5 * (self.foot_center(RIGHT) + self.foot_center(LEFT))[:2]
        first = self.foot_center(self.state.stance)[:2]
        b_lat = self.step_cfg.nominal_width_m / (math.exp(w * self.step_cfg.step_time_s) + 1.0)
        shift = min(1.0, t / (0.7 * self.cfg.stand_before_s))
        goal = first + (centre - first) * (b_lat / max(np.linalg.norm(centre - first), 1e-6))
        return centre + (goal - centre) * (3 * shift**2 - 2 * shift**3)

    def _start_step(self, t: float) -> None:
        swing = 1 - self.state.stance
        self.state.step_start_s = t
        self.state.swing_start = [self.qp.p_points[k].copy() for k in self.foot_points(swing)]
        self.state.swing_start_yaw_rad = self.state.yaw_des_rad
        self.state.swing_ref = [(p[:2].copy(), np.zeros(2)) for p in self.state.swing_start]  # horizontal (position, velocity)
        self.state.target = None
        self.state.step_duration_s = self.step_cfg.step_time_s
        self.state.stats["steps"] += 1
        self.state.step_history = (self.state.step_history + [(t, self.qp.com[:2].copy(), self.state.command[:2].copy())])[-3:]
        steady = len(self.state.step_history) == 3 and all(np.allclose(h[2], self.state.command[:2]) for h in self.state.step_history)
        if steady:
            (t_old, c_old, _), (t_new, c_new, _) = self.state.step_history[0], self.state.step_history[-1]
            c, s = math.cos(self.state.yaw_des_rad), math.sin(self.state.yaw_des_rad)
            speed = np.array([[c, s], [-s, c]]) @ (c_new - c_old) / (t_new - t_old)  # heading frame
            self.state.speed_correction = np.clip(
                self.state.speed_correction + self.cfg.speed_feedback_gain * (self.state.command[:2] - speed),
                -self.cfg.max_speed_correction_mps, self.cfg.max_speed_correction_mps)

    def _plan(self, xi: np.ndarray, elapsed: float, command: np.ndarray) -> None:
        """Footstep plan from the measured DCM. With ``adapt_step_time`` the current step may
        also end sooner (down to ``min_step_time_s``) where that lowers the plan's cost by more
        than ``step_time_weight`` (T_nominal - T)^2: a pushed robot puts its foot down early."""
        cfg, T_nom = self.cfg, self.step_cfg.step_time_s
        shorter = []
        if cfg.adapt_step_time:
            shorter = [d for d in np.linspace(cfg.min_step_time_s, self.state.step_duration_s, 4)[:-1]
                       if d - elapsed >= cfg.swing_min_replan_s]
        best, best_cost, best_duration = None, math.inf, self.state.step_duration_s
        for duration in [self.state.step_duration_s] + shorter[::-1]:
            penalty = cfg.step_time_weight * (T_nom - duration) ** 2
            if penalty >= best_cost:  # costs are >= 0: no shorter step can win any more
                break
            plan = self.planner.plan(xi, self.foot_center(self.state.stance)[:2], self.state.stance == LEFT, duration - elapsed,
                                     command[:2] + self.state.speed_correction, self.state.yaw_des_rad)
            if plan.status == "solved" and plan.cost + penalty < best_cost:
                best, best_cost, best_duration = plan, plan.cost + penalty, duration
        if best is None:
            self.state.stats["plan_failures"] += 1
            if self.state.target is not None:
                return
            best = plan
        if best_duration < self.state.step_duration_s:
            self.state.stats["shortened_steps"] += int(self.state.step_duration_s == self.step_cfg.step_time_s)
        self.state.step_duration_s = best_duration
        self.state.target = best.footsteps[0]
        self.state.footsteps = best.footsteps
        self.state.plan_dcm_end = best.dcm_end[0]

    def _clamp_to_foot(self, cop: np.ndarray, foot: int) -> np.ndarray:
        toe, heel = (self.qp.p_points[k][:2] for k in self.foot_points(foot))
        d = toe - heel
        s = np.clip(np.dot(cop - heel, d) / np.dot(d, d), 0.0, 1.0)
        return heel + s * d  # line foot: the CoP lies on the toe-heel segment

    def _swing_tasks(self, swing: int, elapsed: float, T: float) -> list:
        """Toe and heel of the swing foot track references that are re-planned every tick: a
        cubic from the current reference (position, velocity) to the latest footstep, at rest at
        T, so a footstep moved by a push changes the reference smoothly, not by a jump."""
        cfg = self.cfg
        start_center = 0.5 * (self.state.swing_start[0] + self.state.swing_start[1])
        turn = self.state.yaw_des_rad - self.state.swing_start_yaw_rad  # the swing foot turns with the heading
        c, sn = math.cos(turn), math.sin(turn)
        t_left = max(T - elapsed, cfg.swing_min_replan_s)
        points = list(self.foot_points(swing))
        start = np.array(self.state.swing_start)  # (2, 3) toe, heel at lift-off
        goal = self.state.target + (start[:, :2] - start_center[:2]) @ np.array([[c, sn], [-sn, c]])  # rotated offsets
        p_ref, v_ref, a_ref = np.empty((2, 3)), np.empty((2, 3)), np.empty((2, 3))
        p_ref[:, :2], v_ref[:, :2], a_ref[:, :2] = hermite(np.array([r[0] for r in self.state.swing_ref]),
                                                           np.array([r[1] for r in self.state.swing_ref]), goal, 0.0,
                                                           t_left, self.control_period_s)
        self.state.swing_ref = [(p_ref[j, :2].copy(), v_ref[j, :2].copy()) for j in range(2)]
        p_ref[:, 2], v_ref[:, 2], a_ref[:, 2] = self._swing_height(start[:, 2], elapsed, T)
        vel = self.qp.J_points[points] @ self.v  # (2, 3)
        acc = a_ref + cfg.swing_kp * (p_ref - self.qp.p_points[points]) + cfg.swing_kd * self.damping_scale * (v_ref - vel)
        return [self.qp.point_task(k, acc[j], cfg.swing_weight) for j, k in enumerate(points)]

    def _follow_ground(self) -> None:
        """Add the touching foot points to the ground estimate (every ``GROUND_SAMPLE_TICKS``) and
        hold the CoM at its standing height above the ground under it."""
        if self.state.ticks % GROUND_SAMPLE_TICKS == 0 and self.contact.any():
            self.ground.add(self.qp.p_points[self.contact])
        self.state.z_com_m = self.ground.height_m(self.qp.com) + self.com_above_ground_m

    def _swing_height(self, z_start, elapsed: float, T: float) -> tuple:
        """Height reference (position, velocity, acceleration) from ``z_start`` (a float or (k,)):
        landing on the ground estimate's height under the footstep target (relative to the stance
        foot's measured height), its apex above the higher of that, its start and the stance foot."""
        cfg = self.cfg
        stance = self.qp.p_points[list(self.foot_points(self.state.stance))]
        stance_z = float(stance[:, 2].mean())
        z_ground = stance_z if self.state.target is None else \
            stance_z + self.ground.gradient @ (np.asarray(self.state.target)[:2] - stance[:, :2].mean(axis=0))
        return swing_height(z_start, z_ground, elapsed, T, cfg.swing_apex_m, cfg.swing_apex_time_s,
                            cfg.touchdown_depth_m, cfg.touchdown_speed_mps, z_clear=np.maximum(stance_z, z_start))

    def diagnostics(self) -> dict:
        st = self.state.stats
        return {**qp_diagnostics(st["solves"], st["failures"], st["solve_time_s"]),
                **{k: st[k] for k in ("plan_failures", "steps", "early_touchdowns", "late_touchdowns", "shortened_steps")},
                "uses_privileged_state": self.cfg.privileged_state,
                **dict(zip(("ground_pitch_deg", "ground_roll_deg"), np.degrees(np.arctan(self.ground.gradient)).tolist())),
                "loop_delay_s": self.cfg.loop_delay_s if self.delay_estimator is None else self.delay_estimator.estimate_s}
