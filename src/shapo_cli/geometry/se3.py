"""Rigid and similarity transforms as 4x4 matrices ``[R t; 0 1]`` acting on column vectors."""

from __future__ import annotations

import numpy as np


def make_transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """R (3, 3), t (3,) -> (4, 4) float64 ``[R t; 0 1]``."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t, dtype=np.float64).reshape(3)
    return T


def invert_rigid(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid (4, 4) transform, using R^T rather than a general inverse."""
    R, t = T[:3, :3], T[:3, 3]
    return make_transform(R.T, -R.T @ t)


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a (4, 4) transform to points (N, 3) -> (N, 3)."""
    points = np.asarray(points)
    return points @ T[:3, :3].T + T[:3, 3]


def object_to_camera(camera_T_object: np.ndarray, scale: float, points_canonical: np.ndarray) -> np.ndarray:
    """Canonical points (N, 3) (unit bbox diagonal) -> camera frame (N, 3) metres: ``R (scale x) + t``."""
    return transform_points(camera_T_object, scale * np.asarray(points_canonical))


def camera_to_object(camera_T_object: np.ndarray, scale: float, points_camera: np.ndarray) -> np.ndarray:
    """Camera-frame points (N, 3) metres -> canonical frame (N, 3): ``R^T (p - t) / scale``."""
    return transform_points(invert_rigid(camera_T_object), points_camera) / scale


def is_rotation(R: np.ndarray, atol: float = 1e-4) -> bool:
    """True when R (3, 3) is orthonormal with determinant +1 within ``atol``."""
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        return False
    return bool(np.allclose(R @ R.T, np.eye(3), atol=atol) and abs(np.linalg.det(R) - 1.0) < atol)
