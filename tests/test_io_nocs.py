"""NOCS layout: round trips, both depth encodings, determinism, the authors' read path, bad input."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from shapo_cli.errors import ShapoError
from shapo_cli.io import nocs as N
from shapo_cli.io.poses import read_poses
from shapo_cli.types import (
    CAMERA25_INTRINSICS,
    REAL275_INTRINSICS,
    FramePoses,
    Intrinsics,
    MetaRow,
    ObjectPose,
)

H, W = 24, 32
K_SMALL = Intrinsics(30.0, 30.0, 15.5, 11.5, W, H)


def make_frame(seed: int = 0):
    rng = np.random.default_rng(seed)
    color = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    depth = rng.uniform(0.3, 2.5, (H, W)).astype(np.float32)
    depth[0, :5] = 0.0
    mask = np.zeros((H, W), dtype=np.int32)
    mask[4:12, 3:14] = 1
    mask[14:22, 16:30] = 2
    nocs = rng.uniform(-0.5, 0.5, (H, W, 3)).astype(np.float32)
    nocs[mask == 0] = 0.0
    meta = [MetaRow(2, 6, "mug_0000007"), MetaRow(1, 1, "bottle_0000003")]
    return color, depth, mask, nocs, meta


def nocs_authors_read(prefix: str):
    """How the NOCS authors' loader reads a frame (our own re-statement of dataset.py / object-deformnet)."""
    image = cv2.imread(prefix + "_color.png")[:, :, :3][:, :, ::-1]
    raw = cv2.imread(prefix + "_depth.png", -1)
    if raw.ndim == 3:
        depth = raw[:, :, 1].astype(np.uint16) * 256 + raw[:, :, 2].astype(np.uint16)
    else:
        assert raw.dtype == np.uint16
        depth = raw
    mask = cv2.imread(prefix + "_mask.png")[:, :, 2].astype(np.int32)
    coord = cv2.imread(prefix + "_coord.png")[:, :, :3][:, :, (2, 1, 0)].astype(np.float32) / 255
    coord[:, :, 2] = 1 - coord[:, :, 2]
    with open(prefix + "_meta.txt") as f:
        meta = [line[:-1].split(" ") for line in f]
    return image, depth, mask, coord, meta


@pytest.mark.parametrize("encoding", ["real", "camera"])
def test_round_trip(tmp_path, encoding):
    color, depth, mask, nocs, meta = make_frame()
    prefix = tmp_path / "00012" / "0003"
    N.write_nocs_frame(prefix, color, depth, mask, nocs, meta, depth_encoding=encoding)
    fr = N.read_nocs_frame(prefix, intrinsics=K_SMALL)
    assert np.array_equal(fr.color, color)
    assert fr.color.dtype == np.uint8 and fr.depth.dtype == np.float32 and fr.mask.dtype == np.int32
    assert np.abs(fr.depth - depth).max() <= 0.0005 + 1e-6
    assert np.array_equal(fr.mask, mask)
    fg = mask > 0
    assert np.abs(fr.nocs[fg] - nocs[fg]).max() <= 0.5 / 255 + 1e-6
    assert np.all(fr.nocs[~fg] == 0)
    assert fr.meta == tuple(sorted(meta, key=lambda r: r.instance_id))
    assert fr.intrinsics == K_SMALL and fr.poses is None


def test_camera_and_real_encodings_read_the_same(tmp_path):
    color, depth, mask, nocs, meta = make_frame(1)
    N.write_nocs_frame(tmp_path / "a" / "0000", color, depth, mask, nocs, meta, depth_encoding="real")
    N.write_nocs_frame(tmp_path / "b" / "0000", color, depth, mask, nocs, meta, depth_encoding="camera")
    real_img = cv2.imread(str(tmp_path / "a" / "0000_depth.png"), -1)
    cam_img = cv2.imread(str(tmp_path / "b" / "0000_depth.png"), -1)
    assert real_img.dtype == np.uint16 and real_img.ndim == 2
    assert cam_img.dtype == np.uint8 and cam_img.shape == (H, W, 3) and not cam_img[:, :, 0].any()
    a = N.read_nocs_frame(tmp_path / "a" / "0000", K_SMALL)
    b = N.read_nocs_frame(tmp_path / "b" / "0000", K_SMALL)
    assert np.array_equal(a.depth, b.depth)


