"""Refinement pieces: losses and their gradients, parameter groups, robustness flags, config, masks."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from analytic import BoxSDF, LinearTexture, box_extents, box_prior, render_boxes

from shapo_cli.errors import ShapoError
from shapo_cli.extract.octree import octree_extract, project_to_surface
from shapo_cli.geometry.rotations import axis_angle_to_matrix, axis_angle_to_matrix_torch, rotation_about_y
from shapo_cli.geometry.upright import fit_support_plane
from shapo_cli.io.masks import resolve_mask, rle_decode, rle_encode
from shapo_cli.refine.config import FLAT_KEYS, PRESETS, SECTIONS, RefineConfig, load_refine_config, replace
from shapo_cli.refine.losses import (
    ObservationBatch,
    PoseBatch,
    code_losses,
    fast_losses,
    paper_losses,
    to_camera,
    to_canonical,
)
from shapo_cli.refine.observe import observe_object
from shapo_cli.refine.optimizer import (
    FLAG_CONVERGED,
    FLAG_DIVERGED,
    FLAG_INSUFFICIENT,
    ObjectInit,
    _Params,
    build_optimizer,
    refine_objects,
)
from shapo_cli.types import Intrinsics, MaskRef, ObjectPose

K_SMALL = Intrinsics(300.0, 300.0, 159.5, 119.5, 320, 240)


def _Rx(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _pose(x: float = 0.0, z: float = 0.7, yaw: float = 0.6) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = _Rx(np.radians(-35)) @ rotation_about_y(yaw)
    T[:3, 3] = [x, 0.0, z]
    return T


@pytest.fixture(scope="module")
def box_frame():
    zs = np.zeros(64, np.float32)
    zs[:3] = [0.3, -0.2, 0.1]
    zt = np.zeros(64, np.float32)
    zt[:3] = [1.0, -0.5, 0.3]
    T = _pose()
    frame = render_boxes(K_SMALL, [(zs, zt, T, 0.2)])
    return frame, zs, zt, T


def _observation(box_frame, cfg=None):
    frame, zs, zt, T = box_frame
    cfg = cfg or RefineConfig()
    return observe_object(
        frame.depth, frame.color, K_SMALL.K, frame.mask == 1, T, 0.2, cfg, np.random.default_rng(0)
    )


# --- losses and gradients ---------------------------------------------------------------------------------


def test_canonical_camera_round_trip():
    g = torch.Generator().manual_seed(0)
    R = axis_angle_to_matrix_torch(torch.randn(2, 3, generator=g))
    t, s = torch.randn(2, 3, generator=g), torch.tensor([0.2, 0.5])
    x = torch.rand(2, 10, 3, generator=g) - 0.5
    assert torch.allclose(to_canonical(to_camera(x, R, t, s), R, t, s), x, atol=1e-5)


def _batch(ob, support: bool = False) -> ObservationBatch:
    """One object's whole Observation as a batch of one (every point, ray and column valid)."""
    one = lambda a: torch.tensor(a)[None]  # noqa: E731
    every = lambda a: torch.ones(1, len(a), dtype=torch.bool)  # noqa: E731
    extra = (one(ob.support), every(ob.support)) if support else ()
    return ObservationBatch(
        one(ob.points), one(ob.colors), every(ob.points), one(ob.free), every(ob.free), *extra
    )


def test_losses_vanish_at_the_truth(box_frame):
    frame, zs, zt, T = box_frame
    ob = _observation(box_frame)
    assert len(ob.points) > 500 and ob.free.shape[1:] == (RefineConfig().free_space.free_samples_per_ray, 3)
    R = torch.tensor(T[:3, :3], dtype=torch.float32)[None]
    t = torch.tensor(T[:3, 3], dtype=torch.float32)[None]
    codes = torch.tensor(zs)[None], torch.tensor(zt)[None]
    terms = fast_losses(BoxSDF(), LinearTexture(), *codes, PoseBatch(R, t, torch.tensor([0.2])), _batch(ob))
    assert terms["surface"].item() < 1e-8
    assert terms["free"].item() == 0.0
    assert terms["color"].item() < 1e-4
    # 15% too large: it must grow into observed free space.
    grown = fast_losses(BoxSDF(), LinearTexture(), *codes, PoseBatch(R, t, torch.tensor([0.23])), _batch(ob))
    assert grown["free"].item() > 1e-4


def test_support_plane_fit_ignores_outliers():
    rng = np.random.default_rng(0)
    n = np.array([0.0, -0.8, -0.6])  # towards a camera at the origin above the plane
    d = 0.5
    e1, e2 = np.array([1.0, 0.0, 0.0]), np.cross(n, [1.0, 0.0, 0.0])
    ab = rng.uniform(-0.3, 0.3, (700, 2))
    on = -d * n + ab[:, :1] * e1 + ab[:, 1:] * e2 + rng.normal(0, 0.001, (700, 1)) * n
    pts = np.concatenate([on, rng.uniform(-0.5, 0.5, (300, 3)) + [0, 0, 0.8]])
    fit = fit_support_plane(pts, rng, 0.005)
    assert fit is not None
    n_fit, d_fit, frac = fit
    assert np.degrees(np.arccos(min(1.0, n_fit @ n))) < 1.0 and abs(d_fit - d) < 2e-3 and frac > 0.65
    assert fit_support_plane(pts[:10], rng, 0.005) is None


