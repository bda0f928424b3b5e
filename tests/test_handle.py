"""A mug's heading from the handle in its points (geometry.handle) and the scene-priors stage that uses it."""

from __future__ import annotations

import numpy as np
import pytest

from shapo_cli.geometry.handle import (
    body_circle,
    fit_circle,
    geometric_circle,
    handle_azimuth,
    hidden_points,
    seen_handle,
    shape_heading_turn,
    turned_about_body,
)


def _mug_points(
    heading: float, handle: bool = True, seen_from: float = 0.3, seed: int = 0, face: float | None = None
) -> np.ndarray:
    """Object-frame points (canonical units) of an upright mug seen from azimuth ``seen_from``: the camera-facing
    half of a body cylinder (radius 0.25, axis at x = -0.1: the bbox centre sits between body and handle), and a
    handle loop in the vertical plane at azimuth ``heading`` reaching 0.15 beyond the body: both faces of a tube
    0.03 thick, or with ``face`` only the face toward the camera, that far off the loop's plane (0: the plane)."""
    rng = np.random.default_rng(seed)
    a = seen_from + rng.uniform(-np.pi / 2, np.pi / 2, 1500)
    y = rng.uniform(-0.3, 0.3, 1500)
    axis = np.array([-0.1, 0.0, 0.0])
    body = axis + np.c_[0.25 * np.cos(a), y, 0.25 * np.sin(a)]
    parts = [body]
    if handle:
        u = rng.uniform(0.0, np.pi, 300)  # a half-ring from the body wall out and back
        radial = 0.25 + 0.15 * np.sin(u)
        hy = 0.15 * np.cos(u)
        side = 0.015 * rng.choice([-1.0, 1.0], 300)  # the tube's two faces
        d = np.array([np.cos(heading), 0.0, np.sin(heading)])
        n = np.array([-np.sin(heading), 0.0, np.cos(heading)])
        if face is not None:
            side = np.full(300, face * np.sign(np.sin(seen_from - heading)))  # the side toward the camera
        parts.append(axis + radial[:, None] * d + hy[:, None] * [0, 1, 0] + side[:, None] * n)
    return np.concatenate(parts) + rng.normal(0, 0.004, (sum(len(p) for p in parts), 3))


def test_circle_fit_is_exact_on_an_arc():
    t = np.linspace(0.2, 2.0, 50)
    centre, r = fit_circle(np.c_[1.5 + 0.7 * np.cos(t), -0.4 + 0.7 * np.sin(t)])
    np.testing.assert_allclose(centre, [1.5, -0.4], atol=1e-9)
    assert abs(r - 0.7) < 1e-9


def test_geometric_circle_fit_is_exact_on_an_arc_from_a_rough_start():
    t = np.linspace(0.2, 1.6, 40)
    centre, r = geometric_circle(
        np.c_[1.5 + 0.7 * np.cos(t), -0.4 + 0.7 * np.sin(t)], np.array([1.2, 0.0]), 0.4
    )
    np.testing.assert_allclose(centre, [1.5, -0.4], atol=1e-7)
    assert abs(r - 0.7) < 1e-7


FITS = ("algebraic", "seen")


def _deg_off(phi: float, heading: float) -> float:
    """|phi - heading| in degrees, wrapped to [0, 180]; both in radians."""
    return abs(float(np.degrees(np.angle(np.exp(1j * (phi - heading))))))


