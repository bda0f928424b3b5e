"""Active-stereo depth (synth.stereo): analytic planes and a step edge, and `--depth-noise stereo` frames."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from shapo_cli.errors import ShapoError
from shapo_cli.synth.config import SynthConfig
from shapo_cli.synth.dataset import render_scene_frames
from shapo_cli.synth.render import Renderer
from shapo_cli.synth.scene import ObjectSource
from shapo_cli.synth.stereo import StereoSensor, depth_step, render_ir_pair, speckle_pattern, stereo_depth
from shapo_cli.types import Intrinsics

# Small images keep SGBM fast: fx * baseline = 8 pixel-metres, so a plane at 0.5 m has disparity 16.
K_TINY = Intrinsics(160.0, 160.0, 95.5, 47.5, 192, 96)
SENSOR = StereoSensor(num_disparities=32)
FB = K_TINY.fx * SENSOR.baseline


def _scene_depth(camera_x: float, z_far: float, box: tuple[float, float, float, float, float] | None = None):
    """(H, W) z-depth seen by a camera ``camera_x`` m along +x: a plane at ``z_far`` and optionally a nearer
    fronto-parallel rectangle ``box`` = (z, x0, x1, y0, y1) in the left camera's frame."""
    depth = np.full((K_TINY.height, K_TINY.width), z_far, np.float32)
    if box is not None:
        z, x0, x1, y0, y1 = box
        x = (np.arange(K_TINY.width) - K_TINY.cx) / K_TINY.fx * z + camera_x
        y = (np.arange(K_TINY.height) - K_TINY.cy) / K_TINY.fy * z
        inside = ((y >= y0) & (y <= y1))[:, None] & ((x >= x0) & (x <= x1))[None, :]
        depth[inside] = z
    return depth


def _measure(z_far: float, box=None, seed: int = 0) -> np.ndarray:
    views = [_scene_depth(c, z_far, box) for c in (0.0, SENSOR.baseline, SENSOR.projector_x)]
    left, right = render_ir_pair(views[0], views[1], K_TINY.K, SENSOR, views[2], np.random.default_rng(seed))
    return stereo_depth(left, right, K_TINY.fx, SENSOR.baseline, SENSOR)


def _columns_right_of_band(z: float) -> np.ndarray:
    """Columns whose match lies on the right image with a window's margin (the left band is fx B / z wide)."""
    return np.arange(K_TINY.width) >= FB / z + SENSOR.block_size


@pytest.mark.parametrize("disparity", [12, 16, 25])
def test_plane_at_a_whole_disparity_comes_back_within_one_quantisation_step(disparity):
    z = FB / disparity
    depth = _measure(z)
    step = depth_step(z, K_TINY.fx, SENSOR.baseline)
    assert step == pytest.approx(z * z / (16 * FB))
    inner = depth[SENSOR.block_size : -SENSOR.block_size, _columns_right_of_band(z)]
    valid = inner > 0
    assert valid.mean() > 0.98
    error = np.abs(inner[valid] - z)
    assert np.median(error) <= step
    assert np.mean(error <= step * 1.0001) > 0.95
    # Depth is quantised: the values are f B / (k / 16) for whole k.
    levels = 16 * FB / inner[valid]
    np.testing.assert_allclose(levels, np.rint(levels), atol=1e-3)


@pytest.mark.parametrize("z", [0.37, 0.55, 0.71])
def test_plane_between_disparity_levels_is_biased_by_at_most_a_third_of_a_pixel(z):
    # SGBM's sub-pixel parabola fit pulls disparities towards whole pixels ("pixel locking": measured up to
    # 0.28 px at a quarter-pixel offset, 0 at whole and half pixels); real sensors show a smaller such bias.
    depth = _measure(z)
    inner = depth[SENSOR.block_size : -SENSOR.block_size, _columns_right_of_band(z)]
    valid = inner > 0
    assert valid.mean() > 0.98
    disparity_error = FB / inner[valid] - FB / z
    assert abs(np.median(disparity_error)) <= 1 / 3
    assert np.mean(np.abs(disparity_error) <= 0.5) > 0.95


def test_left_band_without_a_match_is_a_hole():
    z = FB / 20
    depth = _measure(z)
    band = np.arange(K_TINY.width) < FB / z - 1
    assert np.mean(depth[:, band] == 0) > 0.9


