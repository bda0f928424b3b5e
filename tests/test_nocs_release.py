"""Data in the published NOCS layout (CAMERA25 / REAL275 as downloaded): no pose JSONs, object-deformnet labels,
NOCS maps, obj_models. Frames are synthesised (exact ground truth kept aside), then rewritten the release's way."""

from __future__ import annotations

import hashlib
import pickle
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from shapo_cli.detect.config import load_detect_config
from shapo_cli.detect.data import CodeTable, load_dataset
from shapo_cli.errors import ShapoError
from shapo_cli.io.meshes import SHAPENET_SYNSETS, scan_nocs_models
from shapo_cli.io.nocs import format_meta, list_frames, poses_path, read_meta, read_nocs_frame
from shapo_cli.io.nocs_labels import (
    GroundTruthReader,
    LabelFileError,
    label_path,
    ransac_similarity,
    read_label,
    umeyama,
)
from shapo_cli.io.poses import read_poses
from shapo_cli.synth.config import SynthConfig
from shapo_cli.synth.dataset import generate_dataset
from shapo_cli.synth.shapes import generate_object
from shapo_cli.types import CAMERA25_INTRINSICS, REAL275_INTRINSICS, MetaRow

SYNSET_OF = {c: s for s, c in SHAPENET_SYNSETS.items()}


def _hash_id(name: str) -> str:
    return hashlib.md5(name.encode()).hexdigest()  # ShapeNet-like model id (32 hex digits)


def _seed_of(model_id: str) -> int:
    return int(model_id.rsplit("_", 1)[1])


def _mug_meta_entry(vertices: np.ndarray) -> list:
    """object-deformnet's mug re-centring of model points (shape_data.py), computed on the mesh vertices."""
    shift_x = (vertices[:, 2].min() - vertices[:, 2].max()) / 2 - vertices[:, 0].min()
    shift = np.array([shift_x, 0.0, 0.0])
    size = 2 * np.abs(vertices + shift).max(0)
    return [shift, np.float64(1.0 / np.linalg.norm(size))]


