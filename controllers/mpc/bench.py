"""Compute time of the model-based stack per 1 kHz control tick, its split and real-time factor.

    python -m controllers.mpc.bench [--controller mpc] [--seconds 3]
    python -m controllers.mpc.bench --controller centroidal_mpc
    python -m controllers.mpc.bench --solvers osqp,proxqp          (compare solvers in one run)

Runs the controller walking at 0.1 m/s through the harness; the footstep (and centroidal) MPC
runs every 20 ms and the whole-body QP every 2 ms, so the per-1-kHz-tick cost is their total
compute time divided by the number of physics ticks. ``--solvers``: the whole-body QP's
solvers for ``mpc``; the centroidal MPC's CasADi plugins for ``centroidal_mpc`` (its
whole-body QP: ``--wbc-solver``); default: the controller's own default. The time split per
simulated second: whole-body QP kinematics / dynamics (Pinocchio), QP build (tasks and
constraints into matrices), QP solve (the solver call, with its data conversion), footstep
plan, centroidal MPC (its set-up and solve), the rest of the controller (Python), physics.
The last line is the real-time factor (simulated seconds per wall-clock second of controller
+ physics, one core) of each solver, all measured in this one run (timings on a shared
machine vary from run to run).
"""

from __future__ import annotations

import argparse
import functools
import time
import warnings

import numpy as np

from controllers.mpc.centroidal import CentroidalConfig, CentroidalMpcController
from controllers.mpc.controller import MpcConfig, MpcController
from sim.harness import EpisodeConfig, VelocityCommand, run_episode

DEFAULT_SOLVERS = "osqp,proxqp"
"""The solvers a comparison usually runs (``--solvers osqp,proxqp``)."""
CONTROLLERS = {"mpc": lambda solver, wbc: MpcController(solver=solver),
               "centroidal_mpc": lambda solver, wbc: CentroidalMpcController(solver=solver, walking=MpcConfig(solver=wbc))}
DEFAULT_SOLVER = {"mpc": MpcConfig.solver, "centroidal_mpc": CentroidalConfig.solver}


class Sections:
    """Wall time per named section; a section entered inside another counts to the outer one."""

    def __init__(self):
        self.seconds: dict[str, float] = {}
        self._depth = 0

    def wrap(self, owner, attr: str, name: str) -> None:
        original = getattr(owner, attr, None)
        if original is None:
            return

        @functools.wraps(original)
        def timed(*args, **kwargs):
            if self._depth:
                return original(*args, **kwargs)
            self._depth += 1
            start = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - start
                self._depth -= 1

        setattr(owner, attr, timed)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(prog="python -m controllers.mpc.bench", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--controller", choices=sorted(CONTROLLERS), default="mpc")
    p.add_argument("--seconds", type=float, default=3.0, help="simulated seconds per solver")
    p.add_argument("--solvers", default=None,
                   help="comma-separated: whole-body QP solvers (mpc) or centroidal MPC CasADi plugins "
                        f"(centroidal_mpc), e.g. {DEFAULT_SOLVERS} (default: the controller's default)")
    p.add_argument("--wbc-solver", default=MpcConfig.solver, help="centroidal_mpc: its whole-body QP's solver")
    args = p.parse_args(argv)
    warnings.filterwarnings("ignore")
    solvers = [x.strip() for x in (args.solvers or DEFAULT_SOLVER[args.controller]).split(",") if x.strip()]
    factors = {}
    for solver in solvers:
        factors[solver] = bench(CONTROLLERS[args.controller](solver, args.wbc_solver), solver, args.seconds)
    print("real-time factor: " + ", ".join(f"{name} {rtf:.2f}" for name, rtf in factors.items()))


def bench(controller, solver: str, seconds: float) -> float:
    ticks = []
    act = controller.act
    sections = Sections()
    qp = controller.qp
    sections.wrap(qp, "update", "pinocchio (WBC kinematics, dynamics)")
    sections.wrap(qp, "build", "QP build")
    sections.wrap(qp, "assemble", "QP build")
    sections.wrap(qp, "solve", "QP solve")
    if getattr(qp, "_in_place", None) is not None:
        sections.wrap(qp._in_place, "solve", "QP solve")
    if hasattr(controller, "centroidal"):
        sections.wrap(controller, "_solve", "centroidal MPC (set-up and solve)")
    sections.wrap(controller.planner, "plan", "footstep plan")

    def timed_act(obs):
        start = time.perf_counter()
        out = act(obs)
        ticks.append(time.perf_counter() - start)
        return out

    controller.act = timed_act
    start = time.perf_counter()
    result = run_episode(controller, EpisodeConfig(duration_s=seconds, command=VelocityCommand.constant(0.1)))
    wall = time.perf_counter() - start
    simulated = len(result.record.t) * 0.001
    per_call = np.array(ticks)
    calls_per_tick = controller.control_period_s / 0.001
    print(f"[{solver}] simulated {simulated:.2f} s, fell={result.fell}, {len(ticks)} controller calls")
    print(f"[{solver}] controller call (footstep MPC amortized + WBC): mean {per_call.mean() * 1e3:.2f} ms, "
          f"p99 {np.percentile(per_call, 99) * 1e3:.2f} ms")
    print(f"[{solver}] per 1 kHz tick: mean {per_call.mean() / calls_per_tick * 1e3:.3f} ms, "
          f"p99 {np.percentile(per_call, 99) / calls_per_tick * 1e3:.3f} ms")
    diag = result.diagnostics
    if "mpc_solves" in diag:
        print(f"[{solver}] centroidal MPC: {diag['mpc_solves']} solves, mean {diag['mpc_solve_ms_mean']:.2f} ms, "
              f"p99 {diag['mpc_solve_ms_p99']:.2f} ms, {diag['mpc_failures']} failed")
    split = dict(sections.seconds)
    split["rest of the controller (Python)"] = per_call.sum() - sum(split.values())
    split["physics and harness"] = wall - per_call.sum()
    print(f"[{solver}] time split, ms per simulated s (share of wall time): " + "; ".join(
        f"{name} {sec / simulated * 1e3:.0f} ({100 * sec / wall:.0f} %)" for name, sec in split.items()))
    return simulated / wall


if __name__ == "__main__":
    main()
