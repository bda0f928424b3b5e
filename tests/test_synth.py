"""The synthetic data engine: exact geometry, round trips, determinism, splits and bad input."""

from __future__ import annotations

import hashlib
from dataclasses import replace
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest

from shapo_cli.errors import ShapoError
from shapo_cli.geometry.camera import backproject
from shapo_cli.geometry.se3 import camera_to_object, is_rotation
from shapo_cli.io.nocs import list_frames, read_nocs_frame
from shapo_cli.synth.config import SynthConfig, load_synth_config
from shapo_cli.synth.dataset import generate_dataset, read_manifest, render_scene_frames
from shapo_cli.synth.render import Renderer
from shapo_cli.synth.scene import ObjectSource, layout_objects
from shapo_cli.synth.shapes import generate_object
from shapo_cli.synth.splits import SPLITS
from shapo_cli.types import Intrinsics

SMALL_K = Intrinsics(295.5, 295.1, 160.0, 120.0, 320, 240)


def small_cfg(**kw) -> SynthConfig:
    base = dict(intrinsics=SMALL_K, objects_per_frame=(2, 4), frames_per_scene=2, instances_per_category=4)
    base.update(kw)
    return replace(SynthConfig(), **base)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("synth") / "ds"
    generate_dataset(out, small_cfg(), frames=4, seed=3, split="train")
    return out


def _surface_distance(mesh, points: np.ndarray) -> np.ndarray:
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(mesh.vertices.astype(np.float32)), o3d.core.Tensor(mesh.faces.astype(np.uint32))
    )
    return scene.compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()


def test_rendered_geometry_is_exact_in_memory():
    cfg = small_cfg()
    source, renderer = ObjectSource(cfg, "train"), Renderer(cfg.intrinsics)
    frames = render_scene_frames(cfg, "train", 0, 0, 2, source, renderer)
    for frame, meta in frames:
        assert frame.poses.objects, "a frame without objects"
        for obj in frame.poses.objects:
            mesh = generate_object(*obj.model_id.rsplit("_", 1)[:1], int(obj.model_id.rsplit("_", 1)[1]))
            sel = frame.mask == obj.instance_id
            pts, uv = backproject(frame.depth, cfg.intrinsics.K, sel)
            canonical = camera_to_object(obj.camera_T_object, obj.scale, pts)
            # float32 ray casting: far below the 1 mm bound
            assert _surface_distance(mesh, canonical).max() * obj.scale < 1e-4
            np.testing.assert_allclose(frame.nocs[uv[:, 1], uv[:, 0]], canonical, atol=1e-4)
            np.testing.assert_allclose(obj.size, mesh.extents * obj.scale, rtol=1e-9)
            assert is_rotation(obj.rotation)
            assert obj.visible_pixels == sel.sum()
        assert {row.instance_id for row in meta} >= set(np.unique(frame.mask)) - {0}


def test_object_windows_lose_no_pixel(monkeypatch):
    """Casting only the rays of each object's projected-bbox window renders what casting every ray renders."""
    cfg = small_cfg(objects_per_frame=(4, 4))
    source = ObjectSource(cfg, "train")
    every_ray = Renderer(cfg.intrinsics)
    K = cfg.intrinsics
    monkeypatch.setattr(every_ray, "_object_window", lambda obj: (0, K.height, 0, K.width))
    for scene in range(2):
        windowed = render_scene_frames(cfg, "train", 0, scene, 2, source, Renderer(cfg.intrinsics))
        full = render_scene_frames(cfg, "train", 0, scene, 2, source, every_ray)
        for (a, _), (b, _) in zip(windowed, full):
            for name in ("color", "depth", "mask", "nocs"):
                assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_written_frames_back_project_onto_the_mesh(dataset):
    frames = list_frames(dataset)
    assert len(frames) == 4
    for prefix in frames:
        frame = read_nocs_frame(prefix, root=dataset)
        assert frame.poses is not None and frame.frame_id == frame.poses.frame_id
        for obj in frame.poses.objects:
            category, seed = obj.model_id.rsplit("_", 1)
            mesh = generate_object(category, int(seed))
            pts, uv = backproject(frame.depth, frame.intrinsics.K, frame.mask == obj.instance_id)
            canonical = camera_to_object(obj.camera_T_object, obj.scale, pts)
            # depth on disk is whole millimetres: points are within 1 mm of the surface
            assert _surface_distance(mesh, canonical).max() * obj.scale <= 1e-3
            # the NOCS map quantizes to 1/255; the depth's half-millimetre rounding adds < 0.5 mm / scale
            err = np.abs(frame.nocs[uv[:, 1], uv[:, 0]] - canonical).max()
            assert err <= 1 / 255 + 0.5e-3 / obj.scale + 1e-6
            assert obj.bbox_2d is not None


