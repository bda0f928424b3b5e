"""Codes -> coloured mesh: the SDF's zero level set by sparse marching cubes, coloured by the texture field.

Also the reconstruction quality of a pair of codes against ground-truth surface samples, with the evaluate
stage's Chamfer distance and PSNR (one definition of each in the project).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from shapo_cli.errors import ShapoError
from shapo_cli.extract.cleanup import manifold_surface
from shapo_cli.extract.marching import sparse_marching_cubes
from shapo_cli.prior.database import Prior
from shapo_cli.prior.fields import field_device
from shapo_cli.runtime import autocast, resolve_precision
from shapo_cli.shape_metrics import (
    N_POINTS_CENTERSNAP,
    chamfer_distance,
    colored_points_psnr,
    sample_surface_points,
)

#: Coarse-to-fine schedule of the mesh decoding: a dense grid of at most this many cells per axis, then each
#: finer level evaluated where the upsampled field lies within DECODE_BAND cell diagonals of the previous level
#: (= twice as many of the new level's) of the zero level. A 1-Lipschitz SDF needs one new-level diagonal (every
#: corner of a cell that holds the surface is that close to it); 0.75 leaves half a diagonal for the network and
#: the interpolation. On the shipped prior it gives the very meshes, vertex for vertex, of the former band of 1.5
#: (120 codes at 64^3: 60 training instances and 60 perturbed; 12 at 128^3) from 48 % fewer network evaluations;
#: 0.5 differed on 1 of the 120.
DECODE_COARSE = 16
DECODE_BAND = 0.75


@dataclass
class DecodedMesh:
    """vertices (V, 3), faces (F, 3), vertex colours (V, 3) uint8 — canonical frame."""

    vertices: np.ndarray
    faces: np.ndarray
    colors: np.ndarray

    def to_trimesh(self):
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, vertex_colors=self.colors, process=False)


def sdf_callable(prior: Prior, z_sdf: torch.Tensor, precision: str = "fp32"):
    """``f(points (N, 3) ndarray) -> sdf (N,)`` for one code, for the extractor; ``precision`` fp32 | bf16."""
    device = field_device(prior.sdf)
    z = prior.check_code("z_sdf", z_sdf)[None].to(device)

    def f(p: np.ndarray) -> np.ndarray:
        x = torch.from_numpy(np.asarray(p, dtype=np.float32))[None].to(device)
        with torch.no_grad(), autocast(precision, device.type):
            return prior.sdf(x, z)[0].float().cpu().numpy()

    return f


def colors_at(prior: Prior, z_sdf: torch.Tensor, z_tex: torch.Tensor, points: np.ndarray, chunk: int = 65536):
    """Texture-field colours (N, 3) float32 in [0, 1] at points (N, 3)."""
    device = field_device(prior.texture)
    zs = prior.check_code("z_sdf", z_sdf)[None].to(device)
    zt = prior.check_code("z_tex", z_tex)[None].to(device)
    out = []
    with torch.no_grad():
        for i in range(0, len(points), chunk):
            p = torch.from_numpy(np.asarray(points[i : i + chunk], dtype=np.float32))[None].to(device)
            out.append(prior.texture(p, zs, zt)[0].cpu().numpy())
    return np.concatenate(out) if out else np.zeros((0, 3), np.float32)


def decode_mesh(
    prior: Prior, z_sdf: torch.Tensor, z_tex: torch.Tensor, resolution: int = 128, precision: str = "auto"
) -> DecodedMesh:
    """Watertight vertex-coloured mesh of the codes at ``resolution`` cells per axis (coarse-to-fine);
    ``precision`` (``shapo_cli.runtime.PRECISIONS``) of the SDF evaluations (colours: float32).

    Closed and 2-manifold also as loaders that merge vertices see it (``extract.cleanup.manifold_surface``).
    """
    precision = resolve_precision(precision, warn=None)
    if resolution < 8:
        raise ShapoError(f"mesh resolution {resolution}: need at least 8 cells per axis")
    coarse = resolution
    while coarse > DECODE_COARSE and coarse % 2 == 0 and coarse // 2 >= 4:  # any resolution: coarse * 2^k
        coarse //= 2
    surf = sparse_marching_cubes(
        sdf_callable(prior, z_sdf, precision), resolution=resolution, coarse=coarse, band=DECODE_BAND
    )
    # no pinched or coincident vertices, no specks: the mesh stays watertight when a viewer merges vertices
    vertices, faces = manifold_surface(surf.vertices, surf.faces)
    rgb = colors_at(prior, z_sdf, z_tex, vertices)
    return DecodedMesh(vertices, faces, (np.clip(rgb, 0, 1) * 255).round().astype(np.uint8))


def reconstruction_quality(
    prior: Prior,
    z_sdf: torch.Tensor,
    z_tex: torch.Tensor,
    gt_points: np.ndarray,
    gt_colors: np.ndarray,
    resolution: int = 64,
    n_points: int | None = None,
    seed: int = 0,
) -> dict[str, float]:
    """Chamfer distance (evaluate convention) and texture PSNR of the decoded codes against GT samples (N, 3).

    The decoded mesh is sampled with the same number of points as the ground truth; PSNR compares each GT
    point's colour with the texture field at its nearest decoded surface point.
    """
    n = n_points or N_POINTS_CENTERSNAP
    gt_points, gt_colors = np.asarray(gt_points)[:n], np.asarray(gt_colors)[:n]
    surf = sparse_marching_cubes(sdf_callable(prior, z_sdf), resolution=resolution, coarse=16)
    pred = sample_surface_points((surf.vertices, surf.faces), n=len(gt_points), seed=seed)
    rgb = colors_at(prior, z_sdf, z_tex, pred)
    return {
        "cd": chamfer_distance(pred, gt_points),
        "psnr": colored_points_psnr(pred, rgb, gt_points, gt_colors),
    }


__all__ = ["DecodedMesh", "colors_at", "decode_mesh", "reconstruction_quality", "sdf_callable"]
