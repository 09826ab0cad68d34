"""The shared harness: every controller runs through :func:`run_episode`, in a physics engine
(:class:`sim.engine.Engine`, chosen by ``EpisodeConfig.engine``).

Physics at 1 kHz (configurable); the leg PD law and the +-10.5 Nm clamp are evaluated by
the model's actuators at every physics step (see ``sim.robot.set_leg_actuation``), so
they are identical for every controller; each controller is called at its own period.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import mujoco
import numpy as np

from sim.controller import Controller, Observation, Privileged
from sim.engine import DEFAULT_ENGINE, Engine, EngineData, engine_class, make_engine
from sim.files import atomic_path
from sim.physics import PAPER_NOISE_1SIGMA, PhysicsVariation, SensorFaults
from sim.pushes import PushApplier, PushSpec, foot_in_contact
from sim.robot import KD_LEG, KP_LEG, NOMINAL_LEG_Q, RobotIndex
from sim.rotations import cos_tilt
from sim.terrain import Terrain


@dataclass(frozen=True)
class VelocityCommand:
    """Piecewise-constant (vx m/s, vy m/s, yaw rate rad/s); segment i holds from its start time."""

    segments: tuple[tuple[float, float, float, float], ...] = ((0.0, 0.0, 0.0, 0.0),)

    @staticmethod
    def constant(vx: float = 0.0, vy: float = 0.0, yaw_rate: float = 0.0) -> "VelocityCommand":
        return VelocityCommand(((0.0, vx, vy, yaw_rate),))

    def __post_init__(self):
        starts = [s[0] for s in self.segments]
        if not self.segments or starts[0] != 0.0 or starts != sorted(starts):
            raise ValueError("VelocityCommand segments must start at t=0 and be sorted by time")

    def at(self, t_s: float) -> np.ndarray:
        current = self.segments[0]
        for seg in self.segments:
            if seg[0] <= t_s + 1e-12:
                current = seg
        return np.array(current[1:], dtype=float)


@dataclass(frozen=True)
class SensorNoise:
    """Gaussian noise (1 sigma) added to what the controller observes."""

    q_rad: float = 0.0
    qd_radps: float = 0.0
    gyro_radps: float = 0.0
    quat: float = 0.0


@dataclass(frozen=True)
class FallCriteria:
    min_base_height_m: float = 0.25
    """A fall: the base below this height (m) ..."""
    max_tilt_rad: float = 1.0
    """Angle between the base z axis and the world vertical."""


@dataclass(frozen=True)
class EpisodeConfig:
    duration_s: float = 10.0
    timestep_s: float = 0.001
    command: VelocityCommand = field(default_factory=VelocityCommand)
    pushes: tuple[PushSpec, ...] = ()
    sensor_noise: SensorNoise | None = None
    action_delay_s: float = 0.0
    fall: FallCriteria = field(default_factory=FallCriteria)
    fall_check_period_s: float = 0.005
    stop_on_fall: bool = True
    init_joint_noise_rad: float = 0.0
    """Uniform +- noise on the initial leg joint angles (varies repeated runs)."""
    init_base_velocity_mps: float = 0.0
    """Uniform +- noise on the initial horizontal base velocity, each axis [m/s] (varies repeated runs)."""
    init_hold_max_s: float = 0.0
    """Before the controller's reset, the harness holds the nominal pose with the paper's leg PD
    gains for a uniform random time up to this [s]: the controller's gait starts at another phase
    of the episode (and of its metric window) in each run. The record starts after the hold."""
    seed: int = 0
    physics: PhysicsVariation = field(default_factory=PhysicsVariation)
    """Changed physics of the simulated robot and world (robustness tests); nominal by default.
    Its timestep_s, when set, must equal timestep_s."""
    engine: str = DEFAULT_ENGINE
    """Physics engine that simulates the episode: a name in :data:`sim.engine.ENGINES`."""

    def __post_init__(self):
        engine_class(self.engine)
        if not self.duration_s > 0:
            raise ValueError(f"duration_s must be positive, got {self.duration_s}")
        if not self.timestep_s > 0:
            raise ValueError(f"timestep_s must be positive, got {self.timestep_s}")
        if self.init_joint_noise_rad < 0 or self.init_base_velocity_mps < 0 or self.init_hold_max_s < 0:
            raise ValueError("init_joint_noise_rad, init_base_velocity_mps and init_hold_max_s must be >= 0")
        if self.action_delay_s < 0:
            raise ValueError(f"action_delay_s must be >= 0, got {self.action_delay_s}")
        if self.physics.timestep_s is not None and abs(self.physics.timestep_s - self.timestep_s) > 1e-15:
            raise ValueError(f"physics.timestep_s {self.physics.timestep_s} differs from timestep_s {self.timestep_s}")

    @property
    def observation_noise(self) -> SensorNoise | None:
        """sensor_noise, or the physics variation's scaled training noise when that is set."""
        k = self.physics.sensor_noise_scale
        if self.sensor_noise is not None or not k:
            return self.sensor_noise
        sigma = PAPER_NOISE_1SIGMA
        return SensorNoise(q_rad=sigma["q_rad"] * k, qd_radps=sigma["qd_radps"] * k,
                           gyro_radps=sigma["ang_vel_radps"] * k, quat=sigma["euler_rad"] * k)


