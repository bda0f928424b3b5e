"""`shapo infer` end to end on tiny synth frames: outputs, schema, overlay, batch resume/errors/shards, API = CLI."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from detect_helpers import make_synth, sphere_prior_file
from typer.testing import CliRunner

from shapo_cli.categories import CATEGORIES
from shapo_cli.cli import app
from shapo_cli.detect.config import load_detect_config
from shapo_cli.detect.model import ShapoDetector
from shapo_cli.detect.weights import export_weights
from shapo_cli.errors import ShapoError
from shapo_cli.evaluate.run import evaluate_dataset
from shapo_cli.infer.batch import (
    Capture,
    EngineSpec,
    InferOptions,
    find_captures,
    load_capture,
    parse_shard,
    run_batch,
    select_shard,
)
from shapo_cli.infer.engine import Shapo, make_frame
from shapo_cli.infer.outputs import FORMATS, is_complete, listed_files, parse_formats
from shapo_cli.infer.overlay import box_corners_camera, project_points
from shapo_cli.infer.scene_priors import ScenePriorConfig
from shapo_cli.io.masks import rle_encode
from shapo_cli.io.nocs import list_frames, read_nocs_frame
from shapo_cli.io.poses import read_poses
from shapo_cli.prior.database import load_prior
from shapo_cli.refine.config import load_refine_config
from shapo_cli.types import MaskRef

runner = CliRunner()


@pytest.fixture(scope="module")
def synth_root(tmp_path_factory) -> Path:
    return make_synth(tmp_path_factory.mktemp("infer") / "synth", frames=3, seed=3)


@pytest.fixture(scope="module")
def tiny_prior(tmp_path_factory) -> Path:
    """A tiny prior (every category) whose SDF is a sphere of radius 0.3."""
    names = [f"{c}_0000000" for c in CATEGORIES]
    return sphere_prior_file(tmp_path_factory.mktemp("prior") / "tiny.pt", names, steps=150)


def _tiny_detector(path: Path, **decode) -> Path:
    """Untrained tiny detector weights; ``decode`` options shape what its random maps decode to."""
    torch.manual_seed(0)
    cfg = load_detect_config("tiny")
    cfg = replace(cfg, decode=replace(cfg.decode, **decode))
    return export_weights(path, ShapoDetector(cfg.model), cfg)


@pytest.fixture(scope="module")
def detector_some(tmp_path_factory) -> Path:
    """Random weights, threshold 0: three arbitrary detections per frame (for API = CLI)."""
    return _tiny_detector(tmp_path_factory.mktemp("det") / "some.pt", peak_threshold=0.0, max_detections=3)


@pytest.fixture(scope="module")
def detector_none(tmp_path_factory) -> Path:
    """Random weights that never fire (a heatmap is below 1): every frame is a frame with no objects."""
    return _tiny_detector(tmp_path_factory.mktemp("det") / "none.pt", peak_threshold=1.0)


class OracleShapo(Shapo):
    """The real engine with detection replaced by the frame's ground truth (plus a pose offset); ``_oracle`` turns
    the scene priors off, so the refinement starts from exactly that."""

    def __init__(self, *args, gt_root: Path, offset: float = 0.0, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.gt_root = gt_root
        self.offset = offset

    def detect(self, frame):
        gt = read_nocs_frame(self.gt_root / frame.frame_id)
        objects = []
        for o in gt.poses.objects:
            T = o.camera_T_object.copy()
            T[:3, 3] += self.offset
            objects.append(
                replace(
                    o,
                    camera_T_object=T,
                    score=0.9,
                    z_sdf=np.zeros(64, np.float32),
                    z_tex=np.zeros(64, np.float32),
                    mask=MaskRef(rle=rle_encode(gt.mask == o.instance_id)),
                    extras={"mask_confidence": 0.9},
                )
            )
        return replace(gt.poses, objects=tuple(objects), extras={"stage": "detect"})


def _oracle(tiny_prior, synth_root, detector_none, offset=0.0, iterations=3, **runtime):
    """``runtime``: ``precision`` and ``threads`` of the engine."""
    base = Shapo.load(
        detector_none,
        tiny_prior,
        load_refine_config(None, "hybrid", iterations=iterations, finish_iterations=0),
        mesh_resolution=16,
        **runtime,
    )
    return OracleShapo(
        base.detector,
        base.detect_cfg,
        base.prior,
        base.refine_cfg,
        mesh_resolution=16,
        sources=base.sources,
        scene_priors=ScenePriorConfig(upright="off"),
        gt_root=synth_root,
        offset=offset,
        **runtime,
    )


def test_end_to_end_writes_every_output_and_evaluate_reads_them(
    tiny_prior, synth_root, detector_none, tmp_path
):
    import trimesh

    engine = _oracle(tiny_prior, synth_root, detector_none, offset=0.005)
    caps = find_captures(synth_root)
    assert [c.frame_id for c in caps] == [
        p.relative_to(synth_root).as_posix() for p in list_frames(synth_root)
    ]
    opts = InferOptions(iterations=3, formats=FORMATS, mesh_resolution=16)
    out = tmp_path / "out"
    summary = run_batch(caps, out, EngineSpec(), opts, engine=engine)
    assert not summary.failed and len(summary.done) == len(caps)
    assert json.loads((out / "errors.json").read_text()) == []
    for cap in caps:
        fdir = out / cap.frame_id
        poses = read_poses(fdir / "poses.json")  # validates against the schema
        gt = read_nocs_frame(synth_root / cap.frame_id)
        assert len(poses.objects) == len(gt.poses.objects)
        assert poses.extras["infer"]["layout"] == 1 and poses.extras["infer"]["stage"] == "refined"
        assert is_complete(fdir, FORMATS) and all(f.is_file() for f in listed_files(fdir / "poses.json"))
        for obj in poses.objects:
            assert set(obj.extras["meshes"]) == {"glb", "ply", "obj"}
            assert obj.extras["refine"]["iterations"] <= 3
            m = trimesh.load(fdir / obj.extras["meshes"]["glb"], force="mesh")
            assert len(m.vertices) > 0 and m.visual.kind == "vertex"
            assert np.asarray(m.visual.vertex_colors).shape == (len(m.vertices), 4)
        scene = trimesh.load(fdir / "scene.glb")
        names = set(scene.geometry)
        assert "observed_points" in names and len(names) == len(poses.objects) + 1
        # overlay: every visible box corner projects near its object's mask, and the image was drawn on
        overlay = cv2.imread(str(fdir / "overlay.png"))[:, :, ::-1]
        assert (np.abs(overlay.astype(int) - gt.color.astype(int)).sum(axis=2) > 30).mean() > 0.002
        for obj in poses.objects:
            m = gt.mask == obj.instance_id
            if m.sum() < 20:
                continue
            ys, xs = np.nonzero(m)
            uv, front = project_points(box_corners_camera(obj), poses.intrinsics.K)
            pad = 0.6 * max(xs.max() - xs.min(), ys.max() - ys.min()) + 5
            assert front.all()
            assert (uv[:, 0] > xs.min() - pad).all() and (uv[:, 0] < xs.max() + pad).all()
            assert (uv[:, 1] > ys.min() - pad).all() and (uv[:, 1] < ys.max() + pad).all()
        ids = cv2.imread(str(fdir / "mask.png"), cv2.IMREAD_UNCHANGED)[:, :, 2]
        assert set(np.unique(ids)) - {255} <= {o.instance_id for o in poses.objects}
    res = evaluate_dataset(out, synth_root)  # every frame's predictions found and scored
    assert not [w for w in res.warnings if "without" in w["kind"] or "missing" in w["kind"]], res.warnings
    assert res.benchmark.point("iou25")[1].max() > 0.3  # a sphere prior: boxes turn cubic, yet they overlap


def test_single_shot_outputs_score_like_their_detections(tiny_prior, synth_root, detector_none, tmp_path):
    engine = _oracle(tiny_prior, synth_root, detector_none)
    opts = InferOptions(refine=False, formats=("json",), mesh_resolution=16)
    summary = run_batch(find_captures(synth_root), tmp_path / "o", EngineSpec(), opts, engine=engine)
    assert not summary.failed
    res = evaluate_dataset(tmp_path / "o", synth_root)
    present = sorted(
        {
            o.class_id - 1
            for c in find_captures(synth_root)
            for o in read_nocs_frame(synth_root / c.frame_id).poses.objects
        }
    )
    for key in ("iou50", "5deg5cm"):  # the ground truth, written and read back, scores 100 per present class
        np.testing.assert_allclose(res.benchmark.point(key)[1][present], 1.0)
    poses = read_poses(tmp_path / "o" / find_captures(synth_root)[0].frame_id / "poses.json")
    assert poses.extras["infer"]["stage"] == "single-shot" and poses.objects[0].mask.rle is not None
    # reconstruction metrics of the outputs: codes decoded by the prior vs the synth library's true shapes
    j = tmp_path / "eval.json"
    r = runner.invoke(
        app,
        [
            "evaluate",
            str(tmp_path / "o"),
            str(synth_root),
            "--shapes",
            "--prior",
            str(tiny_prior),
            "--shape-resolution",
            "16",
            "--json",
            str(j),
        ],
    )
    assert r.exit_code == 0, r.output
    rec = json.loads(j.read_text())["reconstruction"]
    assert sum(rec["n_pairs"].values()) == sum(
        len(read_poses(synth_root / f"{c.frame_id}_poses.json").objects) for c in find_captures(synth_root)
    )
    assert 0 < rec["chamfer_x100"]["mean"] < 50 and np.isfinite(rec["psnr"]["mean"])


def test_api_and_cli_give_the_same_numbers(tiny_prior, synth_root, detector_some, tmp_path):
    cap = find_captures(synth_root)[0]
    frame = load_capture(cap)
    # fp32 on one thread: bf16 matmuls may round differently between two runs in one process (oneDNN), which moved
    # a code entry by 2e-4 in about one run of five; the comparison is of the two entry points, not of bf16
    engine = Shapo.load(detector_some, tiny_prior, "infer", mesh_resolution=16, precision="fp32", threads=1)
    api = engine.infer(frame.color, frame.depth, frame.intrinsics.K, iterations=2, frame_id=cap.frame_id)
    assert len(api.objects) == 3
    prefix = synth_root / cap.frame_id
    r = runner.invoke(
        app,
        [
            "infer",
            str(prefix),
            "--out",
            str(tmp_path / "cli"),
            "--detector",
            str(detector_some),
            "--prior",
            str(tiny_prior),
            "--iters",
            "2",
            "--precision",
            "fp32",
            "--threads",
            "1",
            "--mesh-resolution",
            "16",
            "--format",
            "json",
        ],
    )
    assert r.exit_code == 0, r.output
    cli = read_poses(tmp_path / "cli" / prefix.name / "poses.json")
    assert len(cli.objects) == len(api.objects)
    for a, c in zip(api.objects, cli.objects, strict=True):
        assert a.category == c.category
        np.testing.assert_allclose(a.camera_T_object, c.camera_T_object, atol=1e-6)
        np.testing.assert_allclose(a.size, c.size, rtol=1e-6)
        np.testing.assert_allclose(a.pose.z_sdf, c.z_sdf, atol=1e-5)
    # the mesh accessor: object frame = canonical x scale; camera frame = camera_T_object applied
    o = next((o for o in api.objects if o.mesh is not None), None)
    if o is not None:
        vc, _, _ = o.mesh_arrays("canonical")
        vo, _, _ = o.mesh_arrays("object")
        vk, _, _ = o.mesh_arrays("camera")
        np.testing.assert_allclose(vo, o.scale * vc)
        T = o.camera_T_object
        np.testing.assert_allclose(vk, vo @ T[:3, :3].T + T[:3, 3])


def _infer_args(inp, out, detector, prior, *extra) -> list[str]:
    return [
        "infer",
        str(inp),
        "--out",
        str(out),
        "--detector",
        str(detector),
        "--prior",
        str(prior),
        "--mesh-resolution",
        "16",
        *extra,
    ]


def test_frame_without_objects_gives_empty_valid_outputs(tiny_prior, synth_root, detector_none, tmp_path):
    r = runner.invoke(app, _infer_args(synth_root, tmp_path / "o", detector_none, tiny_prior))
    assert r.exit_code == 0, r.output
    for cap in find_captures(synth_root):
        fdir = tmp_path / "o" / cap.frame_id
        assert read_poses(fdir / "poses.json").objects == ()
        assert (
            (fdir / "overlay.png").is_file()
            and (fdir / "scene.glb").is_file()
            and (fdir / "mask.png").is_file()
        )
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["frames_done"] == 3 and summary["objects"] == 0
    kept = runner.invoke(
        app, _infer_args(synth_root, tmp_path / "k", detector_none, tiny_prior, "--no-handle-agreement")
    )
    assert kept.exit_code == 0, kept.output
    bad = runner.invoke(
        app, _infer_args(synth_root, tmp_path / "b", detector_none, tiny_prior, "--upright", "tilted")
    )
    assert bad.exit_code != 0 and "--upright tilted" in str(bad.exception) and not (tmp_path / "b").exists()
    thick = runner.invoke(
        app,
        _infer_args(synth_root, tmp_path / "c", detector_none, tiny_prior, "--handle-half-thickness", "0.5"),
    )
    assert thick.exit_code != 0 and "handle_half_thickness 0.5" in str(thick.exception)
    assert not (tmp_path / "c").exists()


def _break(root: Path, frame_id: str) -> Path:
    bad = root / f"{frame_id}_depth.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n not really")
    return bad


def test_batch_isolates_a_bad_frame_and_resumes(tiny_prior, synth_root, detector_none, tmp_path):
    import shutil

    root = tmp_path / "data"
    shutil.copytree(synth_root, root)
    ids = [c.frame_id for c in find_captures(root)]
    bad = _break(root, ids[1])
    out = tmp_path / "o"
    args = _infer_args(root, out, detector_none, tiny_prior)
    r = runner.invoke(app, args)
    assert r.exit_code == 1
    errors = json.loads((out / "errors.json").read_text())
    assert [e["frame"] for e in errors] == [ids[1]] and str(bad) in errors[0]["file"] + errors[0]["reason"]
    assert is_complete(out / ids[0]) and is_complete(out / ids[2]) and not is_complete(out / ids[1])
    # an interrupted frame (a listed file missing) is redone; complete ones are skipped
    (out / ids[2] / "overlay.png").unlink()
    before = (out / ids[0] / "poses.json").stat().st_mtime_ns
    (root / f"{ids[1]}_depth.png").write_bytes((synth_root / f"{ids[1]}_depth.png").read_bytes())
    r = runner.invoke(app, [*args, "--resume"])
    assert r.exit_code == 0, r.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames_skipped"] == 1 and summary["frames_done"] == 2
    assert (out / ids[0] / "poses.json").stat().st_mtime_ns == before
    assert all(is_complete(out / i) for i in ids)
    assert json.loads((out / "errors.json").read_text()) == []


def test_parallel_workers_and_shards(tiny_prior, synth_root, detector_none, tmp_path):
    caps = find_captures(synth_root)
    spec = EngineSpec(detector=str(detector_none), prior=str(tiny_prior), refine="hybrid", threads=1)
    opts = InferOptions(formats=("json", "overlay"), mesh_resolution=16)
    s0 = run_batch(caps, tmp_path / "o", spec, opts, workers=2, shard=(0, 2))
    s1 = run_batch(caps, tmp_path / "o", spec, opts, shard=(1, 2))
    got = sorted(r["frame"] for r in s0.done + s1.done)
    assert got == sorted(c.frame_id for c in caps)
    assert (tmp_path / "o" / "errors.shard-0-of-2.json").is_file()
    assert (tmp_path / "o" / "summary.shard-1-of-2.json").is_file()


def test_shard_selection_is_a_partition():
    caps = [Capture(f"{i:04d}", Path(f"/x/{i:04d}")) for i in range(11)]
    parts = [select_shard(caps, (k, 3)) for k in range(3)]
    ids = [c.frame_id for p in parts for c in p]
    assert sorted(ids) == [c.frame_id for c in caps] and len(set(ids)) == 11
    assert select_shard(list(reversed(caps)), (1, 3)) == parts[1]
    assert parse_shard("2/4") == (2, 4)
    for bad in ("4/4", "a/b", "1", "-1/3"):
        with pytest.raises(ShapoError, match="--shard"):
            parse_shard(bad)


def test_formats():
    assert parse_formats("glb,overlay") == ("json", "glb", "overlay")
    assert parse_formats("all") == FORMATS
    with pytest.raises(ShapoError, match="unknown fbx"):
        parse_formats("glb,fbx")


def test_bad_captures_get_clear_errors(synth_root, tmp_path):
    frame = read_nocs_frame(synth_root / find_captures(synth_root)[0].frame_id)
    K = tmp_path / "K.yaml"
    k = frame.intrinsics
    K.write_text(f"fx: {k.fx}\nfy: {k.fy}\ncx: {k.cx}\ncy: {k.cy}\nwidth: {k.width}\nheight: {k.height}\n")
    rgb = tmp_path / "rgb.png"
    cv2.imwrite(str(rgb), frame.color[:, :, ::-1])
    metres = tmp_path / "metres.png"
    cv2.imwrite(str(metres), np.round(frame.depth).astype(np.uint16))  # "1" for 1 m: metres in a mm file
    with pytest.raises(ShapoError, match="metres.png.*metres, not millimetres"):
        load_capture(find_captures(rgb, metres, K)[0])
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), (frame.depth[:100, :100] * 1000).astype(np.uint16))
    with pytest.raises(ShapoError, match="small.png.*colour image"):
        load_capture(find_captures(rgb, small, K)[0])
    zero = tmp_path / "zero.png"
    cv2.imwrite(str(zero), np.zeros(frame.depth.shape, np.uint16))
    with pytest.raises(ShapoError, match="zero.png.*no valid pixel"):
        load_capture(find_captures(rgb, zero, K)[0])
    broken = tmp_path / "broken.png"
    broken.write_bytes(b"nope")
    with pytest.raises(ShapoError, match="broken.png"):
        load_capture(find_captures(broken, zero, K)[0])
    with pytest.raises(ShapoError, match="needs --intrinsics"):
        find_captures(rgb, zero, None)
    with pytest.raises(ShapoError, match="no captures found"):
        find_captures(tmp_path / "empty_dir" if (tmp_path / "empty_dir").mkdir() is None else None)
    with pytest.raises(ShapoError, match="intrinsics are for"):
        make_frame(frame.color, frame.depth, k.scaled(0.5), source="arrays")
    with pytest.raises(ShapoError, match="depth is 100x100"):
        make_frame(frame.color, frame.depth[:100, :100], k.K)


def test_rgb_depth_folder_with_intrinsics_file(synth_root, tmp_path):
    frame = read_nocs_frame(synth_root / find_captures(synth_root)[0].frame_id)
    (tmp_path / "rgb").mkdir()
    (tmp_path / "depth").mkdir()
    for name in ("a", "b"):
        cv2.imwrite(str(tmp_path / "rgb" / f"{name}.jpg"), frame.color[:, :, ::-1])
        cv2.imwrite(str(tmp_path / "depth" / f"{name}.png"), (frame.depth * 1000).astype(np.uint16))
    with pytest.raises(ShapoError, match="without intrinsics"):
        find_captures(tmp_path)
    k = frame.intrinsics
    (tmp_path / "intrinsics.json").write_text(json.dumps(k.to_dict()))
    caps = find_captures(tmp_path)
    assert [c.frame_id for c in caps] == ["a", "b"]
    loaded = load_capture(caps[1])
    assert loaded.intrinsics == k and loaded.frame_id == "b"
    np.testing.assert_allclose(loaded.depth, frame.depth, atol=1e-3)


def test_export_regenerates_meshes_from_poses(tiny_prior, synth_root, detector_none, tmp_path):
    import trimesh

    engine = _oracle(tiny_prior, synth_root, detector_none)
    cap = find_captures(synth_root)[0]
    run_batch(
        [cap], tmp_path / "o", EngineSpec(), InferOptions(refine=False, formats=("json",)), engine=engine
    )
    poses_path = tmp_path / "o" / cap.frame_id / "poses.json"
    r = runner.invoke(
        app,
        [
            "export",
            "--poses",
            str(poses_path),
            "--out",
            str(tmp_path / "m"),
            "--prior",
            str(tiny_prior),
            "--format",
            "obj",
            "--frame",
            "camera",
            "--resolution",
            "24",
        ],
    )
    assert r.exit_code == 0, r.output
    poses = read_poses(poses_path)
    files = sorted((tmp_path / "m").glob("*.obj"))
    assert len(files) == len(poses.objects)
    mesh = trimesh.load(files[0], force="mesh")
    obj = poses.objects[0]
    # camera frame: the mesh sits around the object's translation, within its scale
    assert np.linalg.norm(mesh.vertices.mean(0) - obj.translation) < obj.scale
    prior = load_prior(tiny_prior)
    assert prior.names  # the same prior decodes every code


def test_detector_input_grows_instead_of_cropping_a_wide_camera():
    from shapo_cli.detect.data import fitted_input_size
    from shapo_cli.types import REAL275_INTRINSICS, Intrinsics

    focal = 295.50625
    assert fitted_input_size(REAL275_INTRINSICS, 320, 240, focal) == (320, 240)  # the training geometry
    w, h = fitted_input_size(Intrinsics(608.0, 608.0, 423.5, 239.5, 848, 480), 320, 240, focal)
    assert w >= 848 * focal / 608.0 and w % 16 == 0 and h == 240


def test_render_view_shows_meshes_in_front_of_points():
    import trimesh

    from shapo_cli.extract.render import render_view

    box = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    v = np.asarray(box.vertices) + [0, 0, 1.0]
    red = np.tile([255, 0, 0], (len(v), 1)).astype(np.uint8)
    K = np.array([[100.0, 0, 31.5], [0, 100.0, 23.5], [0, 0, 1]])
    pts = np.array([[0.0, 0.0, 2.0], [0.25, 0.0, 1.0]])  # one behind the box, one beside it
    img = render_view(
        [(v, np.asarray(box.faces), red)], K, 64, 48, None, pts, np.full((2, 3), [0, 0, 255], np.uint8)
    )
    assert (
        img[24, 32, 0] > 80 and img[24, 32, 2] == 0
    )  # the box hides the point behind it (Lambert-shaded red)
    assert tuple(img[24, 57]) == (0, 0, 255)  # u = 100 * 0.25 + 31.5 = 56.5 -> splat at 57
    assert tuple(img[2, 2]) == (255, 255, 255)


def test_single_capture_ids(tmp_path):
    from shapo_cli.infer.batch import capture_id

    (tmp_path / "scene3").mkdir()
    assert capture_id(tmp_path / "scene3" / "color.jpg") == "scene3"
    assert capture_id(tmp_path / "scene3" / "shot_0007.png") == "shot_0007"


@pytest.mark.slow
def test_shipped_weights_find_the_example_objects():
    """The embedded default end to end on the README's example capture (objects never seen in training)."""
    from shapo_cli.io.rgbd import read_intrinsics

    ex = Path(__file__).resolve().parents[1] / "examples" / "captures" / "real275_640x480"
    rgb = cv2.imread(str(ex / "color.jpg"))[:, :, ::-1]
    depth = cv2.imread(str(ex / "depth.png"), cv2.IMREAD_UNCHANGED)
    engine = Shapo.load()
    result = engine.infer(rgb, depth, read_intrinsics(ex / "intrinsics.yaml").K, mesh_resolution=32)
    gt = read_poses(ex / "gt_poses.json")
    # the upright prior: the table fitted to the depth; every object stands on it, before and after refinement
    info = result.poses.extras["upright"]
    assert info["source"] == "plane" and info["snapped"] == len(result.objects) == 5
    up = gt.objects[0].rotation[:, 1]
    assert np.degrees(np.arccos(min(1.0, float(np.array(info["up"]) @ up)))) < 0.5
    for o in (*result.poses.objects, *result.detections.objects):
        np.testing.assert_allclose(o.rotation[:, 1], info["up"], atol=1e-4)
    # the mug faces the handle seen in its depth (the detector alone: 18.9 deg off)
    mug = next(o for o in result.detections.objects if o.category == "mug")
    assert "handle_heading" in mug.extras
    g_mug = next(g for g in gt.objects if g.category == "mug")
    refined_mug = min(
        (o for o in result.poses.objects if o.category == "mug"),
        key=lambda o: np.linalg.norm(o.camera_T_object[:3, 3] - g_mug.translation),
    )
    cos = (np.trace(refined_mug.rotation.T @ g_mug.rotation) - 1) / 2
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))) < 10.0
    # the camera and the laptop turned onto the faces seen in their depth (the detector alone: 8.3 and 0.8 deg off)
    for cat, bound in (("camera", 3.0), ("laptop", 2.0)):
        g = next(g for g in gt.objects if g.category == cat)
        o = min(
            (o for o in result.detections.objects if o.category == cat),
            key=lambda o: np.linalg.norm(o.camera_T_object[:3, 3] - g.translation),
        )
        assert "box_faces" in o.extras, cat
        cos = (np.trace(o.rotation.T @ g.rotation) - 1) / 2
        assert np.degrees(np.arccos(np.clip(cos, -1, 1))) < bound, cat
    with pytest.raises(ShapoError, match="upright"):
        Shapo(
            engine.detector,
            engine.detect_cfg,
            engine.prior,
            scene_priors=ScenePriorConfig(upright="sideways"),
        )
    errors = []
    for g in gt.objects:
        same = [o for o in result.objects if o.category == g.category]
        assert same, f"no {g.category} found"
        errors.append(min(np.linalg.norm(o.camera_T_object[:3, 3] - g.translation) for o in same))
        assert all(o.mesh is not None for o in same)
    assert max(errors) < 0.04 and np.median(errors) < 0.015, errors  # metres


