"""Mesh -> SDF/colour samples: signs against analytic solids, refusal of open meshes, the on-disk cache."""

from __future__ import annotations

import numpy as np
import pytest
from prior_shapes import box, box_sdf, cylinder, sphere, sphere_sdf

from shapo_cli.errors import ShapoError
from shapo_cli.mesh import ObjectMesh
from shapo_cli.prior.config import SamplingConfig, preset
from shapo_cli.prior.sampling import load_or_sample, sample_mesh, signed_distance

CFG = preset("tiny").sampling


@pytest.mark.parametrize("make,exact", [(box, box_sdf), (sphere, sphere_sdf)])
def test_signs_and_distances_match_the_analytic_solid(make, exact):
    mesh = make()
    s = sample_mesh(mesh, CFG)
    truth = exact(s.sdf_points.astype(np.float64), mesh)
    clear = np.abs(truth) > 2e-3  # the sphere mesh is a polyhedron: only its surface band differs
    assert clear.mean() > 0.8
    assert np.all(np.sign(s.sdf[clear]) == np.sign(truth[clear]))
    tol = 1e-4 if make is box else 5e-3
    assert np.abs(s.sdf - truth).max() < tol
    assert len(s.sdf) == CFG.n_near_coarse + CFG.n_near_fine + CFG.n_uniform
    assert s.surface_points.shape == s.surface_colors.shape == (CFG.n_surface, 3)


def test_surface_colours_come_from_the_mesh():
    mesh = cylinder(top=(255, 0, 0), bottom=(0, 0, 255))
    s = sample_mesh(mesh, CFG)
    y_max = mesh.vertices[:, 1].max()
    top = s.surface_points[:, 1] > y_max - 1e-6  # the caps: the side faces blend the two colours
    bottom = s.surface_points[:, 1] < -y_max + 1e-6
    assert top.sum() > 50 and bottom.sum() > 50
    assert np.allclose(s.surface_colors[top], [1, 0, 0], atol=1e-6)
    assert np.allclose(s.surface_colors[bottom], [0, 0, 1], atol=1e-6)


def test_sign_voting_is_robust_to_a_pinhole_but_refuses_an_open_mesh():
    mesh = sphere()
    centres = mesh.vertices[mesh.faces].mean(1)
    pinhole = ObjectMesh(mesh.vertices, mesh.faces[1:], "bowl", "pinhole")
    s = sample_mesh(pinhole, CFG)
    truth = sphere_sdf(s.sdf_points.astype(np.float64), mesh)
    clear = np.abs(truth) > 5e-3
    assert np.mean(np.sign(s.sdf[clear]) == np.sign(truth[clear])) > 0.999
    cup = ObjectMesh(mesh.vertices, mesh.faces[centres[:, 1] < 0.15], "bowl", "open_cup")
    with pytest.raises(ShapoError, match="open_cup.*not watertight enough to sign"):
        sample_mesh(cup, CFG)


def test_mesh_outside_the_canonical_frame_is_refused():
    mesh = box()
    moved = ObjectMesh(mesh.vertices * 3 + 1, mesh.faces, "camera", "big_box")
    with pytest.raises(ShapoError, match="big_box.*canonical"):
        sample_mesh(moved, CFG)


def test_signed_distance_votes_agree_on_a_closed_mesh():
    mesh = box()
    pts = np.random.default_rng(0).uniform(-0.5, 0.5, (2000, 3))
    sdf, disagreement = signed_distance(mesh, pts, votes=3)
    assert disagreement == 0.0
    assert np.allclose(sdf, box_sdf(pts, mesh), atol=1e-5)


def test_cache_is_computed_once_and_reused(tmp_path, monkeypatch):
    pytest.importorskip("shapo_cli.io.meshes")
    from shapo_cli.prior.sampling import folder_sources

    root = tmp_path / "meshes"
    (root / "can").mkdir(parents=True)
    (root / "camera").mkdir()
    cylinder().to_trimesh().export(root / "can" / "tin.ply")
    box().to_trimesh().export(root / "camera" / "cube.ply")
    sources = folder_sources(root)
    assert [s.category for s in sources] == ["camera", "can"]
    cfg = SamplingConfig(n_near_coarse=300, n_near_fine=300, n_uniform=100, n_surface=200)
    calls = []
    first = load_or_sample(
        sources, cfg, tmp_path / "cache", workers=1, progress=lambda d, t, n: calls.append(n)
    )
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 2
    import shapo_cli.prior.sampling as sampling

    monkeypatch.setattr(sampling, "sample_mesh", lambda *a, **k: pytest.fail("resampled a cached mesh"))
    again = load_or_sample(sources, cfg, tmp_path / "cache", workers=1)
    for a, b in zip(first, again, strict=True):
        assert a.name == b.name and np.array_equal(a.sdf, b.sdf)
    assert not list((tmp_path / "cache").glob(".*tmp*"))  # nothing half-written left behind
