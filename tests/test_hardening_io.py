"""Hostile and careless input: bombs, paths that escape, crafted pickles, NaN, deep nesting, coarse depth,
shared run files and meshes that viewers merge. Every input is tiny and made on the fly."""

from __future__ import annotations

import json
import os
import pickle
import struct
import sys
import tracemalloc
import warnings
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from shapo_cli.errors import ShapoError, ShapoWarning
from shapo_cli.extract.cleanup import manifold_surface, split_pinched_vertices
from shapo_cli.extract.export import check_mesh_file, write_colored_mesh
from shapo_cli.infer.batch import BatchSummary, _Run
from shapo_cli.io.images import read_color, read_exr, read_npy, read_raw, write_exr
from shapo_cli.io.limits import header_size, read_named_file, read_regular_file
from shapo_cli.io.masks import resolve_mask
from shapo_cli.io.meshes import MeshSource, load_cad_mesh
from shapo_cli.io.poses import read_poses, write_poses
from shapo_cli.io.rgbd import read_depth, read_intrinsics
from shapo_cli.io.safe_pickle import loads_pickle
from shapo_cli.io.torch_files import load_torch_dict
from shapo_cli.types import FramePoses, Intrinsics, MaskRef, ObjectPose

# --------------------------------------------------------------------------------------- 1: image bombs


def _chunk(kind: bytes, data: bytes) -> bytes:
    return (
        struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    )


def forged_png(width: int, height: int, bit_depth: int = 16) -> bytes:
    """A ~70-byte PNG whose header declares width x height grey pixels (one row of data follows)."""
    ihdr = struct.pack(">IIBBBBB", width, height, bit_depth, 0, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + _chunk(b"IHDR", ihdr)
        + _chunk(b"IDAT", zlib.compress(b"\0" * 64))
        + _chunk(b"IEND", b"")
    )


def test_image_bombs_are_refused_from_the_header(tmp_path, monkeypatch):
    bomb = tmp_path / "depth.png"
    bomb.write_bytes(forged_png(30000, 30000))
    assert bomb.stat().st_size < 200 and header_size(bomb.read_bytes(), "x") == (30000, 30000)
    tracemalloc.start()
    for read in (read_raw, read_depth, read_color):
        with pytest.raises(ShapoError, match=r"30000x30000 pixels \(900 megapixels\).*limit of 100"):
            read(bomb)
    assert tracemalloc.get_traced_memory()[1] < 1 << 20  # nothing decoded
    tracemalloc.stop()
    # JPEG: a real 16x16 file whose start-of-frame is patched to 40000x40000
    ok, buf = cv2.imencode(".jpg", np.zeros((16, 16, 3), np.uint8))
    data = bytearray(buf.tobytes())
    sof = data.index(b"\xff\xc0")
    data[sof + 5 : sof + 9] = struct.pack(">HH", 40000, 40000)
    (tmp_path / "c.jpg").write_bytes(bytes(data))
    with pytest.raises(ShapoError, match="megapixels"):
        read_color(tmp_path / "c.jpg")
    # .npy: a header declaring 100000 x 100000 floats, no data
    header = {"descr": "<f4", "fortran_order": False, "shape": (100000, 100000)}
    npy = tmp_path / "d.npy"
    with open(npy, "wb") as f:
        np.lib.format.write_array_header_1_0(f, header)
    with pytest.raises(ShapoError, match="more than the file holds"):
        read_npy(npy)
    # EXR: the data window of a 2x2 file widened to 30000x30000
    exr = tmp_path / "d.exr"
    write_exr(exr, np.ones((2, 2), np.float32))
    raw = bytearray(exr.read_bytes())
    at = raw.index(b"dataWindow\0box2i\0") + len(b"dataWindow\0box2i\0") + 4
    raw[at : at + 16] = struct.pack("<4i", 0, 0, 29999, 29999)
    exr.write_bytes(bytes(raw))
    with pytest.raises(ShapoError, match="megapixels"):
        read_exr(exr)
    # the limit is configurable: a 64-pixel limit refuses an 8x16 image
    small = tmp_path / "s.png"
    cv2.imwrite(str(small), np.zeros((8, 16), np.uint16))
    assert read_raw(small).shape == (8, 16)
    monkeypatch.setenv("SHAPO_MAX_IMAGE_PIXELS", "64")
    with pytest.raises(ShapoError, match="8 pixels|16x8 pixels"):
        read_raw(small)


