"""Rotations of MuJoCo quaternions (w, x, y, z), vectorized, through SciPy's ``Rotation``.

The one place where the project turns base orientations into angles, tilts and rotated
vectors: the training environment, the deployed policy, the harness, pushes and metrics all
call these. Euler angles are roll, pitch, yaw about the fixed x, y, z axes (R = Rz Ry Rx).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def _rotation(quat_wxyz) -> Rotation:
    return Rotation.from_quat(np.asarray(quat_wxyz, dtype=float), scalar_first=True)


def euler_xyz(quat_wxyz) -> np.ndarray:
    """(..., 4) -> (..., 3) roll, pitch, yaw [rad]."""
    q = np.asarray(quat_wxyz, dtype=float)
    return _rotation(q.reshape(-1, 4)).as_euler("xyz").reshape(*q.shape[:-1], 3)


def quat_from_euler_xyz(rpy) -> np.ndarray:
    """(..., 3) roll, pitch, yaw -> (..., 4) w, x, y, z."""
    rpy = np.asarray(rpy, dtype=float)
    return Rotation.from_euler("xyz", rpy.reshape(-1, 3)).as_quat(scalar_first=True).reshape(*rpy.shape[:-1], 4)


def yaw(quat_wxyz) -> np.ndarray:
    """Heading angle [rad] of (..., 4) quaternions."""
    return euler_xyz(quat_wxyz)[..., 2]


def rotate(quat_wxyz, v) -> np.ndarray:
    """Body-frame vectors (N, 3) into the world by (N, 4) quaternions."""
    return _rotation(quat_wxyz).apply(v)


def rotate_inverse(quat_wxyz, v) -> np.ndarray:
    """World vectors (N, 3) into the body frames of (N, 4) quaternions."""
    return _rotation(quat_wxyz).apply(v, inverse=True)


def to_heading_frame(yaw_rad, v) -> np.ndarray:
    """World vectors (N, 3) into the heading frames (rotated by yaw about the vertical) of N robots."""
    return Rotation.from_euler("z", np.asarray(yaw_rad, dtype=float).reshape(-1, 1)).apply(v, inverse=True)


def from_heading_frame(yaw_rad, v) -> np.ndarray:
    """Heading-frame vectors (N, 3) of N robots into the world."""
    return Rotation.from_euler("z", np.asarray(yaw_rad, dtype=float).reshape(-1, 1)).apply(v)


def compose(quat_a_wxyz, quat_b_wxyz) -> np.ndarray:
    """The rotation a then b in a's frame, R_a R_b, as (..., 4) w, x, y, z (broadcast)."""
    a, b = np.asarray(quat_a_wxyz, dtype=float), np.asarray(quat_b_wxyz, dtype=float)
    shape = np.broadcast_shapes(a.shape, b.shape)
    a, b = np.broadcast_to(a, shape).reshape(-1, 4), np.broadcast_to(b, shape).reshape(-1, 4)
    return (_rotation(a) * _rotation(b)).as_quat(scalar_first=True).reshape(shape)


def cos_tilt(quat_wxyz) -> np.ndarray:
    """Cosine of the angle between the body z axis and the world vertical, (..., 4) -> (...)."""
    q = np.asarray(quat_wxyz, dtype=float)
    return _rotation(q.reshape(-1, 4)).as_matrix()[:, 2, 2].reshape(q.shape[:-1])