@pytest.fixture(scope="module")
def box_on_floor():
    zs = np.zeros(64, np.float32)
    zs[:3] = [0.3, -0.2, 0.1]
    zt = np.zeros(64, np.float32)
    T = _pose()
    return render_boxes(K_SMALL, [(zs, zt, T, 0.2)], floor=True), zs, zt, T


def test_support_columns_lie_under_the_floor(box_on_floor):
    frame, zs, zt, T = box_on_floor
    cfg = RefineConfig()
    ob = observe_object(
        frame.depth, frame.color, K_SMALL.K, frame.mask == 1, T, 0.2, cfg, np.random.default_rng(0)
    )
    assert ob.support.shape[1:] == (cfg.free_space.free_samples_per_ray, 3) and len(ob.support) > 100
    # The plane through the box's bottom face: every column point is beneath it (along the box's up axis).
    from analytic import box_extents

    half_h = 0.1 * float(box_extents(torch.tensor(zs)[None])[0, 1])
    height = (ob.support - (T[:3, 3] - half_h * T[:3, 1])) @ T[:3, 1]
    assert height.max() < -0.5 * cfg.free_space.support_margin_m


def test_support_term_vanishes_at_the_truth_and_catches_sinking(box_on_floor):
    frame, zs, zt, T = box_on_floor
    cfg = RefineConfig()
    ob = observe_object(
        frame.depth, frame.color, K_SMALL.K, frame.mask == 1, T, 0.2, cfg, np.random.default_rng(0)
    )
    R = torch.tensor(T[:3, :3], dtype=torch.float32)[None]

    def support(t):
        pose = PoseBatch(R, torch.tensor(t, dtype=torch.float32)[None], torch.tensor([0.2]))
        codes = torch.tensor(zs)[None], torch.tensor(zt)[None]
        terms = fast_losses(
            BoxSDF(), LinearTexture(), *codes, pose, _batch(ob, support=True), with_color=False
        )
        return terms["support"].item()

    assert support(T[:3, 3]) == 0.0
    assert support(T[:3, 3] - 0.01 * T[:3, 1]) > 1e-3  # 1 cm into the table


def test_no_support_columns_without_a_plausible_plane(box_frame):
    # Only the wall behind the box (far from it, and 55 deg from its up axis): no support term.
    assert len(_observation(box_frame).support) == 0


