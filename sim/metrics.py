"""Episode metrics: plain functions over arrays, the only metric code in the project.

Every controller's numbers come from :func:`episode_metrics` on the harness record, so
they are comparable. Arrays have time as their first axis; ``dt_s`` is the physics step.

Energy models, all from the same logged leg torque ``tau`` and joint velocity ``qd`` (n, 10):

- ``power_mean_w``: the paper's sum_j |tau_j qd_j| (every joint's work counted positive);
- ``positive_power_w``: sum_j max(tau_j qd_j, 0) (negative work free, nothing paid for it);
- ``electrical_power_w``: sum_m max(tau_m b_dot_m + R / k_t^2 tau_m^2, 0) over BRUCE's ten
  leg motors m (joint torques and speeds through its transmission, :mod:`sim.actuator`), what
  the motors draw with copper losses when no motor gives energy back (no regeneration);
- ``electrical_regen_power_w``: sum_m (tau_m b_dot_m + R / k_t^2 tau_m^2), every motor's
  negative electrical power returned to the bus without loss (full regeneration);
- ``electrical_power_low_w`` / ``_high_w`` and ``electrical_regen_power_low_w`` / ``_high_w``:
  the same at the ends of the winding-resistance band (:data:`sim.actuator.COPPER_LOSS_BAND`;
  the unsuffixed ones use the central :data:`sim.actuator.BEAR_KOALA`).

The two electrical models bound what a battery pays (motors that share a bus trade energy
between them: in between).
"""

from __future__ import annotations

import math

import numpy as np

from sim.actuator import BEAR_KOALA, COPPER_LOSS_BAND, ActuatorElectrics, joint_electrical_power_w, motor_electrical_power_w
from sim.terrain import Terrain
from sim.rotations import yaw

GRAVITY_MPS2 = 9.81
METRICS_VERSION = 3
"""Version of what :func:`episode_metrics` returns; bump it when a metric is added or its
definition changes, so that stored results measured before are measured again.
2: the energy models (positive mechanical, electrical with and without regeneration).
3: electrical power per motor through BRUCE's transmission, and at the ends of the band."""
ELECTRICAL_METRICS = {"electrical_power_w": False, "electrical_regen_power_w": True}
"""The electrical power metrics and whether each counts regeneration; each also at every level of
:data:`sim.actuator.COPPER_LOSS_BAND` (:func:`band_metric`)."""


def band_metric(metric: str, level: str) -> str:
    """Name of an electrical metric at a level of the band: ("electrical_power_w", "low") ->
    "electrical_power_low_w"."""
    if metric not in ELECTRICAL_METRICS or level not in COPPER_LOSS_BAND:
        raise ValueError(f"no band metric for {metric!r} at {level!r}; metrics {tuple(ELECTRICAL_METRICS)}, "
                         f"levels {tuple(COPPER_LOSS_BAND)}")
    return metric.removesuffix("_w") + f"_{level}_w"


def metrics_identity(actuator: ActuatorElectrics = BEAR_KOALA,
                     band: dict[str, ActuatorElectrics] = COPPER_LOSS_BAND) -> dict:
    """What decides the metrics of a record besides the record: their version and the
    actuator constants of the electrical models (central and band)."""
    return {"version": METRICS_VERSION, "actuator": actuator.identity(),
            "band": {level: a.identity() for level, a in band.items()}}


def steady_window(t_s: np.ndarray, warmup_s: float) -> np.ndarray:
    """Boolean mask of the samples after the warm-up."""
    return np.asarray(t_s) >= warmup_s - 1e-9


def yaw_from_quat(quat_wxyz: np.ndarray) -> np.ndarray:
    """Heading angle (rad) of each (w, x, y, z) quaternion, (n, 4) -> (n,)."""
    return yaw(quat_wxyz)


def heading_velocity(linvel_world: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """World-frame base velocity expressed in the heading frame: (n, 3) -> (n, 2) (forward, lateral)."""
    v = np.asarray(linvel_world)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1]], axis=1)


def mean_forward_speed(forward_velocity: np.ndarray) -> float:
    """Mean forward speed (m/s) of the samples given (already windowed)."""
    return float(np.mean(forward_velocity)) if len(forward_velocity) else math.nan


def mean_yaw_rate(yaw: np.ndarray, duration_s: float) -> float:
    """Mean turning rate (rad/s): net change of the unwrapped heading over the duration."""
    yaw = np.unwrap(np.asarray(yaw))
    return float((yaw[-1] - yaw[0]) / duration_s) if len(yaw) > 1 and duration_s > 0 else math.nan


def speed_tracking_error(speed_mean_mps: float, command_mps: float) -> float:
    """Absolute difference between mean achieved and commanded speed (m/s)."""
    return abs(speed_mean_mps - command_mps)


