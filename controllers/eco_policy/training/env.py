"""Vectorized BRUCE training environment: N robots stepped together by ``mujoco.rollout``.

Same model file, same leg actuators (PD law and +-10.5 Nm clamp inside MuJoCo), same
fall test as the harness (:func:`sim.harness.fall_flags`); policy at 100 Hz, physics at
``physics_dt_s`` (1 ms as in the paper; 2 ms trains ~1.5x faster, measured with this trainer on a 2-core CPU).
Observations, rewards and costs are numpy over the env axis; no Python loop over envs
except at resets (domain randomization of that env's model).

Time-outs (24 s) are reported separately from falls so the learner can bootstrap them.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field

import mujoco
import numpy as np
from mujoco import rollout

from controllers.eco_policy import spec
from controllers.eco_policy.training import rewards as R
from controllers.eco_policy.training.curriculum import Assist, assist_wrench
from controllers.eco_policy.training.observations import critic_frame, noisy_policy_frame, push_frame
from controllers.eco_policy.training.randomization import (
    ObsNoise, Perturbations, Randomization, ramped, scaled_noise, scaled_perturbations,
)
from sim.harness import FallCriteria, fall_flags
from sim.metrics import electrical_power
from sim.rotations import (
    cos_tilt, euler_xyz, from_heading_frame, quat_from_euler_xyz, rotate, rotate_inverse, to_heading_frame,
)
from sim.terrain import Terrain, plane_quat
from sim.robot import (
    KD_LEG, KP_LEG, LEG_JOINT_KINDS, NOMINAL_ARM_Q, NOMINAL_LEG_Q, RobotIndex, load_model, nominal_qpos,
    set_leg_actuation,
)

STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
CONTROL_SPEC = mujoco.mjtState.mjSTATE_CTRL
PUSH_CONTROL_SPEC = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED
UNREAD_SENSORS = ("base_quat", "base_gyro", "base_acc", "base_pos", "base_linvel")
"""The IMU sensors: the environment reads the base's state from qpos / qvel, and without them
(the accelerometer needs an extra dynamics pass) a physics step took 8 % less time."""


ENERGY_MODELS = ("mechanical", "electrical")


def step_energy_cost_w(tau: np.ndarray, qd: np.ndarray, model: str, mechanical_w: np.ndarray | None = None) -> np.ndarray:
    """Energy cost of one policy step per robot (W): the mean over its (n, substeps, joints)
    samples of the model's power (mechanical_w: sum |tau qd| when already computed)."""
    if model == "electrical":
        n, sub, joints = tau.shape
        return electrical_power(tau.reshape(-1, joints), qd.reshape(-1, joints), regeneration=False).reshape(n, sub).mean(axis=1)
    mechanical = np.abs(tau * qd).sum(axis=2) if mechanical_w is None else mechanical_w
    return mechanical.mean(axis=1)


