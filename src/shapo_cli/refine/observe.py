"""What the camera saw of one object: masked depth points with colours, and free-space samples along the rays.

``observe_object`` turns (depth, colour, intrinsics, instance mask, initial pose) into an ``Observation``:
- surface points (N, 3), camera frame, metres: the mask (eroded by ``mask_erode_px`` so that mixed edge pixels
  and flying points are not matched), valid depth only, outliers farther than ``outlier_radius * scale`` from
  the initial centre dropped (mask bleeding onto the table or a wall behind);
- their colours (N, 3) in [0, 1];
- free-space points (F, 3): on the rays of a ring of pixels around the mask and of the mask itself, up to
  ``free_margin_m`` in front of the measured depth, within the depth range the object can occupy. Nothing of
  the object may be there: the term that stops it from growing into seen-through space, in front of the seen
  surface and beyond its silhouette.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from shapo_cli.geometry.camera import backproject
from shapo_cli.geometry.support import object_support_plane
from shapo_cli.refine.config import RefineConfig


@dataclass(eq=False)
class Observation:
    """points (N, 3) and colors (N, 3) of the object's visible surface; free (F, S, 3) points on free-space rays;
    support (P, S, 3) points on columns just beneath the supporting plane; camera frame, metres.
    ``valid_pixels``: masked pixels with depth (before outlier removal)."""

    points: np.ndarray
    colors: np.ndarray
    free: np.ndarray
    valid_pixels: int
    support: np.ndarray = field(default_factory=lambda: np.zeros((0, 1, 3), np.float32))
    holes: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))


def _erode(mask: np.ndarray, px: int) -> np.ndarray:
    if px <= 0:
        return mask
    k = np.ones((2 * px + 1, 2 * px + 1), np.uint8)
    eroded = cv2.erode(mask.astype(np.uint8), k).astype(bool)
    return eroded if eroded.sum() >= 0.5 * mask.sum() else mask  # thin objects keep their pixels


def observe_object(
    depth: np.ndarray,
    color: np.ndarray,
    K: np.ndarray,
    mask: np.ndarray,
    camera_T_object: np.ndarray,
    scale: float,
    cfg: RefineConfig,
    rng: np.random.Generator,
) -> Observation:
    """depth (H, W) metres, color (H, W, 3) uint8, K (3, 3), mask (H, W) bool, initial pose (4, 4) and scale."""
    mask = np.asarray(mask, dtype=bool)
    depth = np.asarray(depth, dtype=np.float32)
    valid_depth = np.isfinite(depth) & (depth > 0)
    valid_pixels = int((mask & valid_depth).sum())
    sel = _erode(mask, cfg.observe.mask_erode_px) & valid_depth
    pts, uv = backproject(depth, K, sel)
    cols = (
        color[uv[:, 1], uv[:, 0], :3].astype(np.float32) / 255.0 if len(uv) else np.zeros((0, 3), np.float32)
    )
    centre = np.asarray(camera_T_object, dtype=np.float64)[:3, 3]
    if len(pts):
        keep = np.linalg.norm(pts - centre, axis=1) <= cfg.observe.outlier_radius * scale
        pts, cols = pts[keep], cols[keep]
    free = (
        _free_space(depth, K, mask, pts, centre, scale, cfg, rng)
        if cfg.weights.free > 0
        else np.zeros((0, cfg.free_space.free_samples_per_ray, 3))
    )
    support = (
        _support_columns(depth, K, mask, pts, camera_T_object, scale, cfg, rng)
        if cfg.weights.support > 0 and len(pts)
        else np.zeros((0, cfg.free_space.free_samples_per_ray, 3))
    )
    holes = _hole_points(depth, K, mask, valid_depth, centre, scale, cfg) if cfg.observe.fill_holes else None
    return Observation(
        pts.astype(np.float32),
        cols,
        free.astype(np.float32),
        valid_pixels,
        support.astype(np.float32),
        np.zeros((0, 3), np.float32) if holes is None else holes.astype(np.float32),
    )


def _hole_points(
    depth: np.ndarray,
    K: np.ndarray,
    mask: np.ndarray,
    valid_depth: np.ndarray,
    centre: np.ndarray,
    scale: float,
    cfg: RefineConfig,
) -> np.ndarray | None:
    """Points for the mask pixels without depth (sensor holes at depth edges), at the nearest valid mask depth.

    The object is there (the mask says so) but the sensor lost it: without these, the Chamfer's model -> observed
    half pulls the model's rim inwards to the last valid pixels and the object shrinks. Used only as targets of
    that half, never as surface observations.
    """
    from scipy.ndimage import distance_transform_edt

    has = mask & valid_depth
    holes = mask & ~valid_depth
    if not holes.any() or not has.any():
        return None
    dist, (iy, ix) = distance_transform_edt(~has, return_indices=True)
    sel = holes & (dist <= cfg.observe.hole_max_px)
    if not sel.any():
        return None
    filled = np.where(sel, depth[iy, ix], 0.0).astype(np.float32)
    pts, _ = backproject(filled, K, sel)
    return pts[np.linalg.norm(pts - centre, axis=1) <= cfg.observe.outlier_radius * scale]


def _support_columns(
    depth: np.ndarray,
    K: np.ndarray,
    mask: np.ndarray,
    points: np.ndarray,
    camera_T_object: np.ndarray,
    scale: float,
    cfg: RefineConfig,
    rng: np.random.Generator,
    pool: int = 1024,
) -> np.ndarray:
    """Columns of points (P, S, 3) beneath the plane the object stands on, under its footprint: none of them is the
    object.

    The plane is fitted (RANSAC) to the depth of a wide pixel ring around the mask. Free-space rays cannot stop an
    object from sinking into its support (the part below the table hides behind it), and an object seen from
    above is otherwise free to grow downwards with its top fixed: the scale-height ambiguity. Used only when the
    plane is plausible: its normal within ``support_max_tilt_deg`` of the object's initial up axis (+y), enough
    inliers, and the observed points on its camera side.
    """
    S = cfg.free_space.free_samples_per_ray
    empty = np.zeros((0, S, 3))
    plane = object_support_plane(
        depth,
        K,
        mask,
        camera_T_object,
        scale,
        rng,
        ring=cfg.free_space.support_ring,
        inlier_m=cfg.free_space.support_inlier_m,
        max_tilt_deg=cfg.free_space.support_max_tilt_deg,
        min_inlier_share=0.3,
        hinted=False,
    )
    if plane is None:
        return empty
    n, d = plane
    centre = np.asarray(camera_T_object, dtype=np.float64)[:3, 3]
    height = points @ n + d  # observed points above the plane: positive
    if np.median(height) <= 0:
        return empty
    # Columns under a disc of radius scale / 2 (the bbox half diagonal) around the centre's foot on the plane.
    foot = centre - (centre @ n + d) * n
    e1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    r = 0.5 * scale * np.sqrt(rng.random(pool))
    phi = 2 * np.pi * rng.random(pool)
    base = foot + (r * np.cos(phi))[:, None] * e1 + (r * np.sin(phi))[:, None] * e2  # (P, 3) on the plane
    frac_s = (np.arange(S)[None, :] + rng.random((pool, S))) / S
    below = (
        cfg.free_space.support_margin_m + frac_s * cfg.free_space.support_depth * scale
    )  # (P, S) metres under the plane
    return base[:, None, :] - below[..., None] * n


def _free_space(
    depth: np.ndarray,
    K: np.ndarray,
    mask: np.ndarray,
    points: np.ndarray,
    centre: np.ndarray,
    scale: float,
    cfg: RefineConfig,
    rng: np.random.Generator,
    pool: int = 4096,
) -> np.ndarray:
    """Points on pixel rays in front of the measured depth, inside the depth range the object can occupy.

    Half of the pool lies on the rays of a ring of pixels just outside the mask (where a too large or shifted
    model would show), half on the rays of the mask itself, in front of the observed surface.
    """
    v, u = np.nonzero(mask)
    if len(u) == 0:
        return np.zeros((0, cfg.free_space.free_samples_per_ray, 3))
    size = max(u.max() - u.min() + 1, v.max() - v.min() + 1)
    ring_px = max(3, int(round(cfg.free_space.free_ring * size)))
    k = np.ones((2 * ring_px + 1, 2 * ring_px + 1), np.uint8)
    ring = cv2.dilate(mask.astype(np.uint8), k).astype(bool) & ~mask
    # Depth slabs where a wrong model would sit: around the depth of the nearest mask pixel for ring rays (a
    # face that extends past the silhouette recedes from there), and up to half a diagonal in front of the
    # observed surface for mask rays.
    from scipy.ndimage import distance_transform_edt

    mask_depth = np.where(mask & np.isfinite(depth) & (depth > 0), depth, 0.0)
    has = mask_depth > 0
    if not has.any():
        return np.zeros((0, cfg.free_space.free_samples_per_ray, 3))
    dist, (iy, ix) = distance_transform_edt(~has, return_indices=True)
    anchor = mask_depth[iy, ix]
    cap = depth - cfg.free_space.free_margin_m
    ok = np.isfinite(depth) & (depth > 0)
    out = []
    for region, lo_off, hi_off in ((ring, -0.2, 0.5), (mask, -0.5, 0.0)):
        vv, uu = np.nonzero(region & ok)
        if len(uu) == 0:
            continue
        # Ring pixels next to the silhouette matter most (a slightly too large model shows there first).
        w = 1.0 / np.maximum(dist[vv, uu], 1.0)
        idx = rng.choice(len(uu), size=pool // 2, p=w / w.sum())
        vv, uu = vv[idx], uu[idx]
        lo = np.maximum(1e-3, anchor[vv, uu] + lo_off * scale)
        hi = np.minimum(cap[vv, uu], anchor[vv, uu] + hi_off * scale)
        good = hi > lo
        vv, uu, lo, hi = vv[good], uu[good], lo[good], hi[good]
        # Stratified depths along each ray: the loss takes the minimum of G over a ray, so a ray that grazes
        # the model anywhere in its slab is caught (independent points would miss thin slivers).
        S = cfg.free_space.free_samples_per_ray
        frac = (np.arange(S)[None, :] + rng.random((len(hi), S))) / S
        z = lo[:, None] + frac * (hi - lo)[:, None]  # (R, S)
        x = (uu[:, None] - K[0, 2]) * z / K[0, 0]
        y = (vv[:, None] - K[1, 2]) * z / K[1, 1]
        out.append(np.stack([x, y, z], axis=-1))
    return np.concatenate(out) if out else np.zeros((0, cfg.free_space.free_samples_per_ray, 3))


__all__ = ["Observation", "observe_object"]
