"""User captures: depth formats and units, intrinsics files, and the bad-input errors."""

from __future__ import annotations

import base64
import json

import cv2
import numpy as np
import pytest

from shapo_cli.errors import ShapoError
from shapo_cli.io.images import read_exr, write_exr, write_npy
from shapo_cli.io.rgbd import read_capture, read_depth, read_intrinsics, write_intrinsics
from shapo_cli.types import Intrinsics

H, W = 12, 16
K = Intrinsics(20.0, 21.0, 7.5, 5.5, W, H)

# A 5x4 scanline EXR written by the reference OpenEXR library (3.x, ZIP): channel Z float32 and A half,
# both = arange(20).reshape(4, 5) * 0.25 + 0.5.
REFERENCE_EXR = (
    "di8xAQIAAABjaGFubmVscwBjaGxpc3QAJQAAAEEAAQAAAAAAAAABAAAAAQAAAFoAAgAAAAAAAAABAAAAAQAAAABjb21wcmVzc2lvbgBjb2"
    "1wcmVzc2lvbgABAAAAA2RhdGFXaW5kb3cAYm94MmkAEAAAAAAAAAAAAAAABAAAAAMAAABkaXNwbGF5V2luZG93AGJveDJpABAAAAAAAAAA"
    "AAAAAAQAAAADAAAAbGluZU9yZGVyAGxpbmVPcmRlcgABAAAAAHBpeGVsQXNwZWN0UmF0aW8AZmxvYXQABAAAAAAAgD9zY3JlZW5XaW5kb3"
    "dDZW50ZXIAdjJmAAgAAAAAAAAAAAAAAHNjcmVlbldpbmRvd1dpZHRoAGZsb2F0AAQAAAAAAIA/dHlwZQBzdHJpbmcADQAAAHNjYW5saW5l"
    "aW1hZ2UATAEAAAAAAAAAAAAAXQAAAHheY2iAgAMODAwKDxwONDAAQcKChoYJBQsSNgSAeEC5CwYPFD4IMDgcAAIHjh8CHyReKDzQEGhqam"
    "x02u8IhQ2NQGi/3/GAAxg2gfg2UI7DgZYGIN8azgUA1x01wQ=="
)


@pytest.fixture
def capture(tmp_path):
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    depth_m = rng.uniform(0.4, 1.8, (H, W)).astype(np.float32)
    depth_m[0, 0] = 0
    cv2.imwrite(str(tmp_path / "color.png"), rgb[:, :, ::-1])
    cv2.imwrite(str(tmp_path / "depth.png"), np.rint(depth_m * 1000).astype(np.uint16))
    write_intrinsics(tmp_path / "K.yaml", K)
    return tmp_path, rgb, depth_m


def test_png_capture(capture):
    d, rgb, depth_m = capture
    fr = read_capture(d / "color.png", d / "depth.png", d / "K.yaml")
    assert np.array_equal(fr.color, rgb) and fr.color.dtype == np.uint8
    assert fr.depth.dtype == np.float32 and np.abs(fr.depth - depth_m).max() <= 0.0005 + 1e-6
    assert fr.intrinsics == K and fr.depth[0, 0] == 0


def test_jpg_colour_and_npy_exr_depth(capture):
    d, rgb, depth_m = capture
    cv2.imwrite(str(d / "color.jpg"), rgb[:, :, ::-1])
    write_npy(d / "depth.npy", depth_m)
    write_exr(d / "depth.exr", depth_m)
    a = read_capture(d / "color.jpg", d / "depth.npy", K)
    b = read_capture(d / "color.png", d / "depth.exr", K)
    assert a.color.shape == (H, W, 3)
    assert np.array_equal(a.depth, depth_m) and np.array_equal(b.depth, depth_m)
    write_npy(d / "depth_mm.npy", depth_m * 1000)
    assert np.allclose(read_depth(d / "depth_mm.npy", depth_scale=0.001), depth_m)


def test_exr_written_by_reference_library(tmp_path):
    (tmp_path / "ref.exr").write_bytes(base64.b64decode(REFERENCE_EXR))
    ch = read_exr(tmp_path / "ref.exr")
    expected = np.arange(20, dtype=np.float32).reshape(4, 5) * 0.25 + 0.5
    assert sorted(ch) == ["A", "Z"]
    assert np.array_equal(ch["Z"], expected) and np.array_equal(ch["A"], expected)
    assert np.array_equal(read_depth(tmp_path / "ref.exr"), expected)


def test_exr_round_trip_uncompressed_and_multichannel(tmp_path):
    a = np.random.default_rng(1).uniform(0, 3, (7, 9)).astype(np.float32)
    write_exr(tmp_path / "a.exr", a, compress=False)
    write_exr(tmp_path / "b.exr", {"R": a, "G": 2 * a, "B": 3 * a})
    assert np.array_equal(read_exr(tmp_path / "a.exr")["Y"], a)
    assert np.array_equal(read_exr(tmp_path / "b.exr")["G"], 2 * a)


def test_intrinsics_formats(tmp_path):
    (tmp_path / "a.json").write_text(json.dumps({"K": K.K.tolist(), "width": W, "height": H}))
    (tmp_path / "b.yaml").write_text(
        f"image_width: {W}\nimage_height: {H}\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
        f"  data: {K.K.reshape(-1).tolist()}\n"
    )
    (tmp_path / "c.yml").write_text(
        "%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
        f"   data: {K.K.reshape(-1).tolist()}\nimage_size: [{W}, {H}]\n"
    )
    np.savetxt(tmp_path / "d.txt", K.K)
    (tmp_path / "e.json").write_text(json.dumps({"intrinsics": K.to_dict()}))
    for name in ("a.json", "b.yaml", "c.yml", "e.json"):
        assert read_intrinsics(tmp_path / name) == K, name
    assert read_intrinsics(tmp_path / "d.txt", image_size=(W, H)) == K
    write_intrinsics(tmp_path / "out.yaml", K)
    assert read_intrinsics(tmp_path / "out.yaml") == K


