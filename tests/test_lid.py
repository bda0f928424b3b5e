"""A closed top tells a can from a mug (geometry.lid) and the scene-priors step that relabels a mug as a can."""

from __future__ import annotations

import numpy as np

from shapo_cli.geometry.lid import lid_cue


def _body_points(top: str, seen_from: float = 0.3, elevation: bool = True, seed: int = 0) -> np.ndarray:
    """Object-frame points (canonical units) of an upright body of revolution (radius 0.2, height 0.7, axis at
    x = 0.05) seen from azimuth ``seen_from``: the camera-facing half of its wall and, seen from above
    (``elevation``), its top: ``top`` "lid" (a closed disc at the top), or "open" (the far half of the inner wall
    and the floor, a mug's inside)."""
    rng = np.random.default_rng(seed)
    axis = np.array([0.05, 0.0, 0.0])
    a = seen_from + rng.uniform(-np.pi / 2, np.pi / 2, 1500)
    parts = [axis + np.c_[0.2 * np.cos(a), rng.uniform(-0.35, 0.35, 1500), 0.2 * np.sin(a)]]
    if elevation and top == "lid":
        r, b = 0.2 * np.sqrt(rng.uniform(0, 1, 400)), rng.uniform(-np.pi, np.pi, 400)
        parts.append(axis + np.c_[r * np.cos(b), np.full(400, 0.35), r * np.sin(b)])
    elif elevation and top == "open":
        far = seen_from + np.pi + rng.uniform(-np.pi / 2, np.pi / 2, 300)
        parts.append(axis + np.c_[0.18 * np.cos(far), rng.uniform(0.0, 0.33, 300), 0.18 * np.sin(far)])
        r, b = 0.17 * np.sqrt(rng.uniform(0, 1, 100)), rng.uniform(-np.pi, np.pi, 100)
        parts.append(axis + np.c_[r * np.cos(b), np.full(100, -0.3), r * np.sin(b)])
    pts = np.concatenate(parts)
    return pts + rng.normal(0, 0.004, pts.shape)


def test_a_lid_near_the_axis_is_a_closed_top():
    cue = lid_cue(_body_points("lid"))
    assert cue is not None and cue.closed
    assert cue.lid_share > 0.95 and cue.axis_points > 100
    np.testing.assert_allclose(cue.centre, [0.05, 0.0], atol=0.01)  # the body's axis, not the box centre
    assert abs(cue.radius - 0.2) < 0.01


def test_an_open_top_or_an_unseen_one_is_not_closed():
    open_top = lid_cue(_body_points("open"))
    assert open_top is not None and not open_top.closed
    assert open_top.axis_points > 20 and open_top.lid_share < 0.2  # the floor lies near the axis, far below
    side = lid_cue(_body_points("lid", elevation=False))  # seen from the side: nothing near the axis
    assert side is not None and not side.closed and side.axis_points == 0
    assert lid_cue(_body_points("lid")[:20]) is None  # too few points


def _can_frame():
    """A camera looking 35 deg down at a can (radius 3 cm, height 10 cm) whose box centre is at ``t``:
    (intrinsics, depth (H, W) metres, upright rotation, centre, scale of the can)."""
    from shapo_cli.types import Intrinsics

    K = Intrinsics(300.0, 300.0, 160.0, 120.0, 320, 240)
    e = np.radians(180.0 + 35.0)
    R = np.array(
        [[1, 0, 0], [0, np.cos(e), -np.sin(e)], [0, np.sin(e), np.cos(e)]]
    )  # object y up in the image
    t = np.array([0.0, 0.0, 0.5])
    ext = np.array([0.06, 0.10, 0.06])
    s = float(np.linalg.norm(ext))
    seen_from = float(np.arctan2(*(R.T @ -t)[[2, 0]]))
    rng = np.random.default_rng(3)
    a = seen_from + rng.uniform(-np.pi / 2, np.pi / 2, 40000)
    wall = np.c_[0.03 * np.cos(a), rng.uniform(-0.05, 0.05, 40000), 0.03 * np.sin(a)]
    r, b = 0.03 * np.sqrt(rng.uniform(0, 1, 20000)), rng.uniform(-np.pi, np.pi, 20000)
    lid = np.c_[r * np.cos(b), np.full(20000, 0.05), r * np.sin(b)]
    P = np.concatenate([wall, lid]) @ R.T + t
    uv = np.round(P[:, :2] / P[:, 2:] * [K.fx, K.fy] + [K.cx, K.cy]).astype(int)
    depth = np.zeros((K.height, K.width))
    order = np.argsort(-P[:, 2])  # nearest last: it wins
    depth[uv[order, 1], uv[order, 0]] = P[order, 2]
    return K, depth, R, t, s


