"""Train PPO (energy penalty), ECO (PPO-Lagrangian), P3O, IPO or CRPO on BRUCE.

    python -m controllers.eco_policy.train --algo eco --speed 0.1 --energy-threshold 60 \
        --num-envs 1024 --iterations 1500 --seed 0 --out runs/eco_v0.10
    python -m controllers.eco_policy.train --resume runs/eco_v0.10 --iterations 2000

Writes into --out: config.json (the resolved configuration), progress.csv (one row per
iteration), TensorBoard events, checkpoint.pt (the policy: small, what the controller
loads) and resume.pt (everything needed to continue exactly: optimizer, multipliers,
environment state, random generators). Both are rewritten atomically every --save-every
iterations and at the end; each checkpoint is also kept as snapshots/itNNNNN.pt, so that
any saved iteration can be evaluated or packaged later. Phase changes made at --resume
are appended to phases.json.
"""

from __future__ import annotations

import argparse
import copy
import csv
import dataclasses
import json
import math
import os
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from controllers.eco_policy import curriculum as C
from controllers.eco_policy import spec
from controllers.eco_policy.algorithms import ALGORITHMS, AlgoConfig, Batch, ConstrainedPPO, gae
from controllers.eco_policy.config_fields import add_config_flags, given_fields, replace_fields
from controllers.eco_policy.env import BruceVecEnv, EnvConfig, ObsNoise, Perturbations, Randomization
from controllers.eco_policy.networks import ActorCritic
from controllers.eco_policy.policy import CheckpointError, load_checkpoint
from sim.harness import FallCriteria


@dataclass(frozen=True)
class TrainConfig:
    env: EnvConfig = field(default_factory=EnvConfig)
    algo: AlgoConfig = field(default_factory=AlgoConfig)
    iterations: int = 1500
    """Total training iterations (also when resuming)."""
    steps_per_env: int = 24
    """Policy steps per environment per iteration (batch = num_envs x this)."""
    seed: int = 0
    """Seed of the environments, the network initialization and the sampling."""
    save_every: int = 25
    """Checkpoint, resume state and snapshot every this many iterations."""
    curriculum: C.Curriculum = field(default_factory=C.Curriculum)
    """Training wheels: the performance-gated fade of the assist and the stepping reference."""
    robust_ramp: C.RobustRamp = field(default_factory=C.RobustRamp)
    """With randomization, noise or pushes on: their gated ramp, after the training wheels."""
    multipliers_after_curriculum: bool = True
    """ECO's Lagrange multipliers hold their initial value until the training wheels are off:
    with the mirror multiplier growing from the start, ECO stalled at the last of the assist."""
    reference_fade: tuple = (0, 0)
    """Only without the curriculum: stepping reference at full weight until iteration
    ``reference_fade[0]``, then linearly faded to zero at iteration ``reference_fade[1]``.
    (0, 0): never on. Absolute iterations, so that a resumed run fades the same way."""
    mirror_samples: int = 4096
    """States sampled from each batch to estimate the mirror cost for the constraint."""
    init_from: str = ""
    """Checkpoint whose actor and observation normalizer the run starts from ("" = from scratch);
    the critic(s) are new."""
    keep_start_std: bool = False
    """With init_from: the action std starts at the starting policy's own (else at algo.init_std);
    a fresh std of 0.5 on top of a trained ECO walker (std 0.24-0.48) cut its episodes to 1-3 s."""
    critic_warmup_iterations: int = 0
    """First iterations in which only the value function learns (actor, std and multipliers hold)."""
    actor_start_lr: float = 1e-5
    """With init_from: the learning rate (and fresh optimizer moments) of the actor when it starts
    learning; the adaptive schedule raises it while the KL stays small."""
    bc_weight: float = 0.0
    """Behaviour-cloning term bc_weight * ||mu(s) - mu_start(s)||^2 towards the starting actor ..."""
    bc_until_iteration: int = 0
    """... faded linearly to zero at this iteration."""
    freeze_obs_norm: bool = False
    """Keep the observation normalizer as it is (a started actor keeps seeing the inputs it knows)."""
    energy_limit_schedule: tuple = ()
    """(start_w, end_w, from_iteration, to_iteration): the energy threshold moves linearly from
    start to end between the two iterations; () = algo.energy_limit_w throughout."""

    def energy_limit_w(self, iteration: int) -> float:
        if not self.energy_limit_schedule:
            return self.algo.energy_limit_w
        start_w, end_w, first, last = self.energy_limit_schedule
        frac = min(max((iteration - first) / max(last - first, 1e-9), 0.0), 1.0)
        return start_w + frac * (end_w - start_w)

    def bc_weight_at(self, iteration: int) -> float:
        if self.bc_weight <= 0 or iteration >= self.bc_until_iteration:
            return 0.0
        return self.bc_weight * (1.0 - iteration / max(self.bc_until_iteration, 1))

    def reference_scale(self, iteration: int) -> float:
        full, zero = self.reference_fade
        if iteration >= zero:
            return 0.0
        if iteration < full:
            return 1.0
        return (zero - iteration) / max(zero - full, 1e-9)


def config_to_dict(cfg) -> dict:
    return dataclasses.asdict(cfg)


