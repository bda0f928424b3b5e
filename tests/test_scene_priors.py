"""The scene-priors stage (infer.scene_priors): its config, its per-object hints, and how they reach the
refinement and the engine. The box-face and handle steps on rendered depth: test_faces.py, test_handle.py."""

from __future__ import annotations

from dataclasses import FrozenInstanceError

import numpy as np
import pytest

from shapo_cli.errors import ShapoError
from shapo_cli.geometry.rotations import axis_angle_to_matrix, rotation_about_y
from shapo_cli.geometry.upright import UPRIGHT_KEY
from shapo_cli.infer.scene_priors import (
    FACES_KEY,
    HANDLE_KEY,
    ObjectHint,
    ScenePriorConfig,
    apply_scene_priors,
    hints_from_poses,
    resnap_refined,
)
from shapo_cli.types import FramePoses, Intrinsics, ObjectPose

K = Intrinsics(300.0, 300.0, 160.0, 120.0, 320, 240)
# a camera looking 40 deg down at a table: the table's normal in the OpenCV camera frame
CAMERA_R_WORLD = axis_angle_to_matrix(np.radians([40.0, 0.0, 0.0])) @ np.diag([1.0, -1.0, -1.0])


def _object(i: int, category: str, tilt_deg: float, yaw: float, extras=None) -> ObjectPose:
    T = np.eye(4)
    T[:3, :3] = (
        axis_angle_to_matrix(np.radians([0.0, 0.0, tilt_deg])) @ CAMERA_R_WORLD @ rotation_about_y(yaw)
    )
    T[:3, 3] = [0.1 * i - 0.2, 0.0, 0.8]
    return ObjectPose(i, category, T, np.full(3, 0.1), 0.2, 0.9, extras=dict(extras or {}))


def test_the_config_is_keyword_only_frozen_and_checked():
    with pytest.raises(TypeError):
        ScenePriorConfig("plane")  # positional switches are what this config replaces
    cfg = ScenePriorConfig(upright="objects", box_faces=False)
    with pytest.raises(FrozenInstanceError):
        cfg.upright = "off"
    assert cfg.to_dict() == {
        "upright": "objects",
        "box_faces": False,
        "box_erode_px": 3,
        "size_check": True,
        "closed_top": True,
        "mug_handle": True,
        "handle_erode_px": 2,
        "handle_search_pad": 0.25,
        "handle_half_thickness": 0.0,
        "handle_circle": "seen",
        "settle": True,
        "settle_tolerance_m": 0.01,
        "settle_max_growth": 1.5,
        "handle_agreement": True,
        "handle_agreement_free_deg": 6.0,
        "handle_agreement_scale_deg": 3.0,
    }
    with pytest.raises(ShapoError, match="upright sideways"):
        ScenePriorConfig(upright="sideways")
    with pytest.raises(ShapoError, match="erode"):
        ScenePriorConfig(handle_erode_px=-1)
    with pytest.raises(ShapoError, match="handle_search_pad"):
        ScenePriorConfig(handle_search_pad=-0.1)
    with pytest.raises(ShapoError, match="handle_half_thickness"):
        ScenePriorConfig(handle_half_thickness=0.5)
    with pytest.raises(ShapoError, match="handle_circle 'conic'"):
        ScenePriorConfig(handle_circle="conic")
    with pytest.raises(ShapoError, match="handle_agreement_free_deg -1"):
        ScenePriorConfig(handle_agreement_free_deg=-1.0)
    with pytest.raises(ShapoError, match="heading"):
        ObjectHint(instance_id=1, camera_T_object=np.eye(4), heading="compass")