def _short_arc_mug(seed: int, heading: float = 0.9, seen_from: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """Object-frame points (canonical units) of a far upright mug and the camera centre (3,): 120° of its body
    (radius 0.25, axis at x = -0.1) around azimuth ``seen_from`` and a flat handle loop at ``heading`` near the
    arc's end, with depth noise (0.01) along the camera's rays: what a small mug in Kinect-like depth leaves once
    its mask is eroded."""
    rng = np.random.default_rng(seed)
    camera = 7.0 * np.array([np.cos(seen_from), 0.1, np.sin(seen_from)])
    a = seen_from + rng.uniform(-np.pi / 3, np.pi / 3, 500)
    body = np.c_[0.25 * np.cos(a), rng.uniform(-0.3, 0.3, 500), 0.25 * np.sin(a)]
    u = rng.uniform(0.0, np.pi, 100)
    loop = np.c_[
        (0.25 + 0.15 * np.sin(u)) * np.cos(heading),
        0.15 * np.cos(u),
        (0.25 + 0.15 * np.sin(u)) * np.sin(heading),
    ]
    X = np.concatenate([body, loop]) + [-0.1, 0.0, 0.0]
    rays = (camera - X) / np.linalg.norm(camera - X, axis=1, keepdims=True)
    return X + rng.normal(0.0, 0.01, (len(X), 1)) * rays, camera


def test_a_short_arc_keeps_the_body_circle_the_camera_could_see():
    """The algebraic fit of a short noisy arc with its handle shrinks to a circle across the arc (the handle then
    reads 20° off); the geometric fit finds the body, and ``seen`` takes it because the crossing circle would hide
    the seen points on its near half. Without the camera, or asked for ``algebraic``, the algebraic circle stays."""
    heading = 0.9
    for seed in range(4):
        pts, camera = _short_arc_mug(seed, heading)
        crossing, seen = body_circle(pts, camera, "algebraic"), body_circle(pts, camera, "seen")
        assert np.linalg.norm(crossing[0] - [-0.1, 0.0]) > 0.15 and crossing[1] < 0.2, crossing
        assert np.linalg.norm(seen[0] - [-0.1, 0.0]) < 0.04 and abs(seen[1] - 0.25) < 0.03, seen
        band = pts[(pts[:, 1] > seen[2][0]) & (pts[:, 1] < seen[2][1])][:, [0, 2]]
        cam = camera[[0, 2]]
        assert hidden_points(band, *crossing[:2], cam) > 2 * hidden_points(band, *seen[:2], cam)
        for same in (body_circle(pts), body_circle(pts, None, "seen")):
            np.testing.assert_array_equal(same[0], crossing[0])
            assert same[1:] == crossing[1:]
        off = {fit: _deg_off(handle_azimuth(pts, camera=camera, circle=fit)[0], heading) for fit in FITS}
        assert off["algebraic"] > 15.0 and off["seen"] < 5.0, off
    with pytest.raises(ValueError, match="conic"):
        body_circle(pts, camera, "conic")


def test_the_seen_handle_gives_the_heading():
    for heading in (0.0, 1.0, 2.5, -2.0):
        phi, n = handle_azimuth(_mug_points(heading, seen_from=heading))
        assert _deg_off(phi, heading) < 3.0, (heading, phi)
        assert n >= 15


def test_the_seen_face_of_a_thick_handle_is_moved_back_onto_its_mid_plane():
    """The camera sees only the face of the handle toward it: their mean lies half the handle's thickness off its
    mid-plane, toward the camera's side; given ``camera``, the heading is the mid-plane's."""
    from shapo_cli.geometry.handle import PROCEDURAL_HALF_THICKNESS

    heading, half = 0.4, 0.03
    for seen_from in (heading + 1.0, heading - 1.0):  # from the handle's either side
        camera = 5.0 * np.array([np.cos(seen_from), 0.3, np.sin(seen_from)])
        # the body circle from the body alone (the first 1500 points), so that only the handle differs
        mid = _mug_points(heading, seen_from=seen_from, face=0.0)
        plane, _ = handle_azimuth(mid[:1500], around=mid)
        pts = _mug_points(heading, seen_from=seen_from, face=half)  # the same points, the handle's moved
        raw, _ = handle_azimuth(pts[:1500], around=pts)
        moved, _ = handle_azimuth(pts[:1500], around=pts, camera=camera, half_thickness=half)
        procedural, _ = handle_azimuth(
            pts[:1500], around=pts, camera=camera, half_thickness=PROCEDURAL_HALF_THICKNESS
        )
        toward = np.sign(np.sin(seen_from - heading))
        assert np.degrees(raw - plane) * toward > 2.0, (raw, plane)  # the seen face pulls toward the camera
        assert abs(np.degrees(moved - plane)) < 0.5, (moved, plane)
        assert (
            0.0 < np.degrees(procedural - plane) * toward < np.degrees(raw - plane) * toward
        )  # less than half
        assert handle_azimuth(pts[:1500], around=pts, camera=camera)[0] == raw  # not moved unless asked
    assert 0.0 < PROCEDURAL_HALF_THICKNESS < half


def test_no_heading_without_a_handle():
    assert handle_azimuth(_mug_points(0.0, handle=False)) is None
    assert handle_azimuth(_mug_points(0.0)[:20]) is None  # too few points


def test_a_handle_beside_the_points_is_found_around_them():
    """The body circle and rows come from the mug's own points; the handle is looked for ``around`` them."""
    heading = 1.3
    pts = _mug_points(heading, seen_from=heading)
    body = pts[:1500]  # _mug_points puts the body first, then the handle loop
    assert handle_azimuth(body) is None
    phi, n = handle_azimuth(body, around=pts)
    assert _deg_off(phi, heading) < 3.0, phi
    assert n >= 15


def test_the_search_region_is_the_widened_box_less_the_masks():
    from shapo_cli.infer.scene_priors import handle_search_region

    mask = np.zeros((40, 60), bool)
    mask[10:20, 20:30] = True  # a 10 x 10 box
    other = np.zeros_like(mask)
    other[:, 33:] = True
    region = handle_search_region(mask, other, 0.3)  # 3 px around the box
    expected = np.zeros_like(mask)
    expected[7:23, 17:33] = True
    expected[10:20, 20:30] = False
    np.testing.assert_array_equal(region, expected)
    assert not handle_search_region(np.zeros_like(mask), None, 0.3).any()


def _mug_frame():
    """A camera looking 30 deg down at a mug whose handle points to the camera's right and slightly away:
    (intrinsics, depth (H, W) metres, handle pixels (H, W) bool, true rotation, centre, scale)."""
    from shapo_cli.geometry.rotations import rotation_about_y
    from shapo_cli.types import Intrinsics

    K = Intrinsics(300.0, 300.0, 160.0, 120.0, 320, 240)
    Rx = np.array([[1, 0, 0], [0, np.cos(2.62), -np.sin(2.62)], [0, np.sin(2.62), np.cos(2.62)]])
    R_true = Rx @ rotation_about_y(0.6)
    t, s = np.array([0.0, 0.0, 0.6]), 0.2
    seen_from = float(np.arctan2(*(R_true.T @ -t)[[2, 0]]))  # azimuth of the camera in the object frame
    parts = [_mug_points(0.0, seen_from=seen_from, seed=k) for k in range(12)]
    pts = np.concatenate(parts)
    is_handle = np.concatenate([np.arange(len(p)) >= 1500 for p in parts])  # body first, then the handle
    P = (s * pts) @ R_true.T + t
    uv = np.round(P[:, :2] / P[:, 2:] * [K.fx, K.fy] + [K.cx, K.cy]).astype(int)
    depth = np.zeros((K.height, K.width))
    handle = np.zeros(depth.shape, bool)
    order = np.argsort(-P[:, 2])  # nearest last: it wins
    depth[uv[order, 1], uv[order, 0]] = P[order, 2]
    handle[uv[order, 1], uv[order, 0]] = is_handle[order]
    return K, depth, handle, R_true, t, s


def test_the_scene_priors_turn_an_upright_mug_to_its_handle():
    from shapo_cli.geometry.rotations import rotation_about_y
    from shapo_cli.geometry.upright import UPRIGHT_KEY
    from shapo_cli.infer.scene_priors import HANDLE_KEY, ScenePriorConfig, apply_scene_priors
    from shapo_cli.io.masks import rle_encode
    from shapo_cli.types import FramePoses, MaskRef, ObjectPose

    K, depth, _, R_true, t, s = _mug_frame()
    mask = depth > 0
    T = np.eye(4)
    T[:3, :3] = R_true @ rotation_about_y(np.radians(100.0))  # the detector's handle side: 100 deg off
    T[:3, 3] = t
    mug = ObjectPose(
        1,
        "mug",
        T,
        np.array([0.12, 0.1, 0.1]),
        s,
        0.9,
        mask=MaskRef(rle=rle_encode(mask)),
        extras={UPRIGHT_KEY: {"tilt_deg": 0.0}},
    )
    # the up axis is marked as the scene's already: the upright step is off, the handle step runs
    cfg = ScenePriorConfig(upright="off", handle_erode_px=0)
    result = apply_scene_priors(FramePoses(K, (mug,)), depth, cfg)
    out, hint = result.poses.objects[0], result.hints[0]
    err = np.degrees(np.arccos(np.clip((np.trace(out.rotation.T @ R_true) - 1) / 2, -1, 1)))
    assert err < 5.0, err
    assert abs(abs(out.extras[HANDLE_KEY]["turned_deg"]) - 100.0) < 5.0
    assert hint.heading == "handle" and hint.heading_turn_deg == out.extras[HANDLE_KEY]["turned_deg"]
    assert hint.heading_trusted  # the refinement moves a handle-read heading at lr_rotation_seen_heading
    # handle_half_thickness reaches the read: the mean moves away from the camera's side, a few degrees here
    moved = apply_scene_priors(
        FramePoses(K, (mug,)),
        depth,
        ScenePriorConfig(upright="off", handle_erode_px=0, handle_half_thickness=0.02),
    ).poses.objects[0]
    shift = moved.extras[HANDLE_KEY]["turned_deg"] - out.extras[HANDLE_KEY]["turned_deg"]
    assert 0.5 < abs(shift) < 5.0, shift
    switched_off = apply_scene_priors(
        FramePoses(K, (mug,)), depth, ScenePriorConfig(upright="off", mug_handle=False)
    )
    np.testing.assert_array_equal(switched_off.poses.objects[0].camera_T_object, T)
    not_upright = ObjectPose(
        1, "mug", T, mug.size, s, 0.9, mask=mug.mask
    )  # without a known up axis: left alone
    left = apply_scene_priors(FramePoses(K, (not_upright,)), depth, cfg)
    np.testing.assert_array_equal(left.poses.objects[0].camera_T_object, T)
    assert left.hints[0].heading == "detector" and not left.hints[0].upright


def test_a_mug_seen_from_above_keeps_its_handle_rows():
    """Seen from above, the inner floor and the far inner wall hold most of a mug's points; the handle's rows are
    taken from the observed height range, not from where most points lie (which slides below the handle)."""
    rng = np.random.default_rng(3)
    heading, seen_from = 0.8, 2.0
    axis = np.array([-0.1, 0.0, 0.0])
    r = np.sqrt(rng.uniform(0.0, 0.23**2, 10000))
    a = rng.uniform(-np.pi, np.pi, 10000)
    floor = axis + np.c_[r * np.cos(a), np.full(10000, -0.27), r * np.sin(a)]
    a = seen_from + np.pi + rng.uniform(-np.pi / 2, np.pi / 2, 1500)  # the inner wall facing the camera
    wall = axis + np.c_[0.23 * np.cos(a), rng.uniform(-0.27, 0.3, 1500), 0.23 * np.sin(a)]
    pts = np.concatenate([_mug_points(heading, seen_from=seen_from), floor, wall])
    phi, n = handle_azimuth(pts)
    assert _deg_off(phi, heading) < 5.0, phi
    assert n >= 15


def test_a_stray_patch_does_not_pull_the_heading():
    """Points of something else just outside the body (another object's edge in the mask) on the far side of
    the body from the handle: the densest window of azimuth is the handle's."""
    rng = np.random.default_rng(4)
    heading = -1.0
    pts = _mug_points(heading, seen_from=heading)
    stray = (
        np.array([-0.1, 0.0, 0.0])
        + np.c_[
            0.33 * np.cos(heading + 2.2) + rng.normal(0, 0.01, 40),
            rng.uniform(-0.2, 0.2, 40),
            0.33 * np.sin(heading + 2.2) + rng.normal(0, 0.01, 40),
        ]
    )
    phi, _ = handle_azimuth(np.concatenate([pts, stray]))
    assert _deg_off(phi, heading) < 5.0, phi


def test_a_handle_the_mask_left_out_is_found_beside_it():
    """The detector's mask stops short of the handle: the scene priors look for it in the mask's widened box, but
    not in another object's mask."""
    from shapo_cli.geometry.rotations import rotation_about_y
    from shapo_cli.geometry.upright import UPRIGHT_KEY
    from shapo_cli.infer.scene_priors import HANDLE_KEY, ScenePriorConfig, apply_scene_priors
    from shapo_cli.io.masks import rle_encode
    from shapo_cli.types import FramePoses, MaskRef, ObjectPose

    K, depth, handle, R_true, t, s = _mug_frame()
    body = (depth > 0) & ~handle
    assert handle.sum() > 30
    T = np.eye(4)
    T[:3, :3] = R_true @ rotation_about_y(np.radians(100.0))
    T[:3, 3] = t
    size = np.array([0.12, 0.1, 0.1])
    mug = ObjectPose(
        1, "mug", T, size, s, 0.9, mask=MaskRef(rle=rle_encode(body)), extras={UPRIGHT_KEY: {"tilt_deg": 0.0}}
    )
    cfg = ScenePriorConfig(upright="off", handle_erode_px=0)
    out = apply_scene_priors(FramePoses(K, (mug,)), depth, cfg).poses.objects[0]
    err = np.degrees(np.arccos(np.clip((np.trace(out.rotation.T @ R_true) - 1) / 2, -1, 1)))
    assert err < 5.0, err
    # the handle's pixels belong to another detection: no handle is seen, the heading stays the detector's
    cover = np.zeros_like(body)
    rows, cols = np.nonzero(handle)
    cover[rows.min() - 2 : rows.max() + 3, cols.min() - 2 : cols.max() + 3] = True
    other = ObjectPose(2, "can", np.eye(4), size, s, 0.5, mask=MaskRef(rle=rle_encode(cover & ~body)))
    covered = apply_scene_priors(FramePoses(K, (mug, other)), depth, cfg).poses.objects[0]
    assert HANDLE_KEY not in covered.extras
    np.testing.assert_array_equal(covered.camera_T_object, T)


def _loop_sdf(heading: float, axis=(-0.1, 0.0)):
    """An SDF (points (A, M, 3) -> (A, M)) of a handle tube alone: the loop of ``_mug_points`` at azimuth
    ``heading`` (radians) about the vertical axis through ``axis`` (x, z), 0.015 thick."""
    u = np.linspace(0.0, np.pi, 200)
    d = np.array([np.cos(heading), 0.0, np.sin(heading)])
    loop = (
        np.array([axis[0], 0.0, axis[1]])
        + (0.25 + 0.15 * np.sin(u))[:, None] * d
        + np.c_[0 * u, 0.15 * np.cos(u), 0 * u]
    )

    def sdf_at(X):
        X = np.asarray(X, dtype=np.float64)
        return np.linalg.norm(X[..., None, :] - loop, axis=-1).min(-1) - 0.015

    return sdf_at


def test_points_turned_about_the_body_keep_their_height_and_radius():
    centre = np.array([-0.1, 0.2])
    p = np.array([[0.3, 0.05, 0.2], [-0.1, -0.2, 0.6]])  # azimuths 0 and 90 deg about the centre
    out = turned_about_body(p, centre, np.radians([0.0, 30.0]))
    assert out.shape == (2, 2, 3)
    np.testing.assert_allclose(out[0], p, atol=1e-12)
    v = out[1][:, [0, 2]] - centre
    np.testing.assert_allclose(np.degrees(np.arctan2(v[:, 1], v[:, 0])), [30.0, 120.0], atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), [0.4, 0.4], atol=1e-12)
    np.testing.assert_allclose(out[1][:, 1], p[:, 1])