def test_camera_no_depth_sentinel_reads_as_zero():
    img = N.encode_depth(np.full((2, 2), 1.5), "camera")
    img[0, 0, 1], img[0, 0, 2] = N.CAMERA_NO_DEPTH_MM >> 8, N.CAMERA_NO_DEPTH_MM & 0xFF
    d = N.decode_depth(img)
    assert d[0, 0] == 0 and d[1, 1] == pytest.approx(1.5)


def test_deterministic_bytes(tmp_path):
    frame = make_frame(2)
    for d in ("x", "y"):
        N.write_nocs_frame(tmp_path / d / "0000", *frame, depth_encoding="camera")
    for suffix in ("_color.png", "_depth.png", "_mask.png", "_coord.png", "_meta.txt"):
        a = (tmp_path / "x" / f"0000{suffix}").read_bytes()
        b = (tmp_path / "y" / f"0000{suffix}").read_bytes()
        assert a == b, suffix
    assert not [p for p in tmp_path.rglob("*") if p.name.startswith(".")]  # no temp files left


@pytest.mark.parametrize("encoding", ["real", "camera"])
def test_nocs_authors_loader_reads_our_files(tmp_path, encoding):
    color, depth, mask, nocs, meta = make_frame(3)
    prefix = tmp_path / "0000"
    N.write_nocs_frame(prefix, color, depth, mask, nocs, meta, depth_encoding=encoding)
    image, depth_mm, mask_disk, coord, meta_lines = nocs_authors_read(str(prefix))
    assert np.array_equal(image, color)
    assert np.array_equal(depth_mm, np.rint(depth * 1000).astype(np.uint16))
    assert np.array_equal(mask_disk, np.where(mask == 0, 255, mask))
    fg = mask > 0
    assert np.abs((coord - 0.5)[fg] - nocs[fg]).max() <= 0.5 / 255 + 1e-6
    assert meta_lines == [["1", "1", "bottle_0000003"], ["2", "6", "mug_0000007"]]


def test_camera_meta_has_synset(tmp_path):
    rows = (MetaRow(1, 6, "b9be7cfe", synset_id="03797390"), MetaRow(2, 0, "aaa", synset_id="02876657"))
    text = N.format_meta(rows)
    assert text == "1 6 03797390 b9be7cfe\n2 0 02876657 aaa\n"
    assert N.parse_meta(text) == rows


def test_pose_json_gives_intrinsics(tmp_path):
    color, depth, mask, nocs, meta = make_frame(4)
    T = np.eye(4)
    T[2, 3] = 1.0
    obj = ObjectPose(1, "bottle", T, np.array([0.05, 0.2, 0.05]), float(np.linalg.norm([0.05, 0.2, 0.05])))
    poses = FramePoses(K_SMALL, (obj,), frame_id="s/0000")
    prefix = tmp_path / "s" / "0000"
    N.write_nocs_frame(prefix, color, depth, mask, nocs, meta, poses=poses)
    assert N.poses_path(prefix).exists()
    fr = N.read_nocs_frame(prefix)  # no intrinsics given: they come from the pose JSON
    assert fr.intrinsics == K_SMALL
    assert fr.poses.objects[0].category == "bottle"
    assert read_poses(N.poses_path(prefix)).frame_id == "s/0000"


def test_intrinsics_from_path(tmp_path):
    assert N.intrinsics_from_path(tmp_path / "CAMERA" / "val" / "00000" / "0000") == CAMERA25_INTRINSICS
    assert N.intrinsics_from_path(tmp_path / "Real" / "test" / "scene_1" / "0000") == REAL275_INTRINSICS
    color, depth, mask, nocs, meta = make_frame()
    prefix = tmp_path / "Real" / "test" / "scene_1" / "0000"
    N.write_nocs_frame(prefix, color, depth, mask, nocs, meta)
    # REAL275's intrinsics are for 640x480, this frame is 32x24: the mismatch is named
    with pytest.raises(ShapoError, match="32x24.*640x480"):
        N.read_nocs_frame(prefix)
    other = tmp_path / "elsewhere" / "0000"
    N.write_nocs_frame(other, color, depth, mask, nocs, meta)
    with pytest.raises(ShapoError, match="cannot tell the camera intrinsics"):
        N.read_nocs_frame(other)