@dataclass(frozen=True)
class EnvConfig:
    num_envs: int = 1024
    """Parallel environments (robots) stepped as one batch."""
    physics_dt_s: float = 0.002
    """Physics step (s); the paper's is 1 ms, 2 ms trains about 1.5x faster here."""
    policy_dt_s: float = 0.01
    """Policy step (s): 100 Hz as in the paper; the PD loop runs at every physics step."""
    episode_length_s: float = 24.0
    """Episode length (s), the paper's; the energy threshold in J is per episode of this length."""
    command_vx_mps: tuple = (0.05, 0.35)
    """Forward speed command range (m/s), sampled per episode: one command-conditioned policy (the
    recipe's range: above 0.1 m/s standing still earns much less tracking reward than walking)."""
    command_vy_mps: tuple = (0.0, 0.0)
    """Lateral speed command range (m/s)."""
    command_yaw_radps: tuple = (0.0, 0.0)
    """Yaw rate command range (rad/s)."""
    reward_set: str = "authors"
    """"authors": the ECO authors' Humanoid-Gym style set (with low-speed and hard-tracking
    terms); "paper": the paper's table (with it, assisted robots learned to step in place)."""
    reward_scales_override: tuple = ()
    """(name, scale) pairs added to / replacing the reward set's scales (e.g. ("energy", -0.01))."""
    tracking_mean_vel_weight: float = R.MEAN_VEL_WEIGHT
    """Sharpness w of the gait-cycle mean-speed term exp(-w e^2) (1 / (m/s)^2): at 200 it is 0.96 at an
    error of 0.015 m/s (15 % at 0.1 m/s), so it hardly tells a gait on the command from one 15 % off;
    1000 in settle (A/B G, docs/training.md) ran faster in training and ended no closer to the command."""
    obs_frames: int = 15
    """Stacked policy observation frames (the paper's 15)."""
    gait_cycle_s: float = spec.GAIT_CYCLE_S
    """Period of the gait clock in the observation (s); stored with every checkpoint and read
    by the deployed controller."""
    critic_frames: int = 3
    """Stacked frames of the critic's privileged observation."""
    action_clip: float = 18.0
    """Actions are clipped to +-this before scaling (the authors' value)."""
    obs_clip: float = 18.0
    """Observations are clipped to +-this (the authors' value)."""
    stepping_amplitude: tuple = (0.3, -0.6, 0.3)
    """Swing offsets (hip pitch, knee, ankle) of the optional clock-driven reference (rad)."""
    residual_margin_rad: float = 0.2
    """While the reference is on (weight s > 0) the policy's residual on its joints is bounded
    to +-(margin + (1 - s) |amplitude|), so that it cannot cancel the stepping."""
    assist: Assist = field(default_factory=Assist)
    """Gains of the training-wheels wrench on the base (scaled by ``BruceVecEnv.assist_scale``)."""
    randomization: Randomization = field(default_factory=Randomization)
    perturbations: Perturbations = field(default_factory=Perturbations)
    noise: ObsNoise = field(default_factory=ObsNoise)
    fall: FallCriteria = field(default_factory=FallCriteria)
    energy_model: str = "mechanical"
    """What the energy cost (the constraint's, and training's logged energy) measures: "mechanical",
    the paper's sum |tau qd|; or "electrical", sum max(tau_m qd_m + R / k_t^2 tau_m^2, 0) per motor through
    BRUCE's transmission (the battery's power without regeneration, sim/actuator.py). The reward's energy term stays mechanical."""
    nthread: int = 2
    """Threads of MuJoCo's batched rollout (the trainer also gives torch this many)."""
    spread_episode_starts: bool = True
    """At the first reset, each robot's episode clock starts at a random point of the episode
    (legged_gym does the same): otherwise robots that do not fall time out together and every
    iteration's batch comes from the same 0.24 s slice of the episode and of the gait clock; a
    walking ECO policy trained that way at nominal physics drifted to 2.9x its commanded speed."""

    def __post_init__(self):
        if self.tracking_mean_vel_weight <= 0:
            raise ValueError(f"env.tracking_mean_vel_weight must be > 0, got {self.tracking_mean_vel_weight}")
        ratio = self.policy_dt_s / self.physics_dt_s
        if self.num_envs < 1 or abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError("num_envs >= 1 and policy_dt_s a multiple of physics_dt_s are required")
        if self.reward_set not in R.REWARD_SETS:
            raise ValueError(f"unknown reward set {self.reward_set!r}; choose from {sorted(R.REWARD_SETS)}")
        if self.energy_model not in ENERGY_MODELS:
            raise ValueError(f"unknown energy model {self.energy_model!r}; choose from {', '.join(ENERGY_MODELS)}")

    @property
    def substeps(self) -> int:
        return int(round(self.policy_dt_s / self.physics_dt_s))

    @property
    def episode_steps(self) -> int:
        return int(round(self.episode_length_s / self.policy_dt_s))

    def reward_scales(self) -> dict:
        scales = dict(R.REWARD_SETS[self.reward_set].scales)
        scales.update(dict(self.reward_scales_override))
        return scales


