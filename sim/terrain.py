"""Terrain: the floor's shape, one source for the harness, the training environment and the viewer.

A :class:`Terrain` is a height function ``z = h(x, y)`` (world frame, metres):
a tilted plane (pitch along x, roll along y), plus a smooth seeded rough field, plus a
step at a given distance ahead of the start. :func:`apply_terrain` turns the model's
``floor`` geom into it: a rotated plane for a pure slope (exact, as cheap as the flat
floor), a height field sampled from ``h`` otherwise. The floor keeps its name, so its
contact sensors (falls) and friction settings work on every terrain.

Fall tests, body height and speed are measured relative to the terrain: see
:meth:`Terrain.height_m` and :meth:`Terrain.surface_factor`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import mujoco
import numpy as np

HFIELD_NAME = "terrain"
HFIELD_CENTER_X_M = 2.0
"""The height field spans x in [center - half_x, center + half_x]: the walks go along +x."""
HFIELD_HALF_X_M = 4.5
HFIELD_HALF_Y_M = 2.0
HFIELD_CELL_M = 0.01
"""Sample spacing of the height field: a step is a ramp over one cell."""
HFIELD_BASE_M = 0.05
"""Thickness of the height field's solid below its lowest point."""
ROUGH_WAVES = 12
"""Plane waves summed for the rough field (random directions and phases, one wavelength)."""


@dataclass(frozen=True)
class Terrain:
    """The floor's shape (defaults: the flat floor)."""

    slope_deg: float = 0.0
    """Pitch of the floor: positive rises along +x (uphill for a robot walking forwards) [deg]."""
    side_slope_deg: float = 0.0
    """Roll of the floor: positive rises along +y (towards the robot's left) [deg]."""
    roughness_m: float = 0.0
    """Largest |height| of the rough field over the terrain patch [m]."""
    roughness_wavelength_m: float = 0.3
    """Wavelength of the rough field's waves [m]."""
    step_m: float = 0.0
    """Height of a step (negative: a step down) across the whole width [m]."""
    step_distance_m: float = 1.0
    """x of the step's edge, ahead of the start at x = 0 [m]."""
    seed: int = 0
    """Seed of the rough field."""

    def __post_init__(self):
        for name in ("slope_deg", "side_slope_deg"):
            if not abs(getattr(self, name)) < 45.0:
                raise ValueError(f"terrain {name} must be within +-45 deg, got {getattr(self, name)}")
        if self.roughness_m < 0:
            raise ValueError(f"terrain roughness_m must be >= 0, got {self.roughness_m}")
        if not self.roughness_wavelength_m >= 2 * HFIELD_CELL_M:
            raise ValueError(f"terrain roughness_wavelength_m must be >= {2 * HFIELD_CELL_M} m, got {self.roughness_wavelength_m}")
        if not 0 < self.step_distance_m < HFIELD_CENTER_X_M + HFIELD_HALF_X_M:
            raise ValueError(f"terrain step_distance_m must be in (0, {HFIELD_CENTER_X_M + HFIELD_HALF_X_M}) m, got {self.step_distance_m}")

    @property
    def is_flat(self) -> bool:
        return not (self.slope_deg or self.side_slope_deg or self.roughness_m or self.step_m)

    @property
    def needs_height_field(self) -> bool:
        return bool(self.roughness_m or self.step_m)

    @property
    def gradient(self) -> np.ndarray:
        """(dh/dx, dh/dy) of the planar part."""
        return np.array([math.tan(math.radians(self.slope_deg)), math.tan(math.radians(self.side_slope_deg))])

    @cached_property
    def _waves(self) -> tuple[np.ndarray, np.ndarray, float]:
        """Wave vectors (k, 2) [rad/m], phases (k,) and the scale that makes the largest |height|
        over the height-field grid equal roughness_m."""
        rng = np.random.default_rng(self.seed)
        angle = rng.uniform(0.0, 2 * math.pi, ROUGH_WAVES)
        k = 2 * math.pi / self.roughness_wavelength_m * np.stack([np.cos(angle), np.sin(angle)], axis=1)
        phase = rng.uniform(0.0, 2 * math.pi, ROUGH_WAVES)
        x, y = grid_axes()
        peak = max(np.abs(_wave_sum(xi, y[None, :], k, phase)).max() for xi in np.array_split(x[:, None], 8))
        return k, phase, self.roughness_m / peak

    def height_m(self, x, y) -> np.ndarray:
        """Floor height at world (x, y), any matching shapes."""
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        gx, gy = self.gradient
        h = gx * x + gy * y
        if self.roughness_m:
            k, phase, scale = self._waves
            h = h + scale * _wave_sum(x, y, k, phase)
        if self.step_m:
            h = h + np.where(x >= self.step_distance_m, self.step_m, 0.0)
        return h

    def surface_factor(self, heading_yaw: np.ndarray) -> np.ndarray:
        """Distance along the planar floor per horizontal distance walked in the heading
        ``heading_yaw`` (rad): 1 on level ground, 1 / cos(slope) straight up a slope."""
        yaw = np.asarray(heading_yaw, dtype=float)
        gx, gy = self.gradient
        rise = gx * np.cos(yaw) + gy * np.sin(yaw)
        return np.sqrt(1.0 + rise**2)


