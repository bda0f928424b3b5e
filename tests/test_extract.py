"""Octree (Algorithm 1) and dense-grid surface extraction: accuracy, normals, cost, differentiability."""

from __future__ import annotations

import pytest
import torch
from analytic import BoxSDF, LinearTexture, SphereSDF, box_extents

from shapo_cli.errors import ShapoError
from shapo_cli.extract.dense import dense_extract, grid_nodes
from shapo_cli.extract.octree import octree_cells, octree_extract, project_to_surface
from shapo_cli.prior.config import SDFNetConfig
from shapo_cli.prior.fields import SDFField


def _codes(b: int = 2) -> torch.Tensor:
    z = torch.zeros(b, 64)
    z[1, :3] = torch.tensor([0.4, -0.3, 0.2])
    return z


@pytest.mark.parametrize("field", [SphereSDF(), BoxSDF()], ids=["sphere", "box"])
@pytest.mark.parametrize("lod", [5, 6])
def test_octree_points_on_zero_level_set(field, lod):
    z = _codes()
    surf = octree_extract(field, z, start_lod=3, end_lod=lod)
    h = 1.0 / 2**lod
    for i in range(2):
        p = surf.object_points(i)
        assert len(p) > 100
        residual = field(p[None], z[i : i + 1])[0].abs()
        assert residual.max() < 0.05 * h
    # Normals: unit, and outward for these convex shapes centred at the origin.
    n = surf.normals[surf.valid]
    assert torch.allclose(n.norm(dim=-1), torch.ones(len(n)), atol=1e-5)
    assert ((n * surf.points[surf.valid]).sum(-1) > 0).all()


def test_octree_covers_the_whole_surface():
    """Every point of the true sphere has an extracted point within a cell: no holes from the pruning."""
    z = torch.zeros(1, 64)
    surf = octree_extract(SphereSDF(), z, 3, 6)
    g = torch.randn(4000, 3, generator=torch.Generator().manual_seed(0))
    truth = 0.25 * g / g.norm(dim=-1, keepdim=True)
    d = torch.cdist(truth, surf.object_points(0)).min(dim=1).values
    assert d.max() < 1.0 / 2**6


def test_octree_visits_far_fewer_points_than_dense():
    z = _codes()
    for field in (SphereSDF(), BoxSDF()):
        _, evaluated, per_level = octree_cells(field, z, 3, 6)
        dense = 64**3  # the dense grid with the octree's finest resolution
        assert max(evaluated) < 0.2 * dense  # >5x fewer; the gap grows 2x per LoD
        assert per_level[0] == 2 * 8**3  # the coarse start grid, both objects


@pytest.fixture(scope="module")
def mlp_sphere():
    """The prior's SDFField fitted in a second to an ellipsoid-ish sphere (a learned, inexact SDF)."""
    torch.manual_seed(0)
    net = SDFField(SDFNetConfig(width=64, depth=3, pe_octaves=2))
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    z = torch.zeros(1, 64)
    scale = torch.tensor([1.0, 1.3, 0.9])
    for _ in range(300):
        x = torch.rand(1, 2048, 3) - 0.5
        target = (x * scale).norm(dim=-1) - 0.3
        loss = (net(x, z) - target).abs().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return net.eval().requires_grad_(False)


def test_octree_on_a_network_sdf(mlp_sphere):
    net = mlp_sphere
    z = torch.zeros(2, 64)
    surf = octree_extract(net, z, 3, 6)
    assert min(surf.counts) > 500
    h = 1.0 / 2**6
    assert surf.sdf[surf.valid].abs().max() < h  # the occupancy test
    assert net(surf.points, z)[surf.valid].abs().median() < 0.1 * h
    n = surf.normals[surf.valid]
    assert torch.allclose(n.norm(dim=-1), torch.ones(len(n)), atol=1e-4)
    assert ((n * surf.points[surf.valid]).sum(-1) > 0).float().mean() > 0.99


