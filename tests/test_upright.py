"""The scene's up-axis consensus (geometry.upright) and its use by infer and the refinement."""

from __future__ import annotations

import numpy as np

from shapo_cli.geometry.rotations import axis_angle_to_matrix, random_rotation, rotation_about_y
from shapo_cli.geometry.upright import (
    UPRIGHT_KEY,
    align_up,
    snap_frame_upright,
    snap_rotations,
    up_consensus,
)
from shapo_cli.types import FramePoses, Intrinsics, ObjectPose

# A camera looking down at a table at 40 deg: the table's normal (world +y) in the OpenCV camera frame.
CAMERA_R_WORLD = axis_angle_to_matrix(np.radians([40.0, 0.0, 0.0])) @ np.diag([1.0, -1.0, -1.0])
UP = CAMERA_R_WORLD[:, 1]


def _tilted(rng, tilt_deg: float, yaw: float) -> np.ndarray:
    """camera_R_object of an object standing on the table with ``yaw``, then tilted by ``tilt_deg`` about a random
    horizontal axis."""
    axis = rng.normal(size=3)
    axis -= (axis @ UP) * UP
    axis /= np.linalg.norm(axis)
    return axis_angle_to_matrix(np.radians(tilt_deg) * axis) @ CAMERA_R_WORLD @ rotation_about_y(yaw)


def _angle(a, b) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))))


def test_consensus_averages_the_agreeing_axes_and_rejects_an_outlier():
    rng = np.random.default_rng(0)
    Rs = [_tilted(rng, t, rng.uniform(0, 6)) for t in (2.0, 3.0, 1.5, 4.0, 2.5)]
    Rs.append(_tilted(rng, 80.0, 0.3))  # an object lying on its side
    ups = np.stack([R[:, 1] for R in Rs])
    up, inliers = up_consensus(ups)
    assert inliers.tolist() == [True] * 5 + [False]
    # the mean of five axes scattered 1.5-4 deg around the truth is closer than the median single one
    assert _angle(up, UP) < np.median([_angle(u, UP) for u in ups[:5]])
    assert abs(np.linalg.norm(up) - 1.0) < 1e-9


def test_no_consensus_from_one_object_or_two_that_disagree():
    rng = np.random.default_rng(1)
    one = _tilted(rng, 3.0, 0.0)[:, 1][None]
    assert up_consensus(one)[0] is None
    two = np.stack([_tilted(rng, 0.0, 0.0)[:, 1], _tilted(rng, 40.0, 0.0)[:, 1]])
    up, inliers = up_consensus(two)
    assert up is None and not inliers.any()


def test_align_up_turns_the_least_and_keeps_the_heading():
    rng = np.random.default_rng(2)
    for _ in range(20):
        R = random_rotation(rng)
        target = R[:, 1] + 0.3 * rng.normal(size=3)
        target /= np.linalg.norm(target)
        R1 = align_up(R, target)
        np.testing.assert_allclose(R1.T @ R1, np.eye(3), atol=1e-9)
        assert np.linalg.det(R1) > 0
        np.testing.assert_allclose(R1[:, 1], target, atol=1e-9)
        # the smallest rotation onto the axis: R1 R^T turns by exactly the angle between the up axes
        turned = np.degrees(np.arccos(np.clip((np.trace(R1 @ R.T) - 1) / 2, -1, 1)))
        assert abs(turned - _angle(R[:, 1], target)) < 1e-6
    R = random_rotation(rng)
    np.testing.assert_allclose(align_up(R, -R[:, 1])[:, 1], -R[:, 1], atol=1e-9)  # opposite axes
    np.testing.assert_allclose(align_up(R, R[:, 1]), R, atol=1e-12)


def test_snapping_removes_the_tilt_and_keeps_yaw():
    rng = np.random.default_rng(3)
    yaws = rng.uniform(0, 2 * np.pi, 5)
    truth = np.stack([CAMERA_R_WORLD @ rotation_about_y(y) for y in yaws])
    tilts = (1.0, 2.0, 6.0, 1.5, 30.0)
    est = np.stack([_tilted(rng, t, y) for t, y in zip(tilts, yaws, strict=True)])
    up, _ = up_consensus(est[:, :, 1])
    snapped_R, snapped = snap_rotations(est, up)
    assert snapped.tolist() == [True, True, True, True, False]
    np.testing.assert_allclose(snapped_R[4], est[4])  # far from the consensus: left alone

    def err(R, i):
        return np.degrees(np.arccos(np.clip((np.trace(R @ truth[i].T) - 1) / 2, -1, 1)))

    before = np.array([err(est[i], i) for i in range(4)])
    after = np.array([err(snapped_R[i], i) for i in range(4)])
    np.testing.assert_allclose(before, tilts[:4], atol=1e-6)  # the tilt is each estimate's only error
    assert after.max() < 2.0 and after.mean() < before.mean()
    assert after[2] < before[2] / 3  # the badly tilted one gains most


def _frame(rotations, scores=None) -> FramePoses:
    objs = []
    for i, R in enumerate(rotations):
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = (0.1 * i, 0.0, 0.8)
        score = 1.0 if scores is None else scores[i]
        objs.append(ObjectPose(i + 1, "camera", T, np.array([0.1, 0.1, 0.1]), 0.17, score, extras={"k": 1}))
    return FramePoses(Intrinsics(500.0, 500.0, 320.0, 240.0, 640, 480), tuple(objs), "f")


