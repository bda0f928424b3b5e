"""Quarter-turn heading hypotheses (refine/headings.py): the turn that explains the depth is taken, and only it."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from analytic import box_prior, render_boxes
from test_refine import K_SMALL, _pose

import shapo_cli.refine.run as run_mod
from shapo_cli.errors import ShapoError
from shapo_cli.refine.config import PRESETS, RefineConfig, load_refine_config
from shapo_cli.refine.headings import choose_heading, heading_scores, turned_about_up
from shapo_cli.refine.observe import observe_object
from shapo_cli.refine.optimizer import RefinedObject, RefineResult
from shapo_cli.types import FramePoses, MaskRef, ObjectPose


def _yaw_between(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Rotation angle (degrees) of Ra^T Rb."""
    c = (np.trace(Ra.T @ Rb) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(c, -1, 1))))


def test_turns_about_the_objects_own_up_axis():
    T = _pose(0.1, 0.8, 0.4)
    T90 = turned_about_up(T, 90.0)
    np.testing.assert_allclose(T90[:3, 3], T[:3, 3])  # centre fixed
    np.testing.assert_allclose(T90[:3, 1], T[:3, 1], atol=1e-12)  # up axis fixed
    assert _yaw_between(T[:3, :3], T90[:3, :3]) == pytest.approx(90.0)
    np.testing.assert_allclose(turned_about_up(turned_about_up(T90, 180.0), 90.0), T, atol=1e-12)


class _CameraSDF(torch.nn.Module):
    """A box body with a lens: a smaller box protruding from its +z face (not symmetric under a half turn)."""

    def forward(self, x: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        def box(p, half):
            q = p.abs() - torch.tensor(half)
            return q.clamp(min=0).norm(dim=-1) + q.max(dim=-1).values.clamp(max=0)

        lens = x - torch.tensor([0.0, 0.0, 0.2])
        return torch.minimum(box(x, [0.3, 0.2, 0.15]), box(lens, [0.1, 0.1, 0.08]))


def test_scores_tell_a_half_turn_from_the_truth():
    """Points on the camera-facing side (lens included) of the true pose; the estimate is a half turn off."""
    sdf = _CameraSDF()
    g = torch.Generator().manual_seed(0)
    x = (torch.rand(1, 20000, 3, generator=g) - 0.5) * 0.9
    x = x[0][sdf(x, None)[0].abs() < 0.004]
    x = x[x[:, 2] > 0.0]  # the front half, as a camera in front of it sees
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 1.0]
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # object +z towards the camera (camera at -z of the object)
    s = 0.2
    points = (T[:3, :3] @ (s * x.numpy().T)).T + T[:3, 3]
    estimate = turned_about_up(T, 180.0)
    scores = heading_scores(sdf, np.zeros(4), estimate, s, points, np.zeros((0, 6, 3)))
    assert int(np.argmin(scores)) == 2 and scores[2] < 0.05 * scores[0]
    choice = choose_heading(scores, margin=0.2)
    assert choice.turn == 2 and choice.degrees == 180.0
    assert choose_heading(scores[[2, 1, 0, 3]], margin=0.2).turn == 0  # the estimate already best: kept


def _start(T, zs, zt, category: str = "camera"):
    return FramePoses(
        K_SMALL, (ObjectPose(1, category, T, np.full(3, 0.1), 0.2, mask=MaskRef(id=1), z_sdf=zs, z_tex=zt),)
    )


def _box_scene():
    """(code, true pose, frame): one analytic box rendered with the code as both its shape and appearance."""
    zs = np.zeros(64, np.float32)
    zs[:3] = [0.3, -0.2, 0.1]
    T = _pose()
    return zs, T, render_boxes(K_SMALL, [(zs, zs, T, 0.2)])


def _refine_inits(monkeypatch, frame, start, cfg):
    """refine_frame with the optimisation replaced by one that returns its starts: what the heading test chose."""
    seen = []

    def fake_refine(prior, inits, observations, cfg, progress=None, precision="auto"):
        seen.extend(inits)
        return RefineResult(
            [RefinedObject(i.camera_T_object, i.scale, i.z_sdf, i.z_tex, 1, [1.0], {}, []) for i in inits],
            0.0,
        )

    monkeypatch.setattr(run_mod, "refine_objects", fake_refine)
    poses, _ = run_mod.refine_frame(frame, start, box_prior(), cfg)
    return seen, poses


