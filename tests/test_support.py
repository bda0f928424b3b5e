"""Support planes under objects and boxes settled onto them (geometry.support, infer.scene_priors.settle_refined)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from shapo_cli.errors import ShapoError
from shapo_cli.geometry.boxes import box_corners
from shapo_cli.geometry.camera import pixel_rays, project
from shapo_cli.geometry.rotations import axis_angle_to_matrix
from shapo_cli.geometry.support import box_heights, object_support_plane, ring_points, settle_box
from shapo_cli.infer.scene_priors import SETTLE_KEY, ScenePriorConfig, settle_refined
from shapo_cli.io.masks import rle_encode
from shapo_cli.types import FramePoses, Intrinsics, MaskRef, ObjectPose

INTR = Intrinsics(300.0, 300.0, 160.0, 120.0, 320, 240)
K = INTR.K
# camera 0.8 m above the table (world y = 0), 0.6 m in front of the world origin, looking 40 deg down;
# a world point X lands at CAMERA_R_WORLD @ (X - EYE) in the OpenCV camera frame
CAMERA_R_WORLD = axis_angle_to_matrix(np.radians([40.0, 0.0, 0.0])) @ np.diag([1.0, -1.0, -1.0])
EYE = np.array([0.0, 0.8, 0.6])
UP = CAMERA_R_WORLD[:, 1]  # the table's normal, camera frame
TRUE_SIZE = np.array([0.08, 0.2, 0.08])
FOOT = np.array([0.0, 0.0, -0.35])  # where the box stands, world


def _camera(x_world: np.ndarray) -> np.ndarray:
    return CAMERA_R_WORLD @ (np.asarray(x_world, dtype=np.float64) - EYE)


def _pose(centre_world: np.ndarray, R: np.ndarray = CAMERA_R_WORLD) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = _camera(centre_world)
    return T


def _scene(noise: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Depth (H, W) metres of the table with the true box's silhouette in front of it, and that silhouette."""
    rays = pixel_rays(K, INTR.width, INTR.height).reshape(-1, 3)
    d_world = rays @ CAMERA_R_WORLD  # camera -> world directions (rows), z = 1 rays
    t = -EYE[1] / d_world[:, 1]
    depth = np.where(t > 0, t, 0.0).reshape(INTR.height, INTR.width)
    T = _pose(FOOT + [0.0, TRUE_SIZE[1] / 2, 0.0])
    uv = project(box_corners(TRUE_SIZE) @ T[:3, :3].T + T[:3, 3], K)
    mask = np.zeros(depth.shape, np.uint8)
    cv2.fillConvexPoly(mask, cv2.convexHull(np.round(uv).astype(np.int32)), 1)
    mask = mask.astype(bool)
    depth[mask] -= 0.05  # the box is nearer than the table behind it
    depth += noise * np.random.default_rng(0).normal(size=depth.shape) * (depth > 0)
    return depth, mask


def test_ring_points_leave_out_the_mask_and_holes_and_draw_at_most_max_points():
    depth, mask = _scene()
    depth[:, :40] = 0.0  # a strip the sensor lost
    rng = np.random.default_rng(0)
    all_points = ring_points(depth, K, mask, 0.5, rng, max_points=10**6)
    uv = np.round(project(all_points, K)).astype(int)
    assert len(all_points) > 2000 and not mask[uv[:, 1], uv[:, 0]].any() and (uv[:, 0] >= 40).all()
    assert len(ring_points(depth, K, mask, 0.5, rng)) == 2000
    assert len(ring_points(depth, K, mask, 0.01, rng, max_points=10**6)) < len(all_points)


def test_the_plane_under_an_object_is_the_table_and_points_up():
    depth, mask = _scene(noise=0.002)
    T = _pose(FOOT + [0.0, 0.1, 0.0])
    plane = object_support_plane(
        depth, K, mask, T, float(np.linalg.norm(TRUE_SIZE)), np.random.default_rng(0)
    )
    assert plane is not None
    n, d = plane
    assert np.degrees(np.arccos(np.clip(n @ UP, -1, 1))) < 1.0
    assert abs(_camera(FOOT) @ n + d) < 0.003  # the foot lies on it
    # an object on its side (up axis along the table): no plane within 10 deg of its up axis
    lying = _pose(FOOT + [0.0, 0.04, 0.0], CAMERA_R_WORLD @ axis_angle_to_matrix(np.radians([90.0, 0, 0])))
    assert object_support_plane(depth, K, mask, lying, 0.2, np.random.default_rng(0)) is None
    assert object_support_plane(depth, K, np.zeros_like(mask), T, 0.2, np.random.default_rng(0)) is None


