"""Distil the walking ``mpc`` into a policy with the deployed interface, by DAgger.

DAgger: Ross, Gordon and Bagnell, "A Reduction of Imitation Learning and Structured
Prediction to No-Regret Online Learning", AISTATS 2011. Round 0 the teacher drives; in round
r the robot follows the teacher's action with probability beta_r = beta_decay^r at each policy
step, else the student's, while the teacher, running alongside on the same measured state,
labels every step; the student is fit on all rounds' data.

Labels live in the policy's action space: the teacher's torque becomes the PD target that
gives back that torque through the harness's PD law (paper gains, 10 ms hold), see
:func:`pd_label`. One gait clock: the teacher's single support is half of the student's clock
period and it stands for one period before its first step, so its steps start where the
clock says the swing starts (the data records how far its phase drifts).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path

import numpy as np
import torch

from controllers.eco_policy import spec
from controllers.eco_policy.networks import ActorCritic
from controllers.eco_policy.policy import FORMAT, ObservationHistory, load_checkpoint
from controllers.eco_policy.training.run_files import save_atomic, write_text_atomic
from controllers.mpc.controller import LEFT, MpcConfig, MpcController
from sim.controller import Observation
from sim.harness import EpisodeConfig, VelocityCommand, run_episode
from sim.metrics import metrics_of
from sim.physics import PhysicsVariation
from sim.pushes import PushSpec
from sim.robot import KD_LEG, KP_LEG, NOMINAL_LEG_Q
from sim.rotations import yaw


def pd_label(tau_nm, q, qd, qdd, hold_s: float, kp=KP_LEG, kd=KD_LEG) -> np.ndarray:
    """PD target q_des whose torque kp (q_des - q(t)) - kd qd(t), averaged over a hold of ``hold_s``
    while the joints move with the acceleration ``qdd`` the teacher plans, equals ``tau_nm``:
    q_des = q + (tau + kd qd) / kp + qd h / 2 + qdd (h^2 / 6 + kd h / (2 kp)).
    With ``hold_s`` = 0 the PD law at this state gives back ``tau_nm`` exactly."""
    h = hold_s
    return q + (tau_nm + kd * qd) / kp + qd * h / 2 + qdd * (h * h / 6 + kd * h / (2 * kp))


def action_of_target(q_des, action_clip: float) -> np.ndarray:
    """The policy action whose PD target is ``q_des`` (clipped to the action range)."""
    return np.clip((np.asarray(q_des) - NOMINAL_LEG_Q) / spec.ACTION_SCALE, -action_clip, action_clip)


def target_of_action(action) -> np.ndarray:
    return NOMINAL_LEG_Q + spec.ACTION_SCALE * np.asarray(action)


@dataclass(frozen=True)
class TeacherConfig:
    """How the ``mpc`` reaches the robot through PD targets held for one policy period."""

    hold_s: float = 0.01
    """Policy period: a new PD target every this long (the student's 100 Hz)."""
    feedforward: bool = True
    """Label with the motion over the hold (velocity and the QP's planned acceleration); false:
    the torque at the label's instant only (that fell within ~2 s at 0.2 m/s)."""
    dcm_gain: float = 1.0
    """The MPC's DCM feedback gain (mpc: 2.0; with the 10 ms hold it ran away at 0.2 m/s)."""
    base_kp: float = 50.0
    """Base orientation stiffness of the whole-body QP (mpc: 100)."""
    base_kd: float = 14.0
    """Base orientation damping of the whole-body QP (mpc: 20)."""
    gait_cycle_s: float = 0.44
    """The gait clock period shared with the student: single support is half of it (mpc: 0.22 s)
    and the teacher stands for one period before its first step."""
    action_clip: float = 18.0
    """Labels are clipped to the policy's action range (EnvConfig.action_clip)."""
    follow_heading: bool = True
    """The teacher's heading reference follows the measured yaw (it damps the yaw rate only): the
    student observes its yaw rate but not its yaw, so an absolute heading it cannot see is not
    in its labels."""

    def mpc_config(self) -> MpcConfig:
        return dataclasses.replace(MpcConfig(), dcm_gain=self.dcm_gain, base_kp=self.base_kp, base_kd=self.base_kd,
                                   step_time_s=self.gait_cycle_s / 2, stand_before_s=self.gait_cycle_s)


class PdTeacher:
    """``mpc`` through the learned policies' interface: every ``hold_s`` a PD target from
    :func:`pd_label`, held, through the harness's PD (paper gains); the MPC itself still runs
    every 2 ms on the measured state. Registered as controller ``mpc_pd``."""

    name = "mpc_pd"
    command_mode = "position"
    kp = None
    kd = None

    def __init__(self, config: TeacherConfig | None = None, **overrides):
        self.teacher_cfg = cfg = dataclasses.replace(config or TeacherConfig(), **overrides)
        self.mpc = MpcController(cfg.mpc_config())
        self.control_period_s = self.mpc.control_period_s
        self.hold_ticks = max(1, int(round(cfg.hold_s / self.control_period_s)))

    def reset(self, obs: Observation) -> None:
        self.mpc.reset(obs)
        self.tick = 0
        self.action = np.zeros(spec.ACTIONS)
        self.phase_gaps: list[float] = []

    def label(self, obs: Observation, tau_nm: np.ndarray) -> np.ndarray:
        """The teacher's torque as a policy action, on the true joint state (the PD acts on it;
        the student sees the noisy one)."""
        sol = self.mpc.last_solution
        qdd = sol.qdd[self.mpc.leg_v] if sol is not None and sol.ok else np.zeros(spec.ACTIONS)
        index = self.mpc.index
        q, qd = obs.privileged.qpos[index.leg_qpos], obs.privileged.qvel[index.leg_dof]
        ff = self.teacher_cfg.feedforward
        q_des = pd_label(tau_nm, q, qd, qdd if ff else 0.0, self.teacher_cfg.hold_s if ff else 0.0)
        return action_of_target(q_des, self.teacher_cfg.action_clip)

    def teacher_phase(self, t_s: float) -> float:
        """The teacher's gait phase in the student's clock convention (phase 0: the right foot
        lifts; 0.5: the left), from its walking state; while standing, the clock's own phase."""
        state, cycle = self.mpc.state, self.teacher_cfg.gait_cycle_s
        t = t_s - state.t0_s
        if state.step_start_s is None:
            return (t / cycle) % 1.0
        half = 0.0 if state.stance == LEFT else 0.5
        return half + 0.5 * min((t - state.step_start_s) / (cycle / 2), 1.0)

    def choose(self, obs: Observation, label: np.ndarray) -> np.ndarray:
        """The action applied for the next hold (the teacher's own here; DAgger mixes in the student)."""
        return label

    def act(self, obs: Observation) -> np.ndarray:
        if self.teacher_cfg.follow_heading:
            self.mpc.state.yaw_des_rad = float(yaw(obs.privileged.qpos[self.mpc.index.base_quat]))
        tau = self.mpc.act(obs)
        if self.tick % self.hold_ticks == 0:
            clock = ((obs.t_s - self.mpc.state.t0_s) / self.teacher_cfg.gait_cycle_s) % 1.0
            self.phase_gaps.append(circular_gap(self.teacher_phase(obs.t_s), clock))
            self.action = self.choose(obs, self.label(obs, tau))
        self.tick += 1
        return target_of_action(self.action)

    def diagnostics(self) -> dict:
        gaps = np.abs(self.phase_gaps) if self.phase_gaps else np.zeros(1)
        return {**self.mpc.diagnostics(), "phase_gap_mean_cycles": float(gaps.mean()),
                "phase_gap_p95_cycles": float(np.percentile(gaps, 95))}


def circular_gap(a: float, b: float) -> float:
    """a - b in cycles, wrapped to [-0.5, 0.5)."""
    return (a - b + 0.5) % 1.0 - 0.5


def liftoff_phases(foot_touch_n: np.ndarray, t_s: np.ndarray, cycle_s: float, warmup_s: float = 1.0) -> dict:
    """Gait-clock phase error (cycles) of every lift-off after ``warmup_s``: the clock expects
    the right foot to lift at phase 0 and the left at 0.5. Returns the lift-off count, the
    circular mean of the errors and their mean absolute value."""
    from sim.pushes import foot_in_contact, is_liftoff

    errors = []
    prev = foot_in_contact(foot_touch_n[0])
    for i in range(1, len(t_s)):
        now = foot_in_contact(foot_touch_n[i])
        for side, expected in (("right", 0.0), ("left", 0.5)):
            if t_s[i] >= warmup_s and is_liftoff(prev, now, side):
                errors.append(circular_gap((t_s[i] / cycle_s) % 1.0, expected))
        prev = now
    e = np.asarray(errors)
    if not len(e):
        return {"liftoffs": 0, "phase_error_mean_cycles": math.nan, "phase_error_abs_cycles": math.nan}
    mean = float(np.angle(np.exp(2j * np.pi * e).mean()) / (2 * np.pi))
    return {"liftoffs": len(e), "phase_error_mean_cycles": mean, "phase_error_abs_cycles": float(np.abs(e).mean())}


class DaggerCollector(PdTeacher):
    """The teacher labels every policy step on the measured state; the robot follows the label
    with probability ``beta``, else the student's mean action. The student's input is the
    deployed controller's :class:`ObservationHistory` (noise included); its last-action slot is
    the action applied."""

    name = "dagger"

    def __init__(self, config: TeacherConfig, student: ActorCritic | None, beta: float, seed: int,
                 obs_frames: int, obs_clip: float):
        super().__init__(config)
        self.student, self.beta, self.seed = student, beta, seed
        self.obs_frames, self.obs_clip = obs_frames, obs_clip

    def reset(self, obs: Observation) -> None:
        super().reset(obs)
        self.history = ObservationHistory(self.obs_frames, self.obs_clip, self.teacher_cfg.gait_cycle_s, obs.t_s)
        self.rng = np.random.default_rng(self.seed)
        self.observations: list[np.ndarray] = []
        self.labels: list[np.ndarray] = []
        self.student_steps = 0

    def choose(self, obs: Observation, label: np.ndarray) -> np.ndarray:
        stacked = self.history.push(obs, self.action, phase=self.teacher_phase(obs.t_s))
        self.observations.append(stacked)
        self.labels.append(label.astype(np.float32))
        if self.student is None or self.rng.random() < self.beta:
            return label
        self.student_steps += 1
        with torch.no_grad():
            action = self.student.action_mean(torch.from_numpy(stacked[None]))[0].numpy().astype(float)
        return np.clip(action, -self.teacher_cfg.action_clip, self.teacher_cfg.action_clip)


@dataclass(frozen=True)
class ImitationConfig:
    """DAgger rounds, their episodes (with the diversity of the paper's training table, milder
    physics) and the student's fit."""

    speeds_mps: tuple = (0.1, 0.15, 0.2)
    """Commanded forward speeds of the data episodes (m/s)."""
    rounds: int = 12
    """DAgger rounds (round 0: the teacher drives)."""
    episodes_per_speed: int = 10
    """Data episodes per speed per round (randomized physics, noise, pushes)."""
    eval_episodes_per_speed: int = 1
    """Episodes per speed per round at nominal physics in which the student drives alone (beta 0);
    they measure the last round's student and their labelled states join the data."""
    episode_s: float = 4.0
    """Length of each data episode (s): short episodes put more starts from standing (where
    early students fell, in their first steps) into the data for the same simulated time."""
    eval_episode_s: float = 10.0
    """Length of each student-alone episode (s)."""
    beta_decay: float = 0.8
    """beta_r = beta_decay^r: the probability that the teacher's action is applied in round r."""
    seed: int = 0
    """Seed of the episodes' randomization and of the student's fit."""
    teacher: TeacherConfig = field(default_factory=TeacherConfig)
    init_joint_noise_rad: float = 0.05
    """Uniform +- noise on the initial leg joint angles (rad)."""
    sensor_noise_scale: float = 0.0
    """Observation noise as a multiple of the paper's table (1: the paper's; the teacher's base
    state is privileged, its labels use the true joint state). Off by default: the student
    regresses on what it sees, and with noisy inputs its feedback gains come out attenuated;
    runs with 1 and with 0 fell alike (students alone 1-5 s after 4-6 rounds)."""
    pushes_per_episode: int = 2
    """Horizontal pushes at random times after the first step, random direction."""
    push_force_n: float = 10.0
    """Largest push force (N); the teacher alone survives 11-16 N for 0.1 s."""
    push_duration_s: float = 0.1
    """Push duration (s)."""
    friction_range: tuple = (0.7, 1.3)
    """Foot-floor friction coefficient, uniform per episode."""
    payload_kg_max: float = 0.2
    """Mass added to the base, uniform in [0, this] per episode (kg)."""
    motor_strength_range: tuple = (0.9, 1.1)
    """Factor on the actuators' force, uniform per episode."""
    epochs: int = 10
    """Passes over the aggregated data per round's fit (the student starts from the last round's)."""
    batch_size: int = 1024
    """Minibatch of the fit."""
    learning_rate: float = 1e-3
    """Adam learning rate of the fit."""
    mirror_augment: bool = False
    """Fit on every sample and its mirror image (legs swapped, lateral signs flipped, clock
    shifted by half a cycle: the maps of the ECO mirror constraint), so the student is symmetric.
    Off by default: in one run the mirrored fit's students fell sooner (1.1-2.0 s alone after
    3 rounds, against 1.2 s to no fall in 10 s without)."""
    actor_hidden: tuple = (512, 256, 128)
    """Hidden layers of the student (the trainers' actor)."""
    warmup_s: float = 2.0
    """Metrics of an episode (speed, power) leave out its first seconds."""
    drop_before_fall_s: float = 0.3
    """Steps this close before a fall are left out of the data: the teacher cannot recover
    them either, and their labels (often at the action clip) only add noise to the fit."""


FIT_ONLY_FIELDS = ("rounds", "epochs", "batch_size", "learning_rate", "mirror_augment")
"""ImitationConfig fields that do not change an episode given its student."""


@dataclass(frozen=True)
class EpisodeJob:
    """One collection episode; everything that changes its data."""

    round: int
    speed_mps: float
    seed: int
    beta: float
    evaluation: bool
    student_path: str | None
    student_digest: str
    cfg: ImitationConfig

    @property
    def key(self) -> str:
        """Digest of what changes the episode: the student enters by its file digest, so the fit's
        settings and the round count stay out (a longer run reuses the episodes it has)."""
        payload = dataclasses.asdict(self)
        payload.pop("student_path")
        for name in FIT_ONLY_FIELDS:
            payload["cfg"].pop(name)
        return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()[:16]

    def episode_config(self) -> EpisodeConfig:
        cfg = self.cfg
        command = VelocityCommand.constant(self.speed_mps)
        if self.evaluation:
            return EpisodeConfig(duration_s=cfg.eval_episode_s, command=command, seed=self.seed,
                                 init_joint_noise_rad=cfg.init_joint_noise_rad)
        rng = np.random.default_rng(self.seed)
        start = cfg.teacher.gait_cycle_s + 0.5
        pushes = tuple(PushSpec(force_n=float(rng.uniform(0, cfg.push_force_n)), direction_deg=float(rng.uniform(0, 360)),
                                duration_s=cfg.push_duration_s, at_s=float(rng.uniform(start, max(start, cfg.episode_s - 0.5))))
                       for _ in range(cfg.pushes_per_episode))
        physics = PhysicsVariation(friction=float(rng.uniform(*cfg.friction_range)),
                                   payload_kg=float(rng.uniform(0, cfg.payload_kg_max)),
                                   motor_strength=float(rng.uniform(*cfg.motor_strength_range)),
                                   sensor_noise_scale=cfg.sensor_noise_scale)
        return EpisodeConfig(duration_s=cfg.episode_s, command=command, seed=self.seed, pushes=pushes,
                             init_joint_noise_rad=cfg.init_joint_noise_rad, physics=physics)


def new_student(cfg: ImitationConfig) -> ActorCritic:
    env = student_env_config(cfg)
    return ActorCritic(env.obs_frames * spec.OBS_FRAME, env.critic_frames * spec.CRITIC_FRAME, spec.ACTIONS,
                       cfg.actor_hidden, (8,), init_std=0.1, learn_std=False)


def student_env_config(cfg: ImitationConfig):
    from controllers.eco_policy.training.env import EnvConfig

    return EnvConfig(command_vx_mps=(min(cfg.speeds_mps), max(cfg.speeds_mps)), gait_cycle_s=cfg.teacher.gait_cycle_s,
                     action_clip=cfg.teacher.action_clip, nthread=1)


def collect(job: EpisodeJob, out_path: str) -> dict:
    """Run one episode; write its (observation, label) pairs to ``out_path`` (.npz, atomically)
    and return its summary."""
    torch.set_num_threads(1)
    student = load_checkpoint(job.student_path)[0] if job.student_path else None
    env = student_env_config(job.cfg)
    collector = DaggerCollector(job.cfg.teacher, student, 0.0 if job.evaluation else job.beta, job.seed,
                                env.obs_frames, env.obs_clip)
    result = run_episode(collector, job.episode_config())
    metrics = metrics_of(result, job.cfg.warmup_s)
    diag = collector.diagnostics()
    keep = len(collector.labels)
    if result.fell:
        keep = max(0, keep - int(round(job.cfg.drop_before_fall_s / job.cfg.teacher.hold_s)))
    summary = dict(key=job.key, round=job.round, speed_cmd_mps=job.speed_mps, seed=job.seed, beta=job.beta,
                   evaluation=job.evaluation, fell=bool(result.fell), fall_time_s=result.fall_time_s,
                   error=result.error, samples=keep, student_steps=collector.student_steps,
                   speed_mean_mps=metrics.get("speed_mean_mps"), power_mean_w=metrics.get("power_mean_w"),
                   phase_gap_mean_cycles=diag["phase_gap_mean_cycles"], phase_gap_p95_cycles=diag["phase_gap_p95_cycles"],
                   qp_failures=diag.get("qp_failures", 0))
    obs = np.asarray(collector.observations[:keep], dtype=np.float32).reshape(-1, env.obs_frames * spec.OBS_FRAME)
    labels = np.asarray(collector.labels[:keep], dtype=np.float32).reshape(-1, spec.ACTIONS)
    fd, tmp = tempfile.mkstemp(dir=Path(out_path).parent, suffix=".npz.tmp")
    os.close(fd)
    with open(tmp, "wb") as fh:
        np.savez(fh, obs=obs, labels=labels, summary=json.dumps(summary, default=float))
    os.replace(tmp, out_path)
    return summary


def _collect_star(args):
    return collect(*args)


def run_parallel(calls: list[tuple], workers: int, executor: str, desc: str):
    """``collect(*call)`` for each call, in ``workers`` fresh processes (or on Ray), yielding
    summaries as they finish, with a progress bar and its ETA."""
    from tqdm import tqdm

    bar = tqdm(total=len(calls), desc=desc, unit="episode", disable=not calls)
    try:
        if executor == "ray":
            try:
                import ray
            except ImportError:
                raise SystemExit("error: --executor ray needs Ray: pip install 'bruce-eco[ray]'") from None
            ray.init(ignore_reinit_error=True)
            remote = ray.remote(_collect_star)
            pending = [remote.remote(c) for c in calls]
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                bar.update()
                yield ray.get(done[0])
        elif workers <= 1 or len(calls) <= 1:
            for c in calls:
                out = collect(*c)
                bar.update()
                yield out
        else:  # spawn: forking a parent that has run torch's thread pool can deadlock the workers
            with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
                for fut in as_completed([pool.submit(_collect_star, c) for c in calls]):
                    bar.update()
                    yield fut.result()
    finally:
        bar.close()


TORQUE_WEIGHTS = (KP_LEG * spec.ACTION_SCALE) ** 2
"""Per-joint loss weights: an action error costs the torque error (Nm) the PD turns it into,
so the soft ankle (kp 1.5) does not dominate the hips and knees (kp 7-10)."""


def imitation_loss(predicted: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Mean over samples of the squared torque-equivalent error, summed over joints (Nm^2)."""
    return ((predicted - labels) ** 2 * torch.as_tensor(TORQUE_WEIGHTS, dtype=predicted.dtype)).sum(-1).mean()


def fit_student(student: ActorCritic, obs: np.ndarray, labels: np.ndarray, cfg: ImitationConfig, seed: int) -> dict:
    """Regress the student's mean action on the labels (normalizer set from the data; with
    ``mirror_augment`` on the mirror images too); a 5 % hold-out gives the validation loss.
    Returns the loss history."""
    from tqdm import tqdm

    gen = torch.Generator().manual_seed(seed)
    x, y = torch.from_numpy(obs), torch.from_numpy(labels)
    if cfg.mirror_augment:
        x, y = torch.cat([x, spec.mirror_obs(x)]), torch.cat([y, spec.mirror_action(y)])
    with torch.no_grad():
        student.obs_norm.mean.copy_(x.mean(0))
        student.obs_norm.var.copy_(x.var(0, unbiased=False))
        student.obs_norm.count.fill_(len(x))
    order = torch.randperm(len(x), generator=gen)
    n_val = max(1, len(x) // 20)
    val, train = order[:n_val], order[n_val:]
    opt = torch.optim.Adam(student.actor.parameters(), lr=cfg.learning_rate)
    history = []
    bar = tqdm(range(cfg.epochs), desc="fit", unit="epoch")
    for _ in bar:
        total, count = 0.0, 0
        for batch in train[torch.randperm(len(train), generator=gen)].split(cfg.batch_size):
            loss = imitation_loss(student.action_mean(x[batch]), y[batch])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total, count = total + loss.item() * len(batch), count + len(batch)
        with torch.no_grad():
            val_loss = imitation_loss(student.action_mean(x[val]), y[val]).item()
        history.append((total / count, val_loss))
        bar.set_postfix(train=f"{total / count:.3f}", val=f"{val_loss:.3f}")
    return {"train_loss": history[-1][0], "val_loss": history[-1][1], "loss_history": history}


def checkpoint_blob(student: ActorCritic, cfg: ImitationConfig, info: dict) -> dict:
    """A checkpoint the deployed controller loads (the trainers' format), with the imitation
    settings and the rounds' record."""
    from controllers.eco_policy.training.algorithms import AlgoConfig
    from controllers.eco_policy.training.config import TrainConfig, config_to_dict

    train_cfg = TrainConfig(env=student_env_config(cfg), algo=dataclasses.replace(
        AlgoConfig(), actor_hidden=tuple(cfg.actor_hidden), critic_hidden=(8,), init_std=0.1,
        velocity_estimator=False, estimate_imu_bias=False))  # the student is a plain actor
    return {"format": FORMAT, "config": {**config_to_dict(train_cfg), "imitation": dataclasses.asdict(cfg)},
            "policy": student.state_dict(), "assist_scale": 0.0, "reference_scale": 0.0, "imitation": info}


def file_digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


class SettingsError(ValueError):
    """An output folder made with other settings (one-line message)."""


def run(cfg: ImitationConfig, out: Path, workers: int = 2, executor: str = "local", log=print) -> dict:
    """All rounds (resuming any finished episode and round in ``out``); returns the record of
    the rounds. ``out/checkpoint.pt`` is the last round's student."""
    out.mkdir(parents=True, exist_ok=True)
    config_path = out / "config.json"
    settings = json.loads(json.dumps(dataclasses.asdict(cfg), default=list))
    if config_path.exists():
        stored = json.loads(config_path.read_text())
        if {k: v for k, v in stored.items() if k != "rounds"} != {k: v for k, v in settings.items() if k != "rounds"}:
            raise SettingsError(f"{out} holds a run with other settings ({config_path}); choose another --out "
                                "(only --rounds may change: a run continues with more rounds)")
    write_text_atomic(config_path, json.dumps(settings, indent=1))
    torch.manual_seed(cfg.seed)
    student = new_student(cfg)
    student_path: Path | None = None
    rounds, data_files = [], []
    started = time.perf_counter()
    for r in range(cfg.rounds):
        round_dir = out / f"round_{r}"
        (round_dir / "episodes").mkdir(parents=True, exist_ok=True)
        beta = cfg.beta_decay ** r
        digest = file_digest(student_path) if student_path else ""
        jobs = []
        for i, speed in enumerate(cfg.speeds_mps):
            for e in range(cfg.episodes_per_speed + (cfg.eval_episodes_per_speed if r > 0 else 0)):
                evaluation = e >= cfg.episodes_per_speed
                seed = cfg.seed * 1_000_003 + r * 10_007 + i * 101 + e
                jobs.append(EpisodeJob(r, float(speed), seed, beta, evaluation,
                                       str(student_path) if student_path else None, digest, cfg))
        t_collect = time.perf_counter()
        todo = [(j, str(round_dir / "episodes" / f"{j.key}.npz")) for j in jobs
                if not (round_dir / "episodes" / f"{j.key}.npz").exists()]
        for _ in run_parallel(todo, workers, executor, f"round {r} (beta {beta:.3g})"):
            pass
        t_collect = time.perf_counter() - t_collect
        files = [round_dir / "episodes" / f"{j.key}.npz" for j in jobs]
        data_files += files
        summaries = [json.loads(str(np.load(f)["summary"])) for f in files]
        student_file = round_dir / "student.pt"
        if student_file.exists() and (round_dir / "round.json").exists():
            record = json.loads((round_dir / "round.json").read_text())
            student.load_state_dict(torch.load(student_file, weights_only=False)["policy"])
        else:
            obs, labels = load_data(data_files)
            t_fit = time.perf_counter()
            fit = fit_student(student, obs, labels, cfg, seed=cfg.seed + r)
            record = round_record(r, beta, summaries, len(labels), fit, t_collect, time.perf_counter() - t_fit)
            save_atomic(checkpoint_blob(student, cfg, {"rounds": rounds + [record]}), student_file)
            write_text_atomic(round_dir / "round.json", json.dumps(record, indent=1, default=float))
        rounds.append(record)
        log(round_line(record))
        student_path = student_file
    info = {"rounds": rounds, "wall_time_s": time.perf_counter() - started,
            "samples": rounds[-1]["samples_total"] if rounds else 0}
    save_atomic(checkpoint_blob(student, cfg, info), out / "checkpoint.pt")
    write_text_atomic(out / "rounds.json", json.dumps(rounds, indent=1, default=float))
    return info


def load_data(files: list[Path]) -> tuple[np.ndarray, np.ndarray]:
    """The (observation, label) pairs of these episodes, concatenated."""
    obs, labels = [], []
    for path in files:
        with np.load(path) as data:
            obs.append(data["obs"])
            labels.append(data["labels"])
    return np.concatenate(obs), np.concatenate(labels)


def round_record(r: int, beta: float, summaries: list[dict], samples_total: int, fit: dict,
                 collect_s: float, fit_s: float) -> dict:
    def stats(rows):
        return {"episodes": len(rows), "falls": sum(s["fell"] for s in rows),
                "speed_mean_mps": [s["speed_mean_mps"] for s in rows], "power_mean_w": [s["power_mean_w"] for s in rows]}

    data = [s for s in summaries if not s["evaluation"]]
    evals = [s for s in summaries if s["evaluation"]]
    return {"round": r, "beta": beta, "samples_round": sum(s["samples"] for s in summaries), "samples_total": samples_total,
            "data": stats(data), "student_alone": stats(evals) if evals else None,
            "student_alone_by_speed": {str(s["speed_cmd_mps"]): [s["fell"], s["speed_mean_mps"], s["power_mean_w"]] for s in evals},
            "phase_gap_mean_cycles": float(np.mean([s["phase_gap_mean_cycles"] for s in data])),
            "train_loss": fit["train_loss"], "val_loss": fit["val_loss"], "collect_s": collect_s, "fit_s": fit_s}


def round_line(record: dict) -> str:
    alone = record["student_alone_by_speed"]
    text = " ".join(f"{v}: {'FELL' if fell else f'{speed:.3f} m/s {power:.1f} W'}" for v, (fell, speed, power) in alone.items())
    return (f"round {record['round']} beta {record['beta']:.3g}: {record['samples_round']} samples "
            f"({record['samples_total']} total), data falls {record['data']['falls']}/{record['data']['episodes']}, "
            f"phase gap {record['phase_gap_mean_cycles']:.3f} cycles, fit loss {record['train_loss']:.3f} / val "
            f"{record['val_loss']:.3f} Nm^2, collect {record['collect_s']:.0f} s, fit {record['fit_s']:.0f} s"
            + (f"; last round's student alone: {text}" if alone else ""))


def package(out: Path, tag: str, command: str, root: Path | None = None, round_index: int | None = None) -> Path:
    """Copy ``out/checkpoint.pt`` (or the student fit in round ``round_index``) with its config,
    rounds and a model card to ``root``/student/<tag>/ (default root: the committed checkpoints)."""
    from controllers.registry import CHECKPOINT_DIR

    source = out / "checkpoint.pt" if round_index is None else out / f"round_{round_index}" / "student.pt"
    blob = torch.load(source, weights_only=False)
    rounds = blob["imitation"]["rounds"]
    blob["imitation"] = {"rounds": rounds, "samples": rounds[-1]["samples_total"],
                         "wall_time_s": sum(r["collect_s"] + r["fit_s"] for r in rounds)}
    dest = Path(root or CHECKPOINT_DIR) / "student" / tag
    dest.mkdir(parents=True, exist_ok=True)
    save_atomic(blob, dest / "checkpoint.pt")
    write_text_atomic(dest / "config.json", json.dumps(blob["config"]["imitation"], indent=1))
    write_text_atomic(dest / "rounds.json", json.dumps(blob["imitation"]["rounds"], indent=1, default=float))
    rows = "\n".join(f"| {r['round']} | {r['beta']:.3g} | {r['samples_round']} | {r['samples_total']} | "
                     f"{r['data']['falls']}/{r['data']['episodes']} | " + (" ".join(
                         f"{v}: {'fell' if f else f'{s:.3f}'}" for v, (f, s, _) in r['student_alone_by_speed'].items()) or "-")
                     + f" | {r['val_loss']:.3f} |" for r in blob["imitation"]["rounds"])
    write_text_atomic(dest / "README.md", f"""# student {tag}: DAgger from `mpc` (through PD targets)

Command: `{command}`

Samples: {blob['imitation']['samples']} policy steps; wall time {blob['imitation']['wall_time_s'] / 60:.1f} min
(data collection and fits, this 2-core machine).

| round | beta | samples | total | teacher-data falls | last round's student alone (m/s) | val loss [Nm^2] |
|---|---|---|---|---|---|---|
{rows}
""")
    return dest


def main(argv=None) -> int:
    import argparse

    from controllers.eco_policy.training.config_fields import add_config_flags, given_fields, replace_fields

    p = argparse.ArgumentParser(prog="python -m controllers.eco_policy.imitate", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--teacher", default="mpc", choices=("mpc",), help="the model-based controller that labels")
    p.add_argument("--speeds", default=",".join(f"{v:g}" for v in ImitationConfig.speeds_mps),
                   help="comma-separated commanded speeds (m/s)")
    p.add_argument("--rounds", type=int, default=ImitationConfig.rounds, help="DAgger rounds (round 0: the teacher drives)")
    p.add_argument("--out", required=True, help="run folder (resumes an unfinished run made with the same settings)")
    p.add_argument("--jobs", type=int, default=max(1, min(len(os.sched_getaffinity(0)), 8)), help="worker processes")
    p.add_argument("--executor", choices=("local", "ray"), default="local", help="local processes or Ray")
    p.add_argument("--package", metavar="TAG", default=None,
                   help="copy the student to controllers/eco_policy/checkpoints/student/TAG/ when done")
    p.add_argument("--package-round", type=int, default=None,
                   help="with --package: the student fit in this round instead of the last")
    add_config_flags(p, ImitationConfig(), skip=("speeds_mps", "rounds"), title="imitation settings",
                     description="every field of ImitationConfig")
    args = p.parse_args(argv)
    cfg = ImitationConfig()
    try:
        values = {**given_fields(args), "rounds": args.rounds,
                  "speeds_mps": tuple(float(x) for x in args.speeds.split(",") if x.strip())}
        cfg = replace_fields(cfg, values)
        if not cfg.speeds_mps or cfg.rounds < 1 or cfg.episodes_per_speed < 1:
            raise ValueError("--speeds needs at least one speed, --rounds and --episodes-per-speed at least 1")
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        info = run(cfg, Path(args.out), args.jobs, args.executor)
    except SettingsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"student: {Path(args.out) / 'checkpoint.pt'} ({info['samples']} samples, {info['wall_time_s'] / 60:.1f} min)")
    if args.package:
        command = "python -m controllers.eco_policy.imitate " + " ".join(argv if argv is not None else sys.argv[1:])
        print(f"packaged: {package(Path(args.out), args.package, command, round_index=args.package_round)}")
    return 0