def test_upright_step_hints_every_object_in_order():
    """Three objects tilted 2-4 deg off the table, one lying on its side: the objects' consensus snaps the three
    (their hints upright, with the tilt removed) and leaves the fourth; no mask, so no heading cue runs."""
    objects = (
        _object(3, "camera", 2.0, 0.1),
        _object(1, "bottle", -3.0, 0.5),
        _object(7, "mug", 4.0, 1.0),
        _object(2, "laptop", 85.0, 0.0),
    )
    frame = FramePoses(K, objects)
    result = apply_scene_priors(frame, np.zeros((K.height, K.width)), ScenePriorConfig(upright="objects"))
    assert [h.instance_id for h in result.hints] == [3, 1, 7, 2]
    assert [h.upright for h in result.hints] == [True, True, True, False]
    assert all(h.heading == "detector" and h.heading_turn_deg == 0.0 for h in result.hints)
    for h, o in zip(result.hints, result.poses.objects, strict=True):
        np.testing.assert_array_equal(h.camera_T_object, o.camera_T_object)
    up = np.asarray(result.poses.extras[UPRIGHT_KEY]["up"])
    for h, before in zip(result.hints[:3], objects[:3], strict=True):
        np.testing.assert_allclose(h.camera_T_object[:3, 1], up, atol=1e-6)  # the record: 6 digits
        turned = np.degrees(np.arccos(np.clip(before.rotation[:, 1] @ h.camera_T_object[:3, 1], -1, 1)))
        assert h.tilt_deg > 0.5 and abs(h.tilt_deg - turned) < 1e-3
        np.testing.assert_array_equal(h.camera_T_object[:3, 3], before.translation)  # only turned
    np.testing.assert_array_equal(result.hints[3].camera_T_object, objects[3].camera_T_object)
    off = apply_scene_priors(frame, np.zeros((K.height, K.width)), ScenePriorConfig(upright="off"))
    assert off.poses.objects == frame.objects and not any(h.upright for h in off.hints)
    # after refinement: snapped again onto the frame's up axis, unless the upright step is off
    tilted = FramePoses(K, (_object(3, "camera", 5.0, 0.1),), extras=result.poses.extras)
    again = resnap_refined(tilted)
    np.testing.assert_allclose(again.objects[0].rotation[:, 1], up, atol=1e-6)
    assert resnap_refined(tilted, ScenePriorConfig(upright="off")) is tilted


def test_hints_read_back_from_a_pose_files_records():
    objects = (
        _object(1, "camera", 0.0, 0.0, {UPRIGHT_KEY: {"tilt_deg": 1.5}, FACES_KEY: {"turned_deg": -4.2}}),
        _object(
            2,
            "mug",
            0.0,
            0.0,
            {UPRIGHT_KEY: {"tilt_deg": 0.5}, HANDLE_KEY: {"turned_deg": 90.0, "points": 9}},
        ),
        _object(3, "bowl", 0.0, 0.0),
    )
    faces, handle, plain = hints_from_poses(FramePoses(K, objects))
    assert (faces.heading, faces.heading_turn_deg, faces.tilt_deg, faces.heading_trusted) == (
        "faces",
        -4.2,
        1.5,
        True,
    )
    assert (handle.heading, handle.heading_turn_deg, handle.heading_trusted) == ("handle", 90.0, True)
    assert (plain.heading, plain.upright, plain.tilt_deg) == ("detector", False, 0.0)
    bad = FramePoses(K, (_object(1, "camera", 0.0, 0.0, {FACES_KEY: "yes"}),))
    with pytest.raises(ShapoError, match=r"init\.json: objects/0/extras/box_faces"):
        hints_from_poses(bad, "init.json")


def test_the_refinement_takes_the_hints_of_its_objects_only():
    from shapo_cli.refine.run import refine_frame
    from shapo_cli.types import RGBDFrame

    frame = RGBDFrame(
        np.zeros((K.height, K.width, 3), np.uint8), np.zeros((K.height, K.width), np.float32), K
    )
    init = FramePoses(K, (_object(1, "camera", 0.0, 0.0), _object(2, "mug", 0.0, 0.0)))
    swapped = tuple(reversed(hints_from_poses(init)))
    with pytest.raises(ShapoError, match="hints"):
        refine_frame(frame, init, prior=None, hints=swapped)


def test_the_engine_takes_one_keyword_only_scene_priors_config():
    import inspect

    from shapo_cli.infer.batch import EngineSpec
    from shapo_cli.infer.engine import Shapo

    for fn in (Shapo.__init__, Shapo.load):
        params = inspect.signature(fn).parameters
        assert params["scene_priors"].kind is inspect.Parameter.KEYWORD_ONLY
        assert not {"upright", "mug_handle", "box_faces"} & set(params)
    with pytest.raises(TypeError):
        EngineSpec(None, None)
    spec = EngineSpec(scene_priors=ScenePriorConfig(mug_handle=False))
    assert spec.scene_priors.mug_handle is False and EngineSpec().scene_priors == ScenePriorConfig()