def _write_obj(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [f"v {x:.9f} {y:.9f} {z:.9f}" for x, y, z in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")


def _write_label(prefix: Path, gt, mug_meta: dict, model_of: dict[str, str]) -> None:
    """A training label exactly as object-deformnet's annotate_*_train writes it (mugs re-centred)."""
    class_ids, instance_ids, models, scales, rotations, translations, bboxes = [], [], [], [], [], [], []
    for o in gt.objects:
        model = model_of[o.model_id]
        s, R, t = o.scale, o.rotation, o.translation.copy()
        if o.class_id == 6:
            shift, s0 = mug_meta[model]
            t = t - s * R @ shift
            s = s / s0
        x0, y0, x1, y1 = o.bbox_2d
        class_ids.append(o.class_id)
        instance_ids.append(o.instance_id)
        models.append(model)
        scales.append(s)
        rotations.append(R)
        translations.append(t)
        bboxes.append([y0, x0, y1, x1])
    gts = {
        "class_ids": class_ids,
        "bboxes": np.array(bboxes, dtype=np.int32),
        "scales": np.array(scales).astype(np.float32),
        "rotations": np.array(rotations).astype(np.float32),
        "translations": np.array(translations).astype(np.float32),
        "instance_ids": instance_ids,
        "model_list": models,
    }
    label_path(prefix).write_bytes(pickle.dumps(gts))


def _publish(root: Path, kind: str, seed: int, frames: int, labels: bool) -> dict[str, object]:
    """Synth frames rewritten into the release's layout under ROOT/{CAMERA,Real}/train; returns the exact GT."""
    cfg = SynthConfig(
        intrinsics=CAMERA25_INTRINSICS if kind == "camera" else REAL275_INTRINSICS,
        objects_per_frame=(2, 3),
        instances_per_category=2,
        frames_per_scene=2,
        depth_encoding=kind if kind == "camera" else "real",
        shadows=False,
    )
    folder = root / ("CAMERA" if kind == "camera" else "Real") / "train"
    generate_dataset(folder, cfg, frames, seed=seed, split="train", contact_sheet=False)
    models = root / "obj_models"
    mug_meta_path = models / "mug_meta.pkl"
    mug_meta = pickle.loads(mug_meta_path.read_bytes()) if mug_meta_path.exists() else {}
    truth = {}
    for prefix in list_frames(folder):
        gt = read_poses(poses_path(prefix))
        poses_path(prefix).unlink()
        meta = read_meta(str(prefix) + "_meta.txt")
        model_of = {}
        for r in meta:
            mesh = generate_object(r.model_id.rsplit("_", 1)[0], _seed_of(r.model_id))
            cat = mesh.category
            if kind == "camera":
                model = _hash_id(r.model_id)
                _write_obj(
                    models / "train" / SYNSET_OF[cat] / model / "model.obj",
                    mesh.vertices * [1, 1, -1],
                    mesh.faces[:, ::-1],
                )
            else:
                model = f"{r.model_id}_norm"
                diag = 0.2  # the scan in metres, its box dimensions beside it
                _write_obj(models / "real_train" / f"{model}.obj", mesh.vertices * diag, mesh.faces)
                ext = mesh.vertices.max(0) - mesh.vertices.min(0)
                (models / "real_train" / f"{model}.txt").write_text(" ".join(f"{x:.9f}" for x in ext * diag))
            if (
                cat == "mug"
            ):  # computed in the NOCS frame, as shape_data.py does on the flipped / scaled points
                mug_meta[model] = _mug_meta_entry(mesh.vertices)
            model_of[r.model_id] = model
        rows = [
            MetaRow(
                r.instance_id,
                r.class_id,
                model_of[r.model_id],
                SYNSET_OF.get(r.model_id.rsplit("_", 1)[0]) if kind == "camera" else None,
            )
            for r in meta
        ]
        Path(str(prefix) + "_meta.txt").write_text(format_meta(rows))
        if labels:
            _write_label(prefix, gt, mug_meta, model_of)
        truth[str(prefix)] = (gt, model_of)
    mug_meta_path.parent.mkdir(parents=True, exist_ok=True)
    mug_meta_path.write_bytes(pickle.dumps(mug_meta))
    return truth


@pytest.fixture(scope="module")
def release(tmp_path_factory):
    root = tmp_path_factory.mktemp("nocs") / "data"
    camera = _publish(root, "camera", seed=3, frames=2, labels=False)
    real = _publish(root, "real", seed=4, frames=2, labels=True)
    return root, camera, real


def _rot_deg(A, B) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(A.T @ B) - 1) / 2, -1, 1))))


def _compare(derived, exact, model_of, tol_mm=1.0, tol_deg=0.5, tol_scale=0.01):
    truth = {o.instance_id: o for o in exact.objects}
    assert {o.instance_id for o in derived.objects} == set(truth)
    for o in derived.objects:
        g = truth[o.instance_id]
        assert o.category == g.category and o.model_id == model_of[g.model_id]
        assert np.linalg.norm(o.translation - g.translation) <= tol_mm / 1000
        assert _rot_deg(o.rotation, g.rotation) <= tol_deg
        assert abs(o.scale / g.scale - 1) <= tol_scale
        np.testing.assert_allclose(o.size, g.size, rtol=tol_scale)


# ---------------------------------------------------------------------------------------- ground truth
def test_umeyama_recovers_a_similarity_and_ransac_ignores_outliers():
    rng = np.random.default_rng(0)
    src = rng.uniform(-0.5, 0.5, (400, 3))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    R = q * np.sign(np.linalg.det(q))
    dst = 0.3 * src @ R.T + [0.1, -0.2, 0.8]
    s, R1, t = umeyama(src, dst)
    assert abs(s - 0.3) < 1e-9 and np.allclose(R1, R) and np.allclose(t, [0.1, -0.2, 0.8])
    dst[:80] += rng.uniform(-0.3, 0.3, (80, 3))  # 20 % gross outliers
    s, R2, t, ratio = ransac_similarity(src, dst, rng)
    assert abs(s - 0.3) < 1e-6 and _rot_deg(R2, R) < 1e-4 and 0.75 < ratio <= 0.85


