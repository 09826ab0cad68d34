"""Where the training time goes: policy steps per second of each layer, on one batch, in one run.

    python -m controllers.eco_policy.bench [--num-envs 1024] [--seconds 5] [--iterations 3]

For 2 ms and 1 ms physics, with every term on (randomization, pushes, observation noise):

- physics ceiling: plain ``mj_step`` of the training model on standing robots in one thread,
  times the cores this process may use, as policy steps (physics steps / substeps);
- the same physics on all cores at once (what the ceiling loses when every core works);
- ``mujoco.rollout`` of the whole batch (the environment's own call, constant controls);
- the environment: ``BruceVecEnv.step`` with the policy's inference;
- the whole training iteration (collection and the ECO update with its mirror cost).

It prints the time split of the timed iterations as the trainer measures it (mujoco.rollout,
the rest of the environment, inference, the update, the rest), the cores that collection and
update kept busy (CPU time of all threads per wall-clock second), and one update of the same
batch in fp32 and in bf16 (``--algo.precision``) with the CPU's bf16 instructions; the last line
reads ``whole loop 2 ms: <N> policy steps/s, ratio <R> of the physics ceiling``.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import os
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np
import torch
from mujoco import rollout

from controllers.eco_policy import spec
from controllers.eco_policy.training.algorithms import ConstrainedPPO
from controllers.eco_policy.training.env import BruceVecEnv
from controllers.eco_policy.training.cli import build_config, make_parser
from controllers.eco_policy.training.trainer import Trainer, make_policy


def _timed(fn, seconds: float) -> float:
    """Calls per second of ``fn`` over at least ``seconds`` (after one warm-up call)."""
    fn()
    calls, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        fn()
        calls += 1
    return calls / (time.perf_counter() - start)


def physics_ceiling(env: BruceVecEnv, seconds: float, cores: int) -> float:
    """Policy steps/s of plain mj_step on a standing robot, times ``cores``."""
    model, data = env.model, mujoco.MjData(env.model)
    mujoco.mj_setState(model, data, env.nominal_state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    data.ctrl[env.index.leg_act] = env.targets[0]
    data.ctrl[env.index.arm_act] = env.arm_ctrl
    per_call = 100
    rate = _timed(lambda: [mujoco.mj_step(model, data) for _ in range(per_call)], seconds) * per_call
    return rate * cores / env.cfg.substeps


def parallel_physics_rate(env: BruceVecEnv, seconds: float, cores: int) -> float:
    """Policy steps/s of physics on all ``cores`` at once: one long trajectory of the standing
    robot per thread in ``mujoco.rollout`` (no Python between steps). Below the ceiling by what
    the machine loses when both cores work (shared caches, memory, clock)."""
    steps = 2000
    ctrl = np.zeros((cores, steps, env.model.nu))
    ctrl[:, :, env.index.leg_act] = env.targets[0]
    ctrl[:, :, env.index.arm_act] = env.arm_ctrl
    state = np.repeat(env.nominal_state[None], cores, axis=0)
    with rollout.Rollout(nthread=cores) as pool:
        datas = [mujoco.MjData(env.model) for _ in range(cores)]
        rate = _timed(lambda: pool.rollout(env.model, datas, state, ctrl, chunk_size=1), seconds)
    return rate * cores * steps / env.cfg.substeps


def rollout_rate(env: BruceVecEnv, seconds: float) -> float:
    ctrl = np.zeros((env.num_envs, env.cfg.substeps, env.model.nu))
    ctrl[:, :, env.index.leg_act] = env.targets[:, None, :]
    ctrl[:, :, env.index.arm_act] = env.arm_ctrl
    state = env.state.copy()
    return _timed(lambda: env._rollout.rollout(env.models, env.datas, state, ctrl), seconds) * env.num_envs


def env_rate(env: BruceVecEnv, policy, seconds: float) -> float:
    """Environment steps/s with the policy's inference, on the batch."""
    obs = {"x": env.reset()[0]}

    def step():
        with torch.no_grad():
            actions = policy.distribution(torch.from_numpy(obs["x"])).sample().numpy()
        obs["x"] = env.step(actions)[0]

    return _timed(step, seconds) * env.num_envs