def test_round_trip_and_manifest(dataset):
    manifest = read_manifest(dataset)
    assert manifest["frames"] == 4 and manifest["split"] == "train"
    assert (dataset / "contact_sheet.png").stat().st_size > 0
    cfg = small_cfg()
    source, renderer = ObjectSource(cfg, "train"), Renderer(cfg.intrinsics)
    frame, meta = render_scene_frames(cfg, "train", 3, 0, 1, source, renderer)[0]
    back = read_nocs_frame(dataset / "00000" / "0000", root=dataset)
    np.testing.assert_array_equal(back.color, frame.color)
    np.testing.assert_array_equal(back.mask, frame.mask)
    np.testing.assert_allclose(back.depth, frame.depth, atol=0.5e-3 + 1e-7)
    assert [(m.instance_id, m.class_id, m.model_id) for m in back.meta] == [
        (m.instance_id, m.class_id, m.model_id) for m in meta
    ]
    for a, b in zip(back.poses.objects, frame.poses.objects, strict=True):
        np.testing.assert_allclose(a.camera_T_object, b.camera_T_object, atol=1e-12)
        assert a.category == b.category and a.handle_visible == b.handle_visible


def test_camera_depth_encoding_reads_to_the_same_metres(tmp_path, dataset):
    out = tmp_path / "cam"
    generate_dataset(out, small_cfg(depth_encoding="camera"), frames=2, seed=3, contact_sheet=False)
    for prefix in list_frames(out):
        a = read_nocs_frame(prefix, root=out)
        b = read_nocs_frame(dataset / Path(prefix).relative_to(out), root=dataset)
        np.testing.assert_array_equal(a.depth, b.depth)


def _digest(root: Path) -> dict[str, str]:
    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != "manifest.yaml"
    }


def test_same_seed_gives_byte_identical_files_with_any_worker_count(tmp_path):
    cfg = small_cfg(frames_per_scene=1)
    generate_dataset(tmp_path / "a", cfg, frames=3, seed=11, contact_sheet=False)
    generate_dataset(tmp_path / "b", cfg, frames=3, seed=11, workers=2, contact_sheet=False)
    generate_dataset(tmp_path / "c", cfg, frames=3, seed=12, contact_sheet=False)
    assert _digest(tmp_path / "a") == _digest(tmp_path / "b")
    assert _digest(tmp_path / "a") != _digest(tmp_path / "c")


def test_splits_have_disjoint_instances(tmp_path):
    pools = {split: set() for split in ("train", "val", "test")}
    for split in pools:
        manifest = generate_dataset(tmp_path / split, small_cfg(), frames=2, split=split, contact_sheet=False)
        pools[split] = {name for names in manifest["instance_pool"].values() for name in names}
        used = {name for names in manifest["instances_used"].values() for name in names}
        assert used and used <= pools[split]
    assert (
        not pools["train"] & pools["val"]
        and not pools["train"] & pools["test"]
        and not pools["val"] & pools["test"]
    )