def config_from_dict(d: dict) -> TrainConfig:
    def tuples(x):
        return {k: tuple(tuple(i) if isinstance(i, list) else i for i in v) if isinstance(v, list) else v for k, v in x.items()}

    env = dict(tuples(d["env"]))
    env["randomization"] = Randomization(**tuples(env["randomization"]))
    env["perturbations"] = Perturbations(**env["perturbations"])
    env["noise"] = ObsNoise(**env["noise"])
    env["fall"] = FallCriteria(**env["fall"])
    env["assist"] = C.Assist(**env.get("assist", {}))
    # runs written before the ramp existed switched their robustness terms on at once
    ramp = C.RobustRamp(**d["robust_ramp"]) if "robust_ramp" in d else C.RobustRamp(start_scale=1.0)
    # runs written before the curriculum existed trained without it
    curriculum = C.Curriculum(**d["curriculum"]) if "curriculum" in d else C.Curriculum(enabled=False)
    nested = ("env", "algo", "curriculum", "robust_ramp")
    rest = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items() if k not in nested}
    return TrainConfig(env=EnvConfig(**env), algo=AlgoConfig(**tuples(d["algo"])), curriculum=curriculum,
                       robust_ramp=ramp, **rest)


def _save_atomic(obj, path: Path) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def make_policy(cfg: TrainConfig, num_obs: int, num_critic_obs: int) -> ActorCritic:
    a = cfg.algo
    return ActorCritic(num_obs, num_critic_obs, spec.ACTIONS, a.actor_hidden, a.critic_hidden, a.init_std, a.learn_std,
                       num_cost_critics=1 if a.cost_critic else 0)