def test_depth_stays_float32(tmp_path):
    rng = np.random.default_rng(0)
    cv2.imwrite(str(tmp_path / "d.png"), (800 + rng.integers(0, 400, (120, 160))).astype(np.uint16))
    read_depth(tmp_path / "d.png")
    tracemalloc.start()
    depth = read_depth(tmp_path / "d.png")
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert depth.dtype == np.float32
    assert (
        peak / depth.size < 24
    )  # a float64 copy of the frame alone costs 8 bytes a pixel (it was 34 in all)


def test_non_regular_and_oversized_files_are_refused(tmp_path, monkeypatch):
    fifo = tmp_path / "depth.png"
    os.mkfifo(fifo)
    with pytest.raises(ShapoError, match="not a regular file"):
        read_raw(fifo)  # returns at once: opened without blocking
    if Path("/dev/zero").exists():
        with pytest.raises(ShapoError, match="not a regular file"):
            read_regular_file("/dev/zero")
    (tmp_path / "big.txt").write_bytes(b"x" * 100)
    monkeypatch.setenv("SHAPO_MAX_INPUT_BYTES", "50")
    with pytest.raises(ShapoError, match="input limit"):
        read_regular_file(tmp_path / "big.txt")


# ------------------------------------------------------------------------ 2, 7: paths inside input files


def _mask_png(path: Path, shape=(6, 8)) -> None:
    ids = np.full(shape, 255, np.uint8)
    ids[2:4, 3:6] = 1
    cv2.imwrite(str(path), ids)


def test_mask_file_stays_inside_the_pose_folder_with_one_message(tmp_path, monkeypatch):
    folder = tmp_path / "frame"
    folder.mkdir()
    _mask_png(folder / "mask.png")
    _mask_png(tmp_path / "outside.png")
    os.symlink(tmp_path / "outside.png", folder / "link.png")
    os.symlink(folder / "mask.png", folder / "inner_link.png")
    os.mkfifo(folder / "fifo.png")
    (folder / "sub").mkdir()

    def mask(name: str, **kw) -> np.ndarray:
        return resolve_mask(
            MaskRef(id=1, file=name), 1, folder, None, (6, 8), "poses.json: objects/0/mask", **kw
        )

    assert mask("mask.png").sum() == 6 and mask("inner_link.png").sum() == 6
    refused = ["../outside.png", str(tmp_path / "outside.png"), "link.png", "missing.png", "fifo.png", "sub"]
    refused += ["/dev/zero", "/etc/passwd"]
    messages = set()
    for name in refused:
        with pytest.raises(ShapoError) as exc:
            mask(name)
        messages.add(str(exc.value).replace(repr(name), "NAME"))
    assert len(messages) == 1, messages  # no existence oracle: one message shape for every refusal
    assert "inside" in messages.pop()
    monkeypatch.setenv("SHAPO_MAX_INPUT_BYTES", "10")
    with pytest.raises(ShapoError, match="inside"):
        mask("mask.png")
    monkeypatch.delenv("SHAPO_MAX_INPUT_BYTES")
    # an explicit option lets paths leave the folder
    assert mask("../outside.png", allow_outside=True).sum() == 6
    monkeypatch.setenv("SHAPO_ALLOW_OUTSIDE_PATHS", "1")
    assert mask("link.png").sum() == 6
    with pytest.raises(ShapoError, match="inside"):
        read_named_file("fifo.png", folder, "x")  # regular files only, even then


