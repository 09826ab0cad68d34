"""Harness overhead: physics steps per second through run_episode (stand) vs raw mj_step.

    python -m evaluation.bench [--seconds 10]

Both are measured in this one run on the same model; the last line is their ratio.
"""

from __future__ import annotations

import argparse
import time

import mujoco

from controllers.registry import make
from sim.harness import EpisodeConfig, run_episode
from sim.mujoco_engine import MujocoEngine


def raw_steps_per_s(sim: MujocoEngine, n: int) -> float:
    sim.reset()
    start = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(sim.model, sim.data)
    return n / (time.perf_counter() - start)


def harness_steps_per_s(sim: MujocoEngine, seconds: float) -> float:
    config = EpisodeConfig(duration_s=seconds)
    start = time.perf_counter()
    result = run_episode(make("stand"), config, sim)
    return len(result.record.t) / (time.perf_counter() - start)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(prog="python -m evaluation.bench", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per measurement")
    p.add_argument("--repeats", type=int, default=3, help="best of this many")
    args = p.parse_args(argv)
    sim = MujocoEngine()
    sim.configure(make("stand"))  # same actuation (PD) for the raw loop
    n = int(args.seconds / sim.model.opt.timestep)
    raw = max(raw_steps_per_s(sim, n) for _ in range(args.repeats))
    harness = max(harness_steps_per_s(sim, args.seconds) for _ in range(args.repeats))
    print(f"raw mj_step:        {raw:10.0f} steps/s")
    print(f"harness (stand):    {harness:10.0f} steps/s")
    print(f"ratio harness/raw: {harness / raw:.3f}")


if __name__ == "__main__":
    main()
