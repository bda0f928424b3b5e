"""Detector augmentations beyond the shift and jitter: left-right mirrored frames with their mirrored targets,
and the hue turn."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from detect_helpers import fake_codes, instance_names, make_synth

from shapo_cli.detect.config import load_detect_config
from shapo_cli.detect.data import load_dataset, make_sample, mirror_frame
from shapo_cli.detect.losses import detection_losses
from shapo_cli.detect.targets import (
    CANONICAL_MIRROR,
    ObjectTarget,
    build_targets,
    canonical_symmetric_rotation,
    mirror_target,
    object_target,
)
from shapo_cli.geometry.rotations import random_rotation
from shapo_cli.io.nocs import list_frames, read_nocs_frame
from shapo_cli.types import Intrinsics

K = Intrinsics(300.0, 300.0, 159.5, 119.5, 320, 240)


@pytest.fixture(scope="module")
def synth_dir(tmp_path_factory) -> Path:
    return make_synth(
        tmp_path_factory.mktemp("flip") / "synth", frames=6, seed=7
    )  # all classes, a mug with its handle seen


def _target(class_id: int, R: np.ndarray, t, symmetric: bool = False) -> ObjectTarget:
    z = np.zeros(64, np.float32)
    return ObjectTarget(class_id, R, np.asarray(t, float), 0.2, np.array([0.6, 0.5, 0.6]), z, z, symmetric)


def test_mirrored_targets_fit_the_mirrored_image(synth_dir):
    """Every object pixel of the mirrored frame, back-projected with the mirrored intrinsics and taken into the
    mirrored target's object frame, lands on the canonical point the renderer wrote there (reflected by the
    category's canonical mirror): the exact check of intrinsics, translation and rotation together."""
    checked = set()
    for prefix in list_frames(synth_dir):
        f = read_nocs_frame(prefix, root=synth_dir)
        z = np.zeros(64, np.float32)
        objs = tuple(object_target(o, z, z) for o in f.poses.objects)
        _, depth, mask, K2, mirrored = mirror_frame(f.color, f.depth, f.mask, f.intrinsics, objs)
        nocs = f.nocs[:, ::-1]
        for o, m in zip(f.poses.objects, mirrored, strict=True):
            sel = (mask == o.instance_id) & (depth > 0)
            if sel.sum() < 50 or o.category == "camera":
                continue
            v, u = np.nonzero(sel)
            d = depth[sel]
            p = np.stack([(u - K2.cx) * d / K2.fx, (v - K2.cy) * d / K2.fy, d], axis=1)
            x = (p - m.translation) @ m.rotation / m.scale  # R^T (p - t) / s, row-wise
            seen = nocs[sel]
            if m.symmetric:  # the representative is known up to a turn about y: compare height and radius
                err = np.concatenate(
                    [
                        np.abs(x[:, 1] - seen[:, 1]),
                        np.abs(np.hypot(x[:, 0], x[:, 2]) - np.hypot(seen[:, 0], seen[:, 2])),
                    ]
                )
            else:
                err = np.abs(x - seen @ CANONICAL_MIRROR[o.category]).ravel()
            assert np.median(err) < 0.006 and np.percentile(err, 95) < 0.02, (o.category, np.median(err))
            checked.add((o.category, m.symmetric))
    # the exact (non-symmetric) check saw the laptop and the handle-visible mug, and the symmetric one others
    assert {("laptop", False), ("mug", False), ("can", True), ("bowl", True)} <= checked


def test_mirror_keeps_rotations_proper_and_representatives_canonical():
    rng = np.random.default_rng(0)
    for _ in range(20):
        R, t = random_rotation(rng), np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), 1.0])
        rep = canonical_symmetric_rotation(R, t)
        for obj in (_target(5, R, t), _target(6, R, t), _target(1, rep, t, symmetric=True)):
            m = mirror_target(obj)
            assert np.linalg.det(m.rotation) == pytest.approx(1.0)
            assert np.allclose(m.rotation.T @ m.rotation, np.eye(3), atol=1e-9)
            assert np.allclose(m.translation, [-t[0], t[1], t[2]])
            assert m.mirrored and not obj.mirrored
            if obj.symmetric:  # the mirrored representative is the representative of the mirrored view
                assert np.allclose(
                    canonical_symmetric_rotation(m.rotation, m.translation), m.rotation, atol=1e-9
                )
        # a visible mug handle (+x) stays where the mirror image shows it
        handle = np.array([0.4, 0.0, 0.0])
        m = mirror_target(_target(6, R, t))
        assert np.allclose(m.rotation @ handle + m.translation, np.diag([-1, 1, 1]) @ (R @ handle + t))
        assert np.allclose(mirror_target(m).rotation, R)  # mirroring twice is the identity


def test_mirrored_targets_leave_out_what_the_mirror_changes():
    """Mirrored textures supervise no appearance code; a mirrored camera (grip on the wrong side) neither its
    rotation nor its shape code; everything else as before."""
    R = np.eye(3)
    plain = [_target(3, R, [-0.15, 0, 1.0]), _target(5, R, [0.15, 0, 1.0])]
    ref = np.ones((30, 40), np.float32)
    t0 = build_targets(plain, K, ref, load_detect_config("default").targets, 64)
    assert torch.equal(t0["weight_rot"], t0["weight"]) and torch.equal(t0["weight_tex"], t0["weight"])
    t1 = build_targets([mirror_target(o) for o in plain], K, ref, load_detect_config("default").targets, 64)
    left, right = t1["weight"][0, :, :20], t1["weight"][0, :, 20:]  # the camera lands on the right
    assert left.sum() > 0 and right.sum() > 0
    assert t1["weight_tex"].sum() == 0
    assert torch.equal(t1["weight_rot"][0, :, :20], left) and t1["weight_rot"][0, :, 20:].sum() == 0
    assert torch.equal(t1["weight_sdf"][0, :, :20], left) and t1["weight_sdf"][0, :, 20:].sum() == 0

    # the losses follow the maps: wrong appearance codes cost nothing on a mirrored frame
    batch = {k: v[None] for k, v in t1.items()}
    batch["semantic"] = torch.zeros(1, 240, 320, dtype=torch.int64)
    outputs = {k: batch[k].clone() for k in ("heatmap", "z_sdf", "z_tex", "pose")}
    outputs["mask_logits"] = torch.zeros(1, 7, 240, 320)
    outputs["z_tex"] += 1.0
    assert detection_losses(outputs, batch, load_detect_config("default").loss)["tex"] == 0


