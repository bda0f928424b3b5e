"""Analytic fixtures for the prior tests: coloured boxes, cylinders and spheres in the canonical frame.

Each shape comes with its exact signed distance, so sampled signs and reconstructions can be checked against it.
"""

from __future__ import annotations

import functools

import numpy as np
import trimesh

from shapo_cli.mesh import ObjectMesh


def _finish(tm: trimesh.Trimesh, category: str, name: str, top: tuple, bottom: tuple) -> ObjectMesh:
    lo, hi = tm.vertices.min(0), tm.vertices.max(0)
    v = (tm.vertices - (lo + hi) / 2) / np.linalg.norm(hi - lo)
    colors = np.where(v[:, 1:2] > 0, np.array(top), np.array(bottom)).astype(np.uint8)
    return ObjectMesh(v, tm.faces, category, name, vertex_colors=colors)


def box(extents=(0.6, 0.4, 0.3), name="box_0", category="camera", top=(220, 40, 40), bottom=(40, 40, 220)):
    """A box with the given extents (rescaled to a unit diagonal); exact SDF from ``box_sdf``."""
    return _finish(trimesh.creation.box(extents=extents), category, name, top, bottom)


def box_sdf(points: np.ndarray, mesh: ObjectMesh) -> np.ndarray:
    half = mesh.extents / 2
    q = np.abs(points) - half
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(1), 0)


def cylinder(radius=0.3, height=1.0, name="cyl_0", category="can", top=(30, 200, 30), bottom=(200, 200, 30)):
    """A y-axis cylinder (rescaled to a unit diagonal)."""
    tm = trimesh.creation.cylinder(radius=radius, height=height, sections=64)
    tm.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    return _finish(tm, category, name, top, bottom)


def sphere(name="sphere_0", category="bowl", top=(200, 120, 40), bottom=(40, 120, 200)):
    return _finish(trimesh.creation.icosphere(4), category, name, top, bottom)


def sphere_sdf(points: np.ndarray, mesh: ObjectMesh) -> np.ndarray:
    r = np.linalg.norm(mesh.vertices, axis=1).max()
    return np.linalg.norm(points, axis=1) - r


def tiny_library(n_per_category: int = 4) -> list[ObjectMesh]:
    """Boxes ("camera") and cylinders ("can") of varied proportions: a two-category training set."""
    rng = np.random.default_rng(0)
    meshes = []
    for i in range(n_per_category):
        e = rng.uniform(0.3, 1.0, size=3)
        meshes.append(box(tuple(e), name=f"box_{i}"))
        meshes.append(cylinder(rng.uniform(0.15, 0.4), rng.uniform(0.5, 1.2), name=f"cyl_{i}"))
    return meshes


@functools.lru_cache(maxsize=1)
def tiny_samples():
    from shapo_cli.prior.config import preset
    from shapo_cli.prior.sampling import sample_mesh

    cfg = preset("tiny")
    return tuple(sample_mesh(m, cfg.sampling) for m in tiny_library(4))


@functools.lru_cache(maxsize=1)
def tiny_prior():
    """A prior trained in a few seconds on ``tiny_library`` (preset ``tiny``), shared by the prior tests."""
    from shapo_cli.prior.config import preset
    from shapo_cli.prior.train import train_prior

    return train_prior(list(tiny_samples()), preset("tiny"))
