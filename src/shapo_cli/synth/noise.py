"""Depth-sensor noise for synthetic frames: axial noise growing with depth, holes at depth edges, dropout.

The axial model follows Nguyen et al. (3DIMPVT 2012) for structured-light sensors,
sigma_z(z) = 0.0012 + 0.0019 (z - 0.4)^2 metres; edge holes mimic the invalid bands Kinect/RealSense leave at
depth discontinuities (shadowing between projector and camera).
"""

from __future__ import annotations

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
