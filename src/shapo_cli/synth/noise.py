"""Sensor noise for synthetic frames: depth (axial noise growing with depth, holes at depth edges, dropout), colour.

The axial model follows Nguyen et al. (3DIMPVT 2012) for structured-light sensors,
sigma_z(z) = 0.0012 + 0.0019 (z - 0.4)^2 metres; edge holes mimic the invalid bands Kinect/RealSense leave at
depth discontinuities (shadowing between projector and camera).
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np


def kinect_depth_noise(
    depth: np.ndarray,
    rng: np.random.Generator,
    edge_threshold: float = 0.03,
    edge_drop: float = 0.7,
    dropout: float = 0.005,
) -> np.ndarray:
    """Noisy copy of depth (H, W) float32 metres (0 = invalid). Ground-truth masks/NOCS are unaffected."""
    z = depth.astype(np.float32)
    valid = z > 0
    sigma = np.float32(0.0012) + np.float32(0.0019) * (z - np.float32(0.4)) ** 2
    noisy = z + rng.standard_normal(size=z.shape, dtype=np.float32) * sigma
    # Depth edges: where the 3x3 neighbourhood spans more than edge_threshold metres (invalid pixels count as
    # far for the maximum and near for the minimum, so hole borders are edges too).
    kernel = np.ones((5, 5), np.uint8)
    span = cv2.dilate(np.where(valid, z, 0), kernel[:3, :3]) - cv2.erode(
        np.where(valid, z, 1e3).astype(np.float32), kernel[:3, :3]
    )
    edges = cv2.dilate((span > edge_threshold).astype(np.uint8), kernel[:3, :3]).astype(bool)
    u = rng.random(size=z.shape, dtype=np.float32)
    holes = (edges & (u < edge_drop)) | (u > 1.0 - dropout)
    noisy[holes | ~valid] = 0.0
    return noisy


@lru_cache(maxsize=8)
def _rounded_gaussian_tables(std: float) -> tuple[np.ndarray, np.ndarray]:
    """Lookup tables (256,) uint8 taking a uniform byte to the positive and negative parts of round(N(0, std)).

    Entry i is the Gaussian's quantile at (i + 0.5) / 256, rounded to an integer level: a byte drawn uniformly
    gives integer noise distributed as a rounded Gaussian (tails cut at 2.9 std).
    """
    from scipy.special import ndtri

    k = np.rint(std * ndtri((np.arange(256) + 0.5) / 256.0))
    return np.clip(k, 0, 255).astype(np.uint8), np.clip(-k, 0, 255).astype(np.uint8)


def color_noise(color: np.ndarray, std: float, rng: np.random.Generator) -> np.ndarray:
    """color (H, W, 3) uint8 plus per-pixel, per-channel sensor noise of ``std`` 8-bit levels, saturated to 0..255.

    Equivalent to ``round(color + N(0, std))`` with the Gaussian drawn by quantile lookup from one random byte per
    value: a tenth of the cost of drawing float Gaussians for a 640x480 frame. ``rng`` advances by the bytes.
    """
    plus, minus = _rounded_gaussian_tables(float(std))
    u = np.frombuffer(rng.bytes(color.size), dtype=np.uint8).reshape(color.shape)
    # At most one of the two parts is non-zero per value, so two saturating steps clip like one addition.
    return cv2.subtract(cv2.add(color, cv2.LUT(u, plus)), cv2.LUT(u, minus))