def test_a_quarter_turned_camera_starts_from_the_heading_its_depth_shows(monkeypatch):
    zs = np.zeros(64, np.float32)
    zs[:3] = [0.3, -0.2, 0.1]
    zt = np.zeros(64, np.float32)
    T = _pose()
    frame = render_boxes(K_SMALL, [(zs, zt, T, 0.2)])
    seen, poses = _refine_inits(monkeypatch, frame, _start(turned_about_up(T, 90.0), zs, zt), RefineConfig())
    # the box is symmetric under a half turn: either way back is the truth
    err = _yaw_between(T[:3, :3], seen[0].camera_T_object[:3, :3])
    assert min(err, 180.0 - err) < 1e-6
    rec = poses.objects[0].extras["refine"]["heading"]
    assert rec["turned_deg"] in (90.0, 270.0) and rec["scores"][0] == 1.0 and min(rec["scores"]) < 0.8
    # the right heading is kept; the paper preset and heading_turns 1 do not test
    seen, poses = _refine_inits(monkeypatch, frame, _start(T, zs, zt), RefineConfig())
    np.testing.assert_allclose(seen[0].camera_T_object, T)
    assert poses.objects[0].extras["refine"]["heading"]["turned_deg"] == 0.0
    for cfg in (PRESETS["paper"], RefineConfig().override(heading_turns=1)):
        seen, poses = _refine_inits(monkeypatch, frame, _start(turned_about_up(T, 90.0), zs, zt), cfg)
        np.testing.assert_allclose(seen[0].camera_T_object, turned_about_up(T, 90.0))
        assert "heading" not in poses.objects[0].extras["refine"]


def test_heading_options_are_checked(tmp_path):
    with pytest.raises(ShapoError, match="heading_categories: unknown teapot"):
        RefineConfig().override(heading_categories=["teapot"])
    with pytest.raises(ShapoError, match="heading_margin"):
        RefineConfig().override(heading_margin=1.5)
    f = tmp_path / "r.yaml"
    f.write_text("headings:\n  categories: [camera]\n  turns: 2\n")
    cfg = load_refine_config(f)
    assert cfg.headings.categories == ("camera",) and cfg.headings.turns == 2 and cfg.headings.margin == 0.3


def test_the_observation_does_not_depend_on_the_heading():
    """The turn happens after observe_object: its points, free space and support columns use only the centre, the
    scale and the up axis, which a turn about the up axis keeps."""
    zs = np.zeros(64, np.float32)
    T = _pose()
    frame = render_boxes(K_SMALL, [(zs, zs, T, 0.2)], floor=True)
    a, b = (
        observe_object(
            frame.depth,
            frame.color,
            K_SMALL.K,
            frame.mask == 1,
            P,
            0.2,
            RefineConfig(),
            np.random.default_rng(0),
        )
        for P in (T, turned_about_up(T, 90.0))
    )
    for name in ("points", "free", "support"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name))


def test_a_runaway_after_a_turn_goes_back_to_the_turned_start(monkeypatch):
    zs, T, frame = _box_scene()

    def runaway(prior, inits, observations, cfg, progress=None, precision="auto"):
        return RefineResult(
            [
                RefinedObject(i.camera_T_object, 3 * i.scale, i.z_sdf, i.z_tex, 1, [1.0], {}, [])
                for i in inits
            ],
            0.0,
        )

    monkeypatch.setattr(run_mod, "refine_objects", runaway)
    poses, _ = run_mod.refine_frame(
        frame, _start(turned_about_up(T, 90.0), zs, zs), box_prior(), RefineConfig()
    )
    o = poses.objects[0]
    assert "runaway" in o.extras["refine"]["flags"] and o.scale == 0.2
    err = _yaw_between(T[:3, :3], np.asarray(o.camera_T_object)[:3, :3])
    assert min(err, 180.0 - err) < 1e-6  # the turned start, not the detector's heading