class Trainer:
    """Rollout collection, updates, logging and checkpoints for one run."""

    CSV_FIELDS = ("iteration", "env_steps", "wall_s", "steps_per_s", "reward_per_step", "episode_reward",
                  "episode_length_s", "energy_cost_w", "mirror_cost", "lambda_energy", "lambda_mirror",
                  "energy_limit_w", "bc_weight", "actor_frozen", "curriculum_weight", "assist_scale",
                  "reference_scale", "robust_scale", "gate_open", "speed_ratio", "time_between_falls_s", "fall_rate",
                  "approx_kl", "clip_fraction", "explained_variance", "entropy", "learning_rate", "loss_value", "action_std")

    def __init__(self, cfg: TrainConfig, out: Path, resume: bool = False):
        self.cfg, self.out = cfg, Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        torch.manual_seed(cfg.seed)
        self.generator = torch.Generator().manual_seed(cfg.seed)
        self.env = BruceVecEnv(cfg.env, seed=cfg.seed)
        self.policy = make_policy(cfg, self.env.num_obs, self.env.num_critic_obs)
        self.learner = ConstrainedPPO(self.policy, cfg.algo, spec.mirror_obs, spec.mirror_action)
        self.iteration, self.env_steps, self.wall_s = 0, 0, 0.0
        self.weight = cfg.curriculum.start_weight if cfg.curriculum.enabled else None
        """The curriculum weight w the next iteration trains with (None: no curriculum)."""
        self.robust_scale = cfg.robust_ramp.start_scale if robustness_on(cfg.env) else None
        """Scale of randomization, noise and pushes the next iteration trains with (None: all off)."""
        if self.robust_scale is not None:
            self.env.robust_scale = self.robust_scale
        self.trained_scales = self.scales()
        """(assist, reference) scales of the last iteration trained (recorded in checkpoints)."""
        n = self.env.num_envs
        self.ep_return, self.ep_length = np.zeros(n), np.zeros(n, dtype=np.int64)
        self.obs, self.critic_obs = self.env.reset()
        self.bc_reference = None
        if cfg.init_from:
            self.bc_reference = self._start_from(Path(cfg.init_from), fresh=not resume)
        if resume:
            self._load_resume(self.out / "resume.pt")
        (self.out / "config.json").write_text(json.dumps(config_to_dict(cfg), indent=1))
        self.writer = None
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(str(self.out / "tb"))
        except Exception:  # tensorboard is optional
            pass

    def _start_from(self, path: Path, fresh: bool):
        """Load the starting actor (fresh run) and return a frozen copy of it for the BC term."""
        start, start_cfg = load_checkpoint(path)
        if start.obs_norm.mean.shape != self.policy.obs_norm.mean.shape:
            raise CheckpointError(f"--init-from {path}: its policy reads {start.obs_norm.mean.shape[0]} observations "
                                  f"({start_cfg['env']['obs_frames']} frames), this run {self.env.num_obs} "
                                  f"({self.cfg.env.obs_frames} frames); use --obs-frames {start_cfg['env']['obs_frames']}")
        if tuple(start_cfg["algo"]["actor_hidden"]) != tuple(self.cfg.algo.actor_hidden):
            raise CheckpointError(f"--init-from {path}: actor layers {start_cfg['algo']['actor_hidden']} differ from "
                                  f"this run's {list(self.cfg.algo.actor_hidden)}; use --actor-hidden "
                                  + " ".join(map(str, start_cfg["algo"]["actor_hidden"])))
        if fresh:
            self.policy.actor.load_state_dict(start.actor.state_dict())
            self.policy.obs_norm.load_state_dict(start.obs_norm.state_dict())
            if self.cfg.keep_start_std:
                with torch.no_grad():
                    self.policy.log_std.copy_(start.log_std)
        reference = copy.deepcopy(start).eval()
        for p in reference.parameters():
            p.requires_grad_(False)
        return reference.action_mean

    # ------------------------------------------------------------------ one iteration
    def collect(self):
        cfg, env, pol = self.cfg, self.env, self.policy
        t_steps, n = cfg.steps_per_env, env.num_envs
        obs_buf = torch.zeros(t_steps, n, env.num_obs)
        cobs_buf = torch.zeros(t_steps, n, env.num_critic_obs)
        act_buf = torch.zeros(t_steps, n, spec.ACTIONS)
        logp_buf, val_buf, rew_buf, cost_buf, done_buf = (torch.zeros(t_steps, n) for _ in range(5))
        cval_buf = torch.zeros(t_steps, n)
        finished_len, finished_ret, falls, terms_sum = [], [], 0, {}
        vx_sum = command_vx_sum = 0.0
        for t in range(t_steps):
            obs_t = torch.from_numpy(self.obs)
            cobs_t = torch.from_numpy(self.critic_obs)
            with torch.no_grad():
                if not cfg.freeze_obs_norm:
                    pol.obs_norm.update(obs_t)
                pol.critic_norm.update(cobs_t)
                dist = pol.distribution(obs_t)
                actions = dist.mean + dist.stddev * torch.randn(dist.mean.shape, generator=self.generator)
                logp = dist.log_prob(actions).sum(-1)
                values = pol.value(cobs_t)
                if len(pol.cost_critics):
                    cval_buf[t] = pol.cost_values(cobs_t)[0]
            self.obs, self.critic_obs, reward, energy, fallen, timed_out, info = env.step(actions.numpy())
            reward = torch.from_numpy(reward)
            self.ep_return += reward.numpy()
            self.ep_length += 1
            done = fallen | timed_out
            finished_len.extend(self.ep_length[done] * cfg.env.policy_dt_s)
            finished_ret.extend(self.ep_return[done])
            vx_sum += info["vx_mps"]
            command_vx_sum += info["command_vx_mps"]
            self.ep_return[done], self.ep_length[done] = 0.0, 0
            falls += int(fallen.sum())
            # time-out bootstrapping: the episode did not end, the clock did
            reward = reward + cfg.algo.gamma * values * torch.from_numpy(timed_out.astype(np.float32))
            obs_buf[t], cobs_buf[t], act_buf[t] = obs_t, cobs_t, actions
            logp_buf[t], val_buf[t], rew_buf[t] = logp, values, reward
            cost_buf[t] = torch.from_numpy(energy.astype(np.float32))
            done_buf[t] = torch.from_numpy(done.astype(np.float32))
            for k, v in info["terms"].items():
                terms_sum[k] = terms_sum.get(k, 0.0) + v / t_steps
        with torch.no_grad():
            last_values = pol.value(torch.from_numpy(self.critic_obs))
            last_cost_values = pol.cost_values(torch.from_numpy(self.critic_obs))[0] if len(pol.cost_critics) else torch.zeros(n)
        a = cfg.algo
        adv, ret = gae(rew_buf, val_buf, done_buf, last_values, a.gamma, a.lam)
        if a.cost_critic:
            cadv, cret = gae(cost_buf, cval_buf, done_buf, last_cost_values, a.cost_gamma, a.cost_lam)
        else:  # Monte Carlo cost returns (paper), truncated at the rollout's end
            cadv, cret = gae(cost_buf, torch.zeros_like(cost_buf), done_buf, torch.zeros(n), a.cost_gamma, 1.0)
        flat = lambda x: x.reshape(t_steps * n, *x.shape[2:])
        batch = Batch(flat(obs_buf), flat(cobs_buf), flat(act_buf), flat(logp_buf), flat(val_buf), flat(ret), flat(adv),
                      flat(cadv), flat(cval_buf) if a.cost_critic else None, flat(cret) if a.cost_critic else None)
        stats = dict(energy_cost_w=float(cost_buf.mean()), reward_per_step=float(rew_buf.mean()),
                     fall_rate=falls / (t_steps * n), episode_length_s=float(np.mean(finished_len)) if finished_len else math.nan,
                     episode_reward=float(np.mean(finished_ret)) if finished_ret else math.nan)
        dt = cfg.env.policy_dt_s
        gate = C.GateStats(robot_time_s=t_steps * n * dt, falls=falls, run_time_s=(self.iteration + 1) * t_steps * dt,
                           contact_number=terms_sum.get("foot_contact_number", math.nan),
                           speed_ratio=vx_sum / command_vx_sum if command_vx_sum > 0 else math.inf)
        return batch, stats, terms_sum, gate

    def mirror_cost(self, obs: torch.Tensor) -> float:
        k = min(self.cfg.mirror_samples, obs.shape[0])
        i = torch.randperm(obs.shape[0], generator=self.generator)[:k]
        with torch.no_grad():
            mean = self.policy.action_mean(obs[i])
            mirrored = spec.mirror_action(self.policy.action_mean(spec.mirror_obs(obs[i])))
            return float(((mean - mirrored) ** 2).sum(-1).mean())

    def scales(self) -> tuple[float, float]:
        """(assist, reference) scales for the next iteration."""
        if self.weight is None:
            return 0.0, self.cfg.reference_scale(self.iteration)
        return C.assist_scale(self.weight), C.reference_scale(self.weight)

    def step(self) -> dict:
        start = time.perf_counter()
        self.trained_scales = self.env.assist_scale, self.env.reference_scale = self.scales()
        self.env.robust_scale = 1.0 if self.robust_scale is None else self.robust_scale
        weight = self.weight
        batch, stats, terms, gate = self.collect()
        gate_open = C.gate_open(gate, self.cfg.curriculum)
        if self.weight is not None:
            self.weight = C.next_weight(self.weight, gate, self.cfg.curriculum)
        if self.robust_scale is not None and not weight:  # ramps only once the wheels are off
            self.robust_scale = C.next_robust_scale(self.robust_scale, gate, self.cfg.robust_ramp)
        mirror = self.mirror_cost(batch.obs)
        self.learner.energy_limit_w = self.cfg.energy_limit_w(self.iteration)
        frozen = self.iteration < self.cfg.critic_warmup_iterations
        if self.cfg.init_from and self.iteration == self.cfg.critic_warmup_iterations:
            self.learner.restart_actor(self.cfg.actor_start_lr)
        ramping = (self.robust_scale is not None and self.env.robust_scale < 1.0
                   and self.cfg.robust_ramp.hold_multipliers)
        self.learner.multipliers_hold = ramping or (self.cfg.multipliers_after_curriculum and self.weight is not None
                                                    and weight > 0)
        bc_weight = self.cfg.bc_weight_at(self.iteration)
        learn = self.learner.update(batch, stats["energy_cost_w"], mirror, generator=self.generator, actor_frozen=frozen,
                                    bc_reference=self.bc_reference, bc_weight=bc_weight)
        elapsed = time.perf_counter() - start
        steps = self.cfg.steps_per_env * self.env.num_envs
        self.iteration += 1
        self.env_steps += steps
        self.wall_s += elapsed
        row = dict(iteration=self.iteration, env_steps=self.env_steps, wall_s=self.wall_s, steps_per_s=steps / elapsed,
                   mirror_cost=mirror, energy_limit_w=self.learner.energy_limit_w, bc_weight=bc_weight,
                   actor_frozen=float(frozen), curriculum_weight=math.nan if weight is None else weight,
                   assist_scale=self.env.assist_scale, reference_scale=self.env.reference_scale,
                   robust_scale=math.nan if self.robust_scale is None else self.env.robust_scale,
                   gate_open=float(gate_open), speed_ratio=gate.speed_ratio,
                   time_between_falls_s=gate.time_between_falls_s,
                   action_std=float(self.policy.log_std.detach().exp().mean()), **stats,
                   **{k: v for k, v in learn.items() if k != "crpo_target"})
        self._log(row, terms)
        return row

    # ------------------------------------------------------------------ logging and checkpoints
    def _log(self, row: dict, terms: dict) -> None:
        path = self.out / "progress.csv"
        record = {**row, **{f"reward/{k}": v for k, v in terms.items()}}
        fields = list(self.CSV_FIELDS) + [f"reward/{k}" for k in sorted(terms)]
        if path.exists():
            with open(path, newline="") as fh:
                header = next(csv.reader(fh), [])
            if set(fields) - set(header):  # e.g. a resumed run with another reward set: widen the file
                with open(path, newline="") as fh:
                    old = list(csv.DictReader(fh))
                header += [f for f in fields if f not in header]
                with open(path, "w", newline="") as fh:
                    w = csv.DictWriter(fh, fieldnames=header)
                    w.writeheader()
                    w.writerows(old)
            fields = header
        with open(path, "a", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=fields, extrasaction="ignore")
            if fh.tell() == 0:
                w.writeheader()
            w.writerow(record)
        if self.writer is not None:
            for k, v in row.items():
                if isinstance(v, (int, float)) and math.isfinite(v):
                    self.writer.add_scalar(f"train/{k}", v, self.iteration)
            for k, v in terms.items():
                self.writer.add_scalar(f"reward/{k}", v, self.iteration)

    def save(self) -> None:
        cfg_dict = config_to_dict(self.cfg)
        actor_only = {k: v for k, v in self.policy.state_dict().items() if k.startswith(("actor.", "log_std", "obs_norm."))}
        assist, reference = self.trained_scales
        _save_atomic({"format": "bruce-eco-policy-v1", "config": cfg_dict, "policy": actor_only,
                      "assist_scale": assist, "reference_scale": reference,
                      "robust_scale": self.env.robust_scale if self.robust_scale is not None else 0.0,
                      "iteration": self.iteration, "env_steps": self.env_steps, "wall_s": self.wall_s},
                     self.out / "checkpoint.pt")
        snapshots = self.out / "snapshots"
        snapshots.mkdir(exist_ok=True)
        shutil.copyfile(self.out / "checkpoint.pt", snapshots / f"it{self.iteration:05d}.pt")
        _save_atomic({"policy": self.policy.state_dict(), "learner": self.learner.state_dict(),
                      "iteration": self.iteration, "env_steps": self.env_steps, "wall_s": self.wall_s,
                      "curriculum_weight": self.weight, "trained_scales": self.trained_scales,
                      "robust_scale": self.robust_scale,
                      "env": self.env.get_state(), "obs": self.obs, "critic_obs": self.critic_obs,
                      "ep_return": self.ep_return, "ep_length": self.ep_length,
                      "torch_rng": torch.get_rng_state(), "generator": self.generator.get_state()},
                     self.out / "resume.pt")

    def record_phase(self, changes: dict) -> None:
        """Append a phase change (settings changed at --resume) to phases.json."""
        path = self.out / "phases.json"
        phases = json.loads(path.read_text()) if path.exists() else []
        phases.append({"iteration": self.iteration, "env_steps": self.env_steps, "wall_s": self.wall_s, **changes})
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(phases, indent=1))
        os.replace(tmp, path)

    def _load_resume(self, path: Path) -> None:
        if not path.exists():
            raise FileNotFoundError(f"{path} not found: nothing to resume (train without --resume first)")
        state = torch.load(path, weights_only=False)
        self.policy.load_state_dict(state["policy"])
        self.learner.load_state_dict(state["learner"])
        self.iteration, self.env_steps, self.wall_s = state["iteration"], state["env_steps"], state["wall_s"]
        if self.weight is not None:
            self.weight = state.get("curriculum_weight", self.weight)
        self.trained_scales = tuple(state.get("trained_scales", self.trained_scales))
        if self.robust_scale is not None and state.get("robust_scale") is not None:
            self.robust_scale = state["robust_scale"]
        self.env.set_state(state["env"])
        self.obs, self.critic_obs = state["obs"], state["critic_obs"]
        self.ep_return, self.ep_length = state["ep_return"], state["ep_length"]
        torch.set_rng_state(state["torch_rng"])
        self.generator.set_state(state["generator"])
        # drop progress rows written after the checkpoint, so the CSV continues seamlessly
        csv_path = self.out / "progress.csv"
        if csv_path.exists():
            lines = csv_path.read_text().splitlines(keepends=True)
            keep = [lines[0]] + [ln for ln in lines[1:] if int(ln.split(",", 1)[0]) <= self.iteration]
            csv_path.write_text("".join(keep))

    def train(self, progress: bool = True) -> None:
        bar = tqdm(total=self.cfg.iterations, initial=self.iteration, desc=f"train {self.cfg.algo.algo}",
                   unit="it", disable=not progress)
        try:
            while self.iteration < self.cfg.iterations:
                row = self.step()
                bar.update()
                bar.set_postfix(w=f"{row['curriculum_weight']:.2f}", len_s=f"{row['episode_length_s']:.1f}",
                                vx=f"{row['speed_ratio']:.2f}", rew=f"{row['reward_per_step']:.3f}",
                                power=f"{row['energy_cost_w']:.2f}W", lam=f"{row['lambda_energy']:.3f}",
                                sps=f"{row['steps_per_s']:.0f}")
                if self.iteration % self.cfg.save_every == 0:
                    self.save()
        finally:
            self.save()
            bar.close()
            if self.writer is not None:
                self.writer.close()
            self.env.close()


