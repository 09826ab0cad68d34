"""Named variants of the model-based walkers for experiments (``package.module:Factory`` in
the comparison, the push sweep and the robustness grid). The oracles are registered by name:
``mpc_oracle`` and ``centroidal_mpc_oracle`` read the simulator's truth instead of estimating it.

Told the floor's friction (by default both assume the model's floor, 1.0, with cones at
mu = 0.5 x 1.0; these set ``MpcConfig.floor_friction``):

    python -m evaluation.robustness --controllers controllers.mpc.variants:mpc_on_0_3,\
controllers.mpc.variants:centroidal_mpc_on_0_3 --vary friction=0.3 --speed 0.15 --runs 2 --duration 12

Energy-aware, a lower-impact swing (``LOW_IMPACT_SWING``: apex 25 mm instead of 35, touchdown
at 0.05 m/s instead of 0.1): measured in ``docs/mpc.md``.

    python -m evaluation.compare --controllers mpc,controllers.mpc.variants:mpc_low_impact --condition nominal
"""

from __future__ import annotations

from dataclasses import replace

from controllers.mpc.centroidal import CentroidalMpcController
from controllers.mpc.controller import MpcConfig, MpcController

LOW_IMPACT_SWING = {"swing_apex_m": 0.025, "touchdown_speed_mps": 0.05}
"""``MpcConfig`` fields of the lower-impact swing."""
LOW_FRICTION_GAIT = {"step_width_m": 0.10, "stand_before_s": 1.0, "stand_com_kp": 15.0, "stand_com_kd": 8.0,
                     "friction_margin": 0.65}
"""``MpcConfig`` fields of a gentler gait for a slippery floor (``docs/mpc.md``): feet 10 cm apart
instead of 15 (the LIPM's lateral CoM acceleration w^2 (c - p) is bounded by the half-width:
5 cm x 25 / s^2 = 1.3 m/s^2, a force ratio of 0.13), a slower weight shift before the first
step, and pyramids at 0.65 of the floor (their corners, mu sqrt 2, still inside its cone)."""


def mpc_oracle(**overrides) -> MpcController:
    """``mpc`` on the simulator's true base state and contacts (``Observation.privileged``), not
    its estimator: the upper bound the estimator is measured against (``docs/mpc.md``)."""
    controller = MpcController(privileged_state=True, **overrides)
    controller.name = "mpc_oracle"
    return controller


def centroidal_mpc_oracle(**overrides) -> CentroidalMpcController:
    """``centroidal_mpc`` on the simulator's true base state and contacts."""
    walking = replace(overrides.pop("walking", MpcConfig()), privileged_state=True)
    controller = CentroidalMpcController(walking=walking, **overrides)
    controller.name = "centroidal_mpc_oracle"
    return controller


def mpc_on_0_3() -> MpcController:
    return MpcController(floor_friction=0.3)


def mpc_gentle_on_0_3() -> MpcController:
    return MpcController(floor_friction=0.3, **LOW_FRICTION_GAIT)


def mpc_on_0_5() -> MpcController:
    return MpcController(floor_friction=0.5)


def centroidal_mpc_on_0_3() -> CentroidalMpcController:
    return CentroidalMpcController(walking=MpcConfig(floor_friction=0.3))


def centroidal_mpc_on_0_5() -> CentroidalMpcController:
    return CentroidalMpcController(walking=MpcConfig(floor_friction=0.5))


def mpc_low_impact() -> MpcController:
    return MpcController(**LOW_IMPACT_SWING)


def centroidal_mpc_low_impact() -> CentroidalMpcController:
    return CentroidalMpcController(walking=replace(MpcConfig(), **LOW_IMPACT_SWING))
