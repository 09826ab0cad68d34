"""Entry point: ``python -m controllers.eco_policy.imitate --teacher mpc --out runs/student``
(DAgger from the walking MPC; see controllers/eco_policy/training/imitation.py)."""

import sys

from controllers.eco_policy.training.imitation import main

if __name__ == "__main__":
    sys.exit(main())
