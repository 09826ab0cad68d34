"""The paper's domain randomization, training pushes and observation noise, and their scaling by
the robustness ramp (scale 1: the paper's ranges, 0: the nominal model, no noise, no pushes)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from sim.physics import PAPER_NOISE_1SIGMA


@dataclass(frozen=True)
class Randomization:
    """The paper's domain randomization table; each term can be switched off (None)."""

    payload_kg: tuple | None = (-0.5, 0.5)
    """Mass added to the base (kg)."""
    com_shift_m: tuple | None = (-0.05, 0.05)
    """Shift of the base's centre of mass along x and y (m)."""
    floor_friction: tuple | None = (0.1, 2.0)
    """Sliding friction coefficient of the floor."""
    restitution: tuple | None = (0.0, 0.5)
    """MuJoCo has soft contacts: modelled as contact damping ratio 1 - restitution."""
    motor_strength: tuple | None = (0.9, 1.1)
    """Factor on the leg motors' torque."""
    joint_friction_nm: tuple | None = (0.02, 0.05)
    """The paper's "joint friction [0.02, 0.05]", read as friction loss in Nm."""
    armature_add: tuple | None = (0.0, 0.01)
    """Armature added to the leg joints (kg m^2)."""
    action_delay_s: tuple | None = (0.0, 0.01)
    """Delay of a new joint target (s), in whole physics steps."""
    kp_factor: tuple | None = (0.9, 1.1)
    """Factor on the PD stiffness."""
    kd_factor: tuple | None = (0.9, 1.1)
    """Factor on the PD damping."""
    init_euler_rad: float = 0.1
    """Initial roll / pitch / yaw drawn from +-this (rad)."""
    slope_deg: tuple | None = None
    """Terrain: pitch of the floor plane per episode (deg; positive rises along +x; not in the paper)."""
    side_slope_deg: tuple | None = None
    """Terrain: roll of the floor plane per episode (deg; positive rises along +y; not in the paper)."""
    init_base_velocity_mps: float = 0.0
    """Initial horizontal base velocity drawn from +-this per axis (m/s; not in the paper): starts from
    standing that already drift, so that the first step is trained in every direction."""

    @staticmethod
    def off() -> "Randomization":
        return Randomization(None, None, None, None, None, None, None, None, None, None, 0.0)

    @property
    def needs_model_copies(self) -> bool:
        return any(v is not None for v in (self.payload_kg, self.com_shift_m, self.floor_friction, self.restitution,
                                           self.motor_strength, self.joint_friction_nm, self.armature_add,
                                           self.kp_factor, self.kd_factor, self.slope_deg, self.side_slope_deg))

    @property
    def has_terrain(self) -> bool:
        return self.slope_deg is not None or self.side_slope_deg is not None


@dataclass(frozen=True)
class Perturbations:
    """Training pushes (paper): forces every 2 s for 0.001 s up to 100 N per axis;
    base velocity impulses every 4 s up to 0.2 m/s and 0.4 rad/s."""

    push_interval_s: float | None = 2.0
    """Time between pushes (s); none: no pushes."""
    push_force_n: float = 100.0
    """Largest push force per horizontal axis (N)."""
    push_torque_nm: float = 0.0
    """Largest push torque per axis (Nm)."""
    push_duration_s: float = 0.001
    """Push duration (s)."""
    impulse_interval_s: float | None = 4.0
    """Time between base velocity impulses (s); none: no impulses."""
    impulse_lin_mps: float = 0.2
    """Largest horizontal velocity change per axis of an impulse (m/s)."""
    impulse_ang_radps: float = 0.4
    """Largest angular velocity change per axis of an impulse (rad/s)."""
    steady_force_n: float = 0.0
    """Largest steady horizontal force on the base per axis (N), drawn for each episode at its start and held
    through it: a wind or a towed load (not in the paper; 0: none). The lean gait fell within 1.3 s of its
    start in a 2 N headwind from t = 0, pitching backwards without a step (docs/training.md)."""
    steady_force_duration_s: float | None = None
    """How long the steady force acts from each episode's start (s): a start against a force, the walk
    after it free; none: the whole episode."""

    @staticmethod
    def off() -> "Perturbations":
        return Perturbations(push_interval_s=None, impulse_interval_s=None)


@dataclass(frozen=True)
class ObsNoise:
    """Gaussian (1 sigma) observation noise (paper's table) and a per-episode roll/pitch bias."""

    q_rad: float = PAPER_NOISE_1SIGMA["q_rad"]
    """Joint angle noise (rad, 1 sigma)."""
    qd_radps: float = PAPER_NOISE_1SIGMA["qd_radps"]
    """Joint velocity noise (rad/s, 1 sigma)."""
    ang_vel_radps: float = PAPER_NOISE_1SIGMA["ang_vel_radps"]
    """Base angular velocity noise (rad/s, 1 sigma)."""
    euler_rad: float = PAPER_NOISE_1SIGMA["euler_rad"]
    """Roll / pitch noise (rad, 1 sigma)."""
    euler_bias_rad: float = 0.1
    """Per-episode roll / pitch bias drawn from +-this (rad)."""

    @staticmethod
    def off() -> "ObsNoise":
        return ObsNoise(0.0, 0.0, 0.0, 0.0, 0.0)


def ramped(bounds: tuple, nominal, scale: float) -> tuple:
    """The range (lo, hi) shrunk towards the nominal value: scale 1 = (lo, hi), 0 = nominal."""
    lo, hi = bounds
    return nominal + scale * (np.asarray(lo) - nominal), nominal + scale * (np.asarray(hi) - nominal)


def scaled_noise(noise: ObsNoise, scale: float) -> ObsNoise:
    return noise if scale == 1.0 else ObsNoise(*(scale * v for v in dataclasses.astuple(noise)))


def scaled_perturbations(pert: Perturbations, scale: float) -> Perturbations:
    if scale == 1.0:
        return pert
    return dataclasses.replace(pert, push_force_n=scale * pert.push_force_n, push_torque_nm=scale * pert.push_torque_nm,
                               impulse_lin_mps=scale * pert.impulse_lin_mps, impulse_ang_radps=scale * pert.impulse_ang_radps,
                               steady_force_n=scale * pert.steady_force_n)