def energy_threshold_j_for(speed_mps: float) -> float:
    """The paper's thresholds: 60, 70, 80 J per 24 s at 0.10, 0.15, 0.20 m/s (linear between)."""
    return 60.0 + (speed_mps - 0.10) * 200.0


DEFAULT_SPEED_RANGE = (0.05, 0.35)
DEFAULT_ENERGY_COEF = 0.001


def robustness_on(env: EnvConfig) -> bool:
    return (env.randomization.needs_model_copies or env.perturbations != Perturbations.off()
            or env.noise != ObsNoise.off())


def robust_env(env: EnvConfig, robust: bool) -> EnvConfig:
    """The paper's domain randomization, observation noise and training pushes on (or all off)."""
    if robust:
        return dataclasses.replace(env, randomization=Randomization(), perturbations=Perturbations(), noise=ObsNoise())
    return dataclasses.replace(env, randomization=Randomization.off(), perturbations=Perturbations.off(),
                               noise=ObsNoise.off())


def energy_schedule_w(schedule_j, episode_s: float) -> tuple:
    """--energy-schedule START_J,END_J,FROM,TO as TrainConfig.energy_limit_schedule (W); () if not given."""
    if schedule_j is None:
        return ()
    start_j, end_j, first, last = schedule_j
    return start_j / episode_s, end_j / episode_s, int(first), int(last)


