"""Pairwise pose-and-size quantities of the NOCS benchmark: 3D "IoU" of two boxes, rotation and translation error.

Every function here takes the benchmark's inputs — ``sRT`` (4, 4) similarity transforms with the scale folded
into the rotation block (NOCS ``RTs``, ``ObjectPose.sRT()``) and canonical extents (3,) (NOCS ``scales`` =
``size / scale``) — so that a box's corners in the camera frame are ``sRT @ [±e_x/2, ±e_y/2, ±e_z/2, 1]``,
i.e. the object's metric box. Arrays are batched: P predictions against G ground truths.

Conventions, read from the two published implementations (``hughw19/NOCS_CVPR2019`` ``utils.py``:
``compute_3d_iou_new``, ``compute_RT_degree_cm_symmetry``; ``mentian/object-deformnet`` ``lib/utils.py``:
``compute_3d_IoU``, ``compute_RT_errors``), identical in both unless said:

- **Benchmark "IoU"** (``iou_mode="benchmark"``, the default). The 8 corners are transformed into the camera
  frame as a (3, 8) array and reduced with ``amax/amin(axis=0)`` — over the x, y, z coordinates of each corner,
  not over the corners. Each box thus gives 8 per-corner (min coordinate, max coordinate) intervals; the
  "intersection" is the product over the 8 corners of the overlap of the two boxes' intervals (0 if any is
  negative), the "union" is the sum of the two products of interval lengths minus that. The result lies in
  [0, 1] and is 1 for identical boxes, but it is not the volume IoU of the boxes (not even of their
  axis-aligned hulls); this is reported publicly as NOCS issue 47 and object-deformnet issue 17, and the
  published tables were computed with it, so it is what the default reproduces.
- **Geometric IoU** (``iou_mode="geometric"``): the true volume IoU of the two oriented boxes (convex
  polyhedron intersection). Not comparable with published numbers; a separately named mode.
- **Symmetry in IoU**: for a ground truth of class bottle, bowl or can — or a mug whose handle is not visible
  (``handle_visibility == 0``) — and a prediction of the same class, the prediction's sRT is right-multiplied by
  rotations about its own y axis by ``2 pi i / 20``, i = 0..19, and the largest IoU is kept (starting from 0,
  so a NaN never wins). Both IoU modes use these 20 steps.
- **Rotation error** (degrees). ``R = sR / cbrt(det(sR))`` for both poses. Symmetric ground truth (same rule
  as above, decided by the ground truth's class and handle visibility): the angle between the two y axes,
  ``arccos(y1 . y2 / (|y1| |y2|))``. Otherwise the geodesic angle ``arccos((trace(R1 R2^T) - 1) / 2)``. The
  camera, laptop and handle-visible mug get the full rotation error (so a 180-degree flip about y of a
  camera is 180 degrees, of a bottle 0). object-deformnet clips the cosine to [-1, 1]
  (``flavor="spd"``); the NOCS code does not (``flavor="nocs"``), so rounding just past +-1 gives NaN, which
  its matcher then treats as *within* every threshold (a NaN compares false to ``>``). The NOCS code's
  180-degree-symmetric branch (classes phone / eggbox / glue of other datasets) never applies to the six
  NOCS classes.
- **Translation error**: ``|t1 - t2| * 100`` in centimetres (translations in metres).
"""

from __future__ import annotations

import numpy as np

from shapo_cli.categories import CATEGORIES

#: Class ids (1..6) symmetric about y regardless of handle visibility: bottle, bowl, can.
SYMMETRIC_CLASS_IDS = frozenset(CATEGORIES.index(c) + 1 for c in ("bottle", "bowl", "can"))
MUG_CLASS_ID = CATEGORIES.index("mug") + 1
#: Rotations about y tried for symmetric objects in the IoU, as in both published implementations.
N_SYMMETRY_STEPS = 20
IOU_MODES = ("benchmark", "geometric")

# Corner signs (8, 3); the benchmark IoU is a product over corners, so any order used for both boxes gives the
# same value.
_SIGNS = np.array([[sx, sy, sz] for sx in (1, -1) for sy in (1, -1) for sz in (1, -1)], dtype=np.float64)


def symmetric_mask(class_ids: np.ndarray, handle_visibility: np.ndarray) -> np.ndarray:
    """(G,) bool: y-axis symmetric ground truths (bottle/bowl/can, or mug with ``handle_visibility == 0``)."""
    class_ids = np.asarray(class_ids)
    hv = np.asarray(handle_visibility)
    sym = np.isin(class_ids, list(SYMMETRIC_CLASS_IDS))
    return sym | ((class_ids == MUG_CLASS_ID) & (hv == 0))


def _y_rotations4(n: int = N_SYMMETRY_STEPS) -> np.ndarray:
    """(n, 4, 4) homogeneous rotations about y by 2 pi i / n, built as the references do."""
    out = np.zeros((n, 4, 4))
    for i in range(n):
        theta = 2 * np.pi * i / float(n)
        c, s = np.cos(theta), np.sin(theta)
        out[i] = [[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1]]
    return out


