"""A box's heading from the faces seen in its depth (geometry.faces) and the scene-priors stage that uses it."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest

from shapo_cli.geometry.faces import depth_normals, face_heading
from shapo_cli.geometry.rotations import axis_angle_to_matrix, rotation_about_y, rotation_angle_deg
from shapo_cli.types import Intrinsics

K = Intrinsics(300.0, 300.0, 160.0, 120.0, 320, 240)


def _raycast(mesh, camera_T_object: np.ndarray, scale: float) -> np.ndarray:
    """Depth (H, W) metres of a canonical mesh placed at ``camera_T_object`` (bbox diagonal ``scale``); 0 = miss."""
    V = (scale * mesh.vertices) @ camera_T_object[:3, :3].T + camera_T_object[:3, 3]
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(V.astype(np.float32)), o3d.core.Tensor(mesh.faces.astype(np.uint32)))
    u, v = np.meshgrid(np.arange(K.width), np.arange(K.height))
    d = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u, dtype=float)], -1)
    rays = np.concatenate([np.zeros_like(d), d], -1).reshape(-1, 6).astype(np.float32)
    t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().reshape(K.height, K.width)
    return np.where(np.isfinite(t), t, 0.0)  # rays have unit z, so t is the depth


def test_normals_of_a_plane_face_the_camera():
    n_true = np.array([0.3, -0.5, -0.81])
    n_true /= np.linalg.norm(n_true)
    p0 = np.array([0.0, 0.0, 1.0])  # the plane n . (x - p0) = 0
    u, v = np.meshgrid(np.arange(K.width), np.arange(K.height))
    d = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones(u.shape)], -1)
    depth = (n_true @ p0) / (d @ n_true)
    n = depth_normals(depth, K.K, stencil=3)
    inner = n[3:-3, 3:-3].reshape(-1, 3)
    assert np.isfinite(inner).all()
    np.testing.assert_allclose(inner, np.broadcast_to(n_true, inner.shape), atol=1e-6)
    assert np.isnan(n[:3]).all() and np.isnan(n[:, -3:]).all()  # the border has no central difference
    holed = depth.copy()
    holed[100, 100] = 0.0
    nh = depth_normals(holed, K.K, stencil=3)
    assert all(
        np.isnan(nh[v, u]).all() for v, u in ((100, 100), (100, 97), (100, 103), (97, 100), (103, 100))
    )
    assert np.isfinite(nh[100, 101]).all() and np.isfinite(nh[101, 101]).all()
    with pytest.raises(ValueError):
        depth_normals(depth, K.K, stencil=0)


def test_face_heading_is_the_faces_azimuth_modulo_90_degrees():
    rng = np.random.default_rng(0)
    for delta in (0.0, 0.2, -0.6, 0.7):
        az = delta + rng.choice([0.0, np.pi / 2, np.pi, -np.pi / 2], 400) + rng.normal(0, 0.05, 400)
        side = np.c_[np.cos(az), np.zeros(400), np.sin(az)]
        top = np.tile([0.0, 1.0, 0.0], (200, 1))  # top faces: no vote
        got, concentration, n = face_heading(np.concatenate([side, top]))
        assert abs(np.degrees(np.angle(np.exp(4j * (got - delta))) / 4)) < 0.5, (delta, got)
        assert n == 400 and concentration > 0.9


def test_no_heading_from_a_body_of_revolution_or_from_top_faces():
    az = np.linspace(-np.pi, np.pi, 720, endpoint=False)
    assert face_heading(np.c_[np.cos(az), np.zeros_like(az), np.sin(az)]) is None  # a cylinder's wall
    assert face_heading(np.tile([0.1, 1.0, 0.0], (500, 1))) is None
    assert face_heading(np.full((50, 3), np.nan)) is None


@pytest.mark.parametrize(("category", "seed"), [("camera", 3), ("laptop", 5)])
def test_the_scene_priors_turn_an_upright_box_onto_its_seen_faces(category, seed):
    from shapo_cli.geometry.upright import UPRIGHT_KEY
    from shapo_cli.infer.scene_priors import (
        FACES_KEY,
        ScenePriorConfig,
        apply_scene_priors,
        hints_from_poses,
    )
    from shapo_cli.io.masks import rle_encode
    from shapo_cli.synth.shapes import generate_object
    from shapo_cli.types import FramePoses, MaskRef, ObjectPose

    mesh = generate_object(category, seed)
    # a camera 35 deg above the table (about the camera's x axis), the object turned 40 deg on it
    R_true = axis_angle_to_matrix(np.array([np.pi - 0.6, 0.0, 0.0])) @ rotation_about_y(0.7)
    t, s = np.array([0.02, 0.0, 0.7]), 0.25
    T_true = np.eye(4)
    T_true[:3, :3], T_true[:3, 3] = R_true, t
    depth = _raycast(mesh, T_true, s)
    mask = depth > 0
    assert mask.sum() > 1500

    def estimate(turn_deg: float, upright: bool = True, cat: str = category) -> ObjectPose:
        T = T_true.copy()
        T[:3, :3] = R_true @ rotation_about_y(np.radians(turn_deg))  # right up axis, heading off
        extras = {UPRIGHT_KEY: {"tilt_deg": 0.0}} if upright else {}
        return ObjectPose(
            1, cat, T, np.ones(3) * 0.1, s, 0.9, mask=MaskRef(rle=rle_encode(mask)), extras=extras
        )

    # the up axis is marked as the scene's already: the upright step is off, the faces step runs
    faces_only = ScenePriorConfig(upright="off")
    for turn in (-25.0, 12.0, 30.0):
        result = apply_scene_priors(FramePoses(K, (estimate(turn),)), depth, faces_only)
        out, hint = result.poses.objects[0], result.hints[0]
        assert rotation_angle_deg(out.rotation, R_true) < 2.0, (category, turn)
        assert abs(out.extras[FACES_KEY]["turned_deg"] + turn) < 2.0
        assert hint.heading == "faces" and hint.heading_trusted and hint.upright
        assert hint.heading_turn_deg == out.extras[FACES_KEY]["turned_deg"]
        np.testing.assert_array_equal(hint.camera_T_object, out.camera_T_object)
        # the pose file's records say the same as the hints returned in memory
        (back,) = hints_from_poses(result.poses)
        assert (back.heading, back.heading_turn_deg, back.upright) == (
            hint.heading,
            hint.heading_turn_deg,
            True,
        )
    off = apply_scene_priors(
        FramePoses(K, (estimate(20.0),)), depth, ScenePriorConfig(upright="off", box_faces=False)
    )
    np.testing.assert_array_equal(off.poses.objects[0].camera_T_object, estimate(20.0).camera_T_object)
    assert off.hints[0].heading == "detector" and not off.hints[0].heading_trusted
    for alone in (estimate(20.0, upright=False), estimate(20.0, cat="mug")):  # no known up axis; not a box
        result = apply_scene_priors(
            FramePoses(K, (alone,)), depth, ScenePriorConfig(upright="off", mug_handle=False)
        )
        np.testing.assert_array_equal(result.poses.objects[0].camera_T_object, alone.camera_T_object)
        assert FACES_KEY not in result.poses.objects[0].extras and result.hints[0].heading == "detector"
