"""The procedural object library: watertight canonical meshes, determinism, variation, facing conventions."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from shapo_cli.categories import CATEGORIES, SYMMETRIC_CATEGORIES
from shapo_cli.errors import ShapoError
from shapo_cli.synth.shapes import FACING, generate_object
from shapo_cli.synth.splits import instance_name

SEEDS = (0, 7, 1_000_003)


@cache
def _obj(category: str, seed: int):
    return generate_object(category, seed)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("category", CATEGORIES)
def test_watertight_canonical_coloured(category, seed):
    m = _obj(category, seed)
    tm = m.to_trimesh()
    assert tm.is_watertight and tm.is_winding_consistent
    assert tm.volume > 0
    lo, hi = m.vertices.min(0), m.vertices.max(0)
    np.testing.assert_allclose((lo + hi) / 2, 0.0, atol=1e-9)
    assert np.linalg.norm(hi - lo) == pytest.approx(1.0, abs=1e-9)
    assert m.vertex_colors is not None and m.vertex_colors.shape == (len(m.vertices), 3)
    assert m.vertex_colors.dtype == np.uint8
    assert 1_000 <= len(m.vertices) <= 16_000
    assert m.category == category and m.name == instance_name(category, seed)


@pytest.mark.parametrize("category", CATEGORIES)
def test_deterministic(category):
    a, b = generate_object(category, 12), generate_object(category, 12)
    assert a.vertices.tobytes() == b.vertices.tobytes()
    assert a.faces.tobytes() == b.faces.tobytes()
    assert a.vertex_colors.tobytes() == b.vertex_colors.tobytes()


@pytest.mark.parametrize("category", CATEGORIES)
def test_seeds_vary(category):
    ext = np.array([_obj(category, s).extents for s in SEEDS])
    assert np.ptp(ext, axis=0).max() > 0.02
    mean_rgb = np.array([_obj(category, s).vertex_colors.mean(0) for s in SEEDS])
    assert np.ptp(mean_rgb, axis=0).max() > 5  # appearance varies too


def test_patterns_show():
    # multi-part and printed objects carry more than one colour
    for category in ("camera", "laptop"):
        assert len(np.unique(_obj(category, 0).vertex_colors, axis=0)) > 10


def test_numpy_seed_and_name():
    m = generate_object("can", np.int64(3))
    assert m.name == "can_0000003"
    assert m.vertices.tobytes() == generate_object("can", 3).vertices.tobytes()


@pytest.mark.parametrize("category", sorted(SYMMETRIC_CATEGORIES))
def test_symmetric_about_y(category):
    import open3d as o3d

    m = _obj(category, 7)
    v = m.vertices
    # rings: every (height, radius) pair occurs on a full ring of vertices, except at the two poles
    key = np.round(np.stack([v[:, 1], np.hypot(v[:, 0], v[:, 2])], 1), 7)
    _, counts = np.unique(key, axis=0, return_counts=True)
    assert set(counts.tolist()) <= {1, counts.max()} and (counts == 1).sum() <= 2
    # any rotation about y maps the vertices onto the surface (up to the chord error of the rings)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(m.faces.astype(np.uint32)))
    a = 0.37
    Ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    dist = scene.compute_distance(o3d.core.Tensor((v @ Ry.T).astype(np.float32))).numpy()
    assert dist.max() < 1.5e-3


@pytest.mark.parametrize("seed", SEEDS)
def test_mug_handle_on_plus_x(seed):
    v = _obj("mug", seed).vertices
    bottom = v[v[:, 1] < v[:, 1].min() + 1e-3]
    axis_x = (bottom[:, 0].max() + bottom[:, 0].min()) / 2
    assert abs((bottom[:, 2].max() + bottom[:, 2].min()) / 2) < 1e-6
    plus, minus = v[:, 0].max() - axis_x, axis_x - v[:, 0].min()
    assert plus > 1.15 * minus
    np.testing.assert_allclose(v[:, 2].max(), -v[:, 2].min(), atol=1e-9)


@pytest.mark.parametrize("seed", SEEDS)
def test_camera_lens_on_plus_z(seed):
    m = _obj("camera", seed)
    v, ext = m.vertices, m.extents
    front = v[v[:, 2] > v[:, 2].max() - 0.02]
    back = v[v[:, 2] < v[:, 2].min() + 0.02]
    assert np.ptp(back[:, 0]) > 0.8 * ext[0]
    assert np.ptp(front[:, 0]) < 0.75 * ext[0]


@pytest.mark.parametrize("seed", SEEDS)
def test_laptop_hinge_and_screen(seed):
    m = _obj("laptop", seed)
    v, ext = m.vertices, m.extents
    assert ext[1] < min(ext[0], ext[2])  # a laptop is never taller than wide or deep
    base = v[v[:, 1] < v[:, 1].min() + 0.01]
    assert np.ptp(base[:, 0]) > 0.9 * ext[0] and np.ptp(base[:, 2]) > 0.5 * ext[2]
    high = v[v[:, 1] > v[:, 1].max() - 0.1 * ext[1]]
    assert high[:, 2].mean() < 0
    assert 70.0 <= m.meta["hinge_angle_deg"] <= 135.0


def test_facing_documented():
    assert set(FACING) == set(CATEGORIES) and all(isinstance(s, str) and s for s in FACING.values())


def test_bad_input():
    with pytest.raises(ShapoError, match="unknown object category"):
        generate_object("teapot", 0)
    with pytest.raises(ShapoError):
        generate_object("mug", -1)