def build_config(args) -> TrainConfig:
    lo, hi = (args.speed, args.speed) if args.speed is not None else (args.speed_range or DEFAULT_SPEED_RANGE)
    threshold_j = args.energy_threshold if args.energy_threshold is not None else energy_threshold_j_for(0.5 * (lo + hi))
    episode_s = given_fields(args).get("env.episode_length_s", EnvConfig.episode_length_s)
    coef = DEFAULT_ENERGY_COEF if args.energy_coef is None else args.energy_coef
    overrides = (("energy", -coef),) if args.algo == "ppo" and coef else ()
    env = robust_env(EnvConfig(
        num_envs=args.num_envs, physics_dt_s=args.physics_dt, command_vx_mps=(lo, hi), command_vy_mps=args.vy_range,
        command_yaw_radps=args.yaw_rate_range, reward_set=args.reward_set, reward_scales_override=overrides,
        episode_length_s=episode_s, nthread=args.threads, obs_frames=args.obs_frames,
        residual_margin_rad=args.residual_margin,
        assist=C.Assist(args.assist_kp, args.assist_kd, args.assist_velocity_gain),
    ), args.robust)
    init_std = AlgoConfig.init_std if args.init_std is None else args.init_std
    algo = AlgoConfig(algo=args.algo, energy_limit_w=threshold_j / episode_s, learning_rate=args.learning_rate,
                      init_std=init_std, lambda_lr=args.lambda_lr, actor_hidden=tuple(args.actor_hidden),
                      critic_hidden=tuple(args.critic_hidden), cost_critic=args.cost_critic)
    start_weight = args.start_weight if args.start_weight is not None else (0.0 if args.init_from else
                                                                           C.Curriculum.start_weight)
    curriculum = dataclasses.replace(C.Curriculum(enabled=not args.no_curriculum, start_weight=start_weight),
                                     **flag_overrides(args, GATE_FLAGS))
    schedule = energy_schedule_w(args.energy_schedule, episode_s)
    return TrainConfig(env=env, algo=algo, iterations=args.iterations, steps_per_env=args.steps_per_env, seed=args.seed,
                       save_every=args.save_every, reference_fade=tuple(args.reference_fade), curriculum=curriculum,
                       init_from=str(Path(args.init_from).resolve()) if args.init_from else "",
                       critic_warmup_iterations=args.critic_warmup, bc_weight=args.bc_weight,
                       bc_until_iteration=args.bc_until, freeze_obs_norm=bool(args.init_from),
                       keep_start_std=bool(args.init_from) and args.init_std is None,
                       energy_limit_schedule=schedule, robust_ramp=C.RobustRamp(**flag_overrides(args, RAMP_FLAGS)))


