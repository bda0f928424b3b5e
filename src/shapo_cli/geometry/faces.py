"""An upright box's heading from the flat faces seen in its depth.

Cameras and laptops are built from boxes whose faces lie on their canonical axes: a camera's body and grip face
±x and ±z (its lens barrel's wall is parallel to z), a laptop's base and lid edges face ±x and ±z, and its lid's
normal leans towards +z. Once the up axis is known, the normals of the depth seen on such an object, laid in the
plane perpendicular to the up axis, cluster at four azimuths 90° apart, and the object's heading modulo 90° is where
they cluster. The detector tells the four apart (it is rarely 45° off) but not precisely: on 240 synth test frames
its camera headings had a median error of 9°, 37 of 133 between 10° and 30°; the faces give it to about a degree.

Frames: ``depth_normals`` works in the camera frame (OpenCV); ``face_heading`` takes normals in the object frame of
the current estimate, +y its up axis; azimuths are ``atan2(z, x)`` about +y, radians.
"""

from __future__ import annotations

import numpy as np

#: Defaults measured on 120 validation frames (single-shot cameras after the upright prior; 10°10cm AP 41 -> 84):
#: central differences over 3 pixels each way (1 pixel is too noisy on Kinect-like depth, 5 rounds the edges).
STENCIL_PX = 3
#: Normals within asin(0.5) = 30° of the up axis (top faces, the laptop's keyboard) say nothing about the heading.
MIN_HORIZONTAL = 0.5
#: The four-fold mean's resultant length below which the normals do not cluster (no flat vertical faces seen).
MIN_CONCENTRATION = 0.1
MIN_NORMALS = 20


def depth_normals(depth: np.ndarray, K: np.ndarray, stencil: int = STENCIL_PX) -> np.ndarray:
    """Unit surface normals (H, W, 3) of a depth map (H, W) metres, camera frame, turned to face the camera.

    Central differences over ``stencil`` pixels each way of the back-projected points; NaN where the pixel or any
    of its four neighbours has no depth (<= 0 or not finite) and in the ``stencil``-pixel border.
    """
    if stencil < 1:
        raise ValueError(f"stencil {stencil}: expected >= 1 pixel")
    z = np.asarray(depth, dtype=np.float64)
    H, W = z.shape
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    P = np.stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z], -1)
    valid = np.isfinite(z) & (z > 0)
    P[~valid] = np.nan
    s = stencil
    du = np.full_like(P, np.nan)
    dv = np.full_like(P, np.nan)
    du[:, s:-s] = P[:, 2 * s :] - P[:, : -2 * s]
    dv[s:-s] = P[2 * s :] - P[: -2 * s]
    n = np.cross(du, dv)
    with np.errstate(invalid="ignore", divide="ignore"):
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        n[(n * P).sum(-1) > 0] *= -1.0
    n[~valid] = np.nan
    return n


def face_heading(
    normals: np.ndarray,
    min_horizontal: float = MIN_HORIZONTAL,
    min_concentration: float = MIN_CONCENTRATION,
    min_normals: int = MIN_NORMALS,
) -> tuple[float, float, int] | None:
    """How far the seen faces sit from the canonical axes: (delta radians in (-pi/4, pi/4], concentration, count),
    or None where too few normals lean sideways or they do not cluster.

    ``normals`` (N, 3) are object-frame unit normals (+y up). Those whose horizontal part is at least
    ``min_horizontal`` vote with weight |horizontal|² for their azimuth times four (so ±x and ±z vote alike); delta is
    the mean azimuth modulo 90°. Turning the estimate by ``rotation_about_y(-delta)`` puts the faces on the axes.
    """
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    n = n[np.isfinite(n).all(1)]
    h = np.hypot(n[:, 0], n[:, 2])
    keep = h >= min_horizontal
    if keep.sum() < min_normals:
        return None
    a = np.arctan2(n[keep, 2], n[keep, 0])
    w = h[keep] ** 2
    S, C = float((w * np.sin(4 * a)).sum()), float((w * np.cos(4 * a)).sum())
    concentration = float(np.hypot(S, C) / w.sum())
    if concentration < min_concentration:
        return None
    return float(np.arctan2(S, C) / 4.0), concentration, int(keep.sum())