def _fake_terms(seen: list, own: float, rival: float):
    """A ``refine_objects`` that returns its starts (recorded in ``seen``), the object's with final surface term
    ``own`` and its rival's with ``rival`` (free-space terms 0.01)."""

    def refine(prior, inits, observations, cfg, progress=None, precision="auto"):
        seen[:] = inits
        terms = [{"surface": own, "free": 0.01}, {"surface": rival, "free": 0.01}]
        return RefineResult(
            [
                RefinedObject(i.camera_T_object, i.scale, i.z_sdf, i.z_tex, 1, [1.0], t, [])
                for i, t in zip(inits, terms[: len(inits)], strict=True)
            ],
            0.0,
        )

    return refine


def test_the_half_turn_rival_is_kept_only_when_it_explains_the_data_better(monkeypatch):
    """Each tested camera is refined a second time from the half turn of its start, in the same batch; its end
    replaces the object's when its final surface + free terms are rival_margin below the object's own."""
    zs, T, frame = _box_scene()
    seen = []
    for own, rival, kept in ((0.05, 0.02, True), (0.05, 0.045, False)):
        monkeypatch.setattr(run_mod, "refine_objects", _fake_terms(seen, own, rival))
        poses, _ = run_mod.refine_frame(frame, _start(T, zs, zs), box_prior(), RefineConfig())
        assert len(seen) == 2  # the camera and its rival
        np.testing.assert_allclose(seen[1].camera_T_object, turned_about_up(seen[0].camera_T_object, 180.0))
        o = poses.objects[0]
        rec = o.extras["refine"]["heading"]["rival"]
        assert rec["kept"] is kept and rec["scores"] == pytest.approx([own + 0.01, rival + 0.01])
        np.testing.assert_allclose(o.camera_T_object, (seen[1] if kept else seen[0]).camera_T_object)
        np.testing.assert_allclose(
            rec["other_camera_T_object"], (seen[0] if kept else seen[1]).camera_T_object
        )
    # off: no rival refined
    poses, _ = run_mod.refine_frame(
        frame, _start(T, zs, zs), box_prior(), RefineConfig().override(heading_rival=False)
    )
    assert len(seen) == 1 and "rival" not in poses.objects[0].extras["refine"]["heading"]
    with pytest.raises(ShapoError, match="heading_rival_margin"):
        RefineConfig().override(heading_rival_margin=1.0)


def test_where_the_heading_test_turned_a_half_turn_the_rival_has_its_own_margin(monkeypatch):
    """A camera the quarter-turn test turned by a half turn has the detector's heading as its rival: the rival
    ends there when its terms are turned_rival_margin below the turned end's; unturned cameras keep
    rival_margin."""
    zs, T, frame = _box_scene()
    seen = []
    # the rival's terms 0.055 against the own end's 0.06: below at margin 0, not at 0.3
    monkeypatch.setattr(run_mod, "refine_objects", _fake_terms(seen, 0.05, 0.045))
    for half_turned, margin, kept in ((True, 0.3, False), (True, 0.0, True), (False, 0.0, False)):
        scores = np.array([1.0, 2.0, 0.1, 2.0]) if half_turned else np.array([1.0, 2.0, 2.0, 2.0])
        monkeypatch.setattr(run_mod, "heading_scores", lambda *a, scores=scores, **k: scores)
        cfg = RefineConfig().override(heading_turned_rival_margin=margin)
        poses, _ = run_mod.refine_frame(frame, _start(T, zs, zs), box_prior(), cfg)
        rec = poses.objects[0].extras["refine"]["heading"]
        assert rec["turned_deg"] == (180.0 if half_turned else 0.0)
        assert rec["rival"]["kept"] is kept
        # the rival's start is the half turn of the (turned) start: the detector's heading where it was turned
        start = turned_about_up(T, 180.0) if half_turned else T
        np.testing.assert_allclose(seen[0].camera_T_object, start, atol=1e-9)
        np.testing.assert_allclose(seen[1].camera_T_object, turned_about_up(start, 180.0), atol=1e-9)
    with pytest.raises(ShapoError, match="heading_turned_rival_margin"):
        RefineConfig().override(heading_turned_rival_margin=-0.1)