def test_camera_frames_get_their_ground_truth_from_the_nocs_maps(release):
    root, camera, _ = release
    reader = GroundTruthReader()
    for prefix, (exact, model_of) in camera.items():
        frame = read_nocs_frame(prefix)
        assert frame.depth.max() > 0 and frame.poses is None  # CAMERA's 3-channel depth, no pose JSON
        derived = reader.read(prefix, frame)
        assert derived.extras["ground_truth"] == "nocs_alignment"
        _compare(derived, exact, model_of)
    assert not reader.warnings.entries  # every extent came from obj_models


def test_real_labels_map_the_mugs_back_to_the_nocs_frame(release):
    root, _, real = release
    reader = GroundTruthReader()
    mugs = 0
    for prefix, (exact, model_of) in real.items():
        label = read_label(label_path(prefix))
        assert set(label.model_ids) <= set(model_of.values())
        derived = reader.read(prefix, read_nocs_frame(prefix))
        assert derived.extras["ground_truth"] == "label_pickle"
        _compare(derived, exact, model_of, tol_mm=1e-3, tol_deg=0.01, tol_scale=1e-5)  # float32 labels
        mugs += sum(o.category == "mug" for o in derived.objects)
    assert mugs and not reader.warnings.entries  # the re-centred mug labels were exercised


def test_without_mug_meta_mugs_keep_the_label_frame_with_a_warning(release, tmp_path):
    root, _, real = release
    models = shutil.copytree(root / "obj_models", tmp_path / "obj_models")
    (models / "mug_meta.pkl").unlink()
    reader = GroundTruthReader(models)
    for prefix in real:
        reader.read(prefix, read_nocs_frame(prefix))
    n_mugs = sum(o.category == "mug" for gt, _ in real.values() for o in gt.objects)
    assert reader.warnings.count("mug_frame_recentred") == n_mugs


def test_a_sparse_nocs_map_skips_the_frame_with_a_counted_warning(release, tmp_path):
    root, camera, _ = release
    work = shutil.copytree(root / "CAMERA", tmp_path / "CAMERA")
    victim = list_frames(work)[1]
    coord = Path(str(victim) + "_coord.png")
    import cv2

    img = cv2.imread(str(coord))
    mask = read_nocs_frame(victim).mask
    iid = int(read_meta(str(victim) + "_meta.txt")[0].instance_id)
    ys, xs = np.nonzero(mask == iid)
    img[ys[10:], xs[10:]] = 0  # 10 NOCS pixels left on an instance with plenty of depth
    cv2.imwrite(str(coord), img)
    reader = GroundTruthReader(root / "obj_models")
    assert reader.read(victim, read_nocs_frame(victim)) is None
    assert reader.warnings.count("sparse_nocs_frames") == 1
    assert str(victim) in reader.warnings.entries["sparse_nocs_frames"]["examples"][0]

    cfg = load_detect_config("tiny")
    ds = load_dataset(work, None, cfg, ground_truth=GroundTruthReader(root / "obj_models"))
    assert len(ds) == len(camera) - 1 and ds.warnings.count("sparse_nocs_frames") == 1


# ------------------------------------------------------------------------------- train / infer / evaluate
def _codes_for(names: set[str]) -> CodeTable:
    rng = np.random.default_rng(0)
    return CodeTable(
        {
            n: (rng.normal(0, 0.1, 64).astype(np.float32), rng.normal(0, 0.1, 64).astype(np.float32))
            for n in sorted(names)
        },
        "<test prior>",
    )


def _prior_names(truth) -> set[str]:
    """The names ``fit-prior --meshes obj_models`` gives: ``CATEGORY_MODELID`` unless the id starts with it."""
    names = set()
    for gt, model_of in truth.values():
        for o in gt.objects:
            m = model_of[o.model_id]
            names.add(m if m.startswith(o.category) else f"{o.category}_{m}")
    return names


def test_training_reads_the_published_folders(release, tmp_path):
    from shapo_cli.detect.train import train_detector

    root, camera, real = release
    cfg = load_detect_config("tiny")
    cfg = replace(cfg, train=replace(cfg.train, max_steps=1, batch_size=2, log_every=1, epochs=1))
    codes = _codes_for(_prior_names(camera) | _prior_names(real))
    ds = load_dataset(root / "CAMERA" / "train", codes, cfg)
    assert len(ds) == len(camera)
    assert sum(len(f.objects) for f in ds.frames) == sum(len(g.objects) for g, _ in camera.values())
    res = train_detector(root / "Real" / "train", tmp_path / "run", cfg, codes, val=root / "CAMERA" / "train")
    assert res.steps == 1 and (tmp_path / "run" / "detector.pt").is_file()