def box_corners_camera(sRT: np.ndarray, extents: np.ndarray) -> np.ndarray:
    """sRT (..., 4, 4), canonical extents (..., 3) -> corners (..., 8, 3) in the camera frame."""
    sRT = np.asarray(sRT, dtype=np.float64)
    local = _SIGNS * (np.asarray(extents, dtype=np.float64)[..., None, :] / 2.0)  # (..., 8, 3)
    return np.einsum("...ij,...kj->...ki", sRT[..., :3, :3], local) + sRT[..., None, :3, 3]


def _benchmark_iou_from_corners(c1: np.ndarray, c2: np.ndarray) -> np.ndarray:
    """Corners c1 (..., 8, 3), c2 (..., 8, 3) (broadcast) -> the benchmark's per-corner-interval "IoU" (...)."""
    hi1, lo1 = c1.max(-1), c1.min(-1)
    hi2, lo2 = c2.max(-1), c2.min(-1)
    overlap = np.minimum(hi1, hi2) - np.maximum(lo1, lo2)  # (..., 8)
    inter = np.where(overlap.min(-1) < 0, 0.0, np.prod(overlap, axis=-1))
    union = np.prod(hi1 - lo1, axis=-1) + np.prod(hi2 - lo2, axis=-1) - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        return inter / union


def pairwise_iou(
    pred_sRT: np.ndarray,
    pred_extents: np.ndarray,
    gt_sRT: np.ndarray,
    gt_extents: np.ndarray,
    gt_symmetric: np.ndarray,
    mode: str = "benchmark",
) -> np.ndarray:
    """IoU of every prediction (P) with every ground truth (G) -> (P, G) float64, symmetry-maximised.

    pred_sRT (P, 4, 4), pred_extents (P, 3), gt_sRT (G, 4, 4), gt_extents (G, 3), gt_symmetric (G,) bool
    (all pairs are assumed to share a class, as the benchmark evaluates per class). ``mode`` is
    ``"benchmark"`` (the published quirk, see the module docstring) or ``"geometric"``.
    """
    if mode not in IOU_MODES:
        raise ValueError(f"iou mode must be one of {IOU_MODES}, got {mode!r}")
    P, G = len(pred_sRT), len(gt_sRT)
    out = np.zeros((P, G))
    if P == 0 or G == 0:
        return out
    gt_symmetric = np.asarray(gt_symmetric, dtype=bool)
    steps = _y_rotations4() if gt_symmetric.any() else np.eye(4)[None]
    rotated = np.einsum("pij,rjk->prik", np.asarray(pred_sRT, dtype=np.float64), steps)  # (P, R, 4, 4)
    if mode == "benchmark":
        pc = box_corners_camera(rotated, np.asarray(pred_extents)[:, None, :])  # (P, R, 8, 3)
        gc = box_corners_camera(np.asarray(gt_sRT), np.asarray(gt_extents))  # (G, 8, 3)
        ious = _benchmark_iou_from_corners(pc[:, :, None], gc[None, None])  # (P, R, G)
    else:
        ious = np.zeros((P, len(steps), G))
        for p in range(P):
            for g in range(G):
                n_rot = len(steps) if gt_symmetric[g] else 1
                for r in range(n_rot):
                    ious[p, r, g] = oriented_box_iou(rotated[p, r], pred_extents[p], gt_sRT[g], gt_extents[g])
    asym = ious[:, 0, :]
    # Python's max(0, x) ignores NaN (x > 0 is False); keep that.
    sym = np.maximum(0.0, np.where(np.isnan(ious), -np.inf, ious).max(axis=1))
    return np.where(gt_symmetric[None, :], sym, asym)


