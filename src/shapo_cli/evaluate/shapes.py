"""Shape sources for the reconstruction metrics of ``shapo evaluate --shapes``.

Predictions: an object's ``z_sdf``/``z_tex`` decoded by a prior (marching cubes, texture-field colours).
Ground truth: the procedural object library, from the ``model_id`` that ``shapo synth`` writes
(``category_SEED``; ``category_wSEED`` for the wide library); objects of other datasets (CAD models) have no
reproducible shape here and are skipped.
Both are sampled area-uniformly in the canonical frame with the same number of points.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import torch

from shapo_cli.errors import ShapoError
from shapo_cli.shape_metrics import sample_surface
from shapo_cli.types import ObjectPose

N_POINTS = 2048


def prior_shape_fn(prior, resolution: int = 64, n_points: int = N_POINTS):
    """``f(frame_id, obj) -> (points (n, 3), colours (n, 3) in [0, 1]) | None`` from the object's codes."""
    from shapo_cli.prior.decode import colors_at, decode_mesh

    def f(frame_id: str, obj: ObjectPose):
        if obj.z_sdf is None or obj.z_tex is None:
            return None
        try:
            mesh = decode_mesh(prior, torch.as_tensor(obj.z_sdf), torch.as_tensor(obj.z_tex), resolution)
        except ShapoError:
            return None  # an empty shape
        pts = sample_surface((mesh.vertices, mesh.faces), n_points)[0]
        return pts, colors_at(prior, torch.as_tensor(obj.z_sdf), torch.as_tensor(obj.z_tex), pts)

    return f


@lru_cache(maxsize=256)
def _library_samples(
    category: str, seed: int, n_points: int, library: str = "classic"
) -> tuple[np.ndarray, np.ndarray | None]:
    from shapo_cli.synth.shapes import generate_object

    mesh = generate_object(category, seed, library)
    pts, face_ids, bary = sample_surface(mesh, n_points)
    textured = mesh.vertex_colors is not None or (mesh.uv is not None and mesh.texture is not None)
    return pts, (mesh.colors_at(face_ids, bary) if textured else None)


def synth_library_shape_fn(n_points: int = N_POINTS):
    """``f(frame_id, gt_obj)``: the synth object library's instance named by ``model_id`` (else None)."""

    def f(frame_id: str, obj: ObjectPose):
        from shapo_cli.synth.splits import parse_library_instance_name

        try:
            library, cat, seed = parse_library_instance_name(obj.model_id or "")
        except ShapoError:
            return None
        if cat != obj.category:
            return None
        return _library_samples(obj.category, seed, n_points, library)

    return f


__all__ = ["N_POINTS", "prior_shape_fn", "synth_library_shape_fn"]
