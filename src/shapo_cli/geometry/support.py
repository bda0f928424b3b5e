"""The plane an object stands on, fitted to the depth around its mask, and a box settled onto it.

An object on a table touches it. A refinement that fits only the seen surface cannot tell where a box whose bottom
is hidden (behind a laptop's lid, another bottle, the image border) ends below: with the scale held, the box
follows the seen top and floats. ``settle_box`` grows such a box down onto the plane under it, its top kept.

Frames: camera frame (OpenCV, metres); ``camera_T_object`` (4, 4) rigid, the canonical box centred on the origin
with extents ``size`` (3,) metres; a plane is (n (3,) unit normal, d) with n . X + d = 0 and n pointing out of
the object's side (the table's up).
"""

from __future__ import annotations

import cv2
import numpy as np

from shapo_cli.geometry.boxes import box_corners
from shapo_cli.geometry.camera import backproject
from shapo_cli.geometry.upright import fit_support_plane


def ring_points(
    depth: np.ndarray,
    K: np.ndarray,
    mask: np.ndarray,
    ring: float,
    rng: np.random.Generator,
    max_points: int = 2000,
) -> np.ndarray:
    """Back-projected depth (N, 3) camera frame of a pixel ring around ``mask`` (H, W) bool: the mask dilated by
    ``ring`` times its bounding box's larger side (3 pixels at least), less the mask and pixels without depth;
    at most ``max_points`` of them, drawn by ``rng`` (drawn only when there are more)."""
    v, u = np.nonzero(mask)
    size = max(u.max() - u.min() + 1, v.max() - v.min() + 1)
    ring_px = max(3, int(round(ring * size)))
    k = np.ones((2 * ring_px + 1, 2 * ring_px + 1), np.uint8)
    band = cv2.dilate(mask.astype(np.uint8), k).astype(bool) & ~mask & np.isfinite(depth) & (depth > 0)
    Q, _ = backproject(depth, K, band)
    if len(Q) > max_points:
        Q = Q[rng.choice(len(Q), max_points, replace=False)]
    return Q


def object_support_plane(
    depth: np.ndarray,
    K: np.ndarray,
    mask: np.ndarray,
    camera_T_object: np.ndarray,
    scale: float,
    rng: np.random.Generator,
    *,
    ring: float = 0.5,
    radius: float = 1.5,
    inlier_m: float = 0.005,
    max_tilt_deg: float = 10.0,
    min_inlier_share: float = 0.1,
    hinted: bool = True,
) -> tuple[np.ndarray, float] | None:
    """The plane (n (3,), d) under an object, or None: RANSAC (``fit_support_plane``) on the ``ring_points`` of its
    ``mask`` within ``radius`` times its ``scale`` (bbox diagonal, m) of its centre, kept when its normal lies
    within ``max_tilt_deg`` of the object's up axis ``camera_T_object[:3, 1]`` and at least ``min_inlier_share``
    of the points lie within ``inlier_m`` metres of it. ``hinted``: only such planes are drawn (the table, not
    the laptop lid or the wall beside it, even where those hold more points); else the best plane is drawn and
    then checked. n points along the up axis."""
    if not mask.any():
        return None
    T = np.asarray(camera_T_object, dtype=np.float64)
    centre, up = T[:3, 3], T[:3, 1]
    Q = ring_points(depth, K, mask, ring, rng)
    Q = Q[np.linalg.norm(Q - centre, axis=1) <= radius * scale]  # the table near the object, not the far wall
    fit = (
        fit_support_plane(Q, rng, inlier_m, 64, up, max_tilt_deg)
        if hinted
        else fit_support_plane(Q, rng, inlier_m)
    )
    if fit is None:
        return None
    n, d, share = fit
    if n @ up < 0:  # the table's normal points up, out of the object's side
        n, d = -n, -d
    if share < min_inlier_share or n @ up < np.cos(np.radians(max_tilt_deg)):
        return None
    return n, float(d)


def box_heights(camera_T_object: np.ndarray, size: np.ndarray, plane: tuple[np.ndarray, float]) -> np.ndarray:
    """Heights (8,) metres of a box's corners above ``plane`` (positive on the normal's side)."""
    T = np.asarray(camera_T_object, dtype=np.float64)
    corners = box_corners(size) @ T[:3, :3].T + T[:3, 3]
    n, d = plane
    return corners @ np.asarray(n, dtype=np.float64) + d


def settle_box(
    camera_T_object: np.ndarray,
    size: np.ndarray,
    scale: float,
    plane: tuple[np.ndarray, float],
    tolerance: float,
    max_growth: float,
) -> tuple[np.ndarray, np.ndarray, float, float] | None:
    """A box whose lowest corner floats more than ``tolerance`` metres above ``plane``, grown about its top until
    that corner touches it: the scale and the extents times g = top / (top - bottom) (heights of its highest and
    lowest corners), the centre moved along -n by (g - 1) times the top's height above the centre (half the gap
    for an upright box). Rotation kept.

    Returns (camera_T_object (4, 4), size (3,), scale, gap m), or None where the box touches the plane (within
    ``tolerance``), reaches below it, its top is not above it, or g would exceed ``max_growth``."""
    h = box_heights(camera_T_object, size, plane)
    lo, hi = float(h.min()), float(h.max())
    if lo <= tolerance or hi <= lo:
        return None
    g = hi / (hi - lo)
    if g > max_growth:
        return None
    T = np.array(camera_T_object, dtype=np.float64)
    n = np.asarray(plane[0], dtype=np.float64)
    hc = float(T[:3, 3] @ n + plane[1])
    T[:3, 3] = T[:3, 3] + (hi - hc) * (1.0 - g) * n
    return T, np.asarray(size, dtype=np.float64) * g, float(scale) * g, lo
