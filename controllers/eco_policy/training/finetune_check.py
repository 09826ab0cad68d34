"""Does continued training keep (and improve) a walker? Continue a checkpoint and compare.

    python -m controllers.eco_policy.finetune_check                     # plain PPO, nominal physics
    python -m controllers.eco_policy.finetune_check --robust            # full randomization (r = 1)
    python -m controllers.eco_policy.finetune_check --algo eco --energy-threshold 60
    python -m controllers.eco_policy.finetune_check --evaluate runs/x   # only read a run's progress.csv

The run continues the committed ``eco/v0.30`` walker (or ``--checkpoint``) at 0.1-0.2 m/s with
the trainer's defaults for a started walker: a critic warm-up, then the actor learns. The
iterations before the actor starts (the last ``--window`` of the warm-up: the start policy
itself) are compared with the last ``--window`` iterations of the run:

- reward per step (the environment's, without the time-out bootstrap) after >= 0.95 x before;
- speed / command after within 0.8-1.25;
- energy after <= 1.3 x before (PPO) or below before (ECO, whose constraint should lower it);
- with ``--robust``: no more falls after than before.

Prints one line per quantity and PASS / FAIL; exits 1 on a failed bar, 2 on bad input.
A run folder that already holds the same configuration is continued, not restarted.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

from controllers.eco_policy.training import cli
from controllers.eco_policy.training.config import config_from_dict, config_to_dict, robustness_on
from controllers.eco_policy.training.config_fields import given_fields, replace_fields
from controllers.eco_policy.training.curves import read_progress

DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[1] / "checkpoints" / "eco" / "v0.30" / "checkpoint.pt"


@dataclass(frozen=True)
class Window:
    """Means over a window of training iterations."""

    first: int
    last: int
    reward_per_step: float
    speed_ratio: float
    energy_w: float
    falls: float
    """Falls counted over the window (fall rate x samples)."""
    explained_variance: float


def window(progress: dict[str, list[float]], first: int, last: int) -> Window:
    """Means of iterations ``first``..``last`` (1-based, inclusive) of a run's progress columns
    (:func:`controllers.eco_policy.training.curves.read_progress`)."""
    its = [int(i) for i in progress.get("iteration", [])]
    sel = [k for k, it in enumerate(its) if first <= it <= last]
    if len(sel) != last - first + 1:
        raise ValueError(f"iterations {first}-{last} are not all in the run ({len(its)} rows)")

    def mean(key):
        return sum(progress[key][k] for k in sel) / len(sel)

    steps = progress["env_steps"]
    falls = sum(progress["fall_rate"][k] * (steps[k] - (steps[k - 1] if k else 0.0)) for k in sel)
    return Window(first, last, mean("reward_per_step"), mean("speed_ratio"), mean("energy_cost_w"), falls,
                  mean("explained_variance"))


def verdict(before: Window, after: Window, algo: str, robust: bool) -> list[tuple[str, bool, str]]:
    """(quantity, passed, text) for each bar of the check."""
    lines = [
        ("reward per step", after.reward_per_step >= 0.95 * before.reward_per_step,
         f"{before.reward_per_step:.4f} -> {after.reward_per_step:.4f} (x{after.reward_per_step / before.reward_per_step:.3f}; bar >= x0.95)"),
        ("speed / command", 0.8 <= after.speed_ratio <= 1.25,
         f"{before.speed_ratio:.3f} -> {after.speed_ratio:.3f} (bar 0.8-1.25)"),
    ]
    if algo == "eco":
        lines.append(("energy [W]", after.energy_w < before.energy_w,
                      f"{before.energy_w:.2f} -> {after.energy_w:.2f} (bar: falls)"))
    else:
        lines.append(("energy [W]", after.energy_w <= 1.3 * before.energy_w,
                      f"{before.energy_w:.2f} -> {after.energy_w:.2f} (x{after.energy_w / before.energy_w:.2f}; bar <= x1.3)"))
    lines.append(("falls", after.falls <= before.falls or not robust,
                  f"{before.falls:.0f} -> {after.falls:.0f}" + (" (bar: no more)" if robust else " (no bar at nominal)")))
    return lines


def report(progress: dict[str, list[float]], warmup: int, size: int, algo: str, robust: bool) -> bool:
    last = int(progress["iteration"][-1]) if progress.get("iteration") else 0
    if warmup < size or last < warmup + size:
        raise ValueError(f"the run needs a critic warm-up of >= {size} iterations and >= {size} after it "
                         f"(warm-up {warmup}, {last} iterations)")
    before, after = window(progress, warmup - size + 1, warmup), window(progress, last - size + 1, last)
    ok = True
    print(f"iterations {before.first}-{before.last} (start policy) -> {after.first}-{after.last}; "
          f"critic explained variance {before.explained_variance:.2f} -> {after.explained_variance:.2f}")
    for name, passed, text in verdict(before, after, algo, robust):
        ok &= passed
        print(f"{'PASS' if passed else 'FAIL'}  {name:16s} {text}")
    return ok


def train_argv(args) -> list[str]:
    """The reproducer's training command (issue: continued training destroyed walkers)."""
    argv = ["--algo", args.algo, "--init-from", str(args.checkpoint), "--speed-range", "0.1,0.2",
            "--robust", "--robust-start", "1" if args.robust else "0", "--robust-step", "0",
            "--robust-backoff-s", "0", "--critic-warmup", str(args.warmup), "--iterations", str(args.iterations),
            "--threads", str(args.threads), "--seed", str(args.seed), "--out", str(args.out)]
    if args.algo == "ppo":
        argv += ["--energy-coef", "0", "--algo.use-mirror", "false"]
    if args.energy_threshold is not None:
        argv += ["--energy-threshold", str(args.energy_threshold)]
    return argv + list(args.extra)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m controllers.eco_policy.finetune_check",
                                description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--algo", choices=("ppo", "eco"), default="ppo",
                   help="ppo: no energy term, no mirror term; eco: both constraints")
    p.add_argument("--energy-threshold", type=float, default=None, help="ECO's energy budget [J per 24 s]")
    p.add_argument("--robust", action="store_true", help="full randomization, noise and pushes (r = 1) instead of nominal")
    p.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT, help="the walker to continue")
    p.add_argument("--iterations", type=int, default=60, help="total iterations, warm-up included")
    p.add_argument("--warmup", type=int, default=30, help="critic warm-up iterations (the actor holds)")
    p.add_argument("--window", type=int, default=10, help="iterations averaged before and after")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1, help="CPU threads")
    p.add_argument("--out", type=Path, default=None, help="run folder (default runs/finetune-check-<algo>[-robust])")
    p.add_argument("--evaluate", type=Path, default=None, help="only evaluate this run folder (any run with a critic warm-up)")
    p.add_argument("extra", nargs="*", help="further training flags after --, e.g. -- --algo.lam 0.95")
    args = p.parse_args(argv)
    try:
        if args.evaluate is None:
            if args.out is None:
                args.out = Path("runs") / f"finetune-check-{args.algo}{'-robust' if args.robust else ''}"
            if not args.checkpoint.exists():
                raise FileNotFoundError(f"--checkpoint {args.checkpoint} not found")
            argv_train = train_argv(args)
            if (args.out / "config.json").exists():
                wanted = config_of(argv_train)
                have = json.loads((args.out / "config.json").read_text())
                have.pop("iterations", None), wanted.pop("iterations", None)
                have["env"].pop("nthread", None), wanted["env"].pop("nthread", None)
                if have != wanted:
                    raise ValueError(f"{args.out} holds a run with other settings; choose another --out or delete it")
                argv_train = ["--resume", str(args.out), "--iterations", str(args.iterations),
                              "--threads", str(args.threads)]
            else:
                args.out.parent.mkdir(parents=True, exist_ok=True)
            rc = cli.main(argv_train)
            if rc:
                return rc
        run = args.out if args.evaluate is None else args.evaluate
        if not (Path(run) / "config.json").exists() or not (Path(run) / "progress.csv").exists():
            raise FileNotFoundError(f"{run}: no config.json and progress.csv, not a training run folder")
        cfg = config_from_dict(json.loads((Path(run) / "config.json").read_text()))
        robust = robustness_on(cfg.env) and cfg.robust_ramp.start_scale >= 1.0
        ok = report(read_progress(run), cfg.critic_warmup_iterations, args.window, cfg.algo.algo, robust)
    except (FileNotFoundError, ValueError, TypeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0 if ok else 1


def config_of(argv: list[str]) -> dict:
    """The configuration (as in config.json) that the training command line ``argv`` makes."""
    args = cli.make_parser().parse_args(argv)
    cfg = replace_fields(cli.build_config(args), given_fields(args))
    return json.loads(json.dumps(config_to_dict(cfg)))


if __name__ == "__main__":
    sys.exit(main())
