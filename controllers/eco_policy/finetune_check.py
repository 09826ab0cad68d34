"""``python -m controllers.eco_policy.finetune_check``: continue a walker and check it improves
(controllers.eco_policy.training.finetune_check)."""

import sys

from controllers.eco_policy.training.finetune_check import main

if __name__ == "__main__":
    sys.exit(main())
