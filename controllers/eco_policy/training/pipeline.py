"""The whole recipe in one run: walk -> track -> energy -> robust, each phase entered by a gate.

1. **walk**: from scratch with the training wheels (the curriculum of ``curriculum.py``), the
   recipe's 1024 x 24 rollout, wide speed commands and a slack energy threshold (a binding
   threshold on a fresh ~30 W gait collapsed it to standing). Ends once the wheels have been off
   for ``walk_hold_iterations`` and the robots fall less than once per ``min_time_between_falls_s``.
2. **track**: the walker-start rollout (102 x 240, GAE lambda 1), the commands of the energy
   phase and the gait-cycle speed term: ends when the speed is on the command.
3. **energy**: at nominal physics, ECO's threshold moves from the gait's own training energy
   (measured at the phase's start: no cliff) to ``energy_threshold_j``, with the PID multiplier,
   in ``energy_ramp_iterations`` steps, each taken only while the energy is within
   ``energy_tolerance`` of the threshold and the fall gate holds; PPO's penalty is
   ``ppo_energy_coef``. Ends once the threshold is final and the energy within ``energy_tolerance``
   of it (PPO: after the ramp's iterations). Energy comes before
   robustness: under the randomization at r = 0.4-0.5 the descent did not move from 11-12 W
   (eco/v0.30) in 130 iterations, and a gait trained robust first sat at 35 W; at nominal physics
   the same rule took eco/v0.30 from 9.2 W to 2.5 W in 170 iterations (eco/v0.40).
4. **robust**: domain randomization, observation noise, pushes and velocity impulses and sloped
   floors (``terrain_slope_deg``), ramped by the gated robustness ramp up to
   ``robust_max_scale``, with the energy constraint in force throughout (the multipliers move
   during the ramp). Runs up to the settle phase (to the end of the run without one).
5. **settle**: the last ``settle_iterations`` of the run, the robust phase's settings with the action
   std bounded by ``settle_max_std`` and ECO's threshold stepping on down towards
   ``settle_energy_threshold_j`` by the hold rule: what the constraint and the speed term measure
   comes closer to the mean action that the deployed controller takes. Optionally the gate goes on
   raising the pushes and impulses past the paper's (``settle_perturbation_max_scale``) while the speed
   stays below ``settle_max_speed_ratio`` x the command, and the policy's steps may shrink over its second
   half (``settle_final_desired_kl``) and the payload and motor-strength ranges may widen
   (``settle_payload_kg``, ``settle_motor_strength``); all off by default.

Every phase change is appended to phases.json (phase, reason, iteration, what was measured) and
the exact resume state at the change is kept in snapshots/PHASE-itNNNNN/;
config.json is the current phase's configuration, so ``--resume`` continues the phase it was
in and the phases after it.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
from pathlib import Path

import numpy as np
from tqdm import tqdm

from controllers.eco_policy.training.config import GATE_WINDOW, Pipeline, WalkerStart, robust_env, time_between_falls_s
from controllers.eco_policy.training.curves import read_progress
from controllers.eco_policy.training.trainer import Trainer

PHASES = ("walk", "track", "energy", "robust", "settle")
"""The phases in their order (Pipeline: their gates and settings; settle only with settle_iterations > 0)."""


def last_phase(p: Pipeline) -> str:
    return "settle" if p.settle_iterations > 0 else "robust"


def phase_limit(phase: str, first: int, iterations: int, p: Pipeline) -> float:
    """The iteration at which ``phase``, begun at ``first``, ends at the latest (robust: where settle begins)."""
    if phase == "robust" and p.settle_iterations > 0:
        return iterations - p.settle_iterations
    return first + p.max_iterations(phase)


def recent_time_between_falls_s(rows: list[dict], policy_dt_s: float) -> float:
    return time_between_falls_s([r["fall_rate"] for r in rows[-GATE_WINDOW:]], policy_dt_s)


def gate_passed(phase: str, rows: list[dict], p: Pipeline, policy_dt_s: float, constrained: bool = True,
                final_limit_w: float | None = None) -> bool:
    """The phase's own gate over its rows so far (one progress row per iteration); ``constrained``:
    the energy is a constraint with a threshold (ECO), not a penalty (PPO), whose ramp is over once
    the threshold has reached ``final_limit_w`` (W, needed for that case)."""
    steady = recent_time_between_falls_s(rows, policy_dt_s) >= p.min_time_between_falls_s
    if phase == "walk":
        k = p.walk_hold_iterations
        return len(rows) >= k and all(not r["curriculum_weight"] > 0 for r in rows[-k:]) and steady
    if phase == "track":
        ratio = float(np.mean([r["speed_ratio"] for r in rows[-GATE_WINDOW:]])) if rows else math.nan
        return len(rows) >= p.track_min_iterations and abs(ratio - 1.0) <= p.track_speed_tolerance and steady
    if phase == "energy":
        if len(rows) < p.energy_ramp_iterations or not steady:
            return False
        if not constrained:
            return True
        if final_limit_w is None:
            raise ValueError("the constrained energy gate needs final_limit_w")
        if rows[-1]["energy_limit_w"] > final_limit_w + 1e-9:
            return False
        energy = float(np.mean([r["energy_cost_w"] for r in rows[-GATE_WINDOW:]]))
        return energy <= (1.0 + p.energy_tolerance) * rows[-1]["energy_limit_w"]
    return False


def next_phase_config(cfg, phase: str, rows: list[dict]):
    """The configuration of ``phase`` following the one whose rows are given."""
    p, env, algo = cfg.pipeline, cfg.env, cfg.algo
    if phase == "track":
        scales = dict(env.reward_scales_override, tracking_mean_vel=p.tracking_mean_vel_scale)
        env = dataclasses.replace(env, num_envs=p.walker_num_envs, command_vx_mps=tuple(p.speed_range_mps),
                                  reward_scales_override=tuple(scales.items()))
        algo = dataclasses.replace(algo, lam=WalkerStart.lam, standardize_cost_advantages=True)
        return dataclasses.replace(cfg, env=env, algo=algo, steps_per_env=p.walker_steps_per_env)
    if phase == "energy":
        if algo.algo == "ppo":
            scales = dict(env.reward_scales_override, energy=-p.ppo_energy_coef)
            return dataclasses.replace(cfg, env=dataclasses.replace(env, reward_scales_override=tuple(scales.items())))
        episode_s, first = env.episode_length_s, int(rows[-1]["iteration"]) if rows else 0
        end_w = p.energy_threshold_j / episode_s
        start_w = max(float(np.mean([r["energy_cost_w"] for r in rows[-GATE_WINDOW:]])) if rows else end_w, end_w)
        algo = dataclasses.replace(algo, multiplier_rule="pid", energy_limit_w=end_w, lambda_max=p.lambda_max)
        return dataclasses.replace(cfg, algo=algo, energy_limit_hold_tolerance=p.energy_tolerance,
                                   energy_limit_schedule=(start_w, end_w, first, first + p.energy_ramp_iterations))
    if phase == "robust":
        env = robust_env(env, True)
        slope = (-p.terrain_slope_deg / p.robust_max_scale, p.terrain_slope_deg / p.robust_max_scale) \
            if p.terrain_slope_deg else None  # the ramp scales ranges by r: +-terrain_slope_deg at r_max
        env = dataclasses.replace(env, perturbations=dataclasses.replace(
            env.perturbations, push_force_n=p.push_force_n, push_duration_s=p.push_duration_s),
            randomization=dataclasses.replace(env.randomization, slope_deg=slope, side_slope_deg=slope))
        ramp = dataclasses.replace(cfg.robust_ramp, start_scale=0.0, step=p.robust_step, max_scale=p.robust_max_scale,
                                   perturbation_max_scale=p.perturbation_max_scale, hold_multipliers=False)
        return dataclasses.replace(cfg, env=env, robust_ramp=ramp)
    if phase == "settle":
        algo = dataclasses.replace(algo, max_std=p.settle_max_std)
        ramp = cfg.robust_ramp  # settle never loosens the robust phase's ramp
        ramp = dataclasses.replace(ramp, perturbation_max_scale=max(ramp.perturbation_max_scale, p.settle_perturbation_max_scale),
                                   max_speed_ratio=min(ramp.max_speed_ratio, p.settle_max_speed_ratio))
        first, cfg = int(rows[-1]["iteration"]) if rows else 0, dataclasses.replace(cfg, robust_ramp=ramp)
        wider = {k: tuple(float(x) for x in v) for k, v in (("payload_kg", p.settle_payload_kg), ("motor_strength", p.settle_motor_strength))
                 if v is not None}
        if wider:
            env = dataclasses.replace(env, randomization=dataclasses.replace(env.randomization, **wider))
            cfg = dataclasses.replace(cfg, env=env)
        if p.settle_final_desired_kl > 0:
            cfg = dataclasses.replace(cfg, desired_kl_schedule=(algo.desired_kl, p.settle_final_desired_kl,
                                                                first + p.settle_iterations // 2, first + p.settle_iterations))
        end_w = p.settle_energy_threshold_j / env.episode_length_s
        if algo.algo == "ppo" or end_w >= algo.energy_limit_w:
            return dataclasses.replace(cfg, algo=algo)
        return dataclasses.replace(cfg, algo=dataclasses.replace(algo, energy_limit_w=end_w),
                                   energy_limit_schedule=(algo.energy_limit_w, end_w, first, first + p.settle_iterations // 2))
    raise ValueError(f"unknown phase {phase!r}")


def current_phase(out: Path) -> tuple[str, int]:
    """(phase, first iteration) of the run's current phase, from phases.json."""
    path = Path(out) / "phases.json"
    entries = [e for e in (json.loads(path.read_text()) if path.exists() else []) if "phase" in e]
    return (entries[-1]["phase"], int(entries[-1]["iteration"])) if entries else ("walk", 0)