def test_list_frames_and_ids(tmp_path):
    color, depth, mask, nocs, meta = make_frame()
    prefixes = [
        tmp_path / "CAMERA" / "val" / "00001" / "0000",
        tmp_path / "CAMERA" / "val" / "00000" / "0009",
        tmp_path / "CAMERA" / "val" / "00000" / "0001",
        tmp_path / "Real" / "test" / "scene_1" / "0000",
    ]
    for p in prefixes:
        N.write_nocs_frame(p, color, depth, mask, None, meta)
    (tmp_path / "CAMERA" / "val" / "00000" / ".0002_color.tmp.png").write_bytes(b"")
    found = N.list_frames(tmp_path)
    assert found == sorted(prefixes, key=lambda p: p.relative_to(tmp_path).parts)
    assert N.frame_id_of(found[0], tmp_path / "CAMERA" / "val") == "00000/0001"
    fr = N.read_nocs_frame(found[0], K_SMALL, root=tmp_path / "CAMERA" / "val")
    assert fr.frame_id == "00000/0001" and fr.nocs is None
    with pytest.raises(ShapoError, match="not under dataset root"):
        N.frame_id_of(found[0], tmp_path / "Real")


def test_bad_input(tmp_path):
    color, depth, mask, nocs, meta = make_frame()
    with pytest.raises(ShapoError, match="1..N"):
        N.write_nocs_frame(tmp_path / "0", color, depth, mask, nocs, [MetaRow(1, 1, "a"), MetaRow(3, 1, "b")])
    with pytest.raises(ShapoError, match=r"ids \[2\] have no meta row"):
        N.write_nocs_frame(tmp_path / "0", color, depth, mask, nocs, [MetaRow(1, 1, "a")])
    with pytest.raises(ShapoError, match="1..254"):
        N.write_nocs_frame(tmp_path / "0", color, depth, np.full((H, W), 255), nocs, meta)
    with pytest.raises(ShapoError, match="negative depth"):
        N.write_nocs_frame(tmp_path / "0", color, -depth, mask, nocs, meta)
    with pytest.raises(ShapoError, match="exceeds the camera encoding"):
        N.write_nocs_frame(tmp_path / "0", color, depth + 40, mask, nocs, meta, depth_encoding="camera")
    with pytest.raises(ShapoError, match="depth size"):
        N.write_nocs_frame(tmp_path / "0", color, depth[:-1], mask, nocs, meta)
    assert not list(tmp_path.iterdir())  # nothing written by a rejected frame
    with pytest.raises(ShapoError, match="0000_color.png: no such file"):
        N.read_nocs_frame(tmp_path / "0000", K_SMALL)
    N.write_nocs_frame(tmp_path / "0000", color, depth, mask, nocs, meta)
    (tmp_path / "0000_depth.png").write_bytes(b"not a png")
    with pytest.raises(ShapoError, match="0000_depth.png: not a readable image"):
        N.read_nocs_frame(tmp_path / "0000", K_SMALL)
    cv2.imwrite(str(tmp_path / "0000_depth.png"), np.zeros((H, W), np.uint8))
    with pytest.raises(ShapoError, match="0000_depth.png: REAL depth must be 16-bit"):
        N.read_nocs_frame(tmp_path / "0000", K_SMALL)
    (tmp_path / "0000_meta.txt").write_text("1 2\n")
    N.write_nocs_frame(tmp_path / "0001", color, depth, mask, nocs, meta)
    (tmp_path / "0001_meta.txt").write_text("1 x y\n")
    with pytest.raises(ShapoError, match="0001_meta.txt: line 1"):
        N.read_nocs_frame(tmp_path / "0001", K_SMALL)


def test_mask_disk_values():
    disk = np.array([[255, 1, 0], [7, 255, 254]], dtype=np.uint8)
    assert N.decode_mask(disk).tolist() == [[0, 1, 0], [7, 0, 254]]  # 0 is no instance id: background
    assert N.decode_mask(np.repeat(disk[:, :, None], 3, axis=2)).tolist() == [[0, 1, 0], [7, 0, 254]]
    enc = N.encode_mask(np.array([[0, 3]]))
    assert enc.shape == (1, 2, 3) and enc[0, 0].tolist() == [255] * 3 and enc[0, 1].tolist() == [3] * 3
