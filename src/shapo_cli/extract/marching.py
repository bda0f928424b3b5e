"""Coarse-to-fine marching cubes of any ``sdf(points (N, 3)) -> values (N,)`` callable (negative inside).

A dense coarse grid is evaluated first; each finer level (twice the resolution) evaluates only the grid points
whose trilinearly upsampled value lies within a band of a few cell diagonals of the zero level, and keeps the
upsampled value elsewhere (it is far from zero there, so it cannot create a surface). The final grid's border
is forced outside, so the marching-cubes surface (scikit-image, Lewiner) is closed and watertight. At 256^3
this evaluates a few percent of the dense grid's 16.8 M points.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from shapo_cli.errors import ShapoError

SDFCallable = Callable[[np.ndarray], np.ndarray]


@dataclass
class ExtractedSurface:
    """vertices (V, 3) float64 and faces (F, 3) int64 wound counter-clockwise seen from outside; stats."""

    vertices: np.ndarray
    faces: np.ndarray
    evaluated_points: int
    dense_points: int


def _eval(sdf: SDFCallable, pts: np.ndarray, chunk: int) -> np.ndarray:
    out = np.empty(len(pts), dtype=np.float32)
    for i in range(0, len(pts), chunk):
        out[i : i + chunk] = np.asarray(sdf(pts[i : i + chunk]), dtype=np.float32).reshape(-1)
    return out


def _upsample(grid: np.ndarray) -> np.ndarray:
    """Trilinear upsampling of an (r+1)^3 vertex grid to (2r+1)^3; the old vertices keep their values."""
    n = grid.shape[0]
    t = torch.from_numpy(grid)[None, None]
    up = torch.nn.functional.interpolate(t, size=(2 * n - 1,) * 3, mode="trilinear", align_corners=True)
    return up[0, 0].numpy()


def sparse_marching_cubes(
    sdf: SDFCallable,
    resolution: int = 128,
    bounds: tuple[float, float] = (-0.55, 0.55),
    coarse: int = 32,
    band: float = 2.0,
    chunk: int = 65536,
) -> ExtractedSurface:
    """Zero level set of ``sdf`` inside the cube ``bounds``^3 at ``resolution`` cells per axis.

    ``resolution`` must be ``coarse * 2^k``; ``band`` is the half-width, in cell diagonals of the previous level,
    of the shell that is evaluated at the next level. ShapoError when the field has no zero crossing.
    """
    if coarse < 4 or resolution < coarse:
        raise ShapoError(f"marching cubes: need 4 <= coarse ({coarse}) <= resolution ({resolution})")
    levels = int(round(np.log2(resolution / coarse)))
    if coarse * 2**levels != resolution:
        raise ShapoError(f"marching cubes: resolution {resolution} must be {coarse} times a power of two")
    lo, hi = float(bounds[0]), float(bounds[1])

    def coords(r: int) -> np.ndarray:
        return np.linspace(lo, hi, r + 1, dtype=np.float32)

    r = coarse
    ax = coords(r)
    pts = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), axis=-1).reshape(-1, 3)
    grid = _eval(sdf, pts, chunk).reshape((r + 1,) * 3)
    evaluated = grid.size
    for _ in range(levels):
        h_prev = (hi - lo) / r
        grid = _upsample(grid)
        r *= 2
        ax = coords(r)
        near = np.abs(grid) < band * h_prev * np.sqrt(3.0)
        near[::2, ::2, ::2] = False  # the previous level's points are exact already
        idx = np.nonzero(near)
        if len(idx[0]):
            q = np.stack([ax[idx[0]], ax[idx[1]], ax[idx[2]]], axis=-1)
            grid[idx] = _eval(sdf, q, chunk)
            evaluated += len(q)
    for axis in range(3):  # the border is outside: the surface closes on the box instead of leaving it open
        for end in (0, -1):
            sl = [slice(None)] * 3
            sl[axis] = end
            grid[tuple(sl)] = np.maximum(grid[tuple(sl)], 1e-3)
    if not (grid.min() < 0.0 < grid.max()):
        raise ShapoError(
            "marching cubes: the field has no zero crossing inside the extraction box (empty shape)"
        )
    from skimage.measure import marching_cubes

    h = (hi - lo) / r
    verts, faces, _, _ = marching_cubes(grid, level=0.0, spacing=(h, h, h), gradient_direction="ascent")
    verts = verts.astype(np.float64) + lo
    faces = faces.astype(np.int64)
    faces = _orient_outward(verts, faces)
    return ExtractedSurface(verts, faces, evaluated, (resolution + 1) ** 3)


def _orient_outward(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Flip the winding if the signed volume is negative (the surface then faces inward)."""
    tri = verts[faces]
    vol = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0
    return faces[:, ::-1].copy() if vol < 0 else faces


__all__ = ["ExtractedSurface", "sparse_marching_cubes"]
