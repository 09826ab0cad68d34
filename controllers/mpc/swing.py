"""Swing-foot trajectories of the walking controller: cubic segments in time."""

from __future__ import annotations

import numpy as np


def hermite(p0: float, v0: float, p1: float, v1: float, duration_s: float, t_s: float) -> tuple[float, float, float]:
    """Cubic from (p0, v0) to (p1, v1) over duration_s: position, velocity, acceleration at t_s."""
    T = duration_s
    s = min(max(t_s / T, 0.0), 1.0)
    d, m0, m1 = p1 - p0, v0 * T, v1 * T
    c2, c3 = 3 * d - 2 * m0 - m1, -2 * d + m0 + m1
    p = p0 + m0 * s + c2 * s * s + c3 * s ** 3
    v = (m0 + 2 * c2 * s + 3 * c3 * s * s) / T
    a = (2 * c2 + 6 * c3 * s) / (T * T)
    return p, v, a


def swing_height(z_start: float, z_ground: float, elapsed_s: float, step_time_s: float, apex_m: float,
                 apex_time_s: float, touchdown_depth_m: float, touchdown_speed_mps: float,
                 z_clear=None) -> tuple[float, float, float]:
    """Height (position, velocity, acceleration) of the swing foot: up to ``apex_m`` above the
    ground (above ``z_clear`` if that is higher: e.g. the stance foot's ground on a slope) by
    ``apex_time_s`` (at most 0.8 of the step), then down to ``touchdown_depth_m`` below the
    ground at the step's end, arriving at ``touchdown_speed_mps``; after the step's end it
    keeps descending at that speed (a late touchdown still lands)."""
    z_apex = (z_ground if z_clear is None else np.maximum(z_ground, z_clear)) + apex_m
    z_land = z_ground - touchdown_depth_m
    t_apex = min(apex_time_s, 0.8 * step_time_s)
    if elapsed_s < t_apex:
        return hermite(z_start, 0.0, z_apex, 0.0, t_apex, elapsed_s)
    if elapsed_s < step_time_s:
        return hermite(z_apex, 0.0, z_land, -touchdown_speed_mps, step_time_s - t_apex, elapsed_s - t_apex)
    return z_land - touchdown_speed_mps * (elapsed_s - step_time_s), -touchdown_speed_mps, 0.0