def test_where_the_heading_test_turned_a_quarter_the_detector_heading_is_refined_too(monkeypatch):
    """With heading_detector_rival (the default), a camera the test turned by a quarter turn is also refined
    from the detector's heading and its half turn (in the same batch, after the half-turn rival); the better of the two
    (by rival_margin, the detector's heading standing) replaces the object's end when its terms are
    detector_rival_margin below it. Unturned objects, and the option off, refine no more ends."""
    zs, T, frame = _box_scene()
    seen = []

    def refine(surface):
        def run(prior, inits, observations, cfg, progress=None, precision="auto"):
            seen[:] = inits
            return RefineResult(
                [
                    RefinedObject(i.camera_T_object, i.scale, i.z_sdf, i.z_tex, 1, [1.0], t, [])
                    for i, t in zip(inits, [{"surface": v, "free": 0.01} for v in surface], strict=False)
                ],
                0.0,
            )

        return run

    on = RefineConfig()  # the default: on, margin 0
    quarter = np.array([1.0, 0.1, 2.0, 2.0])
    # (own, its half-turn rival, detector, detector's half turn), margin -> the end kept (0: own)
    for surface, margin, kept in (
        ((0.05, 0.05, 0.02, 0.05), 0.0, 1),
        ((0.05, 0.05, 0.045, 0.05), 0.0, 1),
        ((0.05, 0.05, 0.045, 0.05), 0.3, 0),  # 0.055 is not 0.3 below 0.06
        ((0.05, 0.05, 0.06, 0.05), 0.0, 0),
        ((0.05, 0.05, 0.04, 0.01), 0.0, 2),  # the half turn beats the detector's heading by rival_margin
    ):
        monkeypatch.setattr(run_mod, "refine_objects", refine(surface))
        monkeypatch.setattr(run_mod, "heading_scores", lambda *a, **k: quarter)
        cfg = on.override(heading_detector_rival_margin=margin)
        poses, _ = run_mod.refine_frame(frame, _start(T, zs, zs), box_prior(), cfg)
        assert len(seen) == 4
        np.testing.assert_allclose(seen[0].camera_T_object, turned_about_up(T, 90.0), atol=1e-9)
        np.testing.assert_allclose(seen[2].camera_T_object, T, atol=1e-9)
        np.testing.assert_allclose(seen[3].camera_T_object, turned_about_up(T, 180.0), atol=1e-9)
        o = poses.objects[0]
        rec = o.extras["refine"]["heading"]
        assert rec["turned_deg"] == 90.0 and rec["detector"]["kept"] == kept
        assert rec["detector"]["scores"] == pytest.approx(
            [surface[0] + 0.01, surface[2] + 0.01, surface[3] + 0.01]
        )
        assert len(rec["detector"]["fits"]) == 3 and len(rec["detector"]["ends"]) == 2
        np.testing.assert_allclose(o.camera_T_object, seen[[0, 2, 3][kept]].camera_T_object)
        fit = rec["detector"]["fits"][kept]
        assert o.extras["refine"]["score"]["data"] == pytest.approx(fit)
    # not turned, or the option off: the half-turn rival alone
    for scores, cfg in (
        (np.array([1.0, 2.0, 2.0, 2.0]), on),
        (quarter, RefineConfig().override(heading_detector_rival=False)),
    ):
        monkeypatch.setattr(run_mod, "heading_scores", lambda *a, scores=scores, **k: scores)
        poses, _ = run_mod.refine_frame(frame, _start(T, zs, zs), box_prior(), cfg)
        assert len(seen) == 2 and "detector" not in poses.objects[0].extras["refine"]["heading"]


