"""Depth-sensor noise for synthetic frames: axial noise growing with depth, holes at depth edges, dropout.

The axial model follows Nguyen et al. (3DIMPVT 2012) for structured-light sensors,
sigma_z(z) = 0.0012 + 0.0019 (z - 0.4)^2 metres; edge holes mimic the invalid bands Kinect/RealSense leave at
depth discontinuities (shadowing between projector and camera).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage


def kinect_depth_noise(
    depth: np.ndarray,
    rng: np.random.Generator,
    edge_threshold: float = 0.03,
    edge_drop: float = 0.7,
    dropout: float = 0.005,
) -> np.ndarray:
    """Noisy copy of depth (H, W) float32 metres (0 = invalid). Ground-truth masks/NOCS are unaffected."""
    valid = depth > 0
    z = depth.astype(np.float64)
    sigma = 0.0012 + 0.0019 * (z - 0.4) ** 2
    noisy = z + rng.normal(size=z.shape) * sigma
    # Depth edges: where the 3x3 neighbourhood spans more than edge_threshold metres.
    span = ndimage.maximum_filter(np.where(valid, z, 0), 3) - ndimage.minimum_filter(
        np.where(valid, z, 1e3), 3
    )
    edges = ndimage.binary_dilation(span > edge_threshold, iterations=1)
    holes = (edges & (rng.random(z.shape) < edge_drop)) | (rng.random(z.shape) < dropout)
    noisy[holes | ~valid] = 0.0
    return noisy.astype(np.float32)