def test_existing_output_is_refused_and_failures_leave_nothing(tmp_path, monkeypatch):
    out = tmp_path / "ds"
    out.mkdir()
    with pytest.raises(ShapoError, match="already exists"):
        generate_dataset(out, small_cfg(), frames=1)
    import shapo_cli.synth.dataset as ds

    calls = {"n": 0}
    real = ds.write_frame

    def failing(*args, **kw):
        calls["n"] += 1
        if calls["n"] == 2:
            raise RuntimeError("disk full")
        return real(*args, **kw)

    monkeypatch.setattr(ds, "write_frame", failing)
    target = tmp_path / "half"
    with pytest.raises(RuntimeError):
        generate_dataset(target, small_cfg(), frames=4, contact_sheet=False)
    assert not target.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".half")]


def test_impossible_layout_is_a_clear_error():
    cfg = small_cfg(max_layout_radius=0.2)
    meshes = [generate_object("laptop", i) for i in range(8)]
    with pytest.raises(ShapoError, match="cannot place 8 objects"):
        layout_objects(meshes, [0.5] * 8, cfg, np.random.default_rng(0))


def test_layout_footprints_do_not_overlap():
    cfg = small_cfg()
    rng = np.random.default_rng(5)
    meshes = [generate_object(c, 1) for c in ("mug", "bowl", "laptop", "can", "bottle", "camera")]
    scales = [0.15, 0.2, 0.4, 0.15, 0.3, 0.18]
    placed = layout_objects(meshes, scales, cfg, rng)
    from shapo_cli.synth.scene import footprint_radius

    for i, a in enumerate(placed):
        # resting on the table: the bbox bottom is at y = 0
        assert abs(a.world_T_object[1, 3] - a.scale * a.mesh.extents[1] / 2) < 1e-12
        for b in placed[i + 1 :]:
            gap = np.linalg.norm(a.world_T_object[[0, 2], 3] - b.world_T_object[[0, 2], 3])
            assert gap > footprint_radius(a.mesh, a.scale) + footprint_radius(b.mesh, b.scale)


def test_config_errors(tmp_path):
    with pytest.raises(ShapoError, match="unknown categories"):
        SynthConfig(categories=("spoon",))
    with pytest.raises(ShapoError, match="objects per frame"):
        SynthConfig(objects_per_frame=(3, 2))
    bad = tmp_path / "c.yaml"
    bad.write_text("frames_per_scen: 3\n")
    with pytest.raises(ShapoError, match="unknown synth option"):
        load_synth_config(bad)
    good = tmp_path / "g.yaml"
    good.write_text("# a comment\nobjects_per_frame: [2, 3]\ndepth_noise: kinect\n")
    cfg = load_synth_config(good, depth_noise="none")
    assert cfg.objects_per_frame == (2, 3) and cfg.depth_noise == "none"


def test_kinect_noise_keeps_ground_truth_and_makes_holes(tmp_path):
    cfg = small_cfg(depth_noise="kinect", frames_per_scene=1)
    source, renderer = ObjectSource(cfg, "train"), Renderer(cfg.intrinsics)
    noisy, _ = render_scene_frames(cfg, "train", 0, 0, 1, source, renderer)[0]
    clean, _ = render_scene_frames(replace(cfg, depth_noise="none"), "train", 0, 0, 1, source, renderer)[0]
    np.testing.assert_array_equal(noisy.mask, clean.mask)
    holes = (noisy.depth == 0) & (clean.depth > 0)
    assert 0 < holes.mean() < 0.2
    both = (noisy.depth > 0) & (clean.depth > 0)
    assert 0 < np.abs(noisy.depth[both] - clean.depth[both]).mean() < 0.01