def _detected_mug(K, depth, R, t, s, shift=(0.0, 0.0, 0.0)):
    """The detector's mug on that can: box centre ``shift`` (object frame, metres) off the can's axis, a mug's
    box (wider along x, the handle side), the up axis already the scene's."""
    from shapo_cli.geometry.upright import UPRIGHT_KEY
    from shapo_cli.io.masks import rle_encode
    from shapo_cli.types import MaskRef, ObjectPose

    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t + R @ np.asarray(shift)
    size = np.array([0.085, 0.10, 0.062])
    return ObjectPose(
        1,
        "mug",
        T,
        size,
        float(np.linalg.norm(size)),
        0.8,
        z_sdf=np.ones(64, np.float32),
        z_tex=np.ones(64, np.float32),
        mask=MaskRef(rle=rle_encode(depth > 0)),
        extras={UPRIGHT_KEY: {"tilt_deg": 0.0}},
    )


def test_the_scene_priors_make_a_mug_with_a_lid_a_can():
    from shapo_cli.infer.scene_priors import LID_KEY, ScenePriorConfig, apply_scene_priors
    from shapo_cli.types import FramePoses

    K, depth, R, t, s = _can_frame()
    mug = _detected_mug(
        K, depth, R, t, s, shift=(0.012, 0.0, 0.0)
    )  # a mug's box centre lies towards its handle
    cfg = ScenePriorConfig(upright="off", handle_erode_px=0)
    means = {"can": (np.full(64, 2.0), np.full(64, 3.0))}
    result = apply_scene_priors(FramePoses(K, (mug,)), depth, cfg, codes=lambda c: means[c])
    can = result.poses.objects[0]
    assert can.category == "can" and can.class_id == 4
    assert can.extras[LID_KEY]["from"] == "mug" and can.extras[LID_KEY]["lid_share"] > 0.9
    assert np.linalg.norm(can.translation - t) < 0.004  # moved onto the body's axis (it was 1.2 cm off)
    np.testing.assert_array_equal(can.rotation, R)
    np.testing.assert_allclose(can.size, [0.062, 0.10, 0.062])  # the mug's box without the handle
    assert abs(can.scale - np.linalg.norm(can.size)) < 1e-12
    np.testing.assert_array_equal(can.z_sdf, means["can"][0])
    np.testing.assert_array_equal(can.z_tex, means["can"][1])
    assert result.hints[0].heading == "detector"  # a can has no heading to read
    without_codes = apply_scene_priors(FramePoses(K, (mug,)), depth, cfg).poses.objects[0]
    assert (
        without_codes.category == "can" and without_codes.z_sdf is None
    )  # the refinement starts at the mean
    off = apply_scene_priors(FramePoses(K, (mug,)), depth, ScenePriorConfig(upright="off", closed_top=False))
    assert off.poses.objects[0].category == "mug"


def test_a_mug_seen_from_the_side_stays_a_mug():
    from shapo_cli.infer.scene_priors import LID_KEY, ScenePriorConfig, apply_scene_priors
    from shapo_cli.types import FramePoses

    K, depth, R, t, s = _can_frame()
    lidless = depth.copy()
    # a view that shows no top: keep only the pixels of the wall (the lid's pixels lie above the wall's top edge)
    P = np.stack(np.meshgrid(np.arange(K.width), np.arange(K.height)), -1)
    ray = np.c_[(P[..., 0].ravel() - K.cx) / K.fx, (P[..., 1].ravel() - K.cy) / K.fy, np.ones(P[..., 0].size)]
    X = (ray * depth.ravel()[:, None] - t) @ R  # object frame
    near_top = (np.abs(X[:, 1] - 0.05) < 0.004).reshape(depth.shape)
    lidless[near_top] = 0.0
    mug = _detected_mug(K, lidless, R, t, s)
    out = apply_scene_priors(
        FramePoses(K, (mug,)), lidless, ScenePriorConfig(upright="off", handle_erode_px=0)
    )
    assert out.poses.objects[0].category == "mug" and LID_KEY not in out.poses.objects[0].extras