def _textured_cube(folder: Path, map_kd: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    corners = [[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)]
    quads = [(4, 6, 7, 5), (0, 1, 3, 2), (2, 3, 7, 6), (0, 4, 5, 1), (1, 5, 7, 3), (0, 2, 6, 4)]
    lines = ["mtllib cube.mtl", *(f"v {a} {b} {c}" for a, b, c in corners)]
    lines += ["vt 0 0", "vt 1 0", "vt 1 1", "vt 0 1", "usemtl skin"]
    lines += ["f " + " ".join(f"{q[i] + 1}/{i + 1}" for i in range(4)) for q in quads]
    (folder / "cube.obj").write_text("\n".join(lines) + "\n")
    (folder / "cube.mtl").write_text(f"newmtl skin\nKd 1 1 1\nmap_Kd {map_kd}\n")
    return folder / "cube.obj"


def test_symlinked_texture_pointing_outside_is_refused_like_the_outside_path(tmp_path):
    red = np.zeros((8, 8, 3), np.uint8)
    red[:] = (0, 0, 255)
    cv2.imwrite(str(tmp_path / "red.png"), red)
    inst = tmp_path / "meshes" / "mug" / "cube"
    obj = _textured_cube(inst, "tex.png")
    cv2.imwrite(str(inst / "tex.png"), red)

    def load():
        return load_cad_mesh(MeshSource("mug", "cube", (obj,)))

    assert load().texture is not None  # the texture inside the folder is used
    (inst / "tex.png").unlink()
    os.symlink(tmp_path / "red.png", inst / "tex.png")
    linked = load()
    _textured_cube(inst, str(tmp_path / "red.png"))
    direct = load()
    assert linked.texture is None and direct.texture is None
    assert np.array_equal(linked.vertex_colors, direct.vertex_colors)


# ------------------------------------------------------------------------------------------- 4: pickles


def test_unpickler_admits_plain_data_only():
    obj = {
        "a": np.arange(6, dtype=np.float32).reshape(2, 3),
        "b": [1, "x", None, True, (2.5,)],
        "c": np.int64(3),
    }
    for proto in range(pickle.HIGHEST_PROTOCOL + 1):
        back = loads_pickle(pickle.dumps(obj, protocol=proto))
        assert np.array_equal(back["a"], obj["a"]) and back["b"] == obj["b"] and back["c"] == 3
    tricks = {
        # bytearray(2**32): 4 GiB from a few bytes
        "bytearray": b"\x80\x02cbuiltins\nbytearray\nJ\x00\x00\x00\x80\x85R.",
        # list(range(10**10))
        "list-range": b"\x80\x02cbuiltins\nlist\ncbuiltins\nrange\n\x8a\x05\x00\xe4\x0bT\x02\x85R\x85R.",
        # a BYTEARRAY8 opcode that declares 4 GiB and holds nothing
        "bytearray8": b"\x80\x05\x96" + struct.pack("<Q", 4 << 30) + b".",
        # numpy.core.multiarray._reconstruct(ndarray, (2**32,), b'b')
        "reconstruct": b"\x80\x02cnumpy.core.multiarray\n_reconstruct\ncnumpy\nndarray\n"
        b"\x8a\x05\x00\x00\x00\x00\x01\x85C\x01b\x87R.",
        # ndarray itself is no callable: ndarray((2**32,))
        "ndarray": b"\x80\x02cnumpy\nndarray\n\x8a\x05\x00\x00\x00\x00\x01\x85\x85R.",
        # _codecs.encode(..., "hex") applied again and again doubles the data each time
        "codec": b"\x80\x02c_codecs\nencode\nX\x02\x00\x00\x00abX\x03\x00\x00\x00hex\x86R.",
        # an object array and a set are not plain data
        "object-array": pickle.dumps(np.array([1, "x"], dtype=object), protocol=2),
        "set": pickle.dumps({1, 2}, protocol=2),
        "os.system": b"\x80\x02cos\nsystem\nX\x04\x00\x00\x00trueq\x85R.",
    }
    tracemalloc.start()
    for name, data in tricks.items():
        assert len(data) < 400
        with pytest.raises(ShapoError, match="refusing|not a readable pickle"):
            loads_pickle(data, name)
    assert tracemalloc.get_traced_memory()[1] < 16 << 20, "a crafted pickle allocated memory"
    tracemalloc.stop()


# -------------------------------------------------------------------------- 6, 8: numbers and nesting


def _frame(**obj) -> FramePoses:
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 1.0]
    o = ObjectPose(1, "mug", T, np.array([0.1, 0.1, 0.1]), 0.17, 0.9, z_sdf=np.zeros(4), bbox_2d=(1, 2, 3, 4))
    o = ObjectPose(**{**o.__dict__, **obj})
    return FramePoses(Intrinsics(500.0, 500.0, 319.5, 239.5, 640, 480), (o,), "f")