def test_instances_without_codes_are_left_out_up_to_the_stated_share(release):
    root, camera, _ = release
    names = _prior_names(camera)
    dropped = sorted(names)[0]
    codes = _codes_for(names - {dropped})
    cfg = load_detect_config("tiny")
    with pytest.raises(ShapoError, match="max_missing_codes"):
        load_dataset(root / "CAMERA" / "train", codes, cfg)
    loose = replace(cfg, train=replace(cfg.train, max_missing_codes=0.5))
    ds = load_dataset(root / "CAMERA" / "train", codes, loose)
    n = ds.warnings.count("no_codes")
    assert n >= 1 and dropped.split("_", 1)[1] in ds.warnings.entries["no_codes"]["examples"][0]
    total = sum(len(g.objects) for g, _ in camera.values())
    assert sum(len(f.objects) for f in ds.frames) == total - n


def test_evaluation_reads_the_published_folders(release, tmp_path):
    from shapo_cli.evaluate.run import evaluate_dataset
    from shapo_cli.io.poses import write_poses

    root, camera, real = release
    for truth, folder in ((camera, root / "CAMERA" / "train"), (real, root / "Real" / "train")):
        pred = tmp_path / folder.parent.name
        for prefix, (gt, _) in truth.items():
            rel = Path(prefix).relative_to(folder)
            write_poses(pred / rel.parent / f"{rel.name}_poses.json", replace(gt, frame_id=rel.as_posix()))
        result = evaluate_dataset(pred, folder)
        assert result.sources["kind"] == "pose_json_vs_nocs_frames"
        metrics = result.to_json()["metrics"]
        # the exact synth poses against the GT read from the NOCS maps (CAMERA) or the labels (Real)
        assert metrics["iou50"]["mean_present"] == pytest.approx(1.0)
        assert metrics["5deg2cm"]["mean_present"] == pytest.approx(1.0)


def test_inference_reads_camera_depth_of_the_published_layout(release, tmp_path):
    from typer.testing import CliRunner

    from shapo_cli.cli import app

    root, camera, _ = release
    prefix = next(iter(camera))
    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["infer", prefix, "--out", str(out), "--no-refine", "--format", "json"])
    assert r.exit_code == 0, r.output
    poses = read_poses(next(out.rglob("poses.json")))
    assert poses.intrinsics == CAMERA25_INTRINSICS and poses.objects


# -------------------------------------------------------------------------------------------- bad input
def test_a_label_that_is_not_one_is_one_line_naming_it(release, tmp_path):
    import collections

    root, _, real = release
    work = shutil.copytree(root / "Real", tmp_path / "Real")
    victim = label_path(list_frames(work)[0])
    victim.write_bytes(b"not a pickle at all")
    cfg = load_detect_config("tiny")
    with pytest.raises(LabelFileError, match=victim.name) as e:
        load_dataset(work, None, cfg, ground_truth=GroundTruthReader(root / "obj_models"))
    assert "\n" not in str(e.value)
    victim.write_bytes(pickle.dumps({"class_ids": collections.Counter([1])}))
    with pytest.raises(LabelFileError, match="refusing"):
        read_label(victim)
    victim.write_bytes(pickle.dumps({"class_ids": [1], "instance_ids": [1], "model_list": ["x"]}))
    with pytest.raises(LabelFileError, match="scales"):
        read_label(victim)


