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

import sys

from controllers.eco_policy.training.cli import main

if __name__ == "__main__":
    sys.exit(main())