def test_fp32_and_bf16_refinements_agree(tiny_prior, synth_root, detector_none):
    """The precision changes the speed, not the answer: oracle detections 1 cm off, refined in fp32 and in bf16."""
    frame = load_capture(find_captures(synth_root)[0])
    poses = {}
    for precision in ("fp32", "bf16"):
        engine = _oracle(
            tiny_prior, synth_root, detector_none, offset=0.01, iterations=8, precision=precision, threads=1
        )
        res = engine.infer_frame(frame, meshes=False)
        assert res.poses.extras["runtime"]["precision"] == precision
        poses[precision] = res.poses.objects
    assert len(poses["fp32"]) == len(poses["bf16"]) > 0
    # Tolerance: 8 mm and 2 % after 8 iterations from a 17 mm start error (measured: at most 4.7 mm and 0.5 %).
    # The sphere prior leaves the rotation free, so it drifts apart (4-6 deg) and is not compared.
    for a, b in zip(poses["fp32"], poses["bf16"], strict=True):
        np.testing.assert_allclose(a.camera_T_object[:3, 3], b.camera_T_object[:3, 3], atol=8e-3)
        assert b.scale == pytest.approx(a.scale, rel=0.02)


def test_refined_estimates_settle_after_the_resnap_and_are_scored_by_their_handles_single_shot_ones_not(
    tiny_prior, synth_root, detector_none, monkeypatch
):
    """The engine hands its refined, re-snapped estimates, the frame's depth and its scene-prior config to
    ``settle_refined``, what that returns to ``score_by_handle_agreement`` with its prior's SDF at a code, and
    writes what that returns; without refinement neither runs."""
    import shapo_cli.infer.engine as engine_module

    calls = []

    def resnap(poses, config):
        return replace(poses, extras={**poses.extras, "resnapped": True})

    def spy(poses, depth, config):
        calls.append((depth, config, poses.extras.get("resnapped")))
        return replace(poses, extras={**poses.extras, "settled_by": "spy"})

    scored = []

    def agreement(poses, depth, sdf_for_code, config):
        # after the settling; sdf_for_code is the engine's prior at a code
        scored.append((poses.extras.get("settled_by"), depth, config, sdf_for_code))
        return replace(poses, extras={**poses.extras, "agreement": True})

    monkeypatch.setattr(engine_module, "resnap_refined", resnap)
    monkeypatch.setattr(engine_module, "settle_refined", spy)
    monkeypatch.setattr(engine_module, "score_by_handle_agreement", agreement)
    frame = load_capture(find_captures(synth_root)[0])
    engine = _oracle(tiny_prior, synth_root, detector_none, iterations=1, threads=1)
    refined = engine.infer_frame(frame, meshes=False)
    assert (
        len(calls) == 1 and calls[0][0] is frame.depth and calls[0][1] is engine.scene_priors and calls[0][2]
    )
    assert refined.poses.extras["settled_by"] == "spy" and refined.poses.extras["stage"] == "refined"
    assert refined.poses.extras["agreement"] and len(scored) == 1
    settled_by, depth, config, sdf_for_code = scored[0]
    assert settled_by == "spy" and depth is frame.depth and config is engine.scene_priors
    z = engine.category_codes("mug")[0]
    pts = np.random.default_rng(0).uniform(-0.6, 0.6, (2, 5, 3))
    g = sdf_for_code(z)(pts)
    assert g.shape == (2, 5) and g.dtype == np.float32
    from shapo_cli.refine.losses import bounded_sdf

    with torch.no_grad():
        direct = bounded_sdf(
            engine.prior.sdf,
            torch.as_tensor(pts, dtype=torch.float32),
            torch.as_tensor(z)[None].expand(2, -1),
        )
    np.testing.assert_allclose(g, direct.numpy(), rtol=1e-5, atol=1e-6)
    single = engine.infer_frame(frame, refine=False, meshes=False)
    assert len(calls) == 1 and len(scored) == 1 and "settled_by" not in single.poses.extras