def _strict(text: str):
    return json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in written JSON"))


def test_pose_json_rejects_non_finite_numbers_everywhere(tmp_path):
    good = tmp_path / "good.json"
    write_poses(good, _frame())
    base = json.loads(good.read_text())
    edits = {
        "score": lambda d: d["objects"][0].__setitem__("score", float("nan")),
        "scale": lambda d: d["objects"][0].__setitem__("scale", float("nan")),
        "size": lambda d: d["objects"][0]["size"].__setitem__(1, float("inf")),
        "pose": lambda d: d["objects"][0]["camera_T_object"][0].__setitem__(3, float("nan")),
        "code": lambda d: d["objects"][0]["z_sdf"].__setitem__(2, float("nan")),
        "fx": lambda d: d["intrinsics"].__setitem__("fx", float("nan")),
        "extras": lambda d: d["objects"][0]["extras"].__setitem__("x", [float("-inf")]),
    }
    for name, edit in edits.items():
        d = json.loads(json.dumps(base))
        edit(d)
        path = tmp_path / f"{name}.json"
        path.write_text(json.dumps(d))
        with pytest.raises(ShapoError, match=r"non-finite number"):
            read_poses(path)
    d = json.loads(json.dumps(base))
    d["image_size"][0] = d["intrinsics"]["width"] = 640.7
    (tmp_path / "frac.json").write_text(json.dumps(d))
    with pytest.raises(ShapoError, match="integer"):
        read_poses(tmp_path / "frac.json")
    d = json.loads(json.dumps(base))
    d["objects"] = d["objects"] * 1001
    (tmp_path / "many.json").write_text(json.dumps(d))
    with pytest.raises(ShapoError, match="1001 objects"):
        read_poses(tmp_path / "many.json")


def test_pose_writer_never_emits_nan(tmp_path):
    path = tmp_path / "p.json"
    write_poses(path, _frame(extras={"refine": {"loss": [1.0, float("inf"), float("nan")]}}))
    assert _strict(path.read_text())["objects"][0]["extras"]["refine"]["loss"] == [1.0, None, None]
    bad = np.eye(4)
    bad[0, 3] = np.nan
    with pytest.raises(ShapoError, match="non-finite"):
        write_poses(tmp_path / "q.json", _frame(camera_T_object=bad))
    with pytest.raises(ShapoError, match="non-finite"):
        write_poses(tmp_path / "q.json", _frame(score=float("nan")))
    assert not (tmp_path / "q.json").exists()


def test_intrinsics_sizes_must_be_whole_finite_numbers(tmp_path):
    k = tmp_path / "k.yaml"
    k.write_text("fx: 500\nfy: 500\ncx: 320\ncy: 240\nwidth: 640.0\nheight: 480\n")
    assert read_intrinsics(k).width == 640
    for width in ("640.7", ".nan", "true", "'640'", "-640"):
        k.write_text(f"fx: 500\nfy: 500\ncx: 320\ncy: 240\nwidth: {width}\nheight: 480\n")
        with pytest.raises(ShapoError, match=f"{k}: width must be"):
            read_intrinsics(k)
    k.write_text("fx: .nan\nfy: 500\ncx: 320\ncy: 240\nwidth: 640\nheight: 480\n")
    with pytest.raises(ShapoError, match="non-finite"):
        read_intrinsics(k)