def _box_frame(sRT: np.ndarray, extents: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """sRT, canonical extents -> (unit axes (3, 3) as columns, centre (3,), half extents (3,) metres)."""
    A = np.asarray(sRT, dtype=np.float64)[:3, :3]
    norms = np.linalg.norm(A, axis=0)
    return (
        A / norms,
        np.asarray(sRT, dtype=np.float64)[:3, 3],
        norms * np.asarray(extents, dtype=np.float64) / 2,
    )


_EDGES = np.array([(i, j) for i in range(8) for j in range(i + 1, 8) if np.sum(_SIGNS[i] != _SIGNS[j]) == 1])


def _clip_edges(corners: np.ndarray, half: np.ndarray, tol: float) -> np.ndarray:
    """Points where the 12 edges of a box (corners (8, 3)) cross the faces of the box [-half, half]."""
    a, b = corners[_EDGES[:, 0]], corners[_EDGES[:, 1]]  # (12, 3)
    d = b - a
    pts = []
    for k in range(3):
        for s in (-1.0, 1.0):
            with np.errstate(divide="ignore", invalid="ignore"):
                u = (s * half[k] - a[:, k]) / d[:, k]
            ok = np.isfinite(u) & (u >= -tol) & (u <= 1 + tol)
            p = a[ok] + u[ok, None] * d[ok]
            inside = np.all(np.abs(p) <= half + tol, axis=1)
            pts.append(p[inside])
    return np.concatenate(pts)


def oriented_box_intersection_volume(
    sRT_1: np.ndarray, extents_1: np.ndarray, sRT_2: np.ndarray, extents_2: np.ndarray
) -> float:
    """Exact intersection volume (m^3) of two oriented boxes given as sRT (4, 4) + canonical extents (3,).

    The intersection is a convex polyhedron whose vertices are the corners of either box inside the other and
    the crossings of either box's edges with the other's faces; its volume is that of their convex hull.
    """
    from scipy.spatial import ConvexHull, QhullError

    R1, c1, h1 = _box_frame(sRT_1, extents_1)
    R2, c2, h2 = _box_frame(sRT_2, extents_2)
    if np.linalg.norm(c1 - c2) > np.linalg.norm(h1) + np.linalg.norm(h2):
        return 0.0
    tol = 1e-9 * max(float(h1.max()), float(h2.max()))
    # Work in box 2's frame: x2 = Rrel x1 + trel.
    Rrel = R2.T @ R1
    trel = R2.T @ (c1 - c2)
    corners1 = (_SIGNS * h1) @ Rrel.T + trel  # box 1 in frame 2
    corners2_in1 = (_SIGNS * h2 - trel) @ Rrel  # box 2 in frame 1
    pts = [
        corners1[np.all(np.abs(corners1) <= h2 + tol, axis=1)],
        (_SIGNS * h2)[np.all(np.abs(corners2_in1) <= h1 + tol, axis=1)],
        _clip_edges(corners1, h2, tol),
        _clip_edges(corners2_in1, h1, tol) @ Rrel.T + trel,
    ]
    allp = np.concatenate(pts)
    if len(allp) < 4:
        return 0.0
    try:
        return float(ConvexHull(allp).volume)
    except (QhullError, ValueError):
        return 0.0  # flat (touching) intersection


def oriented_box_iou(
    sRT_1: np.ndarray, extents_1: np.ndarray, sRT_2: np.ndarray, extents_2: np.ndarray
) -> float:
    """Volume IoU of two oriented boxes (sRT (4, 4) + canonical extents (3,) each)."""
    _, _, h1 = _box_frame(sRT_1, extents_1)
    _, _, h2 = _box_frame(sRT_2, extents_2)
    v1, v2 = float(np.prod(2 * h1)), float(np.prod(2 * h2))
    inter = oriented_box_intersection_volume(sRT_1, extents_1, sRT_2, extents_2)
    union = v1 + v2 - inter
    return inter / union if union > 0 else 0.0


def _unscaled_rotation(sRT: np.ndarray) -> np.ndarray:
    A = np.asarray(sRT, dtype=np.float64)[..., :3, :3]
    return A / np.cbrt(np.linalg.det(A))[..., None, None]


def pairwise_rt_errors(
    pred_sRT: np.ndarray,
    gt_sRT: np.ndarray,
    gt_symmetric: np.ndarray,
    clip: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Rotation error (degrees) and translation error (cm) of every prediction against every ground truth.

    pred_sRT (P, 4, 4), gt_sRT (G, 4, 4), gt_symmetric (G,) bool -> (degrees (P, G), cm (P, G)).
    ``clip=True`` clips the cosine to [-1, 1] (object-deformnet); ``False`` lets arccos return NaN (NOCS).
    """
    P, G = len(pred_sRT), len(gt_sRT)
    if P == 0 or G == 0:
        return np.zeros((P, G)), np.zeros((P, G))
    R1 = _unscaled_rotation(pred_sRT)  # (P, 3, 3)
    R2 = _unscaled_rotation(gt_sRT)  # (G, 3, 3)
    cos_full = (np.einsum("pij,gij->pg", R1, R2) - 1) / 2
    y1, y2 = R1[:, :, 1], R2[:, :, 1]
    cos_y = (y1 @ y2.T) / (np.linalg.norm(y1, axis=1)[:, None] * np.linalg.norm(y2, axis=1)[None, :])
    cos = np.where(np.asarray(gt_symmetric, dtype=bool)[None, :], cos_y, cos_full)
    if clip:
        cos = np.clip(cos, -1.0, 1.0)
    with np.errstate(invalid="ignore"):
        degrees = np.arccos(cos) * 180 / np.pi
    t1 = np.asarray(pred_sRT, dtype=np.float64)[:, :3, 3]
    t2 = np.asarray(gt_sRT, dtype=np.float64)[:, :3, 3]
    cm = np.linalg.norm(t1[:, None, :] - t2[None, :, :], axis=-1) * 100
    return degrees, cm
