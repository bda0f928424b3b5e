"""Chamfer distance and PSNR: analytic cases."""

import numpy as np
import pytest

from shapo_cli.errors import ShapoError
from shapo_cli.shape_metrics import (
    chamfer_distance,
    colored_points_psnr,
    psnr,
    sample_surface,
    sample_surface_points,
)


def _unit_square():
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], dtype=float)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    return v, f


def test_chamfer_identical_is_zero():
    pts = np.random.default_rng(0).normal(size=(100, 3))
    assert chamfer_distance(pts, pts) == 0.0


def test_chamfer_known_offset_squared_mean_sum():
    a = np.zeros((1, 3))
    b = np.array([[0.0, 0.0, 0.1]])
    # one point each side: 0.01 + 0.01 (squared, summed over directions)
    assert chamfer_distance(a, b) == pytest.approx(0.02)
    assert chamfer_distance(a, b, squared=False) == pytest.approx(0.2)


def test_chamfer_asymmetric_sets_mean_per_direction():
    pred = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    gt = np.array([[0.0, 0, 0]])
    # pred->gt: (0 + 1)/2 ; gt->pred: 0
    assert chamfer_distance(pred, gt) == pytest.approx(0.5)


def test_chamfer_bad_input():
    with pytest.raises(ShapoError):
        chamfer_distance(np.zeros((3, 2)), np.zeros((3, 3)))
    with pytest.raises(ShapoError):
        chamfer_distance(np.full((3, 3), np.nan), np.zeros((3, 3)))


def test_sample_surface_on_plane_and_seeded():
    v, f = _unit_square()
    pts = sample_surface_points((v, f), 500, seed=3)
    assert pts.shape == (500, 3)
    assert np.allclose(pts[:, 2], 0)
    assert pts[:, :2].min() >= 0 and pts[:, :2].max() <= 1
    assert np.array_equal(pts, sample_surface_points((v, f), 500, seed=3))
    _, fid, bary = sample_surface((v, f), 50, seed=1)
    assert np.allclose(bary.sum(1), 1) and fid.max() <= 1


def test_sample_surface_area_weighted():
    # second triangle is 9x larger; it should get ~90% of the samples
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [3, 0, 1], [0, 3, 1]], dtype=float)
    f = np.array([[0, 1, 2], [3, 4, 5]])
    _, fid, _ = sample_surface((v, f), 20000, seed=0)
    assert abs(np.mean(fid == 1) - 0.9) < 0.01


def test_psnr():
    a = np.zeros((10, 3))
    b = np.full((10, 3), 0.1)
    assert psnr(b, a) == pytest.approx(20.0)
    assert psnr(a, a) == float("inf")
    assert psnr(b * 255, a, max_val=255) == pytest.approx(20.0)
    with pytest.raises(ShapoError):
        psnr(a, np.zeros((9, 3)))
    pts = np.random.default_rng(0).random((20, 3))
    assert colored_points_psnr(pts, b[:1].repeat(20, 0), pts, a[:1].repeat(20, 0)) == pytest.approx(20.0)
