"""Everything the code uses by default is installed with the project."""

import qpsolvers

from controllers.mpc import bench
from controllers.wbc.qp import WbcConfig


def test_every_default_solver_is_available():
    defaults = {WbcConfig().solver} | set(bench.DEFAULT_SOLVERS.split(","))
    missing = defaults - set(qpsolvers.available_solvers)
    assert not missing, f"solvers used by default but not installed: {sorted(missing)} (declare them in pyproject.toml)"
