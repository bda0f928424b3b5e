"""Single-shot detector: targets, losses, symmetry canonicalization, peak decoding, training, resume, bad input."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from detect_helpers import fake_codes, fake_prior_file, instance_names, make_synth

from shapo_cli.detect.config import DecodeConfig, TargetConfig, config_to_dict, load_detect_config
from shapo_cli.detect.data import collate, epoch_batches, load_dataset, make_sample
from shapo_cli.detect.decode import (
    decode_peaks,
    detections_to_frame,
    find_peaks,
    instance_masks,
)
from shapo_cli.detect.heads import POSE_CHANNELS
from shapo_cli.detect.losses import detection_losses
from shapo_cli.detect.model import ShapoDetector, reference_depth
from shapo_cli.detect.targets import (
    ObjectTarget,
    build_targets,
    canonical_symmetric_rotation,
    decode_rotation,
    encode_rotation,
    pixel_to_cell,
    projected_centre,
    target_rotation,
)
from shapo_cli.detect.train import train_detector
from shapo_cli.detect.weights import export_weights, load_detector
from shapo_cli.errors import ShapoError
from shapo_cli.geometry.rotations import (
    random_rotation,
    ray_rotation,
    rotation_about_y,
    rotation_angle_deg,
)
from shapo_cli.io.masks import rle_decode
from shapo_cli.io.poses import frame_to_dict, validate_poses_dict
from shapo_cli.runs import last_checkpoint, load_checkpoint
from shapo_cli.types import Intrinsics, ObjectPose

K = Intrinsics(300.0, 300.0, 159.5, 119.5, 320, 240)


@pytest.fixture(scope="module")
def synth_dir(tmp_path_factory) -> Path:
    return make_synth(tmp_path_factory.mktemp("detect") / "synth", frames=8)


@pytest.fixture(scope="module")
def codes(synth_dir):
    return fake_codes(instance_names(synth_dir))


def tiny_cfg(**train):
    cfg = load_detect_config("tiny")
    return replace(cfg, train=replace(cfg.train, **{"log_every": 1, **train}))


def _object(t, R=None, scale=0.2, class_id=6):
    return ObjectTarget(
        class_id,
        np.eye(3) if R is None else R,
        np.asarray(t, dtype=np.float64),
        scale,
        np.array([0.6, 0.5, 0.62]) / np.linalg.norm([0.6, 0.5, 0.62]),
        np.zeros(64, np.float32),
        np.zeros(64, np.float32),
    )


# ------------------------------------------------------------------------------------------------ targets
def test_heatmap_peak_at_projected_centre():
    obj = _object([0.05, -0.03, 0.8])
    ref = torch.full((1, 30, 40), 0.75)
    t = build_targets([obj], K, ref, TargetConfig(), 64)
    u, v = projected_centre(obj.translation, K)
    cx, cy = pixel_to_cell(u, v)
    iy, ix = divmod(int(torch.argmax(t["heatmap"][0])), 40)
    assert (ix, iy) == (round(cx), round(cy))
    assert float(t["heatmap"].max()) == pytest.approx(1.0)
    # the offset at the peak points at the exact (sub-cell) centre; the depth residual is (z - ref) in dm
    assert float(t["pose"][9, iy, ix]) == pytest.approx(cx - ix, abs=1e-5)
    assert float(t["pose"][10, iy, ix]) == pytest.approx(cy - iy, abs=1e-5)
    assert float(t["pose"][11, iy, ix]) == pytest.approx((0.8 - 0.75) / 0.1, abs=1e-4)
    # supervised region = heatmap > 0.3, and nothing outside it
    assert torch.equal(t["weight"] > 0, t["heatmap"] > 0.3)
    assert float(t["pose"][:, t["weight"][0] == 0].abs().sum()) == 0.0


def test_bigger_objects_get_wider_gaussians():
    small = build_targets([_object([0, 0, 0.8], scale=0.1)], K, torch.ones(1, 30, 40), TargetConfig(), 64)
    big = build_targets([_object([0, 0, 0.8], scale=0.4)], K, torch.ones(1, 30, 40), TargetConfig(), 64)
    assert (big["heatmap"] > 0.3).sum() > (small["heatmap"] > 0.3).sum()


def test_masked_losses_zero_where_no_object():
    cfg = load_detect_config("tiny")
    t = build_targets([], K, torch.ones(1, 30, 40), cfg.targets, 64)
    targets = {k: v[None] for k, v in t.items()}
    targets["semantic"] = torch.zeros(1, 240, 320, dtype=torch.long)
    g = torch.Generator().manual_seed(0)
    outputs = {
        "heatmap": torch.rand(1, 1, 30, 40, generator=g),
        "z_sdf": torch.randn(1, 64, 30, 40, generator=g),
        "z_tex": torch.randn(1, 64, 30, 40, generator=g),
        "pose": torch.randn(1, POSE_CHANNELS, 30, 40, generator=g),
        "mask_logits": torch.randn(1, 7, 240, 320, generator=g),
    }
    losses = detection_losses(outputs, targets, cfg.loss)
    assert float(losses["sdf"]) == 0.0 and float(losses["tex"]) == 0.0 and float(losses["pose"]) == 0.0
    assert float(losses["inst"]) > 0 and float(losses["mask"]) > 0


def test_reference_depth_numpy_twin_matches_torch():
    from shapo_cli.detect.model import reference_depth_np

    rng = np.random.default_rng(0)
    d = rng.uniform(0.4, 2.0, (48, 64)).astype(np.float32)
    d[rng.random(d.shape) < 0.3] = 0.0
    d[0:16, 0:24] = 0.0  # whole empty cells, some with empty neighbourhoods
    expected = reference_depth(torch.from_numpy(d)[None, None])[0, 0].numpy()
    assert np.allclose(reference_depth_np(d), expected)
    assert np.allclose(reference_depth_np(np.zeros((16, 16), np.float32)), 1.0)


def test_input_geometry_normalises_the_focal_length():
    from shapo_cli.detect.data import InputGeometry
    from shapo_cli.types import CAMERA25_INTRINSICS, REAL275_INTRINSICS

    same = InputGeometry.of(REAL275_INTRINSICS, 320, 240, focal=REAL275_INTRINSICS.fx / 2)
    assert same.resized == (320, 240) and same.offset == (0, 0)
    assert same.input.cx == pytest.approx(REAL275_INTRINSICS.scaled(0.5).cx)
    geo = InputGeometry.of(CAMERA25_INTRINSICS, 320, 240, focal=295.5)
    assert geo.input.fx == pytest.approx(295.5, rel=2e-3) and (geo.input.width, geo.input.height) == (
        320,
        240,
    )
    point = np.array([0.1, -0.05, 0.9])
    u0, v0 = projected_centre(point, CAMERA25_INTRINSICS)
    labels = np.zeros((480, 640), np.int32)
    labels[round(v0) - 6 : round(v0) + 7, round(u0) - 6 : round(u0) + 7] = 3
    u1, v1 = projected_centre(point, geo.input)
    assert geo.to_input(labels, nearest=True)[round(v1), round(u1)] == 3  # the same point in both images
    back = geo.to_frame(geo.to_input(labels, nearest=True))
    assert back.shape == (480, 640) and back[round(v0), round(u0)] == 3


def test_reference_depth_is_nearest_surface_and_fills_holes():
    d = torch.full((1, 1, 16, 16), 2.0)
    d[0, 0, 2, 3] = 1.0
    d[0, 0, 8:16, 8:16] = 0.0
    ref = reference_depth(d, 8)
    assert ref[0, 0, 0, 0] == pytest.approx(1.0)
    assert ref[0, 0, 1, 1] == pytest.approx(1.0)  # hole filled from the 3x3 neighbourhood
    assert ref[0, 0, 0, 1] == pytest.approx(2.0)


# ------------------------------------------------------------------------------------------------ symmetry
def test_symmetric_canonicalization_idempotent_and_correct():
    rng = np.random.default_rng(3)
    for _ in range(50):
        R = random_rotation(rng)
        t = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(0.4, 1.2)])
        C = canonical_symmetric_rotation(R, t)
        assert np.allclose(C.T @ C, np.eye(3), atol=1e-9) and np.linalg.det(C) == pytest.approx(1.0)
        # idempotent
        assert np.allclose(canonical_symmetric_rotation(C, t), C, atol=1e-9)
        # a rotation of R about the object's y axis: same y axis
        assert np.allclose((R.T @ C)[:, 1], [0, 1, 0], atol=1e-9)
        # every symmetric equivalent maps to the same representative
        R2 = R @ rotation_about_y(rng.uniform(0, 2 * np.pi))
        assert np.allclose(canonical_symmetric_rotation(R2, t), C, atol=1e-9)
        # the object's z axis faces the camera as much as the y axis allows
        assert C[:, 2] @ (-t) >= 0


def test_canonicalization_only_for_symmetric_classes():
    rng = np.random.default_rng(0)
    R = random_rotation(rng)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, [0.1, 0.0, 0.8]

    def pose(cat, hv=None):
        return ObjectPose(1, cat, T, np.ones(3) * 0.1, 0.17, handle_visible=hv)

    assert np.allclose(target_rotation(pose("laptop")), R)
    assert np.allclose(target_rotation(pose("mug", True)), R)
    for sym in (pose("bottle"), pose("bowl"), pose("can"), pose("mug", False)):
        C = target_rotation(sym)
        assert not np.allclose(C, R) and np.allclose((R.T @ C)[:, 1], [0, 1, 0], atol=1e-9)


def test_allocentric_rotation_round_trip_and_ray():
    rng = np.random.default_rng(5)
    t = np.stack([rng.uniform(-0.5, 0.5, 20), rng.uniform(-0.4, 0.4, 20), rng.uniform(0.3, 1.5, 20)], axis=1)
    Q = ray_rotation(t)  # (20, 3, 3)
    assert np.allclose(Q @ np.swapaxes(Q, 1, 2), np.eye(3), atol=1e-12) and np.allclose(np.linalg.det(Q), 1)
    assert np.allclose(Q[:, :, 2], t / np.linalg.norm(t, axis=1, keepdims=True), atol=1e-12)
    assert np.allclose(ray_rotation(np.array([0.0, 0.0, 0.7])), np.eye(3))
    for i in range(20):
        R = random_rotation(rng)
        A = encode_rotation(R, t[i], "allocentric")
        assert np.allclose(decode_rotation(A[None], t[i][None], "allocentric")[0], R, atol=1e-12)
        assert np.allclose(encode_rotation(R, t[i], "egocentric"), R)
        # the same view of an object (the object turned with the ray through it) has the same allocentric rotation
        j = (i + 1) % 20
        M = ray_rotation(t[j]) @ ray_rotation(t[i]).T
        moved = M @ t[i] * (np.linalg.norm(t[j]) / np.linalg.norm(t[i]))
        assert np.allclose(encode_rotation(M @ R, moved, "allocentric"), A, atol=1e-9)


def test_detector_saved_without_rotation_frame_loads_egocentric(tmp_path):
    cfg = load_detect_config("tiny")
    model = ShapoDetector(cfg.model)
    path = tmp_path / "det.pt"
    export_weights(path, model, cfg)
    blob = torch.load(path, weights_only=True)
    del blob["config"]["targets"]["rotation_frame"]  # as written before the option existed
    torch.save(blob, path)
    assert load_detector(path)[1].targets.rotation_frame == "egocentric"
    with pytest.raises(ShapoError, match="rotation_frame"):
        load_detect_config("tiny", overrides={"targets": {"rotation_frame": "camera"}})


def test_detector_saved_before_stem_and_pose_head_fields_loads_unchanged(tmp_path):
    # The tiny preset's stem (width / 2) and pose head (head_channels) are what older files implied.
    cfg = load_detect_config("tiny")
    assert (cfg.model.stem_channels, cfg.model.pose_head_channels) == (
        cfg.model.width // 2,
        cfg.model.head_channels,
    )
    model = ShapoDetector(cfg.model).eval()
    path = tmp_path / "det.pt"
    export_weights(path, model, cfg)
    blob = torch.load(path, weights_only=True)
    for section in (blob["config"]["model"], blob["model_config"]):
        del section["stem_channels"], section["pose_head_channels"]
    torch.save(blob, path)
    loaded, got = load_detector(path)
    assert got.model == cfg.model
    color, depth = torch.rand(1, 3, 120, 160), torch.rand(1, 1, 120, 160) + 0.5
    with torch.no_grad():
        assert torch.equal(loaded(color, depth)["pose"], model(color, depth)["pose"])
    assert load_detector(path, cfg)[1] is cfg  # the architecture check compares the upgraded fields
    wider = load_detect_config("tiny", overrides={"model": {"pose_head_channels": 32}})
    with pytest.raises(ShapoError, match="pose_head_channels"):
        load_detector(path, wider)


def test_old_run_config_keeps_its_architecture_and_rotation_frame(tmp_path):
    cfg = load_detect_config("default")
    dump = config_to_dict(cfg)
    for key in ("stem_channels", "pose_head_channels"):
        del dump["model"][key]
    del dump["targets"]["rotation_frame"]
    run_config = tmp_path / "config.yaml"
    run_config.write_text(yaml.safe_dump({"config": dump, "command": "shapo train ..."}))
    old = load_detect_config("default", run_config)
    assert (old.model.stem_channels, old.model.pose_head_channels) == (16, 64)
    assert old.targets.rotation_frame == "egocentric"
    # a user's partial YAML is not a dump: what it leaves out takes today's defaults
    partial = tmp_path / "partial.yaml"
    partial.write_text("train:\n  lr: 0.001\n")
    assert load_detect_config("default", partial).targets.rotation_frame == "allocentric"


# ------------------------------------------------------------------------------------------------ decoding
def test_peak_decoding_recovers_planted_centres():
    rng = np.random.default_rng(1)
    h, w = 30, 40
    ys, xs = np.mgrid[0:h, 0:w]
    planted = [(5, 7), (5, 30), (20, 12), (25, 33), (14, 22)]
    heat = np.zeros((h, w))
    for (cy, cx), s in zip(planted, (1.0, 1.5, 2.0, 1.2, 0.9), strict=True):
        heat = np.maximum(heat, 0.95 * np.exp(-((xs - cx) ** 2 + (ys - cy) ** 2) / (2 * s * s)))
    heat += rng.uniform(0, 0.05, heat.shape)
    peaks = find_peaks(torch.tensor(heat), threshold=0.5, min_distance=2)
    assert sorted((y, x) for y, x, _ in peaks) == sorted(planted)
    assert all(a[2] >= b[2] for a, b in zip(peaks, peaks[1:]))
    # a plateau gives one peak, not several
    flat = torch.zeros(h, w)
    flat[10:12, 10:12] = 0.8
    assert len(find_peaks(flat, 0.5, 2)) == 1
    assert find_peaks(torch.zeros(h, w), 0.3) == []


def test_perfect_maps_decode_to_ground_truth(synth_dir, codes):
    """Targets fed back as predictions must decode to the ground truth: the encoding and decoding agree."""
    from shapo_cli.evaluate.benchmark import evaluate_frames
    from shapo_cli.evaluate.sources import frame_result_from_poses

    cfg = load_detect_config("default")
    ds = load_dataset(synth_dir, codes, cfg)
    results = []
    for f in ds.frames:
        s = make_sample(f, cfg, None)
        sem = s["semantic"].clone()
        sem[sem == 255] = 0
        outputs = {
            "heatmap": s["heatmap"],
            "pose": s["pose"],
            "z_sdf": s["z_sdf"],
            "z_tex": s["z_tex"],
            "depth_ref": reference_depth(s["depth"][None])[0],
            "mask_logits": 10.0 * torch.nn.functional.one_hot(sem, 7).permute(2, 0, 1).float(),
        }
        dets = decode_peaks(outputs, f.intrinsics, DecodeConfig(peak_threshold=0.5))
        inst = instance_masks(dets, outputs["mask_logits"], s["depth"][0], f.intrinsics, 0.8)
        pred = detections_to_frame(dets, f.geometry.to_frame(inst), f.gt.intrinsics, f.frame_id)
        validate_poses_dict(json.loads(json.dumps(frame_to_dict(pred))), "pred")  # the pose-JSON schema holds
        for obj in pred.objects:  # masks at the frame's own size, on the object
            m = rle_decode(obj.mask.rle)
            assert (
                m.shape == (f.gt.intrinsics.height, f.gt.intrinsics.width) and m.sum() == obj.visible_pixels
            )
        for gt in f.gt.objects:
            u, v = projected_centre(gt.translation, f.intrinsics)
            cx, cy = pixel_to_cell(u, v)
            if not (0 <= round(cx) < 40 and 0 <= round(cy) < 30):
                continue
            best = min(pred.objects, key=lambda p: np.linalg.norm(p.translation - gt.translation))
            assert np.linalg.norm(best.translation - gt.translation) < 1e-3
            assert best.category == gt.category and best.scale == pytest.approx(gt.scale, rel=1e-4)
            # the class vote's probabilities are recorded (extras.class_scores), its argmax the class
            scores = best.extras["class_scores"]
            assert max(scores, key=scores.get) == gt.category and sum(scores.values()) == pytest.approx(
                1, abs=1e-3
            )
            if gt.category in ("camera", "laptop") or (gt.category == "mug" and gt.handle_visible):
                assert rotation_angle_deg(best.rotation, gt.rotation) < 0.1
        results.append(frame_result_from_poses(f.frame_id, f.gt, pred))
    bench = evaluate_frames(results)
    present = bench.n_gt > 0
    assert np.all(bench.point("iou50")[1][present] > 0.9)
    assert np.all(bench.point("5deg5cm")[1][present] > 0.9)


# ------------------------------------------------------------------------------------------------ training
def _fixed_batch_loss(model, cfg, batch):
    model.eval()
    with torch.no_grad():
        return float(detection_losses(model(batch["color"], batch["depth"]), batch, cfg.loss)["total"])


def test_two_step_training_lowers_loss_and_writes_loadable_checkpoint(tmp_path, synth_dir, codes):
    cfg = tiny_cfg(max_steps=2, batch_size=8, lr=2e-3, epochs=2)
    cfg = replace(cfg, augment=replace(cfg.augment, enabled=False))
    ds = load_dataset(synth_dir, codes, cfg)
    batch = collate([make_sample(f, cfg, None) for f in ds.frames])
    torch.manual_seed(cfg.train.seed)
    start = ShapoDetector(cfg.model)
    start.set_code_stats(*codes.stats())
    before = _fixed_batch_loss(start, cfg, batch)
    res = train_detector(synth_dir, tmp_path / "run", cfg, codes)
    assert res.steps == 2 and len(res.step_losses) == 2
    model, cfg2 = load_detector(tmp_path / "run" / "detector.pt")
    assert cfg2.model == cfg.model
    after = _fixed_batch_loss(model, cfg, batch)
    assert after < before
    blob = load_checkpoint(last_checkpoint(tmp_path / "run"), "detector")
    assert blob["step"] == 2
    for name in ("config.yaml", "metrics.csv", "history.json", "summary.json", "curves.png"):
        assert (tmp_path / "run" / name).exists(), name


def test_resume_continues_at_the_same_step(tmp_path, synth_dir, codes):
    cfg4 = tiny_cfg(max_steps=4, epochs=2)
    full = train_detector(synth_dir, tmp_path / "full", cfg4, codes)
    part = train_detector(synth_dir, tmp_path / "part", tiny_cfg(max_steps=3, epochs=2), codes)
    assert part.steps == 3 and load_checkpoint(last_checkpoint(tmp_path / "part"), "detector")["step"] == 3
    with pytest.raises(ShapoError, match="already holds a run"):
        train_detector(synth_dir, tmp_path / "part", cfg4, codes)
    resumed = train_detector(synth_dir, tmp_path / "part", cfg4, codes, resume=True)
    assert [r["step"] for r in resumed.step_losses] == [4]
    assert resumed.step_losses[0]["total"] == pytest.approx(full.step_losses[3]["total"], rel=1e-4)
    a = load_checkpoint(last_checkpoint(tmp_path / "full"), "detector")["state_dict"]
    b = load_checkpoint(last_checkpoint(tmp_path / "part"), "detector")["state_dict"]
    for k in a:
        assert torch.allclose(a[k], b[k], atol=1e-5), k


def test_checkpoint_by_time_survives_an_interruption_between_step_checkpoints(tmp_path, synth_dir, codes):
    """With checkpoint_every far away, ``checkpoint_seconds`` alone saves a resumable state: a run stopped at
    interrupted in step 2 resumes after step 1 (here the interval is tiny, so every step is past it)."""

    class Stop(Exception):
        pass

    def stop_at_2(event, info):
        if event == "step" and info["step"] == 2:
            raise Stop

    timed = tiny_cfg(max_steps=3, epochs=2, checkpoint_every=10_000, checkpoint_seconds=1e-9)
    with pytest.raises(Stop):
        train_detector(synth_dir, tmp_path / "run", timed, codes, log=stop_at_2)
    assert load_checkpoint(last_checkpoint(tmp_path / "run"), "detector")["step"] == 1
    resumed = train_detector(synth_dir, tmp_path / "run", timed, codes, resume=True)
    assert [r["step"] for r in resumed.step_losses] == [2, 3]


def test_epoch_batches_split_global_batches_across_ranks():
    single = epoch_batches(10, 4, epoch=1, seed=0)
    r0 = epoch_batches(10, 4, epoch=1, seed=0, rank=0, world=2)
    r1 = epoch_batches(10, 4, epoch=1, seed=0, rank=1, world=2)
    assert len(single) == 2
    for s, a, b in zip(single, r0, r1, strict=True):
        assert sorted(s) == sorted(a + b) and len(a) == len(b) == 2


# ------------------------------------------------------------------------------------------------ bad input
def test_bad_input_fails_before_training(tmp_path, synth_dir, codes):
    cfg = tiny_cfg(max_steps=1)
    (tmp_path / "empty").mkdir()
    with pytest.raises(ShapoError, match="no frames"):
        load_dataset(tmp_path / "empty", codes, cfg)

    nogt = shutil.copytree(synth_dir, tmp_path / "nogt")
    victim = next(nogt.rglob("*_poses.json"))
    victim.unlink()
    Path(str(victim).replace("_poses.json", "_coord.png")).unlink()  # nothing left to derive GT from
    with pytest.raises(ShapoError, match="no ground truth"):
        load_dataset(nogt, codes, cfg)

    badcls = shutil.copytree(synth_dir, tmp_path / "badcls")
    p = sorted(badcls.rglob("*_poses.json"))[0]
    data = json.loads(p.read_text())
    data["objects"][0]["class_id"] = 9
    p.write_text(json.dumps(data))
    with pytest.raises(ShapoError, match="class id 9 outside 1..6"):
        load_dataset(badcls, codes, cfg)

    names = instance_names(synth_dir)
    with pytest.raises(ShapoError, match="no shape/appearance codes"):
        load_dataset(synth_dir, fake_codes(set(sorted(names)[1:])), cfg)


def test_corrupt_frames_are_skipped_and_counted(tmp_path, synth_dir, codes):
    broken = shutil.copytree(synth_dir, tmp_path / "broken")
    victim = sorted(broken.rglob("*_color.png"))[1]
    victim.write_bytes(victim.read_bytes()[:100])
    res = train_detector(broken, tmp_path / "run", tiny_cfg(max_steps=1), codes)
    assert len(res.skipped) == 1 and victim.name[:4] in res.skipped[0][0]
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["skipped_frames"] == 1


def test_checkpoint_of_another_architecture_is_refused(tmp_path, synth_dir, codes):
    cfg = tiny_cfg()
    path = export_weights(tmp_path / "w.pt", ShapoDetector(cfg.model), cfg)
    other = replace(cfg, model=replace(cfg.model, width=12))
    with pytest.raises(ShapoError, match="another architecture"):
        load_detector(path, other)
    with pytest.raises(ShapoError, match="another architecture"):
        train_detector(synth_dir, tmp_path / "run", other, codes, init=path)


def test_cli_train_smoke(tmp_path, synth_dir):
    from typer.testing import CliRunner

    from shapo_cli.cli import app

    prior = fake_prior_file(tmp_path / "prior.pt", instance_names(synth_dir))
    args = ["train", "--data", str(synth_dir), "--val", str(synth_dir), "--out", str(tmp_path / "run")]
    args += [
        "--prior",
        str(prior),
        "--preset",
        "tiny",
        "--max-steps",
        "4",
        "--batch-size",
        "2",
        "--epochs",
        "2",
    ]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    history = json.loads((tmp_path / "run" / "history.json").read_text())
    assert len(history) == 1 and set(history[0]["val"]) >= {"iou50", "10deg10cm"}
    model, _ = load_detector(tmp_path / "run" / "detector.pt")
    assert model.code_std_sdf.min() > 0
    # --resume without --preset / --config continues with the run's own config.yaml (the tiny architecture)
    more = ["train", "--data", str(synth_dir), "--out", str(tmp_path / "run"), "--prior", str(prior)]
    result = CliRunner().invoke(app, [*more, "--resume", "--max-steps", "8"])
    assert result.exit_code == 0, result.output
    history = json.loads((tmp_path / "run" / "history.json").read_text())
    assert [h["step"] for h in history] == [4, 8]


def test_time_budget_fits_the_schedule(tmp_path, synth_dir, codes):
    res = train_detector(synth_dir, tmp_path / "run", tiny_cfg(epochs=5, time_budget_min=1e-4), codes)
    assert res.epochs_done == 1 and res.steps == 4  # 8 frames / batch 2: one epoch, then no time left
    assert res.history[0]["planned_epochs"] == 1


def test_balanced_mask_loss_weights_objects_like_background():
    from shapo_cli.detect.losses import balanced_cross_entropy

    labels = torch.zeros(1, 10, 10, dtype=torch.long)
    labels[0, :1, :1] = 3  # one object pixel among 100
    logits = torch.zeros(1, 7, 10, 10)
    logits[:, 0] = 10.0  # "background everywhere"
    loss = float(balanced_cross_entropy(logits, labels)[0])
    plain = float(torch.nn.functional.cross_entropy(logits, labels))
    assert loss > 40 * plain  # the missed object counts half, not 1 %
    assert float(balanced_cross_entropy(logits, torch.zeros(1, 10, 10, dtype=torch.long))[0]) < 1e-3