def test_a_floating_box_grows_about_its_top_onto_the_plane():
    n = UP
    plane = (n, -float(_camera(FOOT) @ n))  # the table, exactly
    g = 0.8  # the seen top is right, the box 0.8 times too small: its bottom floats 4 cm up
    size, scale = TRUE_SIZE * g, float(np.linalg.norm(TRUE_SIZE)) * g
    T = _pose(FOOT + [0.0, 0.2 - size[1] / 2, 0.0])
    before = box_heights(T, size, plane)
    assert before.min() == pytest.approx(0.04) and before.max() == pytest.approx(0.2)
    T2, size2, scale2, gap = settle_box(T, size, scale, plane, 0.01, 1.5)
    assert gap == pytest.approx(0.04)
    np.testing.assert_allclose(size2, TRUE_SIZE, atol=1e-9)
    assert scale2 == pytest.approx(np.linalg.norm(TRUE_SIZE))
    np.testing.assert_allclose(T2[:3, :3], T[:3, :3])
    np.testing.assert_allclose(T2[:3, 3], _camera(FOOT + [0.0, 0.1, 0.0]), atol=1e-9)
    after = box_heights(T2, size2, plane)
    assert after.min() == pytest.approx(0.0, abs=1e-9) and after.max() == pytest.approx(0.2)
    # touching (within the tolerance), reaching below, or growing more than allowed: left alone
    assert settle_box(T2, size2, scale2, plane, 0.01, 1.5) is None
    sunk = _pose(FOOT + [0.0, 0.05, 0.0])
    assert settle_box(sunk, TRUE_SIZE, 0.23, plane, 0.01, 1.5) is None
    assert settle_box(T, size, scale, plane, 0.01, 1.2) is None
    assert settle_box(T, size, scale, plane, 0.05, 1.5) is None


def _frame(T: np.ndarray, size: np.ndarray, mask: np.ndarray | None) -> FramePoses:
    ref = None if mask is None else MaskRef(rle=rle_encode(mask))
    o = ObjectPose(1, "bottle", T, size, float(np.linalg.norm(size)), 0.9, mask=ref)
    return FramePoses(INTR, (o,))


def test_settle_refined_grows_a_refined_box_whose_bottom_is_hidden():
    depth, mask = _scene(noise=0.002)
    size = TRUE_SIZE * 0.8
    T = _pose(FOOT + [0.0, 0.2 - size[1] / 2, 0.0])
    out = settle_refined(_frame(T, size, mask), depth).objects[0]
    record = out.extras[SETTLE_KEY]
    assert record["gap_m"] == pytest.approx(0.04, abs=0.004) and record["growth"] == pytest.approx(
        1.25, abs=0.03
    )
    assert np.linalg.norm(out.camera_T_object[:3, 3] - _camera(FOOT + [0, 0.1, 0])) < 0.004
    assert out.scale == pytest.approx(np.linalg.norm(out.size))
    # off, no mask, or a box already on the table: unchanged and unrecorded
    frame = _frame(T, size, mask)
    assert settle_refined(frame, depth, ScenePriorConfig(settle=False)) is frame
    assert settle_refined(_frame(T, size, None), depth).objects[0].extras == {}
    standing = settle_refined(_frame(_pose(FOOT + [0, 0.1, 0]), TRUE_SIZE, mask), depth).objects[0]
    assert SETTLE_KEY not in standing.extras
    # a looser tolerance leaves the 4 cm gap alone
    loose = settle_refined(frame, depth, ScenePriorConfig(settle_tolerance_m=0.05)).objects[0]
    assert loose is frame.objects[0]


def test_settle_config_is_checked():
    with pytest.raises(ShapoError, match="settle_tolerance_m"):
        ScenePriorConfig(settle_tolerance_m=0.0)
    with pytest.raises(ShapoError, match="settle_max_growth"):
        ScenePriorConfig(settle_max_growth=1.0)
