"""`shapo optimize` end to end on a tiny frame: NOCS layout and colour+depth captures, masks by id and RLE."""

from __future__ import annotations

import json

import numpy as np
import pytest
from analytic import render_boxes
from detect_helpers import sphere_prior_file
from typer.testing import CliRunner

from shapo_cli.cli import app
from shapo_cli.io.masks import rle_encode
from shapo_cli.io.nocs import write_nocs_frame
from shapo_cli.io.poses import read_poses, write_poses
from shapo_cli.types import FramePoses, Intrinsics, MaskRef, MetaRow, ObjectPose

K = Intrinsics(200.0, 200.0, 79.5, 59.5, 160, 120)


@pytest.fixture(scope="module")
def tiny_prior(tmp_path_factory):
    """A tiny prior whose SDF is fitted in a second to a sphere of radius 0.3 (enough for a smoke test)."""
    return sphere_prior_file(tmp_path_factory.mktemp("prior") / "tiny.pt", ["camera_1", "mug_1"])


@pytest.fixture(scope="module")
def frame_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("frame")
    zs = np.zeros(64, np.float32)
    T1, T2 = np.eye(4), np.eye(4)
    T1[:3, 3] = [-0.08, 0.0, 0.6]
    T2[:3, 3] = [0.09, 0.0, 0.65]
    frame = render_boxes(K, [(zs, zs, T1, 0.15), (zs, zs, T2, 0.15)])
    meta = [MetaRow(1, 3, "camera_1"), MetaRow(2, 6, "mug_1")]
    write_nocs_frame(root / "scene" / "0000", frame.color, frame.depth, frame.mask, None, meta)
    T1i = T1.copy()
    T1i[:3, 3] += [0.01, -0.01, 0.01]
    objects = (
        ObjectPose(1, "camera", T1i, np.full(3, 0.15 / np.sqrt(3)), 0.17, score=0.9, mask=MaskRef(id=1)),
        ObjectPose(
            2,
            "mug",
            T2,
            np.full(3, 0.15 / np.sqrt(3)),
            0.15,
            score=0.8,
            mask=MaskRef(rle=rle_encode(frame.mask == 2)),
        ),
    )
    write_poses(root / "init.json", FramePoses(K, objects, frame_id="scene/0000"))
    np.save(root / "depth.npy", frame.depth)
    return root, frame


def test_optimize_nocs_frame_with_meshes(tiny_prior, frame_dir):
    root, _ = frame_dir
    out = root / "out"
    res = CliRunner().invoke(
        app,
        [
            "optimize",
            str(root / "scene" / "0000"),
            "--init",
            str(root / "init.json"),
            "--out",
            str(out),
            "--prior",
            str(tiny_prior),
            "--preset",
            "fast",
            "--iterations",
            "15",
            "--meshes",
            "--threads",
            "1",
        ],
    )
    assert res.exit_code == 0, res.output
    poses = read_poses(out / "poses.json")
    assert len(poses.objects) == 2
    for obj in poses.objects:
        info = obj.extras["refine"]
        assert 0 < info["iterations"] <= 15 and len(info["loss"]) == info["iterations"]
        assert np.all(np.isfinite(obj.camera_T_object)) and obj.z_sdf is not None
    assert (out / "refine_config.yaml").is_file()
    assert sorted(p.name for p in (out / "meshes").iterdir()) == ["001_camera.ply", "002_mug.ply"]


def test_optimize_capture_files(tiny_prior, frame_dir, tmp_path):
    root, frame = frame_dir
    from shapo_cli.io.images import write_color

    write_color(tmp_path / "rgb.png", frame.color)
    init = json.loads((root / "init.json").read_text())
    init["objects"][0]["mask"] = {"id": None, "file": None, "rle": rle_encode(frame.mask == 1)}
    (tmp_path / "init.json").write_text(json.dumps(init))
    res = CliRunner().invoke(
        app,
        [
            "optimize",
            str(tmp_path / "rgb.png"),
            "--depth",
            str(root / "depth.npy"),
            "--init",
            str(tmp_path / "init.json"),
            "--out",
            str(tmp_path / "out"),
            "--prior",
            str(tiny_prior),
            "--preset",
            "paper",
            "--iterations",
            "5",
            "--lod",
            "3-5",
        ],
    )
    assert res.exit_code == 0, res.output
    poses = read_poses(tmp_path / "out" / "poses.json")
    assert poses.objects[0].extras["refine"]["mode"] == "paper"