def phase_rows(out: Path, first_iteration: int) -> list[dict]:
    progress = read_progress(Path(out))
    n = len(progress.get("iteration", []))
    rows = [{k: v[i] for k, v in progress.items()} for i in range(n)]
    return [r for r in rows if r["iteration"] > first_iteration]


def keep_phase_start(out: Path, phase: str, iteration: int) -> None:
    """Copy the exact resume state at a phase's start to snapshots/PHASE-itNNNNN/, so that another
    setting of that phase can be tried from the same state: ``--resume`` that folder (or a copy)."""
    keep = Path(out) / "snapshots" / f"{phase}-it{iteration:05d}"
    keep.mkdir(parents=True, exist_ok=True)
    for name in ("resume.pt", "checkpoint.pt", "config.json", "phases.json", "progress.csv"):
        shutil.copyfile(Path(out) / name, keep / name)


def run(cfg, out: Path, resume: bool, progress: bool = True):
    """Train every phase from the current one on, up to ``cfg.iterations`` in all; returns the last trainer."""
    out = Path(out)
    phase, first = current_phase(out) if resume else ("walk", 0)
    trainer = Trainer(cfg, out, resume=resume)
    if not resume:
        trainer.record_phase({"phase": "walk", "reason": "start"})
    rows = phase_rows(out, first) if resume else []
    bar = tqdm(total=cfg.iterations, initial=trainer.iteration, unit="it", disable=not progress,
               desc=f"{cfg.algo.algo} {phase}")
    try:
        while True:
            limit = phase_limit(phase, first, cfg.iterations, cfg.pipeline)

            def passed() -> bool:
                return gate_passed(phase, rows, cfg.pipeline, trainer.cfg.env.policy_dt_s,
                                   trainer.cfg.algo.algo != "ppo", trainer.cfg.algo.energy_limit_w)

            def stop(row) -> bool:
                rows.append(row)
                return passed() or row["iteration"] >= limit

            trainer.train(progress=progress, stop=stop, bar=bar)
            if trainer.iteration >= cfg.iterations or phase == last_phase(cfg.pipeline):
                return trainer
            reason = "gate" if passed() else "end of the run" if phase == "robust" else "max iterations"
            measured = {"speed_ratio": float(np.mean([r["speed_ratio"] for r in rows[-GATE_WINDOW:]])),
                        "energy_cost_w": float(np.mean([r["energy_cost_w"] for r in rows[-GATE_WINDOW:]])),
                        "time_between_falls_s": recent_time_between_falls_s(rows, trainer.cfg.env.policy_dt_s)}
            phase = PHASES[PHASES.index(phase) + 1]
            cfg = next_phase_config(trainer.cfg, phase, rows)
            first, rows = trainer.iteration, []
            trainer = Trainer(cfg, out, resume=True)
            trainer.record_phase({"phase": phase, "reason": reason, "measured_before": measured})
            keep_phase_start(out, phase, first)
            bar.set_description(f"{cfg.algo.algo} {phase}")
    finally:
        bar.close()