def test_txt_intrinsics_take_size_from_image(capture):
    d, _, _ = capture
    np.savetxt(d / "K.txt", K.K)
    assert read_capture(d / "color.png", d / "depth.png", d / "K.txt").intrinsics == K


def test_errors(capture):
    d, rgb, depth_m = capture
    with pytest.raises(ShapoError, match="nope.png: no such file"):
        read_capture(d / "nope.png", d / "depth.png", K)
    (d / "broken.png").write_bytes(b"\x89PNG garbage")
    with pytest.raises(ShapoError, match="broken.png: not a readable image"):
        read_capture(d / "broken.png", d / "depth.png", K)
    cv2.imwrite(str(d / "depth8.png"), np.full((H, W), 100, np.uint8))
    with pytest.raises(ShapoError, match="depth8.png: 8-bit PNG, expected a 16-bit"):
        read_capture(d / "color.png", d / "depth8.png", K)
    cv2.imwrite(str(d / "small.png"), np.full((H - 2, W), 800, np.uint16))
    with pytest.raises(
        ShapoError, match=r"small.png: depth is 16x10 but the colour image .*color.png is 16x12"
    ):
        read_capture(d / "color.png", d / "small.png", K)
    with pytest.raises(ShapoError, match="intrinsics are for 640x480 but the image is 16x12"):
        read_capture(d / "color.png", d / "depth.png", Intrinsics(500, 500, 320, 240, 640, 480))
    (d / "K640.yaml").write_text("fx: 500\nfy: 500\ncx: 320\ncy: 240\nwidth: 640\nheight: 480\n")
    with pytest.raises(ShapoError, match="K640.yaml: intrinsics are for 640x480 but the image is 16x12"):
        read_capture(d / "color.png", d / "depth.png", d / "K640.yaml")
    cv2.imwrite(str(d / "zero.png"), np.zeros((H, W), np.uint16))
    with pytest.raises(ShapoError, match="zero.png: depth has no valid pixel"):
        read_capture(d / "color.png", d / "zero.png", K)
    # metres written into a "millimetre" PNG: values 0..2
    cv2.imwrite(str(d / "metres.png"), np.rint(depth_m).astype(np.uint16) + 1)
    with pytest.raises(ShapoError, match="metres.png: .*look like metres.*--depth-scale 1"):
        read_capture(d / "color.png", d / "metres.png", K)
    write_npy(d / "mm.npy", depth_m * 1000)
    with pytest.raises(ShapoError, match="mm.npy: .*look like millimetres.*--depth-scale 0.001"):
        read_capture(d / "color.png", d / "mm.npy", K)
    write_npy(d / "neg.npy", -depth_m)
    with pytest.raises(ShapoError, match="neg.npy: depth has negative values"):
        read_capture(d / "color.png", d / "neg.npy", K)
    with pytest.raises(ShapoError, match="unsupported depth format '.tiff'"):
        read_capture(d / "color.png", d / "depth.tiff", K)
    write_exr(d / "bad.exr", depth_m)
    (d / "bad.exr").write_bytes((d / "bad.exr").read_bytes()[:-40])
    with pytest.raises(ShapoError, match="bad.exr: EXR .*truncated or corrupt"):
        read_capture(d / "color.png", d / "bad.exr", K)


def test_intrinsics_errors(tmp_path):
    (tmp_path / "a.yaml").write_text("fx: 1\n")
    with pytest.raises(ShapoError, match="a.yaml: no intrinsics found"):
        read_intrinsics(tmp_path / "a.yaml")
    (tmp_path / "b.yaml").write_text("fx: 500\nfy: 500\ncx: 1\ncy: 1\n")
    with pytest.raises(ShapoError, match="b.yaml: intrinsics give no image size"):
        read_intrinsics(tmp_path / "b.yaml")
    (tmp_path / "c.txt").write_text("1 2 3\n4 5 6\n")
    with pytest.raises(ShapoError, match="c.txt: expected a 3x3 matrix"):
        read_intrinsics(tmp_path / "c.txt", image_size=(W, H))
    (tmp_path / "d.yaml").write_text("K: [[-5, 0, 1], [0, 5, 1], [0, 0, 1]]\nwidth: 2\nheight: 2\n")
    with pytest.raises(ShapoError, match="d.yaml: focal lengths must be positive"):
        read_intrinsics(tmp_path / "d.yaml")
    (tmp_path / "e.yaml").write_text("fx: [unclosed\n")
    with pytest.raises(ShapoError, match="e.yaml: not valid YAML"):
        read_intrinsics(tmp_path / "e.yaml")
    with pytest.raises(ShapoError, match="missing.yaml: no such file"):
        read_intrinsics(tmp_path / "missing.yaml")


def test_image_size_reads_the_header(tmp_path):
    from shapo_cli.io.images import image_size, write_color

    write_color(tmp_path / "c.png", np.zeros((37, 53, 3), np.uint8))
    assert image_size(tmp_path / "c.png") == (53, 37)
    (tmp_path / "bad.png").write_bytes(b"not an image")
    with pytest.raises(ShapoError, match="bad.png: not a readable image"):
        image_size(tmp_path / "bad.png")
    with pytest.raises(ShapoError, match="no such file"):
        image_size(tmp_path / "missing.png")