# ---------------------------------------------------------------------------------------------- obj_models
def test_obj_models_keep_the_nocs_normalisation_and_the_label_names(release):
    from shapo_cli.io.meshes import load_cad_mesh
    from shapo_cli.prior.sampling import folder_sources

    root, camera, real = release
    sources = scan_nocs_models(root / "obj_models")
    names = {s.name for s in sources}
    assert {m for _, mo in camera.values() for m in mo.values()} <= names
    assert {m for _, mo in real.values() for m in mo.values()} <= names
    for s in sources[:: max(1, len(sources) // 4)]:
        mesh = load_cad_mesh(s)
        original = None
        for _, mo in list(camera.values()) + list(real.values()):
            for k, v in mo.items():
                if v == s.name:
                    original = generate_object(k.rsplit("_", 1)[0], _seed_of(k))
        assert original is not None, s.name
        np.testing.assert_allclose(mesh.vertices, original.vertices, atol=1e-6)  # z flipped back / unscaled
    prior_names = {s.name for s in folder_sources(root / "obj_models")}
    codes = CodeTable({n: (np.zeros(64, np.float32), np.zeros(64, np.float32)) for n in prior_names})
    for gt, mo in list(camera.values()) + list(real.values()):
        for o in gt.objects:
            assert codes.resolve(mo[o.model_id], o.category) is not None


def test_evaluate_and_train_help_name_obj_models():
    from typer.testing import CliRunner

    from shapo_cli.cli import app

    for cmd in ("train", "evaluate"):
        r = CliRunner().invoke(app, [cmd, "--help"])
        assert "--obj-models" in r.output
    r = CliRunner().invoke(app, ["fit-prior", "--help"])
    assert "--nocs-subsets" in r.output


def test_nocs_poses_writes_the_ground_truth_once(release, tmp_path):
    from typer.testing import CliRunner

    from shapo_cli.cli import app

    root, camera, _ = release
    work = shutil.copytree(root / "CAMERA", tmp_path / "CAMERA")
    args = ["nocs-poses", str(work / "train"), "--obj-models", str(root / "obj_models")]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    assert f"{len(camera)} pose files written" in r.output
    assert not [p for p in work.rglob("*") if p.name.startswith(".")]  # no temporary files left
    for prefix, (exact, model_of) in camera.items():
        written = read_poses(poses_path(work / Path(prefix).relative_to(root / "CAMERA")))
        _compare(written, exact, model_of)
    r = CliRunner().invoke(app, args)
    assert "0 pose files written" in r.output and f"{len(camera)} already there" in r.output


def test_fit_prior_on_obj_models_names_instances_by_model_id(release, tmp_path):
    from shapo_cli.prior.config import preset
    from shapo_cli.prior.pipeline import fit_prior

    root, camera, _ = release
    cfg = preset("tiny")
    cfg = replace(cfg, train=replace(cfg.train, sdf_steps=10, tex_steps=5))
    res = fit_prior(
        tmp_path / "p.pt",
        cfg,
        meshes=root / "obj_models",
        categories=("can", "bowl"),
        held_out_per_category=0,
        cache_dir=tmp_path / "cache",
        workers=1,
    )
    codes = CodeTable.from_prior(res.prior)
    wanted = [(mo[o.model_id], o.category) for gt, mo in camera.values() for o in gt.objects]
    wanted = [(m, c) for m, c in wanted if c in ("can", "bowl")]
    assert wanted and all(codes.resolve(m, c) is not None for m, c in wanted)
    assert res.prior.meta["data"]["source"] == "nocs_obj_models"


def test_predictions_of_frames_whose_gt_cannot_be_derived_are_left_out(release, tmp_path):
    from shapo_cli.evaluate.run import evaluate_dataset
    from shapo_cli.io.poses import write_poses

    root, camera, _ = release
    work = shutil.copytree(root / "CAMERA", tmp_path / "CAMERA")
    shutil.copytree(root / "obj_models", tmp_path / "obj_models")
    victim = list_frames(work / "train")[0]
    Path(str(victim) + "_coord.png").unlink()
    pred = tmp_path / "pred"
    for prefix, (gt, _) in camera.items():
        rel = Path(prefix).relative_to(root / "CAMERA" / "train")
        write_poses(pred / rel.parent / f"{rel.name}_poses.json", replace(gt, frame_id=rel.as_posix()))
    result = evaluate_dataset(pred, work / "train")
    kinds = {w["kind"]: w["count"] for w in result.warnings}
    assert kinds["prediction_of_excluded_frame"] == 1 and kinds["gt_no_annotations"] == 1
    assert result.sources["n_frames"] == len(camera) - 1
