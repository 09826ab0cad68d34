"""Centroidal (DCM footstep) MPC over the whole-body QP; registers controller ``mpc``."""

from controllers import registry
from controllers.mpc.controller import MpcController

registry.register("mpc", MpcController, overwrite=True)