def test_sensor_holes_in_the_mask_become_chamfer_targets(box_frame):
    frame, zs, zt, T = box_frame
    depth = frame.depth.copy()
    m = frame.mask == 1
    import cv2

    rim = m & ~cv2.erode(m.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    depth[rim] = 0.0  # the Kinect's edge holes
    cfg = RefineConfig()
    ob = observe_object(depth, frame.color, K_SMALL.K, m, T, 0.2, cfg, np.random.default_rng(0))
    assert len(ob.holes) == rim.sum()
    # Filled from the nearest valid mask pixel: close to the box surface (within a few mm).
    x = to_canonical(
        torch.tensor(ob.holes)[None],
        torch.tensor(T[:3, :3]).float()[None],
        torch.tensor(T[:3, 3]).float()[None],
        torch.tensor([0.2]),
    )
    assert BoxSDF()(x, torch.tensor(zs)[None]).abs().max().item() * 0.2 < 0.01
    off = observe_object(
        depth,
        frame.color,
        K_SMALL.K,
        m,
        T,
        0.2,
        RefineConfig().override(fill_holes=False),
        np.random.default_rng(0),
    )
    assert len(off.holes) == 0 and len(_observation(box_frame).holes) == 0


def _fd_setup(box_frame, paper: bool):
    """loss(z, omega, dt) in float64 for finite differences."""
    frame, zs, zt, T = box_frame
    ob = _observation(box_frame)
    P = torch.tensor(ob.points[:200], dtype=torch.float64)[None]
    C = torch.tensor(ob.colors[:200], dtype=torch.float64)[None]
    F = torch.tensor(ob.free[:50], dtype=torch.float64)[None]
    valid = torch.ones(1, P.shape[1], dtype=torch.bool)
    fvalid = torch.ones(1, F.shape[1], dtype=torch.bool)
    R0 = torch.tensor(T[:3, :3], dtype=torch.float64)[None]
    t0 = torch.tensor(T[:3, 3], dtype=torch.float64)[None]
    s = torch.tensor([0.2], dtype=torch.float64)
    z_tex = torch.tensor(zt, dtype=torch.float64)[None]
    grid = None
    if paper:
        with torch.no_grad():
            z0 = torch.tensor(zs, dtype=torch.float64)[None]
        grid = octree_extract(BoxSDF(), z0, 3, 5)
        grid.points = (grid.points + grid.normals * grid.sdf[..., None]).detach()  # the cell centres

    def loss(z, omega, dt):
        R = axis_angle_to_matrix_torch(omega) @ R0
        t = t0 + s[:, None] * dt
        if paper:
            p, n, g = project_to_surface(BoxSDF(), grid.points, z, normal_grad=True)  # the exact derivative
            surf = type(grid)(p, n, g, grid.valid, grid.counts, grid.evaluated, None)
            obs = ObservationBatch(P, C, valid, F, fvalid)
            terms = paper_losses(surf, PoseBatch(R, t, s), obs, with_color=False)
        else:
            # Colour is left out: by design it moves only z_tex (its pose/shape gradient is cut).
            obs = ObservationBatch(P, C, valid, F, fvalid)
            terms = fast_losses(
                BoxSDF(), LinearTexture(), z, z_tex, PoseBatch(R, t, s), obs, with_color=False
            )
        terms.update(code_losses(z, z_tex))
        return sum(terms.values()).sum()

    # Start away from the optimum so every term has a gradient.
    z = torch.tensor(zs, dtype=torch.float64)[None].clone()
    z[0, 0] += 0.2
    omega = torch.tensor([[0.05, -0.03, 0.04]], dtype=torch.float64)
    dt = torch.tensor([[0.02, -0.01, 0.03]], dtype=torch.float64)
    return loss, z, omega, dt


@pytest.mark.parametrize("paper", [False, True], ids=["fast", "paper"])
def test_gradients_match_finite_differences(box_frame, paper):
    loss, z, omega, dt = _fd_setup(box_frame, paper)
    args = [t.clone().requires_grad_(True) for t in (z, omega, dt)]
    grads = torch.autograd.grad(loss(*args), args)
    eps = 1e-7  # nearest-neighbour switches make the loss piecewise smooth: stay inside one piece
    for k, (which, idx) in enumerate(
        [(0, (0, 0)), (2, (0, 2)), (1, (0, 1))]
    ):  # code entry, translation, rotation
        plus = [t.clone() for t in (z, omega, dt)]
        minus = [t.clone() for t in (z, omega, dt)]
        plus[which][idx] += eps
        minus[which][idx] -= eps
        fd = (loss(*plus) - loss(*minus)).item() / (2 * eps)
        assert grads[which][idx].item() == pytest.approx(fd, rel=1e-3, abs=1e-8), k


# --- optimizer --------------------------------------------------------------------------------------------


def test_named_parameter_groups_scaled_by_confidence():
    prior = box_prior()
    inits = [
        ObjectInit("camera", _pose(), 0.2, confidence=1.0),
        ObjectInit("camera", _pose(0.1), 0.2, confidence=0.5),
    ]
    params = _Params(inits, prior, torch.device("cpu"))
    cfg = RefineConfig().override(optimize=("z_sdf", "rotation", "translation", "scale"))
    opt = build_optimizer(params, cfg, [1.0, 0.5])
    lr = {g["name"]: g["lr"] for g in opt.param_groups}
    assert lr["rotation/0"] == pytest.approx(cfg.lr.rotation)
    assert lr["rotation/1"] == pytest.approx(0.5 * cfg.lr.rotation)
    assert lr["z_tex/0"] == 0.0  # not optimized
    assert {n.split("/")[0] for n in lr} == {"z_sdf", "z_tex", "rotation", "translation", "scale"}
    # symmetric categories: the rotation rate scaled by lr_rotation_symmetric, other groups and categories as before
    cfg = RefineConfig().override(lr_rotation_symmetric=0.25)
    lr = {
        g["name"]: g["lr"]
        for g in build_optimizer(params, cfg, [1.0, 1.0], None, ["bottle", "mug"]).param_groups
    }
    assert lr["rotation/0"] == pytest.approx(0.25 * cfg.lr.rotation) and lr["rotation/1"] == pytest.approx(
        cfg.lr.rotation
    )
    assert lr["translation/0"] == pytest.approx(cfg.lr.translation)


def test_tilt_factor_scales_the_up_axis_increment_in_the_object_frame():
    prior = box_prior()
    R0 = _pose(0.4)[:3, :3] @ axis_angle_to_matrix(np.array([0.3, 0.0, 0.2]))
    T0 = np.eye(4)
    T0[:3, :3] = R0
    T0[:3, 3] = (0.0, 0.0, 0.6)
    inits = [ObjectInit("camera", T0, 0.2), ObjectInit("bottle", T0, 0.2)]
    w = torch.tensor([0.05, 0.2, -0.04])
    for factor in (1.0, 0.0, 0.5):
        params = _Params(inits, prior, torch.device("cpu"), tilt_factor=factor)
        with torch.no_grad():
            for leaf in params.leaves["rotation"]:
                leaf.copy_(w)
        R = params.stacked([0, 1])[2].detach().double().numpy()
        camera_frame = axis_angle_to_matrix(w.double().numpy()) @ R0
        # y-symmetric: always the camera-frame increment
        np.testing.assert_allclose(R[1], camera_frame, atol=1e-5)
        if factor == 1.0:  # the default: unchanged, a camera-frame increment for every object
            np.testing.assert_allclose(R[0], camera_frame, atol=1e-5)
        else:  # R0 exp(w'), w' = w with its x and z scaled: yaw about the object's own up axis keeps that axis
            w_obj = w.double().numpy() * (factor, 1.0, factor)
            np.testing.assert_allclose(R[0], R0 @ axis_angle_to_matrix(w_obj), atol=1e-5)
            if factor == 0.0:  # only yaw: the object's up axis stays the initial one
                np.testing.assert_allclose(R[0][:, 1], R0[:, 1], atol=1e-5)


def test_yaw_factor_scales_an_objects_heading_increment():
    prior = box_prior()
    T0 = _pose(0.4)
    w = torch.tensor([0.05, 0.2, -0.04])
    held = ObjectInit("camera", T0, 0.2, yaw_factor=0.0)
    free = ObjectInit("camera", T0, 0.2)
    params = _Params([held, free, ObjectInit("bottle", T0, 0.2, yaw_factor=0.0)], prior, torch.device("cpu"))
    with torch.no_grad():
        for leaf in params.leaves["rotation"]:
            leaf.copy_(w)
    R = params.stacked([0, 1, 2])[2].detach().double().numpy()
    R0 = T0[:3, :3]
    # the held camera: R0 exp(w') with w's y (the heading about its own up axis) zeroed, the tilt as given
    np.testing.assert_allclose(
        R[0], R0 @ axis_angle_to_matrix(w.double().numpy() * (1.0, 0.0, 1.0)), atol=1e-5
    )
    camera_frame = axis_angle_to_matrix(w.double().numpy()) @ R0
    np.testing.assert_allclose(R[1], camera_frame, atol=1e-5)  # yaw_factor 1: the camera-frame increment
    np.testing.assert_allclose(R[2], camera_frame, atol=1e-5)  # y-symmetric: no heading to hold


def test_headings_read_off_the_depth_refine_at_the_seen_heading_rate():
    from shapo_cli.infer.scene_priors import ObjectHint
    from shapo_cli.refine.run import _init_of

    prior = box_prior()
    obj = ObjectPose(1, "camera", _pose(0.4), np.ones(3) * 0.1, 0.2)
    cfg = RefineConfig().override(lr_rotation_seen_heading=0.25)
    faces = ObjectHint(instance_id=1, camera_T_object=obj.camera_T_object, upright=True, heading="faces")
    assert _init_of(obj, prior, "here", cfg, faces).yaw_factor == 0.25
    assert _init_of(obj, prior, "here", cfg, replace(faces, heading="handle")).yaw_factor == 0.25
    assert _init_of(obj, prior, "here", cfg, replace(faces, heading="detector")).yaw_factor == 1.0
    assert _init_of(obj, prior, "here", cfg).yaw_factor == 1.0
    # the option's earlier name (box faces only) is read as the new one, flat and in its section
    assert RefineConfig().override(lr_rotation_box_faces=0.5).lr.rotation_seen_heading == 0.5
    assert RefineConfig().override(lr={"rotation_box_faces": 0.5}).lr.rotation_seen_heading == 0.5
    assert load_refine_config(None, "infer").lr.rotation_seen_heading == 0.0


def test_too_few_depth_pixels_left_at_init(box_frame):
    frame, zs, zt, T = box_frame
    cfg = RefineConfig().override(iterations=20)
    tiny = np.zeros_like(frame.mask, dtype=bool)
    v, u = np.nonzero(frame.mask == 1)
    tiny[v[:10], u[:10]] = True
    T_init = T.copy()
    T_init[0, 3] += 0.02
    obs = [
        observe_object(frame.depth, frame.color, K_SMALL.K, tiny, T_init, 0.2, cfg, np.random.default_rng(0)),
        _observation(box_frame, cfg),
    ]
    res = refine_objects(
        box_prior(), [ObjectInit("camera", T_init, 0.2), ObjectInit("camera", T_init, 0.2)], obs, cfg
    )
    first, second = res.objects
    assert FLAG_INSUFFICIENT in first.flags
    np.testing.assert_allclose(first.camera_T_object, T_init)
    assert first.scale == 0.2 and first.iterations == 0
    assert FLAG_INSUFFICIENT not in second.flags and second.iterations > 0
    assert np.all(np.isfinite(second.camera_T_object))


def test_diverging_object_rolled_back(box_frame):
    cfg = RefineConfig().override(iterations=60, lr_scale=2.0, lr_translation=1.0)
    ob = _observation(box_frame, cfg)
    frame, zs, zt, T = box_frame
    res = refine_objects(box_prior(), [ObjectInit("camera", T, 0.23, zs, zt)], [ob], cfg)
    r = res.objects[0]
    assert FLAG_DIVERGED in r.flags
    assert np.all(np.isfinite(r.camera_T_object)) and np.isfinite(r.scale)
    assert 0.5 * 0.23 <= r.scale <= 2.0 * 0.23
    assert r.losses[r.best_iteration] == min(r.losses[: r.best_iteration + 1])


def test_the_run_stops_where_its_loss_history_says(box_frame):
    """The loop's flags and best iterate are those the stop tracker gives for the loss history it returns."""
    from shapo_cli.refine.stopping import CONVERGED, track

    frame, zs, zt, T = box_frame
    cfg = RefineConfig().override(
        mode="fast", iterations=80, min_iterations=5, patience=4, finish_iterations=0
    )
    res = refine_objects(
        box_prior(), [ObjectInit("camera", T, 0.21, zs, zt)], [_observation(box_frame, cfg)], cfg
    )
    r = res.objects[0]
    state = track(r.losses, cfg.schedule, cfg.guard)
    assert state.verdict == CONVERGED and FLAG_CONVERGED in r.flags
    assert state.iteration == len(r.losses) - 1 < 79 and state.best_iteration == r.best_iteration


def test_observation_batches_select_rows_on_the_state_device(box_frame):
    from shapo_cli.refine.optimizer import ObservationSampler, default_device

    cfg = RefineConfig()
    ob = _observation(box_frame, cfg)
    gens = [np.random.default_rng(0), np.random.default_rng(1)]
    sampler = ObservationSampler([ob, ob], cfg, gens, torch.device("cpu"))
    both, second = sampler.batch([0, 1]), sampler.batch([1])
    assert both.points.shape == (2, cfg.observe.n_surface_points, 3) and second.points.shape[0] == 1
    assert torch.equal(second.free, both.free[1:]) and torch.equal(
        second.support_valid, both.support_valid[1:]
    )
    assert second.holes is None and all(t.device.type == "cpu" for t in (both.points, both.free, both.valid))
    assert default_device(box_prior()) == torch.device("cpu")  # an analytic field without parameters


def test_nan_depth_is_ignored(box_frame):
    frame, zs, zt, T = box_frame
    depth = frame.depth.copy()
    depth[::7, ::5] = np.nan
    cfg = RefineConfig().override(iterations=10)
    ob = observe_object(depth, frame.color, K_SMALL.K, frame.mask == 1, T, 0.2, cfg, np.random.default_rng(0))
    assert np.all(np.isfinite(ob.points)) and np.all(np.isfinite(ob.free))
    res = refine_objects(box_prior(), [ObjectInit("camera", T, 0.2)], [ob], cfg)
    assert np.all(np.isfinite(res.objects[0].camera_T_object)) and np.isfinite(res.objects[0].losses).all()


def test_finishing_stage_goes_on_in_fast_mode(box_frame):
    """After the main run, ``finish_iterations`` fast-mode iterations continue from its best iterate: the budget,
    the loss trajectory and the progress callback run on, and the flags name both stages; paper mode has none."""
    frame, zs, zt, T = box_frame
    T_init = T.copy()
    T_init[:3, 3] += [0.01, -0.005, 0.01]
    cfg = RefineConfig().override(iterations=20, min_iterations=20, finish_iterations=30)
    seen: list[int] = []
    res = refine_objects(
        box_prior(),
        [ObjectInit("camera", T_init, 0.21)],
        [_observation(box_frame, cfg)],
        cfg,
        lambda it, loss: seen.append(it),
    )
    r = res.objects[0]
    assert r.iterations == 50 and len(r.losses) == 50 and res.stats["iterations"] == 50
    assert seen == list(range(50))
    assert r.flags[-1] == "finish_budget" and 20 <= r.best_iteration < 50
    main_only = refine_objects(
        box_prior(),
        [ObjectInit("camera", T_init, 0.21)],
        [_observation(box_frame, cfg)],
        cfg.override(finish_iterations=0),
    ).objects[0]
    assert main_only.iterations == 20
    error = lambda o: np.linalg.norm(o.camera_T_object[:3, 3] - T[:3, 3])  # noqa: E731
    assert error(r) < error(main_only)
    paper = PRESETS["paper"].override(iterations=3, min_iterations=3, end_lod=4, finish_iterations=30)
    assert (
        refine_objects(
            box_prior(), [ObjectInit("camera", T_init, 0.21)], [_observation(box_frame, paper)], paper
        )
        .objects[0]
        .iterations
        == 3
    )


def test_mismatched_inputs():
    with pytest.raises(ShapoError, match="observations"):
        refine_objects(box_prior(), [ObjectInit("camera", np.eye(4), 0.2)], [])


# --- config -----------------------------------------------------------------------------------------------


def test_config_presets_yaml_and_overrides(tmp_path):
    assert PRESETS["paper"].mode == "paper" and PRESETS["paper"].schedule.iterations == 200
    f = tmp_path / "r.yaml"
    f.write_text("iterations: 50\noptimize: [rotation, translation]\n")
    cfg = load_refine_config(f, "fast", iterations=70)
    assert cfg.schedule.iterations == 70 and cfg.optimize == ("rotation", "translation")
    f.write_text("iteratons: 5\n")
    with pytest.raises(ShapoError, match="iteratons"):
        load_refine_config(f)
    with pytest.raises(ShapoError, match="preset"):
        load_refine_config(None, "slow")
    with pytest.raises(ShapoError, match="mode"):
        RefineConfig().override(mode="magic")
    with pytest.raises(ShapoError, match="groups"):
        RefineConfig().override(optimize=("pose",))
    with pytest.raises(ShapoError, match="lr_rotation_tilt"):
        RefineConfig().override(lr_rotation_tilt=-0.5)
    with pytest.raises(ShapoError, match="lr_rotation_seen_heading"):
        RefineConfig().override(lr_rotation_seen_heading=-1.0)
    with pytest.raises(ShapoError, match="finish_iterations"):
        RefineConfig().override(finish_iterations=-1)


@pytest.mark.parametrize(
    "key", ["yaw_hypotheses", "code_search", "w_contact", "normal_grad", "resample_every"]
)
def test_options_left_off_give_a_one_line_hint(tmp_path, key):
    f = tmp_path / "old.yaml"
    f.write_text(f"{key}: 0\n")
    with pytest.raises(ShapoError, match="left off") as info:
        load_refine_config(f)
    msg = str(info.value)
    assert "\n" not in msg and str(f) in msg and key in msg and "experiments.md" in msg


def test_preset_file_lists_every_key():
    from importlib import resources

    import yaml

    text = resources.files("shapo_cli").joinpath("presets/refine.yaml").read_text(encoding="utf-8")
    data = yaml.safe_load(text)
    full = RefineConfig().to_dict()
    assert set(data) == set(full)
    for section in SECTIONS:
        assert set(data[section]) == set(full[section]), section
    assert load_refine_config(None, "fast", **data) == RefineConfig()


def test_flat_keys_of_older_files_land_in_their_sections(tmp_path):
    import yaml

    old = {"iterations": 40, "lr_z_sdf": 0.1, "w_support": 0.0, "finish_iterations": 0, "n_free_rays": 8}
    old |= {"max_model_points": 99, "huber_delta": 0.02, "confidence_lr": False, "finish_w_code_sdf": 0.5}
    f = tmp_path / "old.yaml"
    f.write_text(yaml.safe_dump(old))
    cfg = load_refine_config(f, "infer")
    assert cfg.schedule.iterations == 40 and cfg.lr.z_sdf == 0.1 and cfg.weights.support == 0.0
    assert (
        cfg.finish.iterations == 0 and cfg.free_space.n_free_rays == 8 and cfg.extract.max_model_points == 99
    )
    assert cfg.weights.huber_delta == 0.02 and not cfg.lr.confidence_lr and cfg.finish.w_code_sdf == 0.5
    assert cfg.lr.rotation_tilt == PRESETS["infer"].lr.rotation_tilt  # the rest is the preset's
    # every flat name maps to one section field, and a flat dump of a preset reads back as that preset
    for name, preset in PRESETS.items():
        flat = {k: getattr(getattr(preset, sec), key) for k, (sec, key) in FLAT_KEYS.items()}
        flat |= {k: v for k, v in preset.to_dict().items() if k not in SECTIONS}
        f.write_text(yaml.safe_dump({k: list(v) if isinstance(v, tuple) else v for k, v in flat.items()}))
        assert load_refine_config(f) == preset, name
        f.write_text(yaml.safe_dump(preset.to_dict()))
        assert load_refine_config(f) == preset, name


def test_unknown_refine_keys_name_the_file_and_the_nearest_key(tmp_path):
    f = tmp_path / "typo.yaml"
    f.write_text("iteratons: 5\n")
    with pytest.raises(
        ShapoError, match=r"typo.yaml: unknown refine option 'iteratons'; did you mean 'iterations'"
    ):
        load_refine_config(f)
    f.write_text("schedule:\n  patiense: 5\n")
    with pytest.raises(
        ShapoError, match=r"typo.yaml: unknown option 'schedule.patiense'; did you mean 'schedule.patience'"
    ):
        load_refine_config(f)
    f.write_text("lr:\n  yaw_hypotheses: 4\n")
    with pytest.raises(ShapoError, match="left off"):
        load_refine_config(f)
    f.write_text("schedule: 5\n")
    with pytest.raises(ShapoError, match="schedule: expected a mapping"):
        load_refine_config(f)
    f.write_text("- iterations\n")
    with pytest.raises(ShapoError, match="expected a mapping"):
        load_refine_config(f)


# --- masks ------------------------------------------------------------------------------------------------


def test_rle_round_trip_and_column_major():
    rng = np.random.default_rng(0)
    m = rng.random((7, 5)) > 0.6
    rle = rle_encode(m)
    np.testing.assert_array_equal(rle_decode(rle), m)
    # Column-major, background first: a single foreground pixel at (row 1, col 0) of a 2x2 image.
    assert rle_decode({"size": [2, 2], "counts": [1, 1, 2]}).tolist() == [[False, False], [True, False]]
    full = np.ones((2, 3), bool)
    assert rle_encode(full)["counts"][0] == 0


@pytest.mark.parametrize(
    "rle, match",
    [
        ({"size": [2, 2], "counts": [1, 1]}, "sum"),
        ({"size": [2], "counts": [4]}, "size"),
        ({"size": [2, 2], "counts": "abc"}, "compressed"),
        ({"size": [2, 2], "counts": [1, -1, 4]}, "counts"),
        ([1, 2], "mapping"),
    ],
)
def test_bad_rle(rle, match):
    with pytest.raises(ShapoError, match=match):
        rle_decode(rle, "objects/0/mask/rle")


def test_resolve_mask(tmp_path):
    import cv2

    ids = np.zeros((4, 6), np.int32)
    ids[1:3, 2:4] = 3
    cv2.imwrite(str(tmp_path / "m.png"), np.where(ids == 0, 255, ids).astype(np.uint8))
    m = resolve_mask(MaskRef(id=3, file="m.png"), 1, tmp_path, None, (4, 6))
    assert m.sum() == 4
    m2 = resolve_mask(None, 3, tmp_path, ids, (4, 6))
    np.testing.assert_array_equal(m, m2)
    m3 = resolve_mask(MaskRef(rle=rle_encode(ids == 3)), 9, tmp_path, None, (4, 6))
    np.testing.assert_array_equal(m, m3)
    with pytest.raises(ShapoError, match="no mask"):
        resolve_mask(None, 3, tmp_path, None, (4, 6), "objects/0/mask")
    with pytest.raises(ShapoError, match="frame is"):
        resolve_mask(None, 3, tmp_path, ids, (5, 6))


def test_texture_fine_tuning_returns_new_weights(box_frame):
    """Appendix B: the texture network's weights move too (lr 1e-5 by default), the prior's copy does not."""
    from analytic import AnalyticPrior

    from shapo_cli.prior.config import TextureNetConfig
    from shapo_cli.prior.fields import TextureField

    torch.manual_seed(0)
    tex = TextureField(TextureNetConfig(width=16, depth=1)).eval().requires_grad_(False)
    prior = AnalyticPrior(BoxSDF(), tex)
    before = {k: v.clone() for k, v in tex.state_dict().items()}
    frame, zs, zt, T = box_frame
    cfg = RefineConfig().override(iterations=5, fine_tune_texture=True, lr_texture_net=1e-3)
    res = refine_objects(prior, [ObjectInit("camera", T, 0.2, zs)], [_observation(box_frame, cfg)], cfg)
    assert res.texture_state is not None
    assert any(not torch.equal(res.texture_state[k], before[k]) for k in before)
    assert all(torch.equal(tex.state_dict()[k], before[k]) for k in before)


def test_runaway_check_of_start_against_end():
    from shapo_cli.refine.guard import runaway_reason

    T = _pose()
    moved = T.copy()
    moved[:3, 3] += [0.0, 0.0, 0.03]
    assert runaway_reason(T, 0.2, moved, 0.22, 1.5, 0.5) is None  # 3 cm and 10 %: a plausible refinement
    assert "scale x1.98" in runaway_reason(T, 0.2, T, 0.396, 1.5, 0.5)
    assert "scale x0.5" in runaway_reason(T, 0.2, T, 0.1, 1.5, 0.5)
    far = T.copy()
    far[:3, 3] += [0.12, 0.0, 0.0]
    assert "moved 12 cm" in runaway_reason(T, 0.2, far, 0.2, 1.5, 0.5)
    assert runaway_reason(T, 0.2, far, 0.2, 1.5, np.inf) is None  # a limit of inf: that test off
    bad = T.copy()
    bad[0, 3] = np.nan
    assert "non-finite" in runaway_reason(T, 0.2, bad, 0.2, 1.5, 0.5)
    assert "non-finite" in runaway_reason(T, 0.2, T, float("nan"), 1.5, 0.5)
    with pytest.raises(ShapoError, match="runaway_scale"):
        RefineConfig().override(runaway_scale=1.0)


def test_runaway_refinement_rolled_back_to_its_start_and_flagged(box_frame, monkeypatch):
    """An object whose refinement ends twice its size (lower loss or not) keeps its start pose, scale and codes,
    flagged ``runaway`` with the rejected end in extras.refine; a sane neighbour keeps its refined result."""
    import shapo_cli.refine.run as run_mod
    from shapo_cli.refine.optimizer import RefinedObject, RefineResult
    from shapo_cli.types import FramePoses

    frame, zs, zt, T = box_frame
    start = [ObjectPose(1, "camera", T, np.full(3, 0.1), 0.2, mask=MaskRef(id=1), z_sdf=zs, z_tex=zt)] * 2
    start[1] = replace(start[1], instance_id=2)
    near = T.copy()
    near[:3, 3] += 0.005

    def fake_refine(prior, inits, observations, cfg, progress=None, precision="auto"):
        objs = [
            RefinedObject(T, 0.396, zs + 1, zt, 5, [1.0, 0.5], {}, ["converged"]),
            RefinedObject(near, 0.21, zs, zt, 5, [1.0, 0.5], {}, ["converged"]),
        ]
        return RefineResult(objs + objs[: len(inits) - 2], 0.0)  # the heading rivals: no terms, never kept

    monkeypatch.setattr(run_mod, "refine_objects", fake_refine)
    poses, _ = run_mod.refine_frame(frame, FramePoses(K_SMALL, tuple(start)), box_prior(), RefineConfig())
    a, b = poses.objects
    assert a.extras["refine"]["flags"] == ["converged", "runaway"]
    np.testing.assert_allclose(a.camera_T_object, T)
    assert a.scale == 0.2 and np.array_equal(a.z_sdf, zs)
    rolled = a.extras["refine"]["rolled_back"]
    assert rolled["scale"] == 0.396 and "scale x1.98" in rolled["reason"]
    assert "runaway" not in b.extras["refine"]["flags"] and b.scale == 0.21
    np.testing.assert_allclose(b.camera_T_object, near)


def test_size_from_the_shape_or_the_start(box_frame, monkeypatch):
    """size_from shape: the refined code's tight box times the refined scale; detector: the start's canonical
    extents (size / scale) times the refined scale (the infer preset)."""
    import shapo_cli.refine.run as run_mod
    from shapo_cli.refine.optimizer import RefinedObject, RefineResult
    from shapo_cli.types import FramePoses

    frame, zs, zt, T = box_frame
    start = (
        ObjectPose(1, "camera", T, np.array([0.1, 0.12, 0.08]), 0.2, mask=MaskRef(id=1), z_sdf=zs, z_tex=zt),
    )

    def fake_refine(prior, inits, observations, cfg, progress=None, precision="auto"):
        # the camera and its heading rival (no terms: never kept)
        return RefineResult(
            [RefinedObject(T, 0.22, zs, zt, 5, [1.0, 0.5], {}, ["converged"])] * len(inits), 0.0
        )

    monkeypatch.setattr(run_mod, "refine_objects", fake_refine)
    shape, _ = run_mod.refine_frame(frame, FramePoses(K_SMALL, start), box_prior(), RefineConfig())
    ext = box_extents(torch.as_tensor(zs)[None])[0].numpy()
    np.testing.assert_allclose(shape.objects[0].size, 0.22 * ext, rtol=0.05)  # octree points: within a cell
    det, _ = run_mod.refine_frame(frame, FramePoses(K_SMALL, start), box_prior(), PRESETS["infer"])
    np.testing.assert_allclose(det.objects[0].size, np.array([0.1, 0.12, 0.08]) * 0.22 / 0.2)
    with pytest.raises(ShapoError, match="size_from 'mesh': expected one of shape, detector"):
        RefineConfig().override(size_from="mesh")


def test_refined_objects_are_scored_by_their_fit(box_frame, monkeypatch):
    """A refined object's score is its detection score times exp(-data / score.fit_scale), data its fit check at
    the end (surface term at every observed point + free-space term over its ray pool): an end off its depth
    scores lower than one on it. The parts are recorded in extras.refine.score; an object left at its start
    keeps its score, as does every object with the factor off; refining a refined estimate again starts from
    its detection score (not compounded)."""
    import shapo_cli.refine.run as run_mod
    from shapo_cli.refine.optimizer import FLAG_INSUFFICIENT, RefinedObject, RefineResult
    from shapo_cli.types import FramePoses

    frame, zs, zt, T = box_frame
    off_T = T.copy()
    off_T[0, 3] += 0.03  # 3 cm beside its depth
    start = tuple(
        ObjectPose(i + 1, "camera", P, np.full(3, 0.1), sz, score=sc, mask=MaskRef(id=1), z_sdf=zs, z_tex=zt)
        for i, (P, sz, sc) in enumerate([(T, 0.2, 0.8), (off_T, 0.2, 0.8), (T, 0.21, 0.6)])
    )

    def fake_refine(prior, inits, observations, cfg, progress=None, precision="auto"):
        # every object ends where it started; the third (scale 0.21) had too few depth points
        flags = [[FLAG_INSUFFICIENT] if it.scale == 0.21 else ["converged"] for it in inits]
        ends = [
            RefinedObject(it.camera_T_object, it.scale, zs, zt, 5, [1.0, 0.5], {}, f)
            for it, f in zip(inits, flags, strict=True)
        ]
        return RefineResult(ends, 0.0)

    monkeypatch.setattr(run_mod, "refine_objects", fake_refine)
    prior = box_prior()
    poses, _ = run_mod.refine_frame(frame, FramePoses(K_SMALL, start), prior, RefineConfig())
    on, off, few = poses.objects
    rec = on.extras["refine"]["score"]
    assert rec["detection"] == 0.8 and rec["fit"] == pytest.approx(np.exp(-rec["data"] / 0.002), rel=1e-4)
    assert on.score == pytest.approx(0.8 * np.exp(-rec["data"] / 0.002), rel=1e-4)
    assert off.extras["refine"]["score"]["data"] > 2 * rec["data"] and off.score < on.score
    assert few.score == 0.6 and "score" not in few.extras["refine"]
    ob = _observation(box_frame)
    direct = run_mod.fit_check(prior, "camera", T, 0.2, zs, ob, RefineConfig())
    assert direct == pytest.approx(rec["data"], rel=0.3)  # the same check on another draw of free-space rays
    again, _ = run_mod.refine_frame(frame, FramePoses(K_SMALL, (on,)), prior, RefineConfig())
    assert again.objects[0].extras["refine"]["score"]["detection"] == 0.8
    assert again.objects[0].score == pytest.approx(on.score, rel=0.3)
    unscored, _ = run_mod.refine_frame(
        frame, FramePoses(K_SMALL, start), prior, RefineConfig().override(score_fit_scale=0.0)
    )
    assert [o.score for o in unscored.objects] == [0.8, 0.8, 0.6]
    assert all("score" not in o.extras["refine"] for o in unscored.objects)
    assert run_mod.fit_factor(None, 0.002) is None and run_mod.fit_factor(0.004, 0.0) is None
    assert (
        run_mod.fit_factor(-1e-9, 0.002) == 1.0
    )  # a term just below 0 (rounding) is no better than a perfect fit
    for bad in (-0.001, float("nan"), float("inf")):
        with pytest.raises(ShapoError, match="score_fit_scale"):
            RefineConfig().override(score_fit_scale=bad)
    with pytest.raises(ShapoError, match="score_free_rays"):
        RefineConfig().override(score_free_rays=0)


def test_an_objects_refinement_does_not_depend_on_the_others_in_its_batch(box_frame):
    """Each object's random draws (observed points, free-space rays, extracted cells) are its own, keyed by its
    ``draw_key`` (its place in the batch by default): refined alone or beside another object, it ends the same;
    a rival with its key sees the same draws."""
    frame, zs, zt, T = box_frame
    cfg = RefineConfig().override(iterations=20, finish_iterations=20, extract_every=5, max_model_points=64)
    ob = _observation(box_frame, cfg)
    a = ObjectInit("camera", T, 0.21, zs, zt)
    other = ObjectInit("camera", _pose(0.05, 0.75, 0.2), 0.25, zs * 0.5, zt)
    alone = refine_objects(box_prior(), [a], [ob], cfg).objects[0]
    beside = refine_objects(box_prior(), [a, other], [ob, ob], cfg).objects[0]
    np.testing.assert_allclose(beside.camera_T_object, alone.camera_T_object, atol=1e-5)
    np.testing.assert_allclose(beside.z_sdf, alone.z_sdf, atol=1e-5)
    assert beside.losses == pytest.approx(alone.losses, rel=1e-4)
    # second in the batch with the first's key: the same draws, the same end
    keyed = refine_objects(box_prior(), [other, replace(a, draw_key=0)], [ob, ob], cfg).objects[1]
    np.testing.assert_allclose(keyed.camera_T_object, alone.camera_T_object, atol=1e-5)
    # another key: other draws, another end
    moved = refine_objects(box_prior(), [other, a], [ob, ob], cfg).objects[1]
    assert not np.allclose(moved.camera_T_object, alone.camera_T_object, atol=1e-7)