def test_fit_scores_rank_single_shot_estimates_by_their_fit(
    tiny_prior, synth_root, detector_none, detector_some, tmp_path
):
    """``fit_scores`` without refinement: each estimate keeps its pose and its score becomes the detection score
    times its fit at the start (``score_by_fit``), recorded in extras.fit_score; off, nothing changes. A later
    refinement of that output starts from the detection score (no compounding). The CLI flag writes the same."""
    from shapo_cli.refine.run import FIT_SCORE_KEY, detection_score, fit_factor, score_by_fit

    frame = load_capture(find_captures(synth_root)[0])
    engine = _oracle(tiny_prior, synth_root, detector_none, iterations=1, threads=1)
    plain = engine.infer_frame(frame, refine=False, meshes=False)
    scored = engine.infer_frame(frame, refine=False, meshes=False, fit_scores=True)
    assert plain.poses.objects and all(FIT_SCORE_KEY not in o.extras for o in plain.poses.objects)
    direct = score_by_fit(frame, plain.poses, engine.prior, engine.refine_cfg)
    for a, b, c in zip(plain.poses.objects, scored.poses.objects, direct.objects, strict=True):
        np.testing.assert_array_equal(a.camera_T_object, b.camera_T_object)
        rec = b.extras[FIT_SCORE_KEY]
        assert rec["detection"] == a.score == 0.9
        assert rec["fit"] == pytest.approx(
            fit_factor(rec["data"], engine.refine_cfg.score.fit_scale), rel=1e-3
        )
        assert 0.0 < b.score < a.score and b.score == pytest.approx(0.9 * rec["fit"], rel=1e-5)
        assert c.score == b.score and detection_score(b) == 0.9
    assert "fit_score_s" in scored.timings and scored.poses.extras["stage"] == "single-shot"
    # refined, they are always scored: the flag changes nothing
    r1 = engine.infer_frame(frame, meshes=False)
    r2 = engine.infer_frame(frame, meshes=False, fit_scores=True)
    assert [o.score for o in r1.poses.objects] == [o.score for o in r2.poses.objects]
    cap = find_captures(synth_root)[0]
    engine = Shapo.load(detector_some, tiny_prior, "infer", mesh_resolution=16, precision="fp32", threads=1)
    api = engine.infer_frame(load_capture(cap), refine=False, meshes=False, fit_scores=True)
    base = [
        "infer",
        str(synth_root / cap.frame_id),
        "--detector",
        str(detector_some),
        "--prior",
        str(tiny_prior),
    ]
    base += ["--no-refine", "--precision", "fp32", "--threads", "1", "--format", "json"]
    for flag, out in (("--fit-scores", "on"), ("--no-fit-scores", "off")):
        r = runner.invoke(app, [*base, flag, "--out", str(tmp_path / out)])
        assert r.exit_code == 0, r.output
    on, off = (
        read_poses(tmp_path / d / Path(cap.frame_id).name / "poses.json").objects for d in ("on", "off")
    )
    assert len(on) == len(api.poses.objects) == 3
    for a, b, c in zip(api.poses.objects, on, off, strict=True):
        assert (
            b.score == pytest.approx(a.score, rel=1e-6) and b.extras[FIT_SCORE_KEY] == a.extras[FIT_SCORE_KEY]
        )
        assert FIT_SCORE_KEY not in c.extras and c.score == pytest.approx(
            a.extras[FIT_SCORE_KEY]["detection"]
        )
