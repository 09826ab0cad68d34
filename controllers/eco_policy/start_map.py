"""``python -m controllers.eco_policy.start_map``: which starts from standing under a steady force
a policy survives (controllers.eco_policy.training.start_map)."""

import sys

from controllers.eco_policy.training.start_map import main

if __name__ == "__main__":
    sys.exit(main())
