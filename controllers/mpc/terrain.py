"""The ground the MPC walks on, estimated from where its feet have stood.

A plane ``z = c + g . (x, y)`` is fitted (least squares, a weak pull towards level ground)
through the toe and heel points that touched the ground over the last steps, sampled every
``GROUND_SAMPLE_TICKS`` control ticks (a point counts while its contact sensor reads a load:
a foot landing on its heel has its toe still in the air). The walkers use it for the swing
foot's landing height (the plane under the footstep target, not the stance foot's height)
and for the CoM height, held at its standing height above the plane under the CoM. On level
ground the fitted plane is level to a few hundredths of a degree.
"""

from __future__ import annotations

from collections import deque

import numpy as np


class GroundPlane:
    """Plane fit through recent foothold points (world frame)."""

    def __init__(self, samples: int = 60, level_prior: float = 1e-4):
        """``samples``: how many recent contact points the fit uses (about two steps);
        ``level_prior``: ridge weight (m^2 per unit slope^2) that keeps an ill-posed fit near level."""
        self.points: deque = deque(maxlen=samples)
        self.level_prior = level_prior
        self.offset_m, self.gradient = 0.0, np.zeros(2)

    def reset(self, points: np.ndarray) -> None:
        self.points.clear()
        self.add(points)

    def add(self, points: np.ndarray) -> None:
        """Record foothold points (k, 3) and refit."""
        self.points.extend(np.asarray(points, dtype=float).copy())
        p = np.array(self.points)
        centre = p[:, :2].mean(axis=0)
        a = np.c_[np.ones(len(p)), p[:, :2] - centre]
        prior = np.diag([0.0, self.level_prior, self.level_prior])
        c, gx, gy = np.linalg.solve(a.T @ a + prior, a.T @ p[:, 2])
        self.gradient = np.array([gx, gy])
        self.offset_m = c - self.gradient @ centre

    def height_m(self, xy: np.ndarray) -> float:
        return float(self.offset_m + self.gradient @ np.asarray(xy, dtype=float)[:2])


GROUND_SAMPLE_TICKS = 10
"""The walkers add the touching foot points to the fit every this many control ticks."""