def test_optimize_flags_an_object_without_depth(tiny_prior, frame_dir, tmp_path):
    root, frame = frame_dir
    init = json.loads((root / "init.json").read_text())
    empty = np.zeros_like(frame.mask, dtype=bool)
    empty[0, :5] = True  # five pixels of background: far from the object, no usable depth
    init["objects"][1]["mask"] = {"id": None, "file": None, "rle": rle_encode(empty)}
    (tmp_path / "init.json").write_text(json.dumps(init))
    res = CliRunner().invoke(
        app,
        [
            "optimize",
            str(root / "scene" / "0000"),
            "--init",
            str(tmp_path / "init.json"),
            "--out",
            str(tmp_path / "out"),
            "--prior",
            str(tiny_prior),
            "--preset",
            "fast",
            "--iterations",
            "5",
        ],
    )
    assert res.exit_code == 0, res.output
    obj = read_poses(tmp_path / "out" / "poses.json").objects[1]
    assert "insufficient_depth" in obj.extras["refine"]["flags"]
    np.testing.assert_allclose(obj.camera_T_object, init["objects"][1]["camera_T_object"])


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda d: d["objects"][0].pop("camera_T_object"), "camera_T_object"),
        (lambda d: d["objects"][0].__setitem__("size", [0.1, -1, 0.1]), "size"),
        (lambda d: d["objects"][0].__setitem__("z_sdf", [0.0] * 3), "objects/0: z_sdf"),
        (
            lambda d: d["objects"][0].__setitem__(
                "mask", {"id": None, "file": None, "rle": {"size": [2, 2], "counts": [4]}}
            ),
            "objects/0/mask",
        ),
        (lambda d: d["objects"][0].__setitem__("category", "bottle"), "bottle"),
        (lambda d: d["objects"][0].__setitem__("extras", {"box_faces": "yes"}), "objects/0/extras/box_faces"),
    ],
)
def test_malformed_init_names_the_field(tiny_prior, frame_dir, tmp_path, edit, match):
    root, _ = frame_dir
    init = json.loads((root / "init.json").read_text())
    edit(init)
    (tmp_path / "init.json").write_text(json.dumps(init))
    from shapo_cli.errors import ShapoError
    from shapo_cli.refine.run import optimize_files

    with pytest.raises(ShapoError, match=match):
        optimize_files(
            root / "scene" / "0000", tmp_path / "init.json", tmp_path / "out", prior_path=tiny_prior
        )


def test_optimize_bad_frame_path(tiny_prior, frame_dir, tmp_path):
    root, _ = frame_dir
    res = CliRunner().invoke(
        app,
        [
            "optimize",
            str(tmp_path / "nothing"),
            "--init",
            str(root / "init.json"),
            "--out",
            str(tmp_path / "o"),
            "--prior",
            str(tiny_prior),
        ],
    )
    assert res.exit_code != 0


def test_optimize_default_is_the_documented_hybrid_preset(tiny_prior, frame_dir, tmp_path):
    """--help, the code and presets/refine.yaml agree: no --preset runs ``hybrid`` (the README's best measured)."""
    import yaml

    from shapo_cli.refine.config import RefineConfig, load_refine_config

    help_text = CliRunner().invoke(app, ["optimize", "--help"], terminal_width=200).output
    assert "[default: hybrid]" in help_text and "[default: fast]" not in help_text
    assert load_refine_config(None, "hybrid") == RefineConfig() and RefineConfig().mode == "hybrid"
    root, _ = frame_dir
    (tmp_path / "short.yaml").write_text(yaml.safe_dump({"finish_iterations": 2}))
    args = ["optimize", str(root / "scene" / "0000"), "--init", str(root / "init.json")]
    args += ["--prior", str(tiny_prior), "--iterations", "3", "--config", str(tmp_path / "short.yaml")]
    res = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    used = yaml.safe_load((tmp_path / "out" / "refine_config.yaml").read_text())
    assert used == RefineConfig().override(iterations=3, finish_iterations=2).to_dict()
    assert used["schedule"]["iterations"] == 3 and used["finish"]["iterations"] == 2
    # what it wrote reads back as the config it used (sectioned now; the flat file above still works)
    assert load_refine_config(tmp_path / "out" / "refine_config.yaml") == RefineConfig().override(
        iterations=3, finish_iterations=2
    )
    info = read_poses(tmp_path / "out" / "poses.json").objects[0].extras["refine"]
    assert info["mode"] == "hybrid" and any(f.startswith("finish_") for f in info["flags"])