@dataclass
class EpisodeRecord:
    """Per physics step i: the state at t[i] and the torque applied during [t[i], t[i]+dt)."""

    t: np.ndarray  # (n,)
    qpos: np.ndarray  # (n, nq)
    qvel: np.ndarray  # (n, nv)
    tau: np.ndarray  # (n, 10) applied leg torque (after clamp)
    qd_leg: np.ndarray  # (n, 10) leg joint velocity at the same instant as tau
    foot_touch_n: np.ndarray  # (n, 4) touch sensors, FOOT_POINTS order
    command: np.ndarray  # (n, 3)
    leg_qpos_index: np.ndarray  # (10,) where the leg joints sit in qpos
    base_qpos_index: np.ndarray  # (7,) the base's free joint in qpos: position, then quaternion w x y z
    base_qvel_index: np.ndarray  # (3,) the base's linear velocity in qvel

    @property
    def base_pos(self) -> np.ndarray:
        return self.qpos[:, self.base_qpos_index[:3]]

    @property
    def base_quat(self) -> np.ndarray:
        return self.qpos[:, self.base_qpos_index[3:]]

    @property
    def base_linvel(self) -> np.ndarray:
        return self.qvel[:, self.base_qvel_index]

    @property
    def q_leg(self) -> np.ndarray:
        return self.qpos[:, self.leg_qpos_index]


@dataclass
class Snapshot:
    """Everything needed to continue an episode from the physics step ``step`` (just before
    a push starts): the engine's state (:meth:`sim.engine.Engine.get_state`), a copy of the
    controller, and the harness's own state. A trial started from it equals the same trial
    run from scratch."""

    step: int
    engine_state: np.ndarray
    controller: Controller
    last_cmd: np.ndarray
    pending: list
    rng_state: dict
    command: np.ndarray


@dataclass
class EpisodeResult:
    controller: str
    config: EpisodeConfig
    record: EpisodeRecord
    fell: bool
    fall_reason: str | None
    fall_time_s: float | None
    error: str | None  # controller exception or non-finite output; the episode stopped there
    diagnostics: dict
    push_start_s: tuple[float | None, ...]
    total_mass_kg: float
    snapshot: Snapshot | None = None

    @property
    def failed(self) -> bool:
        return self.error is not None

    def save(self, path: str | Path) -> Path:
        """Compressed .npz of the record and scalar outcome, written atomically."""
        path = Path(path)
        rec = self.record
        arrays = {name: getattr(rec, name) for name in
                  ("t", "qpos", "qvel", "tau", "qd_leg", "foot_touch_n", "command", "leg_qpos_index",
                   "base_qpos_index", "base_qvel_index")}
        meta = dict(controller=self.controller, fell=self.fell, fall_reason=self.fall_reason or "",
                    fall_time_s=np.nan if self.fall_time_s is None else self.fall_time_s,
                    error=self.error or "", total_mass_kg=self.total_mass_kg,
                    diagnostics_json=json.dumps(self.diagnostics, default=float))
        with atomic_path(path, suffix=".npz.tmp") as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays, **{f"meta_{k}": np.asarray(v) for k, v in meta.items()})
        return path