def test_flip_probability_one_mirrors_the_sample_and_zero_changes_nothing(synth_dir):
    cfg = load_detect_config("default")
    still = replace(
        cfg.augment,
        max_shift=0.0,
        brightness=0.0,
        contrast=0.0,
        saturation=0.0,
        color_noise=0.0,
        depth_noise=0.0,
        depth_holes=0.0,
    )
    ds = load_dataset(synth_dir, fake_codes(instance_names(synth_dir)), cfg)
    frame = ds.frames[0]
    plain = make_sample(frame, cfg, None)
    flipped = make_sample(frame, replace(cfg, augment=replace(still, flip=1.0)), np.random.default_rng(1))
    for key in ("color", "depth", "semantic"):
        assert torch.equal(flipped[key], plain[key].flip(-1))
    assert torch.allclose(flipped["heatmap"], plain["heatmap"].flip(-1), atol=1e-6)
    # flip 0 draws nothing: the augmentation stream of a seed is the one it was before the option existed
    a = make_sample(frame, replace(cfg, augment=replace(cfg.augment, flip=0.0)), np.random.default_rng(5))
    rng = np.random.default_rng(5)
    from shapo_cli.detect.data import augment

    color, *_ = augment(
        frame.color,
        frame.depth_mm.astype(np.float32) / 1000.0,
        frame.semantic,
        frame.intrinsics,
        cfg.augment,
        rng,
    )
    assert torch.equal(a["color"], torch.from_numpy(color).permute(2, 0, 1).float() / 255.0)


@pytest.mark.parametrize("library", ["classic", "wide"])
def test_canonical_mirrors_map_each_shape_onto_itself(library):
    """A mirrored object is labelled as the same shape (same shape code) only because its canonical mirror S maps
    the shape onto itself: S V lies on V for every category in CANONICAL_MIRROR, and the camera, which has none,
    really is not mirror-symmetric (nor the mug in x: its handle)."""
    from scipy.spatial import cKDTree

    from shapo_cli.synth.shapes import generate_object

    def misfit(category, S, seed):
        V = np.asarray(generate_object(category, seed, library).vertices)
        return np.percentile(cKDTree(V).query(V @ S)[0], 99)

    for seed in range(3):
        for category, S in CANONICAL_MIRROR.items():
            assert misfit(category, S, seed) < 0.015, (category, seed)
        assert misfit("camera", np.diag([-1.0, 1.0, 1.0]), seed) > 0.03
        assert misfit("mug", np.diag([-1.0, 1.0, 1.0]), seed) > 0.03


def test_hue_turn_keeps_grey_and_turns_colours():
    from shapo_cli.detect.data import turn_hue

    img = np.array([[[200, 40, 40], [40, 200, 40], [128, 128, 128]]], np.uint8)  # red, green, grey
    out = turn_hue(img, 1.0 / 3.0)  # a third of the circle: red -> green, green -> blue
    assert np.argmax(out[0, 0]) == 1 and np.argmax(out[0, 1]) == 2
    assert np.array_equal(out[0, 2], img[0, 2])
    assert np.array_equal(turn_hue(img, 1.0), img)  # a full turn is none


def test_flip_average_of_a_mirror_consistent_network_changes_nothing():
    """Maps whose mirror image is what the network gives on the mirrored input average back to themselves; a
    network that sees an object only in the plain input keeps half of its heatmap."""
    from shapo_cli.detect.decode import flip_average_outputs
    from shapo_cli.detect.heads import OFFSET

    g = torch.Generator().manual_seed(0)
    out = {
        "heatmap": torch.rand(2, 1, 30, 40, generator=g),
        "pose": torch.randn(2, 16, 30, 40, generator=g),
        "mask_logits": torch.randn(2, 7, 240, 320, generator=g),
        "z_sdf": torch.randn(2, 64, 30, 40, generator=g),
    }
    mirrored = {k: v.flip(-1).clone() for k, v in out.items()}
    mirrored["pose"][:, OFFSET.start] *= -1
    mirrored["pose"][:, :9] = 0.0  # rotations and codes of the mirror are never used
    mirrored["z_sdf"] = torch.zeros_like(out["z_sdf"])
    merged = flip_average_outputs(out, mirrored)
    for k in out:
        assert torch.allclose(merged[k], out[k], atol=1e-6), k
    blind = dict(mirrored, heatmap=torch.zeros_like(out["heatmap"]))
    assert torch.allclose(flip_average_outputs(out, blind)["heatmap"], 0.5 * out["heatmap"])


def test_shipped_detector_flip_averages_unless_told_not_to():
    from shapo_cli.infer.batch import EngineSpec

    assert EngineSpec().build().detect_cfg.decode.flip_average  # the shipped file's own choice
    assert not EngineSpec(flip_average=False).build().detect_cfg.decode.flip_average
