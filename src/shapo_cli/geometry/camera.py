"""Pinhole projection and back-projection (OpenCV camera: x right, y down, z forward; metres)."""

from __future__ import annotations

import numpy as np


def backproject(
    depth: np.ndarray, K: np.ndarray, mask: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Depth (H, W) metres, K (3, 3), optional bool mask (H, W) -> points (N, 3) camera frame, pixels (N, 2) (u, v).

    Pixel (u, v) is taken at its centre, the integer coordinate. Pixels with depth <= 0 or not finite are dropped.
    """
    valid = np.isfinite(depth) & (depth > 0)
    if mask is not None:
        valid &= mask.astype(bool)
    v, u = np.nonzero(valid)
    z = depth[v, u].astype(np.float64)
    x = (u - K[0, 2]) * z / K[0, 0]
    y = (v - K[1, 2]) * z / K[1, 1]
    return np.stack([x, y, z], axis=1), np.stack([u, v], axis=1)


def project(points: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Camera-frame points (N, 3) -> pixel coordinates (N, 2) (u, v); points must have z > 0."""
    points = np.asarray(points, dtype=np.float64)
    uvw = points @ K.T
    return uvw[:, :2] / uvw[:, 2:3]


def pixel_rays(K: np.ndarray, width: int, height: int) -> np.ndarray:
    """Unnormalized ray directions (H, W, 3) with z = 1 through every pixel centre (integer coordinates)."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    return np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
