"""The SDF and texture fields: shapes, batching over objects, gradients, input checks."""

from __future__ import annotations

import pytest
import torch

from shapo_cli.errors import ShapoError
from shapo_cli.prior.config import SDFNetConfig, TextureNetConfig
from shapo_cli.prior.fields import SDFField, TextureField, fourier_features
from shapo_cli.prior.train import contrastive_loss

SDF_CFG = SDFNetConfig(width=32, depth=3, skip=(1,), pe_octaves=3)
TEX_CFG = TextureNetConfig(width=32, depth=2)


def test_fourier_features_shape_and_identity_part():
    x = torch.rand(5, 7, 3)
    enc = fourier_features(x, 4)
    assert enc.shape == (5, 7, 3 + 24)
    assert torch.equal(enc[..., :3], x)
    assert torch.equal(fourier_features(x, 0), x)


def test_fields_are_batched_over_objects_and_differentiable():
    torch.manual_seed(0)
    sdf, tex = SDFField(SDF_CFG), TextureField(TEX_CFG)
    pts = (torch.rand(3, 50, 3) - 0.5).requires_grad_(True)
    zs = torch.randn(3, 64, requires_grad=True)
    zt = torch.randn(3, 64, requires_grad=True)
    s = sdf(pts, zs)
    c = tex(pts, zs, zt)
    assert s.shape == (3, 50) and c.shape == (3, 50, 3)
    assert c.min() >= 0 and c.max() <= 1
    (s.sum() + c.sum()).backward()
    for t in (pts, zs, zt):
        assert t.grad is not None and torch.isfinite(t.grad).all() and t.grad.abs().sum() > 0
    # object b's output depends only on object b's code
    with torch.no_grad():
        alone = sdf(pts[1:2], zs[1:2])
        assert torch.allclose(alone[0], s[1], atol=1e-6)
        zs2 = zs.clone()
        zs2[0] += 1.0
        assert torch.allclose(sdf(pts, zs2)[1:], s[1:], atol=1e-6)


@pytest.mark.parametrize("bad", [torch.zeros(2, 10), torch.zeros(2, 10, 2)])
def test_bad_point_shapes_are_refused(bad):
    with pytest.raises(ShapoError, match="points"):
        SDFField(SDF_CFG)(bad, torch.zeros(2, 64))


def test_wrong_code_length_is_refused():
    with pytest.raises(ShapoError, match="z_sdf.*64"):
        SDFField(SDF_CFG)(torch.zeros(2, 10, 3), torch.zeros(2, 32))
    with pytest.raises(ShapoError, match="z_tex"):
        TextureField(TEX_CFG)(torch.zeros(1, 10, 3), torch.zeros(1, 64), torch.zeros(2, 64))


def test_contrastive_loss_is_zero_for_separated_categories_and_positive_when_mixed():
    labels = torch.tensor([0, 0, 1, 1])
    e0, e1 = torch.eye(4)[0], torch.eye(4)[1]
    separated = torch.stack([e0, e0 * 2, e1, e1 * 3])
    assert contrastive_loss(separated, labels, 0.5, 0.0) == 0
    mixed = torch.stack([e0, e1, e0, e1])
    assert contrastive_loss(mixed, labels, 0.5, 0.0) > 0.5