def fall_flags(base_height_m, cos_tilt, floor_contacts, criteria: FallCriteria):
    """Vectorized fall test, shared with the training environment: (base too low, tilt too
    large, a non-foot link on the floor), each (...,) bool. ``floor_contacts`` (..., 9) are
    the model's floor-contact sensors of the non-foot links."""
    low = np.asarray(base_height_m) < criteria.min_base_height_m
    tilted = np.asarray(cos_tilt) < math.cos(criteria.max_tilt_rad)
    touching = (np.asarray(floor_contacts) > 0).any(axis=-1)
    return low, tilted, touching


def detect_fall(data: EngineData, index: RobotIndex, criteria: FallCriteria, terrain: Terrain | None = None) -> str | None:
    """Why the robot counts as fallen now, or None (the base height measured above the terrain)."""
    base = data.qpos[index.base_pos]
    ground = 0.0 if terrain is None or terrain.is_flat else float(terrain.height_m(base[0], base[1]))
    flags = fall_flags(base[2] - ground, cos_tilt(data.qpos[index.base_quat]),
                       data.sensordata[index.sens_floor_contact], criteria)
    for flag, reason in zip(flags, ("base too low", "tilt too large", "non-foot body touched the floor")):
        if flag:
            return reason
    return None


def _observe(sim: Engine, rng, noise: SensorNoise | None, last_cmd, command,
             faults: SensorFaults | None = None) -> Observation:
    """What the controller sees now: the sensors with their faults (``faults``), then their noise;
    ``privileged`` holds the truth."""
    d, idx = sim.data, sim.index
    sens = d.sensordata
    q = d.qpos[idx.leg_qpos].copy()
    qd = d.qvel[idx.leg_dof].copy()
    quat = d.qpos[idx.base_quat].copy()
    gyro = d.qvel[idx.base_angvel].copy()
    if faults is not None:
        q, quat, gyro = faults.apply(q, quat, gyro)
    if noise is not None:
        q += rng.normal(0.0, noise.q_rad, q.shape) if noise.q_rad else 0.0
        qd += rng.normal(0.0, noise.qd_radps, qd.shape) if noise.qd_radps else 0.0
        gyro += rng.normal(0.0, noise.gyro_radps, 3) if noise.gyro_radps else 0.0
        if noise.quat:
            quat += rng.normal(0.0, noise.quat, 4)
            quat /= np.linalg.norm(quat)
    privileged = Privileged(
        base_pos_m=d.qpos[idx.base_pos].copy(),
        base_linvel_mps=d.qvel[idx.base_linvel].copy(),
        foot_contact=sens[idx.sens_touch] > 1.0,
        qpos=d.qpos.copy(),
        qvel=d.qvel.copy(),
    )
    return Observation(t_s=d.time, q=q, qd=qd, base_quat_wxyz=quat, base_gyro=gyro,
                       last_command=last_cmd.copy(), command=command, privileged=privileged)


class EstimateErrors:
    """A controller's state estimate against the truth of the observation it came from, over
    the ticks of an episode (a controller with ``state_estimate()``: the estimator-based MPCs)."""

    def __init__(self):
        self.velocity_mps: list[np.ndarray] = []  # (3,) estimated minus true base velocity, world
        self.height_m: list[float] = []
        self.contact_agree: list[float] = []

    def add(self, estimate, truth: Privileged) -> None:
        self.velocity_mps.append(np.asarray(estimate.base_linvel_mps) - truth.base_linvel_mps)
        self.height_m.append(float(estimate.base_pos_m[2] - truth.base_pos_m[2]))
        self.contact_agree.append(float(np.mean(np.asarray(estimate.contact) == truth.foot_contact)))
        self._xy = np.asarray(estimate.base_pos_m[:2]) - truth.base_pos_m[:2]

    def summary(self) -> dict:
        """RMS errors (horizontal and vertical velocity, height), the horizontal drift at the end
        and the fraction of foot points whose contact was estimated right."""
        if not self.height_m:
            return {}
        v = np.array(self.velocity_mps)
        return {"estimate_velocity_xy_rms_mps": float(np.sqrt(np.mean(np.sum(v[:, :2] ** 2, axis=1)))),
                "estimate_velocity_x_mean_mps": float(v[:, 0].mean()),
                "estimate_velocity_z_rms_mps": float(np.sqrt(np.mean(v[:, 2] ** 2))),
                "estimate_height_rms_m": float(np.sqrt(np.mean(np.square(self.height_m)))),
                "estimate_drift_xy_m": float(np.hypot(*self._xy)),
                "estimate_contact_agreement": float(np.mean(self.contact_agree))}