def test_rival_ends_can_be_judged_by_their_fit_checks(monkeypatch):
    """Both ends' fit checks are recorded (own, rival) whatever judges them; with heading_rival_judge fit they
    decide instead of the final terms, and the kept end's check is its score's (computed once)."""
    zs, T, frame = _box_scene()
    seen, calls = [], []
    # the final terms favour the rival (0.02 against 0.05); the checks say what each case gives
    monkeypatch.setattr(run_mod, "refine_objects", _fake_terms(seen, 0.05, 0.02))
    for judge, fits, kept in (
        ("terms", (0.004, 0.001), True),
        ("terms", (0.001, 0.004), True),
        ("fit", (0.001, 0.004), False),
        ("fit", (0.004, 0.001), True),
        ("fit", (0.004, 0.0035), False),  # within the margin
    ):

        def check(prior, category, camera_T_object, scale, z_sdf, ob, cfg, fits=fits):
            calls.append(camera_T_object)
            own = np.allclose(camera_T_object, seen[0].camera_T_object)
            return fits[0] if own else fits[1]

        monkeypatch.setattr(run_mod, "fit_check", check)
        calls.clear()
        start = _start(T, zs, zs)
        cfg = RefineConfig().override(heading_rival_judge=judge)
        poses, _ = run_mod.refine_frame(frame, start, box_prior(), cfg)
        o = poses.objects[0]
        rec = o.extras["refine"]["heading"]["rival"]
        assert rec["judge"] == judge and rec["kept"] is kept
        assert rec["fits"] == pytest.approx(list(fits)) and rec["scores"] == pytest.approx([0.06, 0.03])
        np.testing.assert_allclose(o.camera_T_object, (seen[1] if kept else seen[0]).camera_T_object)
        assert rec["other_scale"] == pytest.approx(seen[0 if kept else 1].scale)
        assert len(calls) == 2  # the two ends, once each
        fit = fits[1] if kept else fits[0]
        assert o.score == pytest.approx(start.objects[0].score * np.exp(-fit / cfg.score.fit_scale))
        assert o.extras["refine"]["score"]["data"] == pytest.approx(fit)
    with pytest.raises(ShapoError, match="heading_rival_judge 'best' is not one of terms, fit"):
        RefineConfig().override(heading_rival_judge="best")


def test_a_seen_heading_is_also_refined_freed_and_kept_only_when_it_explains_the_data_better(monkeypatch):
    """A mug whose heading the scene priors read off its depth (held: lr_rotation_seen_heading 0) is refined a
    second time from the same start with its heading at seen_rival_rate, in the same batch and with the same
    draws; the freed end replaces the held one when its final surface + free terms are seen_rival_margin lower."""
    from dataclasses import replace

    from shapo_cli.infer.scene_priors import ObjectHint

    zs, T, frame = _box_scene()
    start = _start(T, zs, zs, "mug")
    hint = ObjectHint(instance_id=1, camera_T_object=T, upright=True, heading="handle")
    cfg = load_refine_config(None, "infer")
    assert cfg.headings.seen_rival == ("laptop", "mug") and cfg.lr.rotation_seen_heading == 0.0
    seen = []

    def fake(held, freed):
        def refine(prior, inits, observations, cfg, progress=None, precision="auto"):
            seen[:] = inits
            # the freed end: turned a little, so that which end was kept shows
            ends = [inits[0].camera_T_object, turned_about_up(inits[0].camera_T_object, 5.0)]
            terms = [{"surface": held, "free": 0.0}, {"surface": freed, "free": 0.0}]
            return RefineResult(
                [
                    RefinedObject(e, i.scale, i.z_sdf, i.z_tex, 1, [1.0], t, [])
                    for i, e, t in zip(inits, ends[: len(inits)], terms[: len(inits)], strict=True)
                ],
                0.0,
            )

        return refine

    for held, freed, kept in ((0.05, 0.04, True), (0.05, 0.047, False)):
        monkeypatch.setattr(run_mod, "refine_objects", fake(held, freed))
        poses, _ = run_mod.refine_frame(frame, start, box_prior(), cfg, hints=[hint])
        assert len(seen) == 2
        assert (seen[0].yaw_factor, seen[1].yaw_factor) == (0.0, cfg.headings.seen_rival_rate)
        np.testing.assert_allclose(seen[1].camera_T_object, seen[0].camera_T_object)  # the same start
        assert seen[1].draw_key == 0  # ... and the same draws as its object
        rec = poses.objects[0].extras["refine"]["heading"]["seen_rival"]
        assert rec["kept"] is kept and rec["scores"] == pytest.approx([held, freed])
        assert rec["rate"] == cfg.headings.seen_rival_rate
        turned = turned_about_up(T, 5.0)
        np.testing.assert_allclose(poses.objects[0].camera_T_object, turned if kept else T, atol=1e-9)
        np.testing.assert_allclose(rec["other_camera_T_object"], T if kept else turned, atol=1e-9)
    # no rival: a heading the detector set, a category not listed, no hints, or the rival's rate the held one's
    for c, h, hs in (
        (cfg, replace(hint, heading="detector"), True),
        (cfg.override(heading_seen_rival=("laptop",)), hint, True),
        (cfg, hint, False),
        (cfg.override(heading_seen_rival_rate=0.0), hint, True),
    ):
        poses, _ = run_mod.refine_frame(frame, start, box_prior(), c, hints=[h] if hs else None)
        assert len(seen) == 1 and "heading" not in poses.objects[0].extras["refine"]
    # off in the default (hybrid) preset; the options are checked
    assert RefineConfig().headings.seen_rival == ()
    with pytest.raises(ShapoError, match="heading_seen_rival: unknown cup"):
        RefineConfig().override(heading_seen_rival=("cup",))
    with pytest.raises(ShapoError, match="heading_seen_rival_margin"):
        RefineConfig().override(heading_seen_rival_margin=1.0)
    with pytest.raises(ShapoError, match="heading_seen_rival_rate"):
        RefineConfig().override(heading_seen_rival_rate=-0.1)