def test_snap_frame_marks_what_it_changed():
    rng = np.random.default_rng(4)
    frame = _frame([_tilted(rng, t, rng.uniform(0, 6)) for t in (2.0, 5.0, 3.0, 70.0)])
    out = snap_frame_upright(frame)
    up = np.array(out.extras[UPRIGHT_KEY]["up"])
    assert out.extras[UPRIGHT_KEY]["snapped"] == 3
    for before, after in zip(frame.objects[:3], out.objects[:3], strict=True):
        np.testing.assert_allclose(after.rotation[:, 1], up, atol=1e-5)
        np.testing.assert_allclose(after.translation, before.translation)
        assert after.extras["k"] == 1
        tilt = after.extras[UPRIGHT_KEY]["tilt_deg"]
        assert abs(tilt - _angle(before.rotation[:, 1], up)) < 1e-2
    assert out.objects[3] is frame.objects[3] and UPRIGHT_KEY not in out.objects[3].extras
    single = _frame([_tilted(rng, 3.0, 0.0)])
    assert snap_frame_upright(single) is single


def _table_and_wall_depth(K: np.ndarray, width: int, height: int, noise: float = 0.0) -> np.ndarray:
    """Depth (H, W) metres of the table plane (world y = 0, camera 0.8 m above its origin, looking down 40 deg)
    and a wall (world z = -1.2) behind it, seen by ``CAMERA_R_WORLD``; whichever is nearer along each ray."""
    from shapo_cli.geometry.camera import pixel_rays

    rays = pixel_rays(K, width, height).reshape(-1, 3)  # camera frame, z = 1
    world_R_camera = CAMERA_R_WORLD.T
    eye = np.array([0.0, 0.8, 0.6])  # world
    d_world = rays @ world_R_camera.T
    t_table = -eye[1] / d_world[:, 1]
    t_wall = (-1.2 - eye[2]) / d_world[:, 2]
    t = np.where(t_table > 0, t_table, np.inf)
    t = np.minimum(t, np.where(t_wall > 0, t_wall, np.inf))
    z = np.where(np.isfinite(t), t, 0.0).reshape(height, width)  # rays have z = 1: t is the depth
    rng = np.random.default_rng(0)
    return np.where(z > 0, z + noise * rng.normal(size=z.shape), 0.0)


def test_support_plane_is_the_table_not_the_wall():
    from shapo_cli.geometry.upright import support_plane_up

    K = np.array([[300.0, 0, 160], [0, 300.0, 120], [0, 0, 1]])
    depth = _table_and_wall_depth(K, 320, 240, noise=0.002)
    rng = np.random.default_rng(1)
    hint = _tilted(rng, 8.0, 0.0)[:, 1]  # the objects' rough up axis
    n = support_plane_up(depth, K, hint)
    assert n is not None and _angle(n, UP) < 0.5
    wall = support_plane_up(depth, K, CAMERA_R_WORLD[:, 2])  # hinted at the wall's normal: the wall
    assert wall is not None and _angle(wall, CAMERA_R_WORLD[:, 2]) < 0.5
    assert support_plane_up(depth, K, -hint) is None  # objects upside down under the table: no snapping
    assert support_plane_up(np.zeros_like(depth), K, hint) is None


def test_snap_frame_prefers_the_fitted_plane():
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    depth = _table_and_wall_depth(K, 640, 480, noise=0.002)
    rng = np.random.default_rng(6)
    one = _frame([_tilted(rng, 6.0, 0.3)])
    out = snap_frame_upright(one, depth)
    assert out.extras[UPRIGHT_KEY]["source"] == "plane"
    assert _angle(out.objects[0].rotation[:, 1], UP) < 0.5
    many = _frame([_tilted(rng, t, rng.uniform(0, 6)) for t in (2.0, 5.0, 3.0)])
    by_objects = snap_frame_upright(many)
    by_plane = snap_frame_upright(many, depth)
    assert by_objects.extras[UPRIGHT_KEY]["source"] == "objects"
    assert _angle(np.array(by_plane.extras[UPRIGHT_KEY]["up"]), UP) < _angle(
        np.array(by_objects.extras[UPRIGHT_KEY]["up"]), UP
    )


def test_resnap_undoes_a_refinement_tilt():
    from dataclasses import replace

    from shapo_cli.geometry.upright import resnap_frame_upright

    rng = np.random.default_rng(7)
    frame = snap_frame_upright(_frame([_tilted(rng, t, rng.uniform(0, 6)) for t in (2.0, 3.0, 1.0)]))
    up = np.array(frame.extras[UPRIGHT_KEY]["up"])
    T = frame.objects[0].camera_T_object.copy()
    T[:3, :3] = (
        axis_angle_to_matrix(
            np.radians(4.0) * np.cross(up, [1.0, 0, 0]) / np.linalg.norm(np.cross(up, [1.0, 0, 0]))
        )
        @ T[:3, :3]
    )
    refined = replace(frame, objects=(replace(frame.objects[0], camera_T_object=T), *frame.objects[1:]))
    out = resnap_frame_upright(refined)
    np.testing.assert_allclose(out.objects[0].rotation[:, 1], up, atol=1e-5)
    assert abs(out.objects[0].extras[UPRIGHT_KEY]["refined_tilt_deg"] - 4.0) < 1e-2
    assert "tilt_deg" in out.objects[0].extras[UPRIGHT_KEY]  # the detection-time record stays
    plain = _frame([_tilted(rng, 2.0, 0.0)] * 2)
    assert resnap_frame_upright(plain) is plain  # never snapped: nothing to go back to
