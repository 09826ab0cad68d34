"""``python -m controllers.eco_policy.train``: the trainer's command line (controllers.eco_policy.training.cli)."""

import sys

from controllers.eco_policy.training.cli import main

if __name__ == "__main__":
    sys.exit(main())