GATE_FLAGS = {  # flag: (Curriculum field, help)
    "fade_step": ("step", "decrease of w per iteration that passes the gate"),
    "gate_fall_s": ("min_time_between_falls_s", "gate: minimum mean time between falls [s]"),
    "gate_contact": ("min_contact_number", "gate: minimum foot-contact-number term"),
    "gate_speed_ratio": ("min_speed_ratio", "gate: minimum mean forward speed / mean commanded speed"),
}
RAMP_FLAGS = {  # flag: (RobustRamp field, help)
    "robust_start": ("start_scale", "robustness scale r when the --robust phase begins (1 = all at once)"),
    "robust_step": ("step", "increase of r per iteration that passes the robustness gate"),
    "robust_gate_fall_s": ("min_time_between_falls_s", "robustness gate: minimum mean time between falls [s]"),
    "robust_gate_speed_ratio": ("min_speed_ratio", "robustness gate: minimum mean forward speed / mean commanded speed"),
    "robust_backoff_s": ("backoff_below_s", "r drops by the step after an iteration whose time between falls is below this [s] (0: never)"),
}


def add_override_flags(p: argparse.ArgumentParser, flags: dict, defaults) -> None:
    """Optional float flags that override fields of a config dataclass (None = keep its value);
    they apply to a fresh run and, as a recorded phase change, at --resume."""
    for flag, (field, what) in flags.items():
        p.add_argument("--" + flag.replace("_", "-"), type=float, default=None,
                       help=f"{what} (default {getattr(defaults, field):g}; also at --resume)")


def flag_overrides(args, flags: dict) -> dict:
    """Config fields given on the command line, by field name."""
    return {field: getattr(args, flag) for flag, (field, _) in flags.items() if getattr(args, flag) is not None}


def _numbers(count: int):
    def parse(text: str) -> tuple:
        try:
            parts = tuple(float(x) for x in text.split(","))
        except ValueError:
            parts = ()
        if len(parts) != count or not all(math.isfinite(v) for v in parts):
            raise argparse.ArgumentTypeError(f"expected {count} comma-separated finite numbers, got {text!r}")
        return parts
    return parse


_pair = _numbers(2)


SET_BY_FLAGS = (
    "iterations", "steps_per_env", "seed", "save_every", "reference_fade", "init_from", "keep_start_std",
    "critic_warmup_iterations", "bc_weight", "bc_until_iteration", "freeze_obs_norm", "energy_limit_schedule",
    "env.num_envs", "env.physics_dt_s", "env.obs_frames", "env.reward_set", "env.nthread", "env.residual_margin_rad",
    "env.command_vx_mps", "env.command_vy_mps", "env.command_yaw_radps", "env.reward_scales_override",
    "env.assist.kp_nm_per_rad", "env.assist.kd_nms_per_rad", "env.assist.velocity_gain_per_s",
    "algo.algo", "algo.learning_rate", "algo.lambda_lr", "algo.init_std", "algo.actor_hidden", "algo.critic_hidden",
    "algo.cost_critic", "algo.energy_limit_w", "curriculum.enabled", "curriculum.start_weight",
    *(f"curriculum.{field}" for field, _ in GATE_FLAGS.values()), *(f"robust_ramp.{field}" for field, _ in RAMP_FLAGS.values()),
)
"""Fields that a flag above the generated ones sets (they are not generated twice)."""