def test_deeply_nested_json_and_yaml_are_one_line_errors(tmp_path):
    deep = tmp_path / "poses.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(ShapoError, match="nested too deeply"):
        read_poses(deep)
    kj = tmp_path / "k.json"
    kj.write_text('{"a": ' * 100_000 + "1" + "}" * 100_000)
    with pytest.raises(ShapoError, match="nested too deeply"):
        read_intrinsics(kj)
    ky = tmp_path / "k.yaml"
    ky.write_text("[" * 600 + "]" * 600)  # past the recursion limit of PyYAML's composer
    with pytest.raises(ShapoError, match="nested too deeply"):
        read_intrinsics(ky)


def test_torch_files_refuse_code_without_the_weights_only_advice(tmp_path):
    class Evil:
        def __reduce__(self):
            return (os.getcwd, ())

    torch.save({"format": "x", "a": Evil()}, tmp_path / "evil.pt")
    with pytest.raises(ShapoError) as exc:
        load_torch_dict(tmp_path / "evil.pt", "checkpoint", "x")
    assert (
        "refusing" in str(exc.value) and "getcwd" in str(exc.value) and "weights_only" not in str(exc.value)
    )
    torch.save([1, 2], tmp_path / "list.pt")
    with pytest.raises(ShapoError, match="not a shapo checkpoint"):
        load_torch_dict(tmp_path / "list.pt", "checkpoint")
    (tmp_path / "junk.pt").write_bytes(b"hello world")
    with pytest.raises(ShapoError, match="not a readable checkpoint"):
        load_torch_dict(tmp_path / "junk.pt", "checkpoint")


def _run_main(monkeypatch, capsys, *args: str) -> tuple[int, str]:
    from shapo_cli.cli import main

    monkeypatch.setattr(sys, "argv", ["shapo", *args])
    with pytest.raises(SystemExit) as exc:
        main()
    return int(exc.value.code or 0), capsys.readouterr().err


def test_cli_errors_are_one_line_without_traceback(tmp_path, monkeypatch, capsys):
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    code, err = _run_main(
        monkeypatch, capsys, "optimize", str(tmp_path / "f"), "--init", str(deep), "-o", "x"
    )
    last = err.strip().splitlines()[-1]  # (optimize's progress bar may have drawn a line before)
    assert code == 1 and last.startswith(f"error: {deep}: ") and "nested" in last and "Traceback" not in err
    # an output folder that cannot be made (a file stands in the way) names the path
    (tmp_path / "file").write_text("")
    k = tmp_path / "k.yaml"
    k.write_text("fx: 50\nfy: 50\ncx: 15.5\ncy: 11.5\nwidth: 32\nheight: 24\n")
    out = tmp_path / "file" / "ds"
    code, err = _run_main(
        monkeypatch, capsys, "synth", "--out", str(out), "--frames", "1", "--intrinsics", str(k)
    )
    last = err.strip().splitlines()[-1]
    assert code == 1 and last.startswith(f"error: {tmp_path / 'file'}: ") and "Traceback" not in err
    # --debug shows the traceback instead
    monkeypatch.setattr(sys, "argv", ["shapo", "--debug", "optimize", "f", "--init", str(deep), "-o", "x"])
    from shapo_cli.cli import main

    with pytest.raises(ShapoError, match="nested too deeply"):
        main()


