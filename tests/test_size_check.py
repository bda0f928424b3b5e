"""The size check of the scene priors: a box with proportions no object of its class has takes a class that has
them (infer.scene_priors.size_check, categories.ASPECT_RANGE)."""

from __future__ import annotations

import numpy as np
import pytest

from shapo_cli.categories import ASPECT_RANGE, CATEGORIES, box_aspect
from shapo_cli.infer.scene_priors import SIZE_KEY, ScenePriorConfig, apply_scene_priors, size_check
from shapo_cli.types import FramePoses, Intrinsics, ObjectPose


def _detection(category: str, size, scores: dict[str, float]) -> ObjectPose:
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 0.8]
    size = np.asarray(size, dtype=np.float64)
    return ObjectPose(
        1,
        category,
        T,
        size,
        float(np.linalg.norm(size)),
        0.7,
        z_sdf=np.zeros(64, np.float32),
        z_tex=np.zeros(64, np.float32),
        extras={"class_scores": scores},
    )


@pytest.mark.parametrize("library", ["classic", "wide"])
def test_the_aspect_ranges_hold_the_procedural_objects(library):
    from shapo_cli.synth.shapes import generate_object

    for category in CATEGORIES:
        lo, hi = ASPECT_RANGE[category]
        for seed in range(3):
            assert lo <= box_aspect(generate_object(category, seed, library).extents) <= hi, (
                library,
                category,
                seed,
            )


def test_a_camera_twice_as_tall_as_wide_is_a_bottle():
    cam = _detection("camera", [0.077, 0.176, 0.069], {"camera": 0.71, "bottle": 0.29})
    means = {"bottle": (np.full(64, 1.0), np.full(64, 2.0))}
    out = size_check(cam, codes=lambda c: means[c])
    assert out.category == "bottle"
    np.testing.assert_allclose(out.size, [0.073, 0.176, 0.073])  # round: width and depth their mean
    assert abs(out.scale - np.linalg.norm(out.size)) < 1e-12
    np.testing.assert_array_equal(out.camera_T_object, cam.camera_T_object)
    np.testing.assert_array_equal(out.z_sdf, means["bottle"][0])
    assert out.extras[SIZE_KEY] == {"from": "camera", "aspect": 2.286, "probability": 0.29}


def test_what_fits_its_class_or_has_no_fitting_rival_stays():
    assert size_check(_detection("camera", [0.12, 0.08, 0.07], {"camera": 0.7, "bottle": 0.3})) is None
    # too tall for a camera, but the only fitting class is too improbable
    assert size_check(_detection("camera", [0.077, 0.176, 0.069], {"camera": 0.95, "bottle": 0.05})) is None
    # a laptop's proportions follow its lid: exempt
    assert size_check(_detection("laptop", [0.1, 0.21, 0.1], {"laptop": 0.51, "bottle": 0.44})) is None
    assert size_check(_detection("camera", [0.077, 0.176, 0.069], {})) is None


def test_the_scene_priors_run_the_size_check_first():
    K = Intrinsics(300.0, 300.0, 160.0, 120.0, 320, 240)
    cam = _detection("camera", [0.077, 0.176, 0.069], {"camera": 0.71, "bottle": 0.29})
    depth = np.zeros((240, 320))
    out = apply_scene_priors(FramePoses(K, (cam,)), depth, ScenePriorConfig(upright="off"))
    assert out.poses.objects[0].category == "bottle" and out.hints[0].heading == "detector"
    off = apply_scene_priors(FramePoses(K, (cam,)), depth, ScenePriorConfig(upright="off", size_check=False))
    assert off.poses.objects[0].category == "camera"