def test_cad_folder_as_object_source(tmp_path):
    root = tmp_path / "models"
    for category in ("mug", "can"):
        for i in range(3):
            folder = root / category
            folder.mkdir(parents=True, exist_ok=True)
            generate_object(category, 100 + i).to_trimesh().export(folder / f"{category}{i}.ply")
    cfg = small_cfg(categories=("mug", "can"), meshes=str(root), objects_per_frame=(2, 2))
    out = tmp_path / "ds"
    manifest = generate_dataset(out, cfg, frames=2, seed=1, contact_sheet=False)
    assert set(manifest["instance_pool"]) == {"mug", "can"}
    from shapo_cli.io.meshes import load_cad_mesh, scan_mesh_folder

    sources = {s.instance: s for s in scan_mesh_folder(root)}
    for prefix in list_frames(out):
        frame = read_nocs_frame(prefix, root=out)
        for obj in frame.poses.objects:
            mesh = load_cad_mesh(sources[obj.model_id])
            pts, _ = backproject(frame.depth, frame.intrinsics.K, frame.mask == obj.instance_id)
            canonical = camera_to_object(obj.camera_T_object, obj.scale, pts)
            assert _surface_distance(mesh, canonical).max() * obj.scale <= 1e-3


def test_cad_models_split_between_splits_or_all_in_each(tmp_path):
    root = tmp_path / "models"
    (root / "can").mkdir(parents=True)
    for i in range(3):
        generate_object("can", 100 + i).to_trimesh().export(root / "can" / f"can{i}.ply")
    split = {
        s: ObjectSource(small_cfg(categories=("can",), meshes=str(root)), s).instances("can") for s in SPLITS
    }
    assert split == {"train": ["can0"], "val": ["can1"], "test": ["can2"]}
    every = small_cfg(categories=("can",), meshes=str(root), meshes_split=False)
    for s in SPLITS:
        assert ObjectSource(every, s).instances("can") == ["can0", "can1", "can2"]


def test_missing_cad_categories_are_a_clear_error(tmp_path):
    (tmp_path / "models" / "mug").mkdir(parents=True)
    generate_object("mug", 1).to_trimesh().export(tmp_path / "models" / "mug" / "a.ply")
    with pytest.raises(ShapoError, match="no train models for categories can"):
        generate_dataset(
            tmp_path / "ds", small_cfg(categories=("mug", "can"), meshes=str(tmp_path / "models")), frames=1
        )


@pytest.mark.parametrize("side, expected", [(1.0, True), (-1.0, False)])
def test_mug_handle_visibility_follows_the_viewpoint(side, expected):
    from shapo_cli.geometry.rotations import look_at
    from shapo_cli.geometry.se3 import invert_rigid, make_transform
    from shapo_cli.synth.scene import PlacedObject, render_scene

    cfg = small_cfg(min_visible_pixels=1)
    mesh = generate_object("mug", 7)
    scale = 0.15
    placed = [
        PlacedObject(mesh, 1, scale, make_transform(np.eye(3), [0.0, scale * mesh.extents[1] / 2, 0.0]))
    ]
    eye = np.array([0.5 * side, 0.12, 0.0])  # low, on the handle's (+x) side or the opposite one
    camera_T_world = invert_rigid(
        make_transform(look_at(eye, np.array([0.0, 0.05, 0.0]), np.array([0, 1.0, 0])), eye)
    )
    frame = render_scene(placed, camera_T_world, cfg, Renderer(cfg.intrinsics), np.random.default_rng(0))
    (obj,) = frame.poses.objects
    assert obj.handle_visible is expected


def test_crowded_draws_fall_back_to_fewer_objects_but_an_impossible_minimum_fails():
    from shapo_cli.synth.scene import compose_scene

    cfg = small_cfg(objects_per_frame=(1, 8), max_layout_radius=0.3)
    source = ObjectSource(cfg, "train")
    for seed in range(5):
        placed = compose_scene(source, cfg, np.random.default_rng(seed))
        assert 1 <= len(placed) <= 8
    with pytest.raises(ShapoError, match="cannot place"):
        compose_scene(
            source, replace(cfg, objects_per_frame=(8, 8), max_layout_radius=0.2), np.random.default_rng(0)
        )