@pytest.mark.skipif(
    not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root writes to read-only folders"
)
def test_read_only_output_folder_is_one_line(tmp_path, monkeypatch, capsys):
    k = tmp_path / "k.yaml"
    k.write_text("fx: 50\nfy: 50\ncx: 15.5\ncy: 11.5\nwidth: 32\nheight: 24\n")
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        code, err = _run_main(
            monkeypatch, capsys, "synth", "--out", str(ro / "ds"), "--frames", "1", "--intrinsics", str(k)
        )
    finally:
        ro.chmod(0o755)
    last = err.strip().splitlines()[-1]
    assert code == 1 and last.startswith(f"error: {ro}") and "Traceback" not in err


# ----------------------------------------------------------------------------- 11: silent bad results


def test_depth_in_whole_metres_warns(tmp_path):
    rng = np.random.default_rng(0)
    metres = rng.integers(1, 3, (48, 64)).astype(np.uint16)  # 1 or 2: depth stored in whole metres
    cv2.imwrite(str(tmp_path / "m.png"), metres)
    with pytest.warns(ShapoWarning, match="quantised in steps of 1 m"):
        read_depth(tmp_path / "m.png", depth_scale=1)
    cv2.imwrite(str(tmp_path / "mm.png"), (800 + rng.integers(0, 400, (48, 64))).astype(np.uint16))
    np.save(tmp_path / "f.npy", rng.uniform(0.5, 1.5, (48, 64)).astype(np.float32))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_depth(tmp_path / "mm.png")
        read_depth(tmp_path / "f.npy")
    np.save(tmp_path / "r.npy", np.round(rng.uniform(0.5, 3.5, (48, 64))).astype(np.float32))
    with pytest.warns(ShapoWarning, match="quantised"):
        read_depth(tmp_path / "r.npy")


def test_single_captures_into_one_out_keep_each_others_run_records(tmp_path):
    def run(frame: str, status: str) -> BatchSummary:
        summary = BatchSummary(total=1, skipped=0, errors_path=tmp_path / "errors.json")
        summary.summary_path = tmp_path / "summary.json"
        rec = {
            "frame": frame,
            "status": status,
            "objects": 0,
            "categories": [],
            "timings_s": {"total_s": 1.0},
        }
        if status == "failed":
            rec.update(file=f"{frame}.png", reason="bad")
        summary.records.append(rec)
        run_files = _Run(tmp_path, summary, None, None, {frame})
        run_files.write_errors()
        run_files.write_summary()
        return summary

    run("a", "ok")
    run("b", "failed")
    data = json.loads((tmp_path / "summary.json").read_text())
    assert [r["frame"] for r in data["frames"]] == ["a", "b"] and data["frames_from_earlier_runs"] == 1
    assert data["frames_done"] == 0 and data["frames_failed"] == 1  # counts: this run's
    assert [e["frame"] for e in json.loads((tmp_path / "errors.json").read_text())] == ["b"]
    run("b", "ok")  # b redone: its failure is gone, a's record stays
    data = json.loads((tmp_path / "summary.json").read_text())
    assert [(r["frame"], r["status"]) for r in data["frames"]] == [("a", "ok"), ("b", "ok")]
    assert json.loads((tmp_path / "errors.json").read_text()) == []


# ---------------------------------------------------------------------------------- 12: exported meshes


def _tetra(origin, size=1.0, start=0):
    v = np.asarray(origin, float) + size * np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]) + start
    return v, f