def bf16_instructions() -> str:
    """The CPU's matrix / vector bf16 support as Linux reports it ("" elsewhere)."""
    try:
        flags = set(Path("/proc/cpuinfo").read_text().split())
    except OSError:
        return ""
    found = [f for f in ("amx_bf16", "avx512_bf16") if f in flags]
    return ", ".join(found) if found else "none (no amx_bf16, no avx512_bf16)"


def core_times() -> dict[str, tuple[int, int]]:
    """(busy, total) clock ticks of each CPU since boot, from /proc/stat ({} elsewhere)."""
    try:
        lines = Path("/proc/stat").read_text().splitlines()
    except OSError:
        return {}
    out = {}
    for line in lines:
        name, *ticks = line.split()
        if name.startswith("cpu") and name != "cpu":
            t = [int(x) for x in ticks]
            out[name] = (sum(t) - t[3] - t[4], sum(t))  # idle and iowait are not busy
    return out


class CoreUse:
    """Busy share of each CPU during the calls of the wrapped functions (the whole machine's, so
    measure on an otherwise idle one)."""

    def __init__(self):
        self.busy, self.total = {}, {}

    def wrap(self, fn):
        def wrapped(*args, **kwargs):
            before = core_times()
            try:
                return fn(*args, **kwargs)
            finally:
                for cpu, (busy, total) in core_times().items():
                    if cpu in before:
                        self.busy[cpu] = self.busy.get(cpu, 0) + busy - before[cpu][0]
                        self.total[cpu] = self.total.get(cpu, 0) + total - before[cpu][1]
        return wrapped

    def shares(self) -> dict[str, float]:
        return {cpu: self.busy[cpu] / max(self.total[cpu], 1) for cpu in sorted(self.busy)}


def update_seconds(trainer: Trainer, batch, precision: str, repeats: int = 2) -> float:
    """Seconds of one update of ``batch`` by a copy of the trainer's learner in ``precision``."""
    algo = dataclasses.replace(trainer.cfg.algo, precision=precision)
    learner = ConstrainedPPO(copy.deepcopy(trainer.policy), algo, spec.mirror_obs, spec.mirror_action)
    learner.update(batch, algo.energy_limit_w, algo.mirror_limit)  # warm-up
    start = time.perf_counter()
    for _ in range(repeats):
        learner.update(batch, algo.energy_limit_w, algo.mirror_limit)
    return (time.perf_counter() - start) / repeats