def test_atomic_writes_get_normal_permissions(tmp_path):
    import os

    from shapo_cli.io.atomic import atomic_dir, write_text_atomic

    umask = os.umask(0o022)
    try:
        write_text_atomic(tmp_path / "a.txt", "x")
        with atomic_dir(tmp_path / "d") as d:
            (d / "f").write_text("y")
    finally:
        os.umask(umask)
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o644
    assert (tmp_path / "d").stat().st_mode & 0o777 == 0o755


def _dead_pid() -> int:
    import subprocess
    import sys

    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_a_killed_runs_temporary_folder_is_cleaned_by_the_next_run(tmp_path):
    """``synth`` killed before its rename leaves ``.<name>.<host>-<pid>-….tmp``; the next run of the same target
    removes it once its owner is gone, and keeps those of live owners and those it cannot attribute."""
    import os
    import subprocess
    import sys

    from shapo_cli.io.atomic import _host_tag, stale_temp_dirs

    out = tmp_path / "ds"
    killed = (
        "import os, sys\n"
        "from shapo_cli.io.atomic import atomic_dir\n"
        "with atomic_dir(sys.argv[1]) as tmp:\n"
        "    (tmp / 'half').write_text('x')\n"
        "    os._exit(9)\n"
    )
    subprocess.run([sys.executable, "-c", killed, str(out)], env=os.environ, check=False)
    left = list(tmp_path.glob(".ds.*.tmp"))
    assert len(left) == 1 and (left[0] / "half").is_file() and not out.exists()
    assert stale_temp_dirs(out) == left
    live = tmp_path / f".ds.{_host_tag()}-{os.getppid()}-live.tmp"  # a run still going (our parent)
    legacy = tmp_path / ".ds.abc123.tmp"  # no owner in its name: not provably stale
    other = tmp_path / f".other.{_host_tag()}-{_dead_pid()}-x.tmp"  # another target's
    for d in (live, legacy, other):
        d.mkdir()
    generate_dataset(out, small_cfg(), 1, contact_sheet=False)
    assert list_frames(out) and not left[0].exists()
    assert live.is_dir() and legacy.is_dir() and other.is_dir()


@pytest.mark.parametrize("exchange", [True, False])
def test_overwrite_swaps_folders_and_an_interrupted_swap_is_undone(tmp_path, monkeypatch, exchange):
    """--overwrite: the complete new folder takes the old one's place in one step (renameat2 exchange, or rename
    aside + rename in where the system lacks it), then the old one goes; an old folder left aside by a run killed
    between those two renames is put back by the next run."""
    import shapo_cli.io.atomic as atomic
    from shapo_cli.io.atomic import _host_tag, atomic_dir

    swaps = []
    real = atomic.exchange_paths
    monkeypatch.setattr(
        atomic, "exchange_paths", lambda a, b: swaps.append(a) is None and exchange and real(a, b)
    )
    target = tmp_path / "d"
    target.mkdir()
    (target / "old").write_text("1")
    with atomic_dir(target, overwrite=True) as tmp:
        (tmp / "new").write_text("2")
        assert (target / "old").is_file()  # the old folder stays whole until the new one is complete
    assert [p.name for p in target.iterdir()] == ["new"] and len(swaps) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d"]  # neither temporary nor old folders left
    with pytest.raises(FileExistsError):
        with atomic_dir(target) as tmp:
            pass
    assert [p.name for p in target.iterdir()] == ["new"] and sorted(p.name for p in tmp_path.iterdir()) == [
        "d"
    ]
    # a swap killed after the old folder went aside: the target is missing, its previous content aside
    aside = tmp_path / f".d.{_host_tag()}-{_dead_pid()}-x.old"
    target.rename(aside)
    with atomic_dir(tmp_path / "e") as tmp:  # another target's run leaves it alone
        pass
    assert aside.is_dir()
    with atomic_dir(target, overwrite=True) as tmp:
        assert [p.name for p in target.iterdir()] == ["new"] and not aside.exists()  # put back first
        (tmp / "newer").write_text("3")
    assert [p.name for p in target.iterdir()] == ["newer"]