def make_parser() -> argparse.ArgumentParser:
    """The training command line (its defaults are the recipe; see build_config)."""
    p = argparse.ArgumentParser(prog="python -m controllers.eco_policy.train", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--algo", choices=ALGORITHMS, default="eco")
    p.add_argument("--speed", type=float, default=None, help="one commanded forward speed [m/s] instead of a range")
    p.add_argument("--speed-range", type=_pair, default=None,
                   help=f"lo,hi [m/s]: vx sampled per episode, one command-conditioned policy (default "
                        f"{DEFAULT_SPEED_RANGE[0]},{DEFAULT_SPEED_RANGE[1]}: above 0.1 m/s standing still earns much "
                        f"less tracking reward than walking); with --resume: a new range from here on")
    p.add_argument("--vy-range", type=_pair, default=EnvConfig.command_vy_mps, help="lo,hi [m/s]: lateral command range")
    p.add_argument("--yaw-rate-range", type=_pair, default=EnvConfig.command_yaw_radps,
                   help="lo,hi [rad/s]: turning command range")
    p.add_argument("--energy-threshold", type=float, default=None,
                   help="energy budget b1 in J per 24 s episode (default 60/70/80 J at 0.10/0.15/0.20 m/s); "
                        "the constraint is on the mean power: b1 / 24 s (60 J = 2.5 W)")
    p.add_argument("--energy-coef", type=float, default=None,
                   help=f"PPO baseline: energy penalty mu_e (reward -mu_e * W; default {DEFAULT_ENERGY_COEF:g}; "
                        "also at --resume, a recorded phase change)")
    p.add_argument("--num-envs", type=int, default=EnvConfig.num_envs,
                   help="parallel environments")
    p.add_argument("--steps-per-env", type=int, default=TrainConfig.steps_per_env,
                   help="policy steps per environment per iteration")
    p.add_argument("--iterations", type=int, default=TrainConfig.iterations, help="total iterations (also when resuming)")
    p.add_argument("--seed", type=int, default=TrainConfig.seed, help="seed of environments, initialization and sampling")
    p.add_argument("--physics-dt", type=float, default=EnvConfig.physics_dt_s, help="physics step [s] (1 ms in the paper)")
    algo = AlgoConfig()
    p.add_argument("--learning-rate", type=float, default=algo.learning_rate, help="Adam learning rate")
    p.add_argument("--lambda-lr", type=float, default=algo.lambda_lr,
                   help="Adam learning rate of ECO's Lagrange multipliers")
    p.add_argument("--init-std", type=float, default=None,
                   help=f"initial action std (default {algo.init_std:g}; with --init-from: the starting policy's own)")
    p.add_argument("--actor-hidden", type=int, nargs="+", default=list(algo.actor_hidden),
                   help="actor hidden layer sizes")
    p.add_argument("--critic-hidden", type=int, nargs="+", default=list(algo.critic_hidden),
                   help="critic hidden layer sizes")
    p.add_argument("--cost-critic", action="store_true", help="learn a cost value function instead of Monte Carlo")
    p.add_argument("--reward-set", default=EnvConfig.reward_set, choices=("paper", "authors"),
                   help="the ECO authors' (Humanoid-Gym style, with low-speed and hard-tracking terms) or the paper's "
                        "table; with the paper's, assisted robots learned to step in place")
    p.add_argument("--obs-frames", type=int, default=EnvConfig.obs_frames, help="stacked policy frames (paper: 15)")
    p.add_argument("--no-curriculum", action="store_true",
                   help="no training wheels: no assist, reference only by --reference-fade")
    p.add_argument("--start-weight", type=float, default=None,
                   help=f"curriculum weight w at the start: assist = clip(w-1,0,1), reference = clip(w,0,1) "
                        f"(default {C.Curriculum.start_weight:g}, 0 with --init-from)")
    add_override_flags(p, GATE_FLAGS, C.Curriculum())
    p.add_argument("--assist-kp", type=float, default=C.Assist.kp_nm_per_rad, help="assist torque stiffness [Nm/rad] at full assist")
    p.add_argument("--assist-kd", type=float, default=C.Assist.kd_nms_per_rad, help="assist torque damping [Nms/rad] at full assist")
    p.add_argument("--assist-velocity-gain", type=float, default=C.Assist.velocity_gain_per_s,
                   help="assist force mass * gain * (commanded - base velocity) [1/s] at full assist (0: off)")
    p.add_argument("--residual-margin", type=float, default=EnvConfig.residual_margin_rad,
                   help="residual bound margin [rad] on the reference's joints while the reference is on")
    p.add_argument("--reference-fade", type=_pair, default=TrainConfig.reference_fade,
                   help="with --no-curriculum: reference at full weight until iteration A, faded to zero at B (0,0: off)")
    p.add_argument("--init-from", default=None,
                   help="start the actor (and its observation normalizer, then frozen) from this checkpoint.pt")
    p.add_argument("--critic-warmup", type=int, default=TrainConfig.critic_warmup_iterations,
                   help="with --init-from: first iterations in which only the critic learns")
    p.add_argument("--bc-weight", type=float, default=TrainConfig.bc_weight,
                   help="with --init-from: weight of ||mu(s) - mu_start(s)||^2, faded to 0 by --bc-until")
    p.add_argument("--bc-until", type=int, default=TrainConfig.bc_until_iteration, help="iteration at which the behaviour-cloning term is gone")
    p.add_argument("--energy-schedule", type=_numbers(4), default=None,
                   help="START_J,END_J,FROM,TO: the energy threshold (J per 24 s) moves linearly from START_J at "
                        "iteration FROM to END_J at iteration TO (overrides --energy-threshold)")
    p.add_argument("--robust", action="store_true",
                   help="the paper's domain randomization, observation noise and training pushes (the final phase; "
                        "with --resume: switched on from here on)")
    add_override_flags(p, RAMP_FLAGS, C.RobustRamp())
    p.add_argument("--save-every", type=int, default=TrainConfig.save_every,
                   help="checkpoint, resume state and snapshot every this many iterations")
    p.add_argument("--out", default=None, help="run folder (default runs/<algo>-<timestamp>)")
    p.add_argument("--resume", default=None, help="continue the run in this folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (one line per save instead)")
    p.add_argument("--threads", type=int, default=EnvConfig.nthread, help="CPU threads for physics and for torch")
    add_config_flags(p, TrainConfig(), skip=SET_BY_FLAGS)
    return p


def main(argv=None) -> int:
    args = make_parser().parse_args(argv)
    torch.set_num_threads(args.threads)

    fields = given_fields(args)
    if args.resume:
        if fields:
            print(f"error: --{next(iter(fields)).replace('_', '-')}: configuration fields are fixed at --resume "
                  "(the phase flags --speed-range, --robust, --energy-* and the gate flags can change)", file=sys.stderr)
            return 2
        out = Path(args.resume)
        if not (out / "config.json").exists():
            print(f"error: {out}/config.json not found: --resume needs a run folder written by train", file=sys.stderr)
            return 2
        cfg = config_from_dict(json.loads((out / "config.json").read_text()))
        env = dataclasses.replace(cfg.env, nthread=args.threads)
        changes = {}
        ramp = cfg.robust_ramp
        if args.robust and not robustness_on(cfg.env):
            env, changes["robust"], ramp = robust_env(env, True), True, C.RobustRamp()
        ramp_changes = {k: v for k, v in flag_overrides(args, RAMP_FLAGS).items() if getattr(ramp, k) != v}
        if ramp_changes or changes.get("robust"):
            ramp = dataclasses.replace(ramp, **ramp_changes)
            changes["robust_ramp"] = dataclasses.asdict(ramp)
        if args.speed_range is not None and tuple(args.speed_range) != tuple(cfg.env.command_vx_mps):
            env, changes["command_vx_mps"] = dataclasses.replace(env, command_vx_mps=tuple(args.speed_range)), args.speed_range
        if args.energy_coef is not None and cfg.algo.algo == "ppo":
            scales = dict(env.reward_scales_override)
            if scales.get("energy") != -args.energy_coef:
                scales["energy"] = -args.energy_coef
                env, changes["energy_coef"] = dataclasses.replace(env, reward_scales_override=tuple(scales.items())), \
                    args.energy_coef
        algo, schedule = cfg.algo, cfg.energy_limit_schedule
        if args.energy_threshold is not None:
            algo = dataclasses.replace(algo, energy_limit_w=args.energy_threshold / env.episode_length_s)
            changes["energy_limit_w"] = algo.energy_limit_w
        if args.energy_schedule is not None:
            schedule = energy_schedule_w(args.energy_schedule, env.episode_length_s)
            changes["energy_limit_schedule"] = schedule
        gates = {k: v for k, v in flag_overrides(args, GATE_FLAGS).items() if getattr(cfg.curriculum, k) != v}
        if gates:
            changes.update(gates)
        cfg = dataclasses.replace(cfg, iterations=args.iterations, env=env, robust_ramp=ramp, algo=algo,
                                  energy_limit_schedule=schedule,
                                  curriculum=dataclasses.replace(cfg.curriculum, **gates))
        trainer = Trainer(cfg, out, resume=True)
        if changes:
            trainer.record_phase(changes)
    else:
        if args.num_envs < 1 or args.iterations < 1 or args.steps_per_env < 1:
            print("error: --num-envs, --iterations and --steps-per-env must be at least 1", file=sys.stderr)
            return 2
        speeds = (args.speed,) if args.speed is not None else (args.speed_range or DEFAULT_SPEED_RANGE)
        if not all(math.isfinite(v) and 0.0 <= v <= 1.0 for v in speeds) or speeds[0] > speeds[-1]:
            print(f"error: commanded speed {speeds} m/s must be finite, within 0..1 m/s and lo <= hi", file=sys.stderr)
            return 2
        out = Path(args.out or f"runs/{args.algo}-{time.strftime('%Y%m%d-%H%M%S')}")
        if not out.parent.exists():
            print(f"error: --out {out}: parent folder {out.parent} does not exist; create it first", file=sys.stderr)
            return 2
        try:
            cfg = replace_fields(build_config(args), fields)
        except (TypeError, ValueError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        try:
            trainer = Trainer(cfg, out)
        except CheckpointError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    if trainer.writer is not None:
        print(f"TensorBoard: tensorboard --logdir {out / 'tb'}", flush=True)
    trainer.train(progress=not args.no_progress)
    print(f"saved {out}/checkpoint.pt after {trainer.iteration} iterations, {trainer.env_steps} env steps, "
          f"{trainer.wall_s / 60:.1f} min")
    return 0


if __name__ == "__main__":
    sys.exit(main())