def _wave_sum(x, y, k, phase) -> np.ndarray:
    return np.cos(x[..., None] * k[:, 0] + y[..., None] * k[:, 1] + phase).sum(axis=-1) / len(phase)


def grid_axes() -> tuple[np.ndarray, np.ndarray]:
    """x (ncol,) and y (nrow,) sample positions of the height field."""
    nx = int(round(2 * HFIELD_HALF_X_M / HFIELD_CELL_M)) + 1
    ny = int(round(2 * HFIELD_HALF_Y_M / HFIELD_CELL_M)) + 1
    return (np.linspace(HFIELD_CENTER_X_M - HFIELD_HALF_X_M, HFIELD_CENTER_X_M + HFIELD_HALF_X_M, nx),
            np.linspace(-HFIELD_HALF_Y_M, HFIELD_HALF_Y_M, ny))


def plane_quat(terrain: Terrain) -> np.ndarray:
    """Orientation (w x y z) of a plane through the origin with the terrain's slopes."""
    gx, gy = terrain.gradient
    normal = np.array([-gx, -gy, 1.0]) / math.sqrt(1 + gx * gx + gy * gy)
    quat = np.zeros(4)
    mujoco.mju_quatZ2Vec(quat, normal)
    return quat


def apply_terrain(spec: mujoco.MjSpec, terrain: Terrain) -> None:
    """Shape the spec's ``floor`` geom as ``terrain`` (before compiling)."""
    if terrain.is_flat:
        return
    floor = spec.geom("floor")
    if floor is None:
        raise KeyError("the model has no geom named 'floor'")
    if not terrain.needs_height_field:
        floor.quat = plane_quat(terrain)
        return
    x, y = grid_axes()
    heights = terrain.height_m(x[None, :], y[:, None])  # (nrow = y, ncol = x), row 0 at -y
    low, high = float(heights.min()), float(heights.max())
    span = max(high - low, 1e-6)
    hfield = spec.add_hfield(name=HFIELD_NAME, nrow=len(y), ncol=len(x),
                             size=[HFIELD_HALF_X_M, HFIELD_HALF_Y_M, span, HFIELD_BASE_M])
    hfield.userdata = ((heights - low) / span).astype(np.float32).ravel().tolist()
    floor.type = mujoco.mjtGeom.mjGEOM_HFIELD
    floor.hfieldname = HFIELD_NAME
    floor.pos = [HFIELD_CENTER_X_M, 0.0, low]
    floor.material = ""
    floor.rgba = [0.55, 0.6, 0.5, 1.0]
