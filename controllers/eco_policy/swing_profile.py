"""``python -m controllers.eco_policy.swing_profile``: a policy's foot heights over the gait clock
(controllers.eco_policy.training.swing_profile)."""

import sys

from controllers.eco_policy.training.swing_profile import main

if __name__ == "__main__":
    sys.exit(main())
