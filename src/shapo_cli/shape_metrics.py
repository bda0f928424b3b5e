"""Reconstruction metrics: Chamfer distance between shapes in the canonical frame, and texture PSNR.

A leaf module (NumPy and SciPy only) shared by the prior's training report and ``shapo evaluate``, so that
neither package imports the other for it.

Chamfer convention (the one ShAPO's Table 2 inherits from CenterSnap and object-deformnet/SPD, which it quotes
side by side): both point sets live in the NOCS canonical frame (bbox diagonal 1, centred), distances are
**squared** Euclidean, each direction is **averaged** over its points and the two directions are **summed**::

    CD(P, G) = mean_{p in P} min_{g in G} |p - g|^2  +  mean_{g in G} min_{p in P} |p - g|^2

This is what ``pytorch3d.loss.chamfer_distance`` returns with its defaults (CenterSnap,
``external/shape_pretraining/train_ae.py``) and what object-deformnet's ``ChamferLoss`` computes
(``lib/nn_distance/chamfer_loss.py``: squared nearest-neighbour distances, mean per direction, summed). CenterSnap
and ShAPO compare 2048 surface points per shape (``N_POINTS_CENTERSNAP``), object-deformnet 1024
(``N_POINTS_SPD``). The papers print the value multiplied by 100 ("CD (10^-2)"): a CD of 0.0014 is reported as
0.14 — see ``REPORT_SCALE``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree

from shapo_cli.errors import ShapoError

if TYPE_CHECKING:
    from shapo_cli.mesh import ObjectMesh

#: Points per shape in CenterSnap/ShAPO's Chamfer evaluation (their point decoder's output size).
N_POINTS_CENTERSNAP = 2048
#: Points per shape in object-deformnet (SPD)'s Chamfer evaluation.
N_POINTS_SPD = 1024
#: Factor between a Chamfer distance and the number printed in the papers' tables ("CD (10^-2)").
REPORT_SCALE = 100.0


def _points(name: str, points: np.ndarray) -> np.ndarray:
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3 or len(arr) == 0:
        raise ShapoError(f"{name}: expected a non-empty (N, 3) point array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ShapoError(f"{name}: contains NaN or inf")
    return arr


def chamfer_distance(pred_points: np.ndarray, gt_points: np.ndarray, squared: bool = True) -> float:
    """Symmetric Chamfer distance: pred (N, 3), gt (M, 3), canonical frame -> float.

    ``squared=True`` (the papers' convention): mean squared nearest-neighbour distance pred->gt plus gt->pred.
    ``squared=False`` gives the same with unsquared distances (the "L1" Chamfer some point-completion papers
    use); it is not comparable with ShAPO's Table 2. Multiply by ``REPORT_SCALE`` to compare with the tables.
    """
    p = _points("pred_points", pred_points)
    g = _points("gt_points", gt_points)
    d_pg, _ = cKDTree(g).query(p, k=1)
    d_gp, _ = cKDTree(p).query(g, k=1)
    if squared:
        return float(np.mean(d_pg**2) + np.mean(d_gp**2))
    return float(np.mean(d_pg) + np.mean(d_gp))


def _mesh_arrays(mesh: ObjectMesh | tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(mesh, tuple):
        vertices, faces = mesh
    else:
        vertices, faces = mesh.vertices, mesh.faces
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if (
        vertices.ndim != 2
        or vertices.shape[1] != 3
        or faces.ndim != 2
        or faces.shape[1] != 3
        or len(faces) == 0
    ):
        raise ShapoError(
            f"mesh: expected vertices (V, 3) and faces (F, 3), got {vertices.shape} and {faces.shape}"
        )
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise ShapoError("mesh: face index out of range")
    return vertices, faces


def sample_surface(
    mesh: ObjectMesh | tuple[np.ndarray, np.ndarray], n: int, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Area-uniform surface samples -> points (n, 3), face ids (n,), barycentrics (n, 3).

    Faces are drawn with probability proportional to their area, points uniformly inside a face
    (``sqrt`` trick of Osada et al.); ``bary[:, k]`` weighs vertex ``faces[f, k]`` (the ``ObjectMesh.colors_at``
    convention, so colours of the samples are ``mesh.colors_at(face_ids, bary)``). Deterministic for a seed.
    """
    vertices, faces = _mesh_arrays(mesh)
    if n <= 0:
        raise ShapoError(f"sample_surface: n must be positive, got {n}")
    tri = vertices[faces]  # (F, 3, 3)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    total = area.sum()
    if not np.isfinite(total) or total <= 0:
        raise ShapoError("mesh: total surface area is zero; cannot sample its surface")
    rng = np.random.default_rng(seed)
    face_ids = rng.choice(len(faces), size=n, p=area / total)
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    bary = np.stack([1.0 - s, s * (1.0 - r2), s * r2], axis=1)
    points = np.einsum("nk,nkc->nc", bary, tri[face_ids])
    return points, face_ids, bary


def sample_surface_points(
    mesh: ObjectMesh | tuple[np.ndarray, np.ndarray], n: int = N_POINTS_CENTERSNAP, seed: int = 0
) -> np.ndarray:
    """Area-uniform surface points (n, 3) of an ObjectMesh or a (vertices (V, 3), faces (F, 3)) pair."""
    return sample_surface(mesh, n, seed)[0]


def psnr(pred_colors: np.ndarray, gt_colors: np.ndarray, max_val: float = 1.0) -> float:
    """Peak signal-to-noise ratio in dB of colours (..., C) against ground truth of the same shape.

    ``10 log10(max_val^2 / MSE)`` with the MSE over every channel of every sample; colours in [0, max_val]
    (1.0 for float colours, 255 for uint8). Identical inputs give ``inf``.
    """
    p = np.asarray(pred_colors, dtype=np.float64)
    g = np.asarray(gt_colors, dtype=np.float64)
    if p.shape != g.shape or p.size == 0:
        raise ShapoError(
            f"psnr: colour arrays must have the same non-empty shape, got {p.shape} and {g.shape}"
        )
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(g))):
        raise ShapoError("psnr: colours contain NaN or inf")
    mse = float(np.mean((p - g) ** 2))
    if mse == 0.0:
        return float("inf")
    return float(10.0 * np.log10(max_val**2 / mse))


def colored_points_psnr(
    pred_points: np.ndarray,
    pred_colors: np.ndarray,
    gt_points: np.ndarray,
    gt_colors: np.ndarray,
    max_val: float = 1.0,
) -> float:
    """Texture PSNR of a coloured point set (N, 3)+(N, C) against the ground truth's (M, 3)+(M, C).

    Each ground-truth surface point is compared with the colour of its nearest predicted point (canonical
    frame), so the score measures texture where the ground truth has surface. The ShAPO paper reports texture
    PSNR (Tables 3 and 4) without spelling out its correspondence; this nearest-neighbour convention is ours.
    """
    p = _points("pred_points", pred_points)
    g = _points("gt_points", gt_points)
    pc = np.asarray(pred_colors, dtype=np.float64)
    gc = np.asarray(gt_colors, dtype=np.float64)
    if len(pc) != len(p) or len(gc) != len(g):
        raise ShapoError("colored_points_psnr: one colour per point expected")
    _, idx = cKDTree(p).query(g, k=1)
    return psnr(pc[idx], gc, max_val=max_val)