def test_shipped_prior_shape():
    from shapo_cli.prior.database import default_prior_path, load_prior

    if not default_prior_path().is_file():
        pytest.skip("the shipped prior (shapo_cli/data/prior_default.pt) is not present")
    prior = load_prior()
    zs = torch.stack([prior.category_codes(c)[0] for c in ("mug", "laptop")])
    surf = octree_extract(prior.sdf, zs, 3, 6)
    h = 1.0 / 2**6
    assert min(surf.counts) > 200
    assert prior.sdf(surf.points, zs)[surf.valid].abs().median() < 0.2 * h
    _, ev, _ = octree_cells(prior.sdf, zs, 3, 6)
    assert max(ev) < 0.25 * 64**3


def test_projection_is_differentiable_wrt_code():
    """d mean|p| / d z_0 of the sphere equals dr/dz_0 = 0.1 (1 - tanh^2 z_0)."""
    z = torch.tensor([[0.3] + [0.0] * 63], requires_grad=True)
    surf = octree_extract(SphereSDF(), z, 3, 5)
    radius = surf.object_points(0).norm(dim=-1).mean()
    (g,) = torch.autograd.grad(radius, z)
    expected = 0.1 * (1 - torch.tanh(torch.tensor(0.3)) ** 2)
    assert g[0, 0].item() == pytest.approx(expected.item(), rel=1e-4)
    assert torch.count_nonzero(g[0, 1:]) == 0


def test_projection_normal_grad_option():
    z = torch.zeros(1, 64, requires_grad=True)
    x = torch.tensor([[[0.3, 0.0, 0.0], [0.0, 0.2, 0.1]]])
    p, n, s = project_to_surface(SphereSDF(), x, z, normal_grad=True)
    assert torch.allclose(p.norm(dim=-1), torch.full((1, 2), 0.25), atol=1e-6)
    p.sum().backward()
    assert z.grad is not None


def test_colours_from_texture_field():
    z = _codes()
    zt = torch.zeros(2, 64)
    zt[0, :3] = torch.tensor([2.0, -2.0, 0.0])
    surf = octree_extract(BoxSDF(), z, 3, 5, texture=LinearTexture(), z_tex=zt)
    assert surf.colors is not None and surf.colors.shape == surf.points.shape
    assert ((surf.colors >= 0) & (surf.colors <= 1)).all()
    with pytest.raises(ShapoError, match="z_tex"):
        octree_extract(BoxSDF(), z, 3, 5, texture=LinearTexture())


def test_dense_grid_baseline_same_interface():
    z = _codes()
    for r in (40, 60):
        surf = dense_extract(BoxSDF(), z, resolution=r, band=0.03)
        assert surf.evaluated == [r**3, r**3]
        assert (surf.sdf[surf.valid].abs() < 0.03).all()
        assert BoxSDF()(surf.points, z)[surf.valid].abs().max() < 1e-5
    assert grid_nodes(4).shape == (64, 3)


def test_octree_box_extents_match_the_code():
    z = _codes()
    surf = octree_extract(BoxSDF(), z, 3, 6)
    for i in range(2):
        p = surf.object_points(i)
        ext = p.max(0).values - p.min(0).values
        assert torch.allclose(ext, box_extents(z[i : i + 1])[0], atol=2e-3)


def test_max_points_subsamples():
    surf = octree_extract(
        SphereSDF(), _codes(), 3, 6, max_points=300, generator=torch.Generator().manual_seed(0)
    )
    assert surf.counts == [300, 300]


@pytest.mark.parametrize("lods", [(0, 5), (6, 5), (3, 11)])
def test_bad_lod(lods):
    with pytest.raises(ShapoError, match="lod"):
        octree_extract(SphereSDF(), torch.zeros(1, 64), *lods)


def test_bad_code_shape_and_grid():
    with pytest.raises(ShapoError, match="z_sdf"):
        octree_extract(SphereSDF(), torch.zeros(64))
    with pytest.raises(ShapoError, match="resolution"):
        dense_extract(SphereSDF(), torch.zeros(1, 64), resolution=2)
