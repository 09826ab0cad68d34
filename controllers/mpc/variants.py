"""Named variants of the model-based walkers for experiments (``package.module:Factory`` in
the comparison, the push sweep and the robustness grid).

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


def mpc_on_0_3() -> MpcController:
    return MpcController(floor_friction=0.3)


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