def test_a_seen_blend_ends_between_the_held_and_the_freed_end(monkeypatch):
    """Objects of seen_blend end seen_blend_weight of the way from the held end to the freed one, whichever fits
    the depth better: a freed end turned 8 deg ends turned 8 w deg, with the codes and scale between the two."""
    from shapo_cli.infer.scene_priors import ObjectHint

    zs, T, frame = _box_scene()
    start = _start(T, zs, zs, "laptop")
    hint = ObjectHint(instance_id=1, camera_T_object=T, upright=True, heading="faces")

    def refine(prior, inits, observations, cfg, progress=None, precision="auto"):
        freed = turned_about_up(inits[0].camera_T_object, 8.0)
        freed[:3, 3] += [0.01, 0.0, 0.0]
        return RefineResult(
            [
                RefinedObject(inits[0].camera_T_object, 0.2, zs, zs, 1, [1.0], {"surface": 0.05}, []),
                RefinedObject(freed, 0.2 * np.e, zs + 1.0, zs - 1.0, 1, [1.0], {"surface": 0.01}, []),
            ],
            0.0,
        )

    monkeypatch.setattr(run_mod, "refine_objects", refine)
    # the start-fit check off: here the start is the truth, and it would keep it
    cfg = load_refine_config(None, "infer").override(
        heading_seen_blend=("laptop",), heading_seen_blend_weight=0.25, start_fit=()
    )
    poses, _ = run_mod.refine_frame(frame, start, box_prior(), cfg, hints=[hint])
    o = poses.objects[0]
    np.testing.assert_allclose(o.camera_T_object[:3, :3], turned_about_up(T, 2.0)[:3, :3], atol=1e-9)
    np.testing.assert_allclose(o.camera_T_object[:3, 3], T[:3, 3] + [0.0025, 0.0, 0.0], atol=1e-9)
    assert o.scale == pytest.approx(0.2 * np.exp(0.25))
    np.testing.assert_allclose(o.z_sdf, zs + 0.25)
    rec = o.extras["refine"]["heading"]["seen_rival"]
    assert rec["blend"] == 0.25 and rec["kept"] is False
    # ends a quarter turn apart are two basins, not two estimates: the margin chooses (the freed end fits better)
    turn = {"deg": 90.0}

    def far(prior, inits, observations, cfg, progress=None, precision="auto"):
        freed = turned_about_up(inits[0].camera_T_object, turn["deg"])
        return RefineResult(
            [
                RefinedObject(inits[0].camera_T_object, 0.2, zs, zs, 1, [1.0], {"surface": 0.05}, []),
                RefinedObject(freed, 0.2, zs, zs, 1, [1.0], {"surface": 0.01}, []),
            ],
            0.0,
        )

    monkeypatch.setattr(run_mod, "refine_objects", far)
    o = run_mod.refine_frame(frame, start, box_prior(), cfg, hints=[hint])[0].objects[0]
    np.testing.assert_allclose(o.camera_T_object, turned_about_up(T, 90.0), atol=1e-9)
    assert o.extras["refine"]["heading"]["seen_rival"]["kept"] is True
    assert "blend" not in o.extras["refine"]["heading"]["seen_rival"]
    with pytest.raises(ShapoError, match="heading_seen_blend_weight"):
        RefineConfig().override(heading_seen_blend_weight=1.5)
    with pytest.raises(ShapoError, match="heading_seen_blend: unknown cup"):
        RefineConfig().override(heading_seen_blend=("cup",))