def hold_nominal(sim: Engine, command_mode: str, steps: int) -> None:
    """Step the physics ``steps`` times with the leg PD of the paper's gains at the nominal pose
    (the actuators in ``command_mode``: torque computed here, or the nominal targets)."""
    d, idx = sim.data, sim.index
    for _ in range(steps):
        if command_mode == "torque":
            d.ctrl[idx.leg_act] = KP_LEG * (NOMINAL_LEG_Q - d.qpos[idx.leg_qpos]) - KD_LEG * d.qvel[idx.leg_dof]
        else:
            d.ctrl[idx.leg_act] = NOMINAL_LEG_Q
        sim.step()


def run_episode(controller: Controller, config: EpisodeConfig, sim: Engine | None = None, *,
                start: Snapshot | None = None, snapshot_on_push: bool = False,
                on_step: Callable[[mujoco.MjModel, EngineData], None] | None = None) -> EpisodeResult:
    """Run one episode from the nominal standing pose and record every physics step.

    ``snapshot_on_push``: stop when the first push is about to start and return the
    :class:`Snapshot` in ``result.snapshot``. ``start``: continue from such a snapshot
    (``controller`` is then ignored; a copy of the snapshot's controller runs).
    ``on_step(model, data)``: called after every physics step (e.g. to stream a live view).
    ``sim``: the engine to run in (:func:`sim.engine.make_engine` of the config's by default)."""
    sim = sim or make_engine(config.engine, config.timestep_s, config.physics.terrain)
    if sim.name != config.engine:
        raise ValueError(f"the simulation's engine {sim.name} differs from the config's {config.engine}")
    if abs(sim.model.opt.timestep - config.timestep_s) > 1e-15:
        raise ValueError("simulation timestep differs from config.timestep_s")
    if sim.terrain != config.physics.terrain:
        raise ValueError(f"the simulation's terrain {sim.terrain} differs from the config's {config.physics.terrain}")
    rng = np.random.default_rng(config.seed)
    if start is not None:
        controller = copy.deepcopy(start.controller)
    sim.configure(controller)
    physics = config.physics
    if not physics.is_nominal:
        sim.apply_variation(physics)
    sim.reset(rng, config.init_joint_noise_rad)
    m, d, idx = sim.model, sim.data, sim.index
    dt = config.timestep_s
    noise = config.observation_noise
    faults = SensorFaults.of(physics) if physics.has_sensor_faults else None
    if start is None and (config.init_base_velocity_mps > 0 or config.init_hold_max_s > 0):  # own stream: old seeds keep theirs
        init_rng = np.random.default_rng([int(config.seed), 0x1417])
        sim.add_base_velocity(np.r_[init_rng.uniform(-config.init_base_velocity_mps, config.init_base_velocity_mps, 2), 0.0])
        hold_nominal(sim, controller.command_mode, int(round(init_rng.uniform(0.0, config.init_hold_max_s) / dt)))

    n_total = int(round(config.duration_s / dt))
    ctrl_every = max(1, int(round(controller.control_period_s / dt)))
    delay_steps = int(round((config.action_delay_s + physics.action_latency_s) / dt))
    sensor_lag_steps = int(round(physics.sensor_latency_s / dt))
    observed: deque = deque(maxlen=sensor_lag_steps + 1)  # observations of the last steps, oldest first
    fall_every = max(1, int(round(config.fall_check_period_s / dt)))
    pushes = [PushApplier(p, idx) for p in config.pushes]

    t_rec = np.empty(n_total)
    qpos_rec = np.empty((n_total, m.nq))
    qvel_rec = np.empty((n_total, m.nv))
    sens_rec = np.empty((n_total, m.nsensordata))
    cmd_rec = np.empty((n_total, 3))

    command = config.command.at(0.0)
    last_cmd = d.ctrl[idx.leg_act].copy() if controller.command_mode == "position" else np.zeros(10)
    if controller.command_mode == "torque":
        d.ctrl[idx.leg_act] = 0.0
    pending: deque = deque()  # (apply_at_step, ctrl) for action delay
    fell, fall_reason, fall_time, error = False, None, None, None
    first = 0
    if start is None:
        controller.reset(_observe(sim, rng, noise, last_cmd, command, faults))
    else:
        sim.set_state(start.engine_state)
        first, last_cmd, command = start.step, start.last_cmd.copy(), start.command.copy()
        pending = deque(start.pending)
        rng.bit_generator.state = start.rng_state
    snapshot: list[Snapshot] = []
    state_estimate = getattr(controller, "state_estimate", None)
    estimate_errors = EstimateErrors()

    def take_snapshot():
        snapshot.append(Snapshot(step=i, engine_state=sim.get_state(), controller=copy.deepcopy(controller), last_cmd=last_cmd.copy(),
                                 pending=list(pending), rng_state=copy.deepcopy(rng.bit_generator.state),
                                 command=command.copy()))

    n = first
    for i in range(first, n_total):
        if sensor_lag_steps:
            observed.append(_observe(sim, rng, noise, last_cmd, command, faults))
        if i % ctrl_every == 0 and not (start is not None and i == first):
            command = config.command.at(d.time)
            if sensor_lag_steps:  # the state of sensor_lag_steps ago (the oldest kept), with today's command
                obs = dataclasses.replace(observed[0], t_s=d.time, last_command=last_cmd.copy(), command=command)
            else:
                obs = _observe(sim, rng, noise, last_cmd, command, faults)
            try:
                out = np.asarray(controller.act(obs), dtype=float)
                estimate = state_estimate() if state_estimate is not None else None
                if estimate is not None:
                    estimate_errors.add(estimate, obs.privileged)
            except Exception as exc:  # a controller bug ends the episode, recorded, never a crash
                error = f"{type(exc).__name__}: {exc}"
                break
            if out.shape != (10,) or not np.all(np.isfinite(out)):
                error = f"controller returned {'non-finite values' if out.shape == (10,) else f'shape {out.shape}'}"
                break
            last_cmd = out
            if delay_steps:
                pending.append((i + delay_steps, out))
            else:
                d.ctrl[idx.leg_act] = out
        while pending and pending[0][0] <= i:
            d.ctrl[idx.leg_act] = pending.popleft()[1]
        if physics.has_wind:
            d.xfrc_applied[idx.base_body] = 0.0  # pushes below set theirs; the wind adds to it
        if pushes:
            contact = foot_in_contact(d.sensordata[idx.sens_touch])
            for p in pushes:
                p.step(m, d, contact, on_fire=take_snapshot if snapshot_on_push and not snapshot else None)
            if snapshot:
                break
        if physics.has_wind:
            d.xfrc_applied[idx.base_body, :3] += physics.external_force_n(d.time)
        t_rec[i] = d.time
        qpos_rec[i] = d.qpos
        qvel_rec[i] = d.qvel
        cmd_rec[i] = command
        sim.step()
        sens_rec[i] = d.sensordata  # computed from the pre-step state: pairs with qpos_rec[i]
        if on_step is not None:
            on_step(m, d)
        n = i + 1
        if n % fall_every == 0:
            if not np.isfinite(d.qacc).all():
                error = "simulation diverged (non-finite accelerations)"
                break
            reason = None if fell else detect_fall(d, idx, config.fall, sim.terrain)
            if reason is not None:
                fell, fall_reason, fall_time = True, reason, d.time
                if config.stop_on_fall:
                    break

    rows = slice(first, n)
    record = EpisodeRecord(
        t=t_rec[rows], qpos=qpos_rec[rows], qvel=qvel_rec[rows], tau=sens_rec[rows, idx.sens_tau].copy(),
        qd_leg=sens_rec[rows, idx.sens_qd].copy(), foot_touch_n=sens_rec[rows, idx.sens_touch].copy(),
        command=cmd_rec[rows], leg_qpos_index=idx.leg_qpos.copy(),
        base_qpos_index=np.r_[idx.base_pos, idx.base_quat], base_qvel_index=np.r_[idx.base_linvel],
    )
    d.xfrc_applied[:] = 0.0
    return EpisodeResult(
        controller=controller.name, config=config, record=record, fell=fell, fall_reason=fall_reason,
        fall_time_s=fall_time, error=error, diagnostics={**controller.diagnostics(), **estimate_errors.summary()},
        push_start_s=tuple(p.start_s for p in pushes), total_mass_kg=float(m.body_subtreemass[0]),
        snapshot=snapshot[0] if snapshot else None,
    )
