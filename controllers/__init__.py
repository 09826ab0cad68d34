"""Controllers of the project; ``controllers.registry`` makes them by name."""

import os

# OSQP looks for its CUDA and MKL backends at every solver setup (a failed import each,
# about a third of a millisecond per whole-body QP) unless told which one to use; a
# user's own choice stands.
os.environ.setdefault("OSQP_ALGEBRA_BACKEND", "builtin")