def bench(physics_dt_s: float, num_envs: int, seconds: float, iterations: int, threads: int,
          precisions: bool = False) -> dict:
    # the trainer's own defaults (the recipe), with every robustness term on at full scale
    args = make_parser().parse_args(["--algo", "eco", "--robust", "--robust-start", "1", "--num-envs", str(num_envs),
                                     "--physics-dt", str(physics_dt_s), "--threads", str(threads),
                                     "--iterations", str(iterations + 1), "--save-every", str(10 ** 9)])
    cfg = build_config(args)
    cfg = dataclasses.replace(cfg, curriculum=dataclasses.replace(cfg.curriculum, enabled=False))  # wheels off
    env_cfg = cfg.env
    cores = len(os.sched_getaffinity(0))
    env = BruceVecEnv(env_cfg, seed=0)
    env.reset()
    policy = make_policy(cfg, env.num_obs, env.num_critic_obs)
    out = {"ceiling": physics_ceiling(env, seconds, cores), "parallel": parallel_physics_rate(env, seconds, cores),
           "rollout": rollout_rate(env, seconds)}
    out["env"] = env_rate(env, policy, seconds)
    env.close()
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(cfg, Path(tmp) / "run")
        trainer.step()  # warm-up
        use = {"collection": CoreUse(), "update": CoreUse()}
        trainer.collect = use["collection"].wrap(trainer.collect)
        trainer.learner.update = use["update"].wrap(trainer.learner.update)
        split, cores = {}, {}
        start = time.perf_counter()
        for _ in range(iterations):
            trainer.step()
            for k, v in trainer.time_split.items():
                split[k] = split.get(k, 0.0) + v / iterations
            for k, v in trainer.cores_busy.items():
                cores[k] = cores.get(k, 0.0) + v / iterations
        per_iteration_s = (time.perf_counter() - start) / iterations
        out["cores_busy"] = cores
        out["core_use"] = {phase: u.shares() for phase, u in use.items()}
        if precisions:
            batch = trainer.collect()[0]
            out["update_by_precision_s"] = {p: update_seconds(trainer, batch, p) for p in ("fp32", "bf16")}
        trainer.env.close()
        if trainer.writer is not None:  # before its folder goes
            trainer.writer.close()
    steps = cfg.steps_per_env * num_envs
    out["loop"] = steps / per_iteration_s
    out["split_s"] = {"physics (mujoco.rollout)": split["physics_s"],
                      "observation, reward, resets": split["env_s"], "inference": split["inference_s"],
                      "update": split["update_s"],
                      "other (advantages, mirror cost, logging)": max(per_iteration_s - sum(split.values()), 0.0),
                      "iteration": per_iteration_s}
    return out


def main(argv=None) -> None:
    p = argparse.ArgumentParser(prog="python -m controllers.eco_policy.bench", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--num-envs", type=int, default=1024, help="environments in the batch")
    p.add_argument("--seconds", type=float, default=5.0, help="measuring time per layer [s]")
    p.add_argument("--iterations", type=int, default=3, help="training iterations timed per physics step")
    p.add_argument("--threads", type=int, default=len(os.sched_getaffinity(0)), help="physics and torch threads")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    results = {}
    for dt in (0.002, 0.001):
        r = results[dt] = bench(dt, args.num_envs, args.seconds, args.iterations, args.threads, precisions=dt == 0.002)
        name = f"{dt * 1000:g} ms"
        print(f"physics {name}, {args.num_envs} envs, {args.threads} threads (policy steps/s):")
        for key, label in (("ceiling", "physics ceiling (mj_step x cores)"),
                           ("parallel", "mj_step on all cores at once"), ("rollout", "mujoco.rollout of the batch"),
                           ("env", "environment + inference"), ("loop", "whole training iteration")):
            print(f"  {label:36s} {r[key]:9.0f}   ratio to ceiling {r[key] / r['ceiling']:.3f}")
        split = r["split_s"]
        total = split["iteration"]
        print("  one iteration: " + ", ".join(f"{k} {v:.2f} s ({100 * v / total:.0f} %)" for k, v in split.items()
                                              if k != "iteration") + f", total {total:.2f} s")
        print("  cores busy: " + ", ".join(f"{k} {v:.2f}" for k, v in r["cores_busy"].items())
              + f" of {len(os.sched_getaffinity(0))}")
        for phase, shares in r["core_use"].items():
            if shares:
                print(f"  use of each CPU during the {phase} (whole machine): "
                      + ", ".join(f"{cpu} {100 * v:.0f} %" for cpu, v in shares.items()))
        if "update_by_precision_s" in r:
            t = r["update_by_precision_s"]
            print(f"  one update of the batch: fp32 {t['fp32']:.2f} s, bf16 {t['bf16']:.2f} s, bf16 / fp32 time "
                  f"{t['bf16'] / t['fp32']:.2f} (CPU bf16 instructions: {bf16_instructions()})")
    r = results[0.002]
    print(f"whole loop 2 ms: {r['loop']:.0f} policy steps/s, ratio {r['loop'] / r['ceiling']:.3f} of the physics ceiling")


if __name__ == "__main__":
    main()
