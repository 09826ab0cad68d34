"""Centroidal (DCM footstep) MPC over the whole-body QP (controller ``mpc`` in controllers.registry)."""
