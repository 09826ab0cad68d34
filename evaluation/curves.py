"""Training curves of one or more runs (progress.csv written by the trainer) as a PNG.

    python -m evaluation.curves runs/eco_v0.10 runs/ppo_v0.10 --out curves.png
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from controllers.eco_policy.training.algorithms import AlgoConfig
from controllers.eco_policy.training.curves import plot_runs


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m evaluation.curves", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("runs", nargs="+", help="run folders containing progress.csv")
    p.add_argument("--out", required=True, help="PNG file")
    p.add_argument("--energy-limit-w", type=float, default=None, help="draw this threshold on the energy panel")
    args = p.parse_args(argv)
    missing = [r for r in args.runs if not (Path(r) / "progress.csv").exists()]
    if missing:
        print(f"error: no progress.csv in {', '.join(missing)}", file=sys.stderr)
        return 2
    limits = {"energy_cost_w": args.energy_limit_w, "mirror_cost": AlgoConfig.mirror_limit} if args.energy_limit_w else {"mirror_cost": AlgoConfig.mirror_limit}
    print(plot_runs([Path(r) for r in args.runs], Path(args.out), limits))
    return 0


if __name__ == "__main__":
    sys.exit(main())