def test_step_edge_leaves_an_occlusion_hole_and_fattens_the_foreground_by_less_than_a_window():
    z_near, z_far = 0.4, 0.8  # disparities 20 and 10
    box = (z_near, -0.05, 0.05, -0.06, 0.06)
    depth = _measure(z_far, box)
    truth = _scene_depth(0.0, z_far, box)
    rows = slice(25, 71)  # rows well inside the rectangle's vertical extent
    u_left = int(np.ceil(K_TINY.cx - 0.05 / z_near * K_TINY.fx))  # first foreground column
    u_right = int(np.floor(K_TINY.cx + 0.05 / z_near * K_TINY.fx))  # last foreground column
    # Background the right camera cannot see: the strip of (d_near - d_far) columns left of the rectangle.
    occluded = depth[rows, u_left - int(FB / z_near - FB / z_far) : u_left]
    assert np.mean(occluded == 0) > 0.4
    assert np.mean(np.abs(occluded - z_far) < 0.02) < 0.5
    # Foreground depth spreads past the silhouette (edge fattening), but never by more than a window.
    near = np.abs(depth - z_near) < 0.02
    spread = near[rows, u_right + 1 :]
    assert not spread[:, SENSOR.block_size :].any()
    # Away from the edges both surfaces come back within one quantisation step.
    for lo, hi, z in ((u_left + 8, u_right - 8, z_near), (u_right + 8, K_TINY.width - 4, z_far)):
        patch, ref = depth[rows, lo:hi], truth[rows, lo:hi]
        assert np.mean(patch > 0) > 0.97
        assert np.mean(np.abs(patch - ref) <= depth_step(z, K_TINY.fx, SENSOR.baseline) * 1.0001) > 0.95


def test_ir_pair_sees_the_pattern_shadow_and_ambient():
    sensor = replace(SENSOR, noise=0.0)
    box = (0.4, -0.05, 0.05, -0.06, 0.06)
    views = [_scene_depth(c, 0.8, box) for c in (0.0, sensor.baseline, sensor.projector_x)]
    left, right = render_ir_pair(views[0], views[1], K_TINY.K, sensor, views[2])
    assert left.dtype == np.uint8 and left.shape == (K_TINY.height, K_TINY.width)
    assert left.min() >= round(sensor.ambient) and left.max() > sensor.ambient + 50
    # The projector (between the cameras) shadows the background just left of the rectangle: only ambient.
    u_left = int(np.ceil(K_TINY.cx - 0.05 / 0.4 * K_TINY.fx))
    shadow_width = int(sensor.projector_x * K_TINY.fx * (1 / 0.4 - 1 / 0.8))
    assert np.all(left[30:66, u_left - shadow_width + 1 : u_left - 1] == round(sensor.ambient))
    # Without a surface there is only ambient light.
    empty = np.zeros_like(views[0])
    blank, _ = render_ir_pair(empty, empty, K_TINY.K, sensor)
    assert np.all(blank == round(sensor.ambient))
    # The pattern is fixed: the same array every call, and read-only.
    a = speckle_pattern(64, 48, 0.08, 0.6)
    assert a is speckle_pattern(64, 48, 0.08, 0.6) and not a.flags.writeable


def test_bad_input_is_refused():
    image = np.zeros((8, 40), np.uint8)
    with pytest.raises(ValueError, match="uint8 IR images"):
        stereo_depth(image, image[:, :20], 100.0, 0.05)
    with pytest.raises(ValueError, match="uint8 IR images"):
        stereo_depth(image.astype(np.float32), image, 100.0, 0.05)
    with pytest.raises(ValueError, match="baseline > 0"):
        stereo_depth(image, image, 100.0, 0.0)
    with pytest.raises(ValueError, match="depth maps of one shape"):
        render_ir_pair(np.ones((4, 4)), np.ones((4, 5)), K_TINY.K)
    with pytest.raises(ShapoError, match="multiple of 16"):
        StereoSensor(num_disparities=40)
    with pytest.raises(ShapoError, match="stereo mode"):
        StereoSensor(mode="bm")
    with pytest.raises(ShapoError, match="depth noise 'tof'"):
        SynthConfig(depth_noise="tof")
    with pytest.raises(ShapoError, match="stereo baseline"):
        SynthConfig(stereo_baseline=0.0)


def test_stereo_frames_keep_ground_truth_and_measure_the_objects():
    cfg = replace(
        SynthConfig(),
        intrinsics=Intrinsics(295.5, 295.1, 160.0, 120.0, 320, 240),
        objects_per_frame=(2, 3),
        frames_per_scene=1,
        instances_per_category=4,
        depth_noise="stereo",
    )
    source, renderer = ObjectSource(cfg, "train"), Renderer(cfg.intrinsics)
    measured, _ = render_scene_frames(cfg, "train", 0, 0, 1, source, renderer)[0]
    again, _ = render_scene_frames(cfg, "train", 0, 0, 1, source, renderer)[0]
    clean, _ = render_scene_frames(replace(cfg, depth_noise="none"), "train", 0, 0, 1, source, renderer)[0]
    np.testing.assert_array_equal(measured.depth, again.depth)  # deterministic per seed
    np.testing.assert_array_equal(measured.mask, clean.mask)
    np.testing.assert_array_equal(measured.color, clean.color)
    np.testing.assert_array_equal(measured.nocs, clean.nocs)
    holes = (measured.depth == 0) & (clean.depth > 0)
    assert 0.01 < holes.mean() < 0.3
    on_objects = (clean.mask > 0) & (measured.depth > 0)
    assert on_objects.sum() > 0.7 * (clean.mask > 0).sum()
    relative = np.abs(measured.depth[on_objects] - clean.depth[on_objects]) / clean.depth[on_objects]
    assert 0 < np.median(relative) < 0.01
