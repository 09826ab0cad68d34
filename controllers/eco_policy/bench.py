"""``python -m controllers.eco_policy.bench``: where training time goes (controllers.eco_policy.training.bench)."""

import sys

from controllers.eco_policy.training.bench import main

if __name__ == "__main__":
    sys.exit(main())