@pytest.mark.parametrize("offset_deg", [0.0, 4.0, -9.0])
def test_the_shape_scan_turns_the_seen_handle_onto_the_shapes(offset_deg):
    """Handle points read at heading 0 (the body's points apart, the handle looked for around them); a shape
    whose handle lies ``offset_deg`` away: the scan finds that turn (within a step), and the seen handle is the
    handle's points, not the body's."""
    pts = _mug_points(0.0, seen_from=0.8)
    body = pts[:1500]  # _mug_points: the body first
    handle = seen_handle(body, around=pts)
    assert handle is not None and 200 < len(handle.points) <= 300
    np.testing.assert_allclose(handle.centre, [-0.1, 0.0], atol=0.01)
    turn = shape_heading_turn(_loop_sdf(np.radians(offset_deg)), handle)
    assert abs(turn - offset_deg) <= 0.5, turn
    assert handle_azimuth(body, around=pts)[1] == len(handle.points)  # handle_azimuth reads the same points


def test_a_refined_mug_is_scored_by_how_its_shape_agrees_with_its_handle():
    from shapo_cli.infer.scene_priors import (
        HANDLE_KEY,
        ScenePriorConfig,
        agreement_factor,
        score_by_handle_agreement,
    )
    from shapo_cli.io.masks import rle_encode
    from shapo_cli.types import FramePoses, MaskRef, ObjectPose

    K, depth, _, R_true, t, s = _mug_frame()
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R_true, t
    record = {"turned_deg": 12.0, "points": 40}
    mug = ObjectPose(
        1,
        "mug",
        T,
        np.array([0.12, 0.1, 0.1]),
        s,
        0.8,
        z_sdf=np.zeros(4),
        mask=MaskRef(rle=rle_encode(depth > 0)),
        extras={HANDLE_KEY: record},
    )
    unread = ObjectPose(2, "mug", T, mug.size, s, 0.7, z_sdf=np.zeros(4), mask=mug.mask)  # no handle read
    cfg = ScenePriorConfig(handle_erode_px=0)
    for shape_deg, turned in [(0.0, False), (11.0, True)]:
        out = score_by_handle_agreement(
            FramePoses(K, (mug, unread)), depth, lambda z, h=shape_deg: _loop_sdf(np.radians(h)), cfg
        )
        got, other = out.objects
        rec = got.extras[HANDLE_KEY]
        assert abs(rec["shape_turn_deg"] - shape_deg) <= 1.0, rec
        assert rec["turned_deg"] == 12.0 and rec["points"] == 40  # the read's record kept
        assert rec["score_factor"] == pytest.approx(
            agreement_factor(rec["shape_turn_deg"], 6.0, 3.0), abs=1e-6
        )
        assert (rec["score_factor"] < 0.3) == turned  # 11 deg: exp(-(11 - 6) / 3) = 0.19
        assert got.score == pytest.approx(0.8 * rec["score_factor"], rel=1e-5)
        np.testing.assert_array_equal(got.camera_T_object, T)  # only the score changes
        assert other is unread
    off = FramePoses(K, (mug,))
    assert score_by_handle_agreement(off, depth, None, ScenePriorConfig(handle_agreement=False)) is off
    assert agreement_factor(-5.9, 6.0, 3.0) == 1.0
    assert agreement_factor(9.0, 6.0, 3.0) == pytest.approx(np.exp(-1.0))
    with pytest.raises(Exception, match="handle_agreement_scale_deg"):
        ScenePriorConfig(handle_agreement_scale_deg=0.0)