class BruceVecEnv:
    """N BRUCE environments. ``step(actions)`` advances all by one policy step."""

    def __init__(self, config: EnvConfig, seed: int = 0):
        self.cfg = config
        self.rng = np.random.default_rng(seed)
        self.model = load_model(config.physics_dt_s, without_sensors=UNREAD_SENSORS)
        self.index = idx = RobotIndex.of(self.model)
        set_leg_actuation(self.model, "position", index=idx)
        n = config.num_envs
        self.num_envs = n
        self.models = ([copy.copy(self.model) for _ in range(n)] if config.randomization.needs_model_copies
                       else [self.model] * n)
        self.datas = [mujoco.MjData(self.model) for _ in range(config.nthread)]
        self._rollout = rollout.Rollout(nthread=config.nthread)
        self.nstate = mujoco.mj_stateSize(self.model, STATE_SPEC)
        nq, nv = self.model.nq, self.model.nv
        # MuJoCo's full-physics state is time, qpos, qvel, ... (mjtState order)
        t_size = mujoco.mj_stateSize(self.model, mujoco.mjtState.mjSTATE_TIME)
        self.sl_time = slice(0, t_size)
        self.sl_qpos = slice(t_size, t_size + nq)
        self.sl_qvel = slice(t_size + nq, t_size + nq + nv)
        shift = lambda sl, by: slice(by + sl.start, by + sl.stop)
        self.sl_base_quat = shift(idx.base_quat, self.sl_qpos.start)
        self.sl_base_linvel = shift(idx.base_linvel, self.sl_qvel.start)
        self.sl_base_angvel = shift(idx.base_angvel, self.sl_qvel.start)
        self.base_body = idx.base_body
        self.scales = config.reward_scales()
        self.only_positive = R.REWARD_SETS[config.reward_set].only_positive
        self.reference_scale = 0.0
        """Weight of the clock-driven stepping reference added to the joint targets (0 = off)."""
        self.assist_scale = 0.0
        """Weight of the assist wrench on the base (0 = off)."""
        self.robust_scale = 1.0
        self.perturbation_scale = 1.0
        """Fraction of the configured push and velocity-impulse magnitudes that is applied."""
        self.physics_s = 0.0
        """Wall-clock time spent in ``mujoco.rollout`` so far (s): the trainer's time split."""
        """Fraction of the configured randomization ranges (about the nominal model), observation
        noise and push magnitudes that is applied (1 = as configured; the trainer ramps it up)."""

        data = mujoco.MjData(self.model)
        data.qpos[:] = nominal_qpos(self.model, idx)
        mujoco.mj_forward(self.model, data)
        self.nominal_state = np.empty(self.nstate)
        mujoco.mj_getState(self.model, data, self.nominal_state, STATE_SPEC)
        self.state = np.tile(self.nominal_state, (n, 1))
        self.arm_ctrl = NOMINAL_ARM_Q
        self.yaw_roll = np.array([i for i, k in enumerate(LEG_JOINT_KINDS * 2) if k in ("hip_yaw", "hip_roll")])

        self.episode_step = np.zeros(n, dtype=np.int64)
        self.global_step = 0
        self.commands = np.zeros((n, 3))
        self.actions = np.zeros((n, 10))
        self.actions_prev = np.zeros((n, 10))
        self.actions_prev2 = np.zeros((n, 10))
        self.targets = np.tile(NOMINAL_LEG_Q, (n, 1))
        self.delay_substeps = np.zeros(n, dtype=np.int64)
        self.euler_bias = np.zeros((n, 2))
        self.air_time = np.zeros((n, 2))
        self.contact_prev = np.ones((n, 2), dtype=bool)
        self.qd_prev = np.zeros((n, 10))
        self.vel_prev = np.zeros((n, 3))
        self.mean_vel_xy = np.zeros((n, 2))
        """Heading-frame planar base velocity, exponentially averaged over one gait cycle (m/s)."""
        self.push_force = np.zeros((n, 3))
        self.push_torque = np.zeros((n, 3))
        self.push_left_s = 0.0
        """Time left of the push in progress (s; pushes longer than a policy step are held)."""
        self.steady_force = np.zeros((n, 2))
        """Each robot's steady horizontal force on the base in this episode (N, world frame; Perturbations.steady_force_n)."""
        self.friction = np.ones(n)
        self.ground_gradient = np.zeros((n, 2))
        """(dh/dx, dh/dy) of each robot's floor plane (terrain randomization; 0 = level)."""
        self.nominal_foot_xy = data.site_xpos[idx.foot_sites, :2].copy()
        self._scratch_data = data
        self.mass = np.full(n, float(self.model.body_subtreemass[0]))
        self.obs_hist = np.zeros((n, config.obs_frames, spec.OBS_FRAME), dtype=np.float32)
        self.critic_hist = np.zeros((n, config.critic_frames, spec.CRITIC_FRAME), dtype=np.float32)

    # ------------------------------------------------------------------ sizes
    @property
    def num_obs(self) -> int:
        return self.cfg.obs_frames * spec.OBS_FRAME

    @property
    def num_critic_obs(self) -> int:
        return self.cfg.critic_frames * spec.CRITIC_FRAME

    # ------------------------------------------------------------------ resets
    def reset(self) -> tuple[np.ndarray, np.ndarray]:
        self._reset_envs(np.arange(self.num_envs))
        if self.cfg.spread_episode_starts:
            self.episode_step[:] = self.rng.integers(0, self.cfg.episode_steps, self.num_envs)
        return self._observe(np.arange(self.num_envs), fill_history=True)

    def _randomize_model(self, i: int) -> None:
        dr, m, base, rho = self.cfg.randomization, self.models[i], self.model, self.robust_scale
        b, idx = self.base_body, self.index
        contact_geoms = [idx.floor_geom, *idx.foot_geoms]

        def u(bounds, nominal, size=None):
            return self.rng.uniform(*ramped(bounds, nominal, rho), size)

        if dr.payload_kg is not None:
            m.body_mass[b] = base.body_mass[b] + u(dr.payload_kg, 0.0)
            m.body_inertia[b] = base.body_inertia[b] * m.body_mass[b] / base.body_mass[b]
        if dr.com_shift_m is not None:
            m.body_ipos[b] = base.body_ipos[b] + u(dr.com_shift_m, 0.0, 3)
        if dr.floor_friction is not None:
            f = u(dr.floor_friction, float(base.geom_friction[contact_geoms, 0].max()))
            m.geom_friction[contact_geoms, 0] = f
            self.friction[i] = f
        if dr.restitution is not None:
            m.geom_solref[contact_geoms, 1] = 1.0 - u(dr.restitution, 1.0 - float(base.geom_solref[idx.floor_geom, 1]))
        if dr.joint_friction_nm is not None:
            m.dof_frictionloss[idx.leg_dof] = u(dr.joint_friction_nm, base.dof_frictionloss[idx.leg_dof], 10)
        if dr.armature_add is not None:
            m.dof_armature[idx.leg_dof] = base.dof_armature[idx.leg_dof] + u(dr.armature_add, 0.0, 10)
        strength = u(dr.motor_strength, 1.0) if dr.motor_strength is not None else 1.0
        kp = KP_LEG * strength * (u(dr.kp_factor, 1.0) if dr.kp_factor is not None else 1.0)
        kd = KD_LEG * strength * (u(dr.kd_factor, 1.0) if dr.kd_factor is not None else 1.0)
        set_leg_actuation(m, "position", kp, kd, idx)
        self.mass[i] = float(m.body_mass.sum())
        if dr.has_terrain:
            terrain = Terrain(slope_deg=u(dr.slope_deg, 0.0) if dr.slope_deg is not None else 0.0,
                              side_slope_deg=u(dr.side_slope_deg, 0.0) if dr.side_slope_deg is not None else 0.0)
            m.geom_quat[idx.floor_geom] = plane_quat(terrain)
            mujoco.mj_setConst(m, self._scratch_data)  # the floor's frame is no longer the world's (geom_sameframe)
            self.ground_gradient[i] = terrain.gradient

    def ground_height(self, xy: np.ndarray, rows=slice(None)) -> np.ndarray:
        """Floor height under world points ``xy`` (n, ..., 2) of the robots ``rows``."""
        g = self.ground_gradient[rows]
        g = g.reshape(g.shape[:1] + (1,) * (xy.ndim - 2) + (2,))
        return (xy * g).sum(axis=-1)

    def _reset_envs(self, ids: np.ndarray) -> None:
        if len(ids) == 0:
            return
        cfg, k, idx = self.cfg, len(ids), self.index
        if cfg.randomization.needs_model_copies:
            for i in ids:
                self._randomize_model(int(i))
        state = np.tile(self.nominal_state, (k, 1))
        if cfg.randomization.init_euler_rad > 0:
            tilt = self.robust_scale * cfg.randomization.init_euler_rad
            rpy = self.rng.uniform(-tilt, tilt, (k, 3))
            state[:, self.sl_base_quat] = quat_from_euler_xyz(rpy)
        drift = self.robust_scale * cfg.randomization.init_base_velocity_mps
        if drift > 0:
            lin = self.sl_base_linvel
            state[:, lin.start : lin.start + 2] = self.rng.uniform(-drift, drift, (k, 2))
        state[:, self.sl_time] = 0.0
        if cfg.randomization.has_terrain:  # the highest foot point on the floor plane
            lift = (self.nominal_foot_xy[None] * self.ground_gradient[ids][:, None]).sum(axis=-1).max(axis=1)
            state[:, self.sl_qpos.start + idx.base_pos.start + 2] += lift
        self.state[ids] = state
        self.commands[ids] = np.stack([self.rng.uniform(*cfg.command_vx_mps, k), self.rng.uniform(*cfg.command_vy_mps, k),
                                       self.rng.uniform(*cfg.command_yaw_radps, k)], axis=1)
        self.episode_step[ids] = 0
        for buf in (self.actions, self.actions_prev, self.actions_prev2, self.air_time, self.qd_prev, self.vel_prev,
                    self.mean_vel_xy, self.push_force, self.push_torque):
            buf[ids] = 0.0
        self.targets[ids] = NOMINAL_LEG_Q
        self.contact_prev[ids] = True
        delay = cfg.randomization.action_delay_s
        if delay:
            lo, hi = ramped(delay, 0.0, self.robust_scale)
            delay_s = self.rng.uniform(lo, hi + 1e-9, k)
            self.delay_substeps[ids] = np.floor(delay_s / cfg.physics_dt_s + 0.5).astype(np.int64).clip(0, cfg.substeps)
        else:
            self.delay_substeps[ids] = 0
        bias = self.robust_scale * cfg.noise.euler_bias_rad
        self.euler_bias[ids] = self.rng.uniform(-bias, bias, (k, 2)) if bias > 0 else 0.0
        steady = self.perturbation_scale * cfg.perturbations.steady_force_n
        self.steady_force[ids] = self.rng.uniform(-steady, steady, (k, 2)) if steady > 0 else 0.0

    # ------------------------------------------------------------------ stepping
    def phase(self) -> np.ndarray:
        return (self.episode_step * self.cfg.policy_dt_s / self.cfg.gait_cycle_s) % 1.0

    def joint_targets(self, actions: np.ndarray) -> np.ndarray:
        """q_des = nominal + s * stepping reference(phase) + bounded 0.25 * action (spec.joint_targets)."""
        return spec.joint_targets(actions, self.phase(), self.reference_scale, self.cfg.stepping_amplitude,
                                  self.cfg.residual_margin_rad)

    def assist(self) -> tuple[np.ndarray, np.ndarray]:
        """World (force, torque) of the training wheels on the base at the current state,
        held over the next policy step's substeps."""
        qpos, qvel = self.state[:, self.sl_qpos], self.state[:, self.sl_qvel]
        quat = qpos[:, self.index.base_quat]
        z_body = rotate(quat, np.tile([0.0, 0.0, 1.0], (len(quat), 1)))
        tilt_axis = np.cross(z_body, [0.0, 0.0, 1.0])[:, :2]
        ang_vel_world = rotate(quat, qvel[:, self.index.base_angvel])[:, :2]
        cmd = np.concatenate([self.commands[:, :2], np.zeros((len(quat), 1))], axis=1)
        cmd_world = from_heading_frame(euler_xyz(quat)[:, 2], cmd)[:, :2]
        vel_error = cmd_world - qvel[:, self.index.base_linvel][:, :2]
        return assist_wrench(tilt_axis, ang_vel_world, vel_error, self.mass, self.assist_scale,
                             self.cfg.assist)

    def steady_force_now(self) -> np.ndarray:
        """(n, 2) the steady force on each base in this step: zero once the episode has run past
        ``Perturbations.steady_force_duration_s``."""
        duration_s = self.cfg.perturbations.steady_force_duration_s
        if duration_s is None:
            return self.steady_force
        return self.steady_force * (self.episode_step * self.cfg.policy_dt_s < duration_s)[:, None]

    def _controls(self, targets: np.ndarray, push: bool, assist: bool, steady_force: np.ndarray | None = None) -> np.ndarray:
        """Per-substep controls: leg targets (with the action delay), arm targets, and, with a
        push, the assist or a steady force ((n, 2) N, :meth:`steady_force_now`), the applied wrench on the
        base (one path for all)."""
        n, sub, m = self.num_envs, self.cfg.substeps, self.model
        wrench = push or assist or steady_force is not None
        width = m.nu + (6 * m.nbody if wrench else 0)
        ctrl = np.empty((n, sub, width))
        late = np.arange(sub)[None, :] >= self.delay_substeps[:, None]  # (n, sub): new target applies
        ctrl[:, :, self.index.leg_act] = np.where(late[:, :, None], targets[:, None, :], self.targets[:, None, :])
        ctrl[:, :, self.index.arm_act] = self.arm_ctrl
        if wrench:
            ctrl[:, :, m.nu:] = 0.0
            col = m.nu + 6 * self.base_body
            if assist:
                force, torque = self.assist()
                ctrl[:, :, col : col + 3] = force[:, None, :]
                ctrl[:, :, col + 3 : col + 6] = torque[:, None, :]
            if steady_force is not None:
                ctrl[:, :, col : col + 2] += steady_force[:, None, :]
        if push:
            duration_s, dt = self.cfg.perturbations.push_duration_s, self.cfg.physics_dt_s
            n_total = max(1, int(round(duration_s / dt)))
            force_scale = duration_s / (n_total * dt)  # keeps the impulse F * duration (a 1 ms push at 2 ms physics)
            n_now = min(sub, max(1, int(round(self.push_left_s / dt))))
            ctrl[:, :n_now, col : col + 3] += (self.push_force * force_scale)[:, None, :]
            ctrl[:, :n_now, col + 3 : col + 6] += (self.push_torque * force_scale)[:, None, :]
        return ctrl

    def _every(self, interval_s: float | None) -> bool:
        if interval_s is None:
            return False
        period = max(1, int(round(interval_s / self.cfg.policy_dt_s)))
        return self.global_step > 0 and self.global_step % period == 0

    def step(self, actions: np.ndarray):
        """Advance one policy step. Returns obs, critic_obs, reward, energy_cost_w, fallen,
        timed_out, info. energy_cost_w is the mean over the substeps of sum |tau qd| (W);
        ``info["timeout_critic_obs"]`` is the critic observation of the robots that timed out, in
        the state their episode was cut at (before their reset), for the learner's bootstrap."""
        cfg, n = self.cfg, self.num_envs
        actions = np.clip(np.asarray(actions, dtype=float), -cfg.action_clip, cfg.action_clip)
        targets = self.joint_targets(actions)
        pert = scaled_perturbations(cfg.perturbations, self.perturbation_scale)
        if self._every(pert.push_interval_s):
            self.push_left_s = pert.push_duration_s
            self.push_force[:, :2] = self.rng.uniform(-pert.push_force_n, pert.push_force_n, (n, 2))
            self.push_torque[:] = 0.0
            if pert.push_torque_nm > 0:
                self.push_torque[:] = self.rng.uniform(-pert.push_torque_nm, pert.push_torque_nm, (n, 3))
        elif self.push_left_s <= 1e-9:
            self.push_left_s = 0.0
            self.push_force[:] = 0.0
            self.push_torque[:] = 0.0
        push = self.push_left_s > 0
        if self._every(pert.impulse_interval_s):
            lin = self.sl_base_linvel
            self.state[:, lin.start : lin.start + 2] += self.rng.uniform(-pert.impulse_lin_mps, pert.impulse_lin_mps, (n, 2))
            self.state[:, self.sl_base_angvel] += self.rng.uniform(-pert.impulse_ang_radps, pert.impulse_ang_radps, (n, 3))

        steady = self.steady_force_now()
        ctrl = self._controls(targets, push, self.assist_scale > 0, steady if steady.any() else None)
        self.push_left_s = max(0.0, self.push_left_s - cfg.policy_dt_s)
        start = time.perf_counter()
        sub = cfg.substeps
        states, sens = np.empty((n, sub, self.nstate)), np.empty((n, sub, self.model.nsensordata))
        # shapes and types are this class's own: skip the wrapper's checks of each of the N models
        self._rollout.rollout(self.models, self.datas, np.ascontiguousarray(self.state), ctrl,
                              control_spec=PUSH_CONTROL_SPEC if ctrl.shape[-1] > self.model.nu else CONTROL_SPEC,
                              skip_checks=True,
                              nstep=sub, state=states, sensordata=sens)
        self.physics_s += time.perf_counter() - start
        self.state = states[:, -1].copy()
        self.targets = targets
        self.actions_prev2, self.actions_prev, self.actions = self.actions_prev, self.actions, actions
        self.episode_step += 1
        self.global_step += 1

        idx = self.index
        tau, qd = sens[:, :, idx.sens_tau], sens[:, :, idx.sens_qd]
        power = np.abs(tau * qd).sum(axis=2)  # (n, sub) W
        energy_cost = step_energy_cost_w(tau, qd, cfg.energy_model, power)
        last = sens[:, -1]
        qpos, qvel = self.state[:, self.sl_qpos], self.state[:, self.sl_qvel]
        base = qpos[:, idx.base_pos]
        low, tilted, touching = fall_flags(base[:, 2] - self.ground_height(base[:, :2]), cos_tilt(qpos[:, idx.base_quat]),
                                           last[:, idx.sens_floor_contact], cfg.fall)
        fallen = low | tilted | touching
        timed_out = (self.episode_step >= cfg.episode_steps) & ~fallen

        ctx = self._reward_context(qpos, qvel, last, energy_cost)
        terms = R.compute_terms(ctx, self.scales, mean_vel_weight=cfg.tracking_mean_vel_weight)
        reward = R.total_reward(terms, self.scales, cfg.policy_dt_s, self.only_positive)

        done = fallen | timed_out
        done_ids = np.flatnonzero(done)
        timeout_critic_obs = self._terminal_critic_obs(np.flatnonzero(timed_out))
        self._reset_envs(done_ids)
        obs, critic_obs = self._observe(np.arange(n), fill_history=False, reset_ids=done_ids)
        settled = self.episode_step * cfg.policy_dt_s >= 2.0 * cfg.gait_cycle_s  # the gait-cycle mean has filled
        info = {"terms": {k: float(v.mean()) for k, v in terms.items()},
                "vx_mps": float(ctx["vel_heading"][:, 0].mean()), "command_vx_mps": float(ctx["cmd"][:, 0].mean()),
                "vx_abs_error_mps": float(np.abs(ctx["mean_vel_xy"][settled, 0] - ctx["cmd"][settled, 0]).sum()),
                "settled": int(settled.sum()), "foot_height_m": ctx["foot_height"],
                "fall_low": float(low.mean()), "fall_tilt": float(tilted.mean()), "fall_contact": float(touching.mean()),
                "timeout_critic_obs": timeout_critic_obs}
        return obs, critic_obs, reward.astype(np.float32), energy_cost, fallen, timed_out, info

    def _reward_context(self, qpos, qvel, sensors, power) -> dict:
        idx, cfg = self.index, self.cfg
        phase = self.phase()
        quat = qpos[:, idx.base_quat]
        rpy = euler_xyz(quat)
        yaw = rpy[:, 2]
        v = qvel[:, idx.base_linvel]
        vel_heading = to_heading_frame(yaw, v)
        ang_vel_base = qvel[:, idx.base_angvel]
        gravity_b = rotate_inverse(quat, np.tile([0.0, 0.0, -1.0], (len(quat), 1)))
        touch = sensors[:, idx.sens_touch]
        foot_force = np.stack([touch[:, 0] + touch[:, 1], touch[:, 2] + touch[:, 3]], axis=1)
        contact = foot_force > 1.0
        foot_pos = sensors[:, idx.sens_foot_pos].reshape(-1, 2, 2, 3)  # (n, foot, point, xyz)
        foot_vel = sensors[:, idx.sens_foot_vel].reshape(-1, 2, 2, 3)
        foot_height = (foot_pos[..., 2] - self.ground_height(foot_pos[..., :2])).min(axis=2) - R.FOOT_RADIUS_M
        first_contact = contact & ~self.contact_prev
        self.air_time += cfg.policy_dt_s
        air_time = self.air_time.copy()
        self.air_time[contact] = 0.0
        self.contact_prev = contact
        qd = qvel[:, idx.leg_dof]
        feet_xy = foot_pos.mean(axis=2)[..., :2]
        left_minus_right = np.concatenate([feet_xy[:, 1] - feet_xy[:, 0], np.zeros((len(yaw), 1))], axis=1)
        feet_lateral = np.abs(to_heading_frame(yaw, left_minus_right)[:, 1])
        self.mean_vel_xy += min(1.0, cfg.policy_dt_s / cfg.gait_cycle_s) * (vel_heading[:, :2] - self.mean_vel_xy)
        ctx = dict(
            cmd=self.commands, vel_heading=vel_heading, ang_vel_base=ang_vel_base,
            yaw_rate=rotate(quat, ang_vel_base)[:, 2],
            air_time=air_time, first_contact=first_contact, foot_vel_xy=foot_vel.mean(axis=2)[..., :2],
            contact=contact, foot_height=foot_height, stance=spec.stance_mask(phase),
            swing_weight=spec.swing_weight(phase),
            roll_pitch=rpy[:, :2], gravity_b=gravity_b, foot_force=foot_force,
            q_yaw_roll=qpos[:, idx.leg_qpos[self.yaw_roll]], q0_yaw_roll=NOMINAL_LEG_Q[self.yaw_roll],
            base_height=qpos[:, idx.base_pos][:, 2] - self.ground_height(qpos[:, idx.base_pos][:, :2]), self_contact=sensors[:, idx.sens_self_contact][:, 0],
            action=self.actions, action_prev=self.actions_prev, action_prev2=self.actions_prev2,
            feet_lateral=feet_lateral, mean_vel_xy=self.mean_vel_xy.copy(), base_acc=(v - self.vel_prev) / cfg.policy_dt_s,
            qdd=(qd - self.qd_prev) / cfg.policy_dt_s, power=power,
        )
        self.qd_prev = qd.copy()
        self.vel_prev = v.copy()
        return ctx

    # ------------------------------------------------------------------ observations
    def _clean_frame(self, rows=slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """(clean policy frame, roll-pitch-yaw) of the robots ``rows`` in their current state."""
        idx = self.index
        qpos, qvel = self.state[rows][:, self.sl_qpos], self.state[rows][:, self.sl_qvel]
        rpy = euler_xyz(qpos[:, idx.base_quat])
        frame = spec.policy_frame(self.commands[rows], self.phase()[rows], qpos[:, idx.leg_qpos] - NOMINAL_LEG_Q,
                                  qvel[:, idx.leg_dof], qvel[:, idx.base_angvel], self.actions[rows], rpy[:, :2])
        return frame, rpy

    def _critic_frame(self, frame_clean: np.ndarray, rpy: np.ndarray, rows=slice(None)) -> np.ndarray:
        """The critic's frame of the robots ``rows``; their contacts are those of the last step, or
        both feet for a robot just reset (not the contacts its previous episode ended with)."""
        qvel = self.state[rows][:, self.sl_qvel]
        yaw = rpy[:, 2]
        critic = critic_frame(frame_clean, to_heading_frame(yaw, qvel[:, self.index.base_linvel]), yaw,
                              self.push_force[rows] + np.pad(self.steady_force_now()[rows], ((0, 0), (0, 1))),
                              self.push_torque[rows], self.friction[rows], self.mass[rows],
                              spec.stance_mask(self.phase()[rows]),
                              self.contact_prev[rows].astype(float))
        return np.clip(critic, -self.cfg.obs_clip, self.cfg.obs_clip).astype(np.float32)

    def _terminal_critic_obs(self, rows: np.ndarray) -> np.ndarray:
        """The critic observation of robots ``rows`` in their current state, before a reset."""
        if len(rows) == 0:
            return np.zeros((0, self.num_critic_obs), dtype=np.float32)
        frame = self._critic_frame(*self._clean_frame(rows), rows)
        return np.concatenate([self.critic_hist[rows, 1:], frame[:, None]], axis=1).reshape(len(rows), -1)

    def _observe(self, ids, fill_history: bool, reset_ids=None):
        cfg, n = self.cfg, self.num_envs
        frame_clean, rpy = self._clean_frame()
        frame = noisy_policy_frame(frame_clean, scaled_noise(cfg.noise, self.robust_scale), self.euler_bias, self.rng)
        refill = ids if fill_history else reset_ids
        push_frame(self.obs_hist, np.clip(frame, -cfg.obs_clip, cfg.obs_clip).astype(np.float32), refill)
        push_frame(self.critic_hist, self._critic_frame(frame_clean, rpy), refill)
        return self.obs_hist.reshape(n, -1).copy(), self.critic_hist.reshape(n, -1).copy()

    # ------------------------------------------------------------------ exact resume
    _BUFFERS = ("state", "episode_step", "global_step", "commands", "actions", "actions_prev", "actions_prev2",
                "targets", "delay_substeps", "euler_bias", "air_time", "contact_prev", "qd_prev", "vel_prev",
                "mean_vel_xy", "push_force", "push_torque", "push_left_s", "steady_force", "friction", "ground_gradient", "mass", "obs_hist", "critic_hist", "reference_scale",
                "assist_scale", "robust_scale", "perturbation_scale")
    _MODEL_FIELDS = ("body_mass", "body_inertia", "body_ipos", "geom_friction", "geom_solref", "geom_quat", "dof_frictionloss",
                     "dof_armature", "actuator_gainprm", "actuator_biasprm")

    def get_state(self) -> dict:
        """Everything that makes the next step what it will be (for --resume)."""
        out = {k: copy.deepcopy(getattr(self, k)) for k in self._BUFFERS}
        out["rng"] = self.rng.bit_generator.state
        if self.cfg.randomization.needs_model_copies:
            out["models"] = {f: np.stack([getattr(m, f) for m in self.models]) for f in self._MODEL_FIELDS}
        return out

    def set_state(self, state: dict) -> None:
        for k in self._BUFFERS:
            if k in state:  # resume files written before a buffer existed keep its default
                setattr(self, k, copy.deepcopy(state[k]))
        self.rng.bit_generator.state = state["rng"]
        if "models" in state:
            for f, values in state["models"].items():
                for m, v in zip(self.models, values):
                    getattr(m, f)[...] = v
            if self.cfg.randomization.has_terrain:  # as after randomizing a floor: its frame is not the world's
                for m in self.models:
                    mujoco.mj_setConst(m, self._scratch_data)

    def close(self) -> None:
        self._rollout.close()