def _cube(origin, start=0):
    v = np.asarray(origin, float) + np.array(
        [[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float
    )
    quads = [(4, 6, 7, 5), (0, 1, 3, 2), (2, 3, 7, 6), (0, 4, 5, 1), (1, 5, 7, 3), (0, 2, 6, 4)]
    f = [[q[0], q[1], q[2]] for q in quads] + [[q[0], q[2], q[3]] for q in quads]
    return v, np.array(f) + start


def test_written_meshes_stay_watertight_when_vertices_are_merged(tmp_path):
    # two cubes touching along an edge, each with its own vertices (as marching cubes leaves a thin wall),
    # two tetrahedra sharing one vertex (a pinch), and a floating speck
    a_v, a_f = _cube([0, 0, 0])
    b_v, b_f = _cube([1, 1, 0], start=8)
    t_v, t_f = _tetra([3, 0, 0], start=16)
    u_v, u_f = _tetra([3, 0, 0], size=-1.0, start=20)
    u_f = u_f[:, [0, 2, 1]]  # mirrored: keep it wound outwards
    u_v, u_f = u_v[1:], np.where(u_f == 20, 16, u_f - 1)  # shares vertex 16 with the first tetrahedron
    s_v, s_f = _tetra([0, 5, 0], size=0.01, start=23)
    V = np.concatenate([a_v, b_v, t_v, u_v, s_v])
    F = np.concatenate([a_f, b_f, t_f, u_f, s_f])
    colors = np.full((len(V), 3), 200, np.uint8)
    before = write_colored_mesh(tmp_path / "before.ply", V, F, colors)
    check = check_mesh_file(before)
    assert not check["watertight"] and check["pinched_vertices"] == 1
    assert len(split_pinched_vertices(V, F)[0]) == len(V) + 1
    V2, F2 = manifold_surface(V, F)
    assert len(F2) == len(F) - 4  # only the speck's faces went
    for suffix in (".ply", ".glb", ".obj"):
        path = write_colored_mesh(tmp_path / f"after{suffix}", V2, F2, np.full((len(V2), 3), 200, np.uint8))
        check = check_mesh_file(path)
        assert check["watertight"] and check["pinched_vertices"] == 0, (suffix, check)
        assert check["components"] == 4 and check["faces"] == len(F2)


@pytest.mark.slow
def test_exported_category_means_are_watertight_as_written(tmp_path):
    """``shapo export --category bowl`` / ``laptop`` at the default 128 cells: a pinch and a speck before."""
    from shapo_cli.prior.database import load_prior
    from shapo_cli.prior.pipeline import export_codes

    prior = load_prior(None)
    for category in ("bowl", "laptop"):
        res = export_codes(prior, tmp_path / f"{category}.ply", category=category, resolution=128)
        check = check_mesh_file(tmp_path / f"{category}.ply")
        assert res.watertight and check["watertight"] and check["pinched_vertices"] == 0, (category, check)
        assert check["components"] == (1 if category == "bowl" else 2)


def test_prior_checkpoint_holding_a_list_is_one_line(tmp_path):
    from shapo_cli.prior.config import preset
    from shapo_cli.prior.sampling import InstanceSamples
    from shapo_cli.prior.train import train_prior

    rng = np.random.default_rng(0)
    samples = [
        InstanceSamples(
            f"box{i}",
            "can",
            rng.uniform(-0.5, 0.5, (64, 3)).astype(np.float32),
            rng.uniform(-0.1, 0.1, 64).astype(np.float32),
            rng.uniform(-0.5, 0.5, (32, 3)).astype(np.float32),
            rng.uniform(0, 1, (32, 3)).astype(np.float32),
        )
        for i in range(2)
    ]
    torch.save([1, 2, 3], tmp_path / "run.ckpt")
    with pytest.raises(ShapoError, match=r"run.ckpt: not a shapo prior checkpoint"):
        train_prior(samples, preset("tiny"), checkpoint=tmp_path / "run.ckpt")


def test_unwritable_output_names_the_target_file(tmp_path, monkeypatch):
    """What a read-only folder does to a writer (simulated: tests may run as root, who writes anyway)."""
    import tempfile

    from shapo_cli.cli import error_line
    from shapo_cli.io.atomic import write_text_atomic

    def refuse(*args, dir=None, **kw):  # noqa: A002
        raise PermissionError(13, "Permission denied", os.path.join(dir, ".poses.x.tmp.json"))

    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    target = tmp_path / "out" / "poses.json"
    with pytest.raises(PermissionError) as exc:
        write_text_atomic(target, "{}")
    assert error_line(exc.value) == f"{target}: cannot write (Permission denied)"
    assert error_line(RecursionError()) and error_line(ValueError("bug")) is None
