"""A shared support plane: the scene's up axis, and poses snapped onto it.

Objects that stand on one table (every NOCS scene, most tabletop captures) share their canonical +y axis, the
table's normal. Each detection estimates that axis on its own (bottles, bowls and cans to about 1.5°, a poorly
seen camera to 3-8°). The scene's axis is better: the normal of the support plane fitted to the depth around the
objects (0.03° median error on 40 synth test frames), or, where no plane is found, the objects' consensus (1.3°;
none for a lone object). Snapping every object that agrees with it within ``SNAP_DEG`` removes their tilt error;
an object far from it (one lying on its side) is left as it is.

Frames: camera frame (OpenCV); rotations (3, 3) are ``camera_R_object``, so an object's up axis is ``R[:, 1]``.

``snap_frame_upright`` applies this to a frame of single-shot estimates and marks each snapped object in its
pose-JSON ``extras`` (``UPRIGHT_KEY``); ``resnap_frame_upright`` snaps the refined estimates again.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from shapo_cli.geometry.camera import backproject
from shapo_cli.geometry.rotations import axis_angle_to_matrix
from shapo_cli.types import FramePoses

#: Pose-JSON ``extras`` key: an object's {"tilt_deg", "refined_tilt_deg"} (the corrections applied) and the frame's
#: {"up", "source", "snapped"}.
UPRIGHT_KEY = "upright"
#: Consensus inlier and snapping angles, measured by snapping refined estimates to the objects' consensus on 80
#: validation frames (5deg10cm mAP, inlier / snap angle: 5/15 85.8, 10/15 86.2, 15/15 85.2, 10/10 84.9, 10/25 86.2).
INLIER_DEG = 10.0
SNAP_DEG = 15.0


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-12)


def fit_support_plane(
    points: np.ndarray,
    rng: np.random.Generator,
    threshold: float,
    iterations: int = 64,
    hint: np.ndarray | None = None,
    max_angle_deg: float = 90.0,
    local_radius: float | None = None,
) -> tuple[np.ndarray, float, float] | None:
    """RANSAC plane n . X + d = 0 through points (N, 3) camera frame, n oriented towards the camera (d > 0); then
    least squares on the inliers. With ``hint`` (3,), only planes whose normal lies within ``max_angle_deg`` of
    +-hint count (a table, not the wall behind it). ``local_radius`` (m): draw each sample's second and third
    point within this distance of its first, so that a plane covering a small part of a scene is still sampled.
    Returns (n (3,), d, inlier fraction), or None for fewer than 20 points or no admissible plane."""
    if len(points) < 20:
        return None
    cos_max = np.cos(np.radians(max_angle_deg)) if hint is not None else -1.0
    h = None if hint is None else _unit(np.asarray(hint, dtype=np.float64))
    best, best_in = None, -1
    for _ in range(iterations):
        if local_radius is None:
            a, b, c = points[rng.choice(len(points), 3, replace=False)]
        else:
            a = points[rng.integers(len(points))]
            near = np.flatnonzero(((points - a) ** 2).sum(1) < local_radius * local_radius)
            if len(near) < 3:
                continue
            b, c = points[rng.choice(near, 2, replace=False)]
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n)
        if norm < 1e-9:
            continue
        n = n / norm
        if h is not None and abs(n @ h) < cos_max:
            continue
        inl = int((np.abs(points @ n - n @ a) < threshold).sum())
        if inl > best_in:
            best, best_in = (n, a), inl
    if best is None:
        return None
    n, a = best
    inliers = points[np.abs(points @ n - n @ a) < threshold]
    centroid = inliers.mean(0)
    n = np.linalg.svd(inliers - centroid, full_matrices=False)[2][-1]
    d = -float(n @ centroid)
    if d < 0:
        n, d = -n, -d
    if h is not None and abs(n @ h) < cos_max:
        return None
    return n, d, len(inliers) / len(points)


def up_consensus(
    ups: np.ndarray, weights: np.ndarray | None = None, inlier_deg: float = INLIER_DEG, min_support: int = 2
) -> tuple[np.ndarray | None, np.ndarray]:
    """The up axis most objects of a scene agree on.

    ``ups`` (N, 3): each object's up axis in the camera frame (any length); ``weights`` (N,) >= 0 (default 1).
    Every object's own axis is a candidate; the one with the largest inlier weight (axes within ``inlier_deg``)
    wins, and the consensus is the normalised weighted mean of its inliers, re-gathered twice around that mean.
    Returns (up (3,) unit vector, inliers (N,) bool), or (None, all False) when fewer than ``min_support`` objects
    agree (one object alone, or two that disagree, give no consensus).
    """
    ups = np.asarray(ups, dtype=np.float64).reshape(-1, 3)
    n = len(ups)
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=np.float64).reshape(n)
    none = (None, np.zeros(n, bool))
    if n < max(1, min_support):
        return none
    u = ups / np.maximum(np.linalg.norm(ups, axis=1, keepdims=True), 1e-12)
    cos_in = np.cos(np.radians(inlier_deg))
    agree = (u @ u.T) >= cos_in  # (N, N): candidate i's inliers
    best = int(np.argmax(agree.astype(np.float64) @ w))
    inliers = agree[best]
    up = u[best]
    for _ in range(2):
        up = _unit((w[inliers, None] * u[inliers]).sum(0)) if w[inliers].sum() > 0 else up
        inliers = (u @ up) >= cos_in
    if inliers.sum() < min_support:
        return none
    return up, inliers


def align_up(R: np.ndarray, up: np.ndarray) -> np.ndarray:
    """The rotation nearest to ``R`` (3, 3) whose up axis ``R[:, 1]`` is ``up`` (3,): R turned about the axis
    ``R[:, 1] x up`` by the angle between them (the heading about the up axis is kept)."""
    R = np.asarray(R, dtype=np.float64)
    y, target = _unit(R[:, 1]), _unit(np.asarray(up, dtype=np.float64))
    axis = np.cross(y, target)
    s, c = float(np.linalg.norm(axis)), float(np.clip(y @ target, -1.0, 1.0))
    if s < 1e-12:
        if c > 0:
            return R.copy()
        # Opposite axes: turn by pi about any axis perpendicular to y (R's own x axis).
        return axis_angle_to_matrix(np.pi * _unit(R[:, 0])) @ R
    return axis_angle_to_matrix(axis / s * np.arctan2(s, c)) @ R


def snap_rotations(
    rotations: np.ndarray, up: np.ndarray, snap_deg: float = SNAP_DEG
) -> tuple[np.ndarray, np.ndarray]:
    """Rotations (N, 3, 3) whose up axis lies within ``snap_deg`` of ``up`` (3,) turned onto it by ``align_up``;
    the others unchanged. Returns (rotations (N, 3, 3), snapped (N,) bool)."""
    rotations = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
    ys = rotations[:, :, 1] / np.maximum(np.linalg.norm(rotations[:, :, 1], axis=1, keepdims=True), 1e-12)
    snapped = (ys @ _unit(np.asarray(up, dtype=np.float64))) >= np.cos(np.radians(snap_deg))
    out = rotations.copy()
    for i in np.flatnonzero(snapped):
        out[i] = align_up(rotations[i], up)
    return out, snapped


def support_plane_up(
    depth: np.ndarray,
    K: np.ndarray,
    hint: np.ndarray,
    exclude: np.ndarray | None = None,
    rng: np.random.Generator | None = None,
    stride: int = 4,
    max_points: int = 4000,
    threshold: float = 0.01,
    max_angle_deg: float = SNAP_DEG,
    min_inliers: int = 300,
    local_radius: float = 0.1,
) -> np.ndarray | None:
    """The normal (3,) of the plane the objects stand on, fitted to the depth map; None when none is found.

    ``depth`` (H, W) metres, ``K`` (3, 3); pixels on a ``stride`` grid outside ``exclude`` (H, W) bool (the
    objects' masks) are back-projected, and ``fit_support_plane`` keeps planes within ``max_angle_deg`` of
    ``hint`` (the objects' up axis, camera frame): the table, not a wall (samples drawn ``local_radius`` metres
    apart at most). The normal points to the camera's side of the plane; a plane with fewer than ``min_inliers``
    inliers, or one the hint says the objects hang under, gives None.
    """
    rng = rng or np.random.default_rng(0)
    grid = np.zeros(depth.shape, bool)
    grid[::stride, ::stride] = True
    if exclude is not None:
        grid &= ~np.asarray(exclude, bool)
    pts, _ = backproject(depth, K, grid)
    if len(pts) > max_points:
        pts = pts[rng.choice(len(pts), max_points, replace=False)]
    fit = fit_support_plane(pts, rng, threshold, 128, hint, max_angle_deg, local_radius)
    if fit is None:
        return None
    n, _, frac = fit
    if frac * len(pts) < min_inliers or n @ _unit(np.asarray(hint, dtype=np.float64)) <= 0:
        return None
    return n


def snap_frame_upright(
    poses: FramePoses,
    depth: np.ndarray | None = None,
    exclude: np.ndarray | None = None,
    inlier_deg: float = INLIER_DEG,
    snap_deg: float = SNAP_DEG,
) -> FramePoses:
    """A frame's estimates with their up axes snapped to the scene's up axis.

    The scene's up axis: the support plane's normal (``support_plane_up``, hinted by the objects) when ``depth``
    (H, W) metres is given and the plane is found, else the objects' score-weighted consensus (``up_consensus``;
    one object alone gives none). ``exclude`` (H, W) bool: the objects' pixels. Objects within ``snap_deg`` of
    it are turned onto it (``snap_rotations``) and get ``extras[UPRIGHT_KEY] = {"tilt_deg": angle turned}``; the
    frame gets ``extras[UPRIGHT_KEY] = {"up": [x, y, z], "source": "plane" | "objects", "snapped": n}``. Without
    an up axis the frame is returned as is.
    """
    if not poses.objects:
        return poses
    R = np.stack([np.asarray(o.rotation, dtype=np.float64) for o in poses.objects])
    scores = np.array([max(float(o.score), 0.0) for o in poses.objects])
    weights = scores if scores.sum() > 0 else None
    up, _ = up_consensus(R[:, :, 1], weights, inlier_deg)
    source = "objects"
    if depth is not None:
        hint = up if up is not None else R[int(np.argmax(scores)), :, 1]
        plane = support_plane_up(depth, poses.intrinsics.K, hint, exclude, max_angle_deg=snap_deg)
        if plane is not None:
            up, source = plane, "plane"
    if up is None:
        return poses
    return _snap_frame(poses, up, snap_deg, {"source": source}, "tilt_deg")


def resnap_frame_upright(poses: FramePoses, snap_deg: float = SNAP_DEG) -> FramePoses:
    """Refined estimates snapped again to the up axis that ``snap_frame_upright`` found for the frame (recorded in
    its ``extras``): the tilt the refinement gave an object's up axis is undone, and
    ``extras[UPRIGHT_KEY]["refined_tilt_deg"]`` records how much it was. Frames without that record are returned as
    is."""
    info = poses.extras.get(UPRIGHT_KEY)
    if not poses.objects or not isinstance(info, dict) or "up" not in info:
        return poses
    return _snap_frame(poses, np.asarray(info["up"], dtype=np.float64), snap_deg, info, "refined_tilt_deg")


def _snap_frame(poses: FramePoses, up: np.ndarray, snap_deg: float, info: dict, key: str) -> FramePoses:
    R = np.stack([np.asarray(o.rotation, dtype=np.float64) for o in poses.objects])
    snapped_R, snapped = snap_rotations(R, up, snap_deg)
    objects = []
    for obj, R1, R0, hit in zip(poses.objects, snapped_R, R, snapped, strict=True):
        if not hit:
            objects.append(obj)
            continue
        T = np.array(obj.camera_T_object, dtype=np.float64)
        T[:3, :3] = R1
        tilt = float(np.degrees(np.arccos(np.clip(R0[:, 1] @ R1[:, 1], -1.0, 1.0))))
        mark = {**(obj.extras.get(UPRIGHT_KEY) or {}), key: round(tilt, 3)}
        objects.append(replace(obj, camera_T_object=T, extras={**obj.extras, UPRIGHT_KEY: mark}))
    info = {**info, "up": [round(float(x), 6) for x in up], "snapped": int(snapped.sum())}
    return replace(poses, objects=tuple(objects), extras={**poses.extras, UPRIGHT_KEY: info})