def motor_power(tau: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Instantaneous motor power sum_j |tau_j * qd_j| (W) per sample, (n, j) -> (n,)."""
    return np.abs(np.asarray(tau) * np.asarray(qd)).sum(axis=1)


def mean_motor_power(tau: np.ndarray, qd: np.ndarray) -> float:
    """Mean of sum_j |tau_j qd_j| over the samples (W)."""
    return float(motor_power(tau, qd).mean()) if len(tau) else math.nan


def motor_energy(tau: np.ndarray, qd: np.ndarray, dt_s: float) -> float:
    """Integral of sum_j |tau_j qd_j| dt over the samples (J)."""
    return float(motor_power(tau, qd).sum() * dt_s)


def joint_power(tau: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Signed mechanical power tau_j * qd_j (W) of every joint, (n, j) -> (n, j)."""
    return np.asarray(tau) * np.asarray(qd)


def positive_mechanical_power(tau: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """sum_j max(tau_j qd_j, 0) (W) per sample, (n, j) -> (n,): negative work costs nothing."""
    return np.maximum(joint_power(tau, qd), 0.0).sum(axis=1)


def electrical_power(tau: np.ndarray, qd: np.ndarray, actuator: ActuatorElectrics = BEAR_KOALA, *,
                     regeneration: bool, per_motor: bool = True) -> np.ndarray:
    """Electrical power (W) per sample, (n, 10 leg joints) -> (n,): the sum over BRUCE's ten
    leg motors of ``tau_m b_dot_m + R / k_t^2 tau_m^2`` (mechanical power plus copper loss, the
    joints' torques and speeds through the transmission: :func:`sim.actuator.motor_electrical_power_w`).
    Without regeneration each motor's negative electrical power is lost (clipped at 0 per
    motor); with it, it is returned to the bus, so the sum (and a sample) may be negative.
    ``per_motor=False``: the older model of one actuator per joint (any number of joints)."""
    per = (motor_electrical_power_w if per_motor else joint_electrical_power_w)(tau, qd, actuator)
    return (per if regeneration else np.maximum(per, 0.0)).sum(axis=-1)


def mean_of(power_w: np.ndarray) -> float:
    """Mean of a per-sample power (W); NaN without samples."""
    return float(np.mean(power_w)) if len(power_w) else math.nan


def cumulative_energy(tau: np.ndarray, qd: np.ndarray, dt_s: float) -> np.ndarray:
    """Running motor energy (J) at each sample."""
    return np.cumsum(motor_power(tau, qd)) * dt_s


def body_height_stats(base_z: np.ndarray) -> tuple[float, float]:
    """(mean, std) of the base height (m)."""
    z = np.asarray(base_z)
    return (float(z.mean()), float(z.std())) if len(z) else (math.nan, math.nan)


def cost_of_transport(energy_j: float, mass_kg: float, distance_m: float) -> float:
    """Dimensionless E / (m g d); NaN when the robot did not move forward."""
    if not distance_m > 1e-6:
        return math.nan
    return energy_j / (mass_kg * GRAVITY_MPS2 * distance_m)


def episode_length_s(t_s: np.ndarray, dt_s: float) -> float:
    return float(len(t_s) * dt_s)


def episode_metrics(
    *, t_s, base_pos, base_quat, base_linvel, tau, qd, dt_s: float, mass_kg: float,
    command_vx_mps: float, warmup_s: float, actuator: ActuatorElectrics = BEAR_KOALA,
    band: dict[str, ActuatorElectrics] = COPPER_LOSS_BAND, terrain: Terrain | None = None,
) -> dict:
    """All summary metrics of one episode over the window after ``warmup_s`` (the energy
    models of the module docstring with the constants of ``actuator``, and the electrical ones
    also with those of each level of ``band``). On a ``terrain``,
    speeds are along its surface and the body height is above the ground under the base."""
    win = steady_window(t_s, warmup_s)
    yaw = yaw_from_quat(base_quat[win])
    v_heading = heading_velocity(base_linvel[win], yaw)
    height = base_pos[win, 2]
    if terrain is not None and not terrain.is_flat:
        v_heading = v_heading.copy()
        v_heading[:, 0] *= terrain.surface_factor(yaw)
        height = height - terrain.height_m(base_pos[win, 0], base_pos[win, 1])
    speed = mean_forward_speed(v_heading[:, 0])
    energy = motor_energy(tau[win], qd[win], dt_s)
    height_mean, height_std = body_height_stats(height)
    electrical = {band_metric(metric, level) if level else metric:
                  mean_of(electrical_power(tau[win], qd[win], constants, regeneration=regeneration))
                  for level, constants in ((None, actuator), *band.items()) for metric, regeneration in ELECTRICAL_METRICS.items()}
    distance = speed * win.sum() * dt_s if win.any() else math.nan
    return dict(
        duration_s=episode_length_s(t_s, dt_s),
        measured_s=float(win.sum() * dt_s),
        speed_mean_mps=speed,
        lateral_speed_mean_mps=mean_forward_speed(v_heading[:, 1]),
        yaw_rate_mean_radps=mean_yaw_rate(yaw, (win.sum() - 1) * dt_s),
        speed_error_mps=speed_tracking_error(speed, command_vx_mps),
        power_mean_w=mean_motor_power(tau[win], qd[win]),
        positive_power_w=mean_of(positive_mechanical_power(tau[win], qd[win])),
        **electrical,
        energy_j=energy,
        body_height_mean_m=height_mean,
        body_height_std_m=height_std,
        cost_of_transport=cost_of_transport(energy, mass_kg, distance),
    )


def metrics_of(result, warmup_s: float) -> dict:
    """:func:`episode_metrics` of a :class:`sim.harness.EpisodeResult`."""
    rec = result.record
    return episode_metrics(
        t_s=rec.t, base_pos=rec.base_pos, base_quat=rec.base_quat, base_linvel=rec.base_linvel,
        tau=rec.tau, qd=rec.qd_leg, dt_s=result.config.timestep_s, mass_kg=result.total_mass_kg,
        command_vx_mps=float(rec.command[0, 0]) if len(rec.command) else math.nan, warmup_s=warmup_s,
        terrain=result.config.physics.terrain,
    )
