"""The PLY / GLB / OBJ encoders (io.mesh_files, extract.export) read back by trimesh and Open3D as written."""

from __future__ import annotations

import struct

import numpy as np
import pytest
import trimesh

from shapo_cli.extract.export import GLTF_FROM_OPENCV, read_colored_mesh, write_colored_mesh, write_scene_glb
from shapo_cli.io.mesh_files import GlbNode, glb_bytes, ply_bytes


def _box():
    m = trimesh.creation.box(extents=(0.1, 0.2, 0.3))
    rng = np.random.default_rng(0)
    colors = rng.integers(0, 256, (len(m.vertices), 3), dtype=np.uint8)
    return np.asarray(m.vertices), np.asarray(m.faces), colors


@pytest.mark.parametrize("suffix", [".ply", ".glb", ".obj"])
def test_mesh_round_trip_through_trimesh(tmp_path, suffix):
    v, f, c = _box()
    path = write_colored_mesh(tmp_path / f"box{suffix}", v, f, c)
    v2, f2, c2 = read_colored_mesh(path)
    assert np.allclose(v2, v, atol=1e-6)
    assert np.array_equal(f2, f)
    assert np.abs(c2.astype(int) - c.astype(int)).max() <= 1  # OBJ stores colours as 8-digit fractions
    assert trimesh.load(path, force="mesh").is_watertight


@pytest.mark.parametrize("suffix", [".ply", ".glb"])
def test_mesh_files_open_in_open3d(tmp_path, suffix):
    import open3d as o3d

    v, f, c = _box()
    path = write_colored_mesh(tmp_path / f"box{suffix}", v, f, c)
    mesh = o3d.io.read_triangle_mesh(str(path))
    assert len(mesh.vertices) == len(v) and len(mesh.triangles) == len(f)
    got_v, got_c = np.asarray(mesh.vertices), np.asarray(mesh.vertex_colors)
    order = [int(np.argmin(np.linalg.norm(v - p, axis=1))) for p in got_v]  # Open3D's glTF reader reorders
    assert np.allclose(got_v, v[order], atol=1e-6)
    assert np.allclose(got_c, c[order] / 255.0, atol=1 / 255)


def test_ply_layout():
    v, f, c = _box()
    data = ply_bytes(v, f, c)
    head, body = data.split(b"end_header\n", 1)
    assert b"format binary_little_endian 1.0" in head and f"element vertex {len(v)}".encode() in head
    assert len(body) == len(v) * (12 + 4) + len(f) * (1 + 12)


def test_glb_chunks_are_aligned_and_sized():
    v, f, c = _box()
    data = glb_bytes([GlbNode("a", v, c, faces=f), GlbNode("pts", v[:5], c[:5])])
    magic, version, length = struct.unpack_from("<III", data)
    assert (magic, version, length) == (0x46546C67, 2, len(data))
    json_len, json_type = struct.unpack_from("<II", data, 12)
    assert json_type == 0x4E4F534A and json_len % 4 == 0
    bin_len, bin_type = struct.unpack_from("<II", data, 20 + json_len)
    assert bin_type == 0x004E4942 and bin_len % 4 == 0 and 28 + json_len + bin_len == len(data)


def test_scene_glb_places_objects_and_points(tmp_path):
    v, f, c = _box()
    T = np.eye(4)
    T[:3, 3] = (0.1, -0.2, 0.9)
    pts = np.array([[0.0, 0.0, 1.0], [0.1, 0.0, 1.0]])
    path = write_scene_glb(tmp_path / "scene.glb", [("box", v, f, c, T)], pts, np.full((2, 3), 7, np.uint8))
    scene = trimesh.load(path)
    assert set(scene.geometry) == {"box", "observed_points"}
    world_T_box, geom = scene.graph["box"]
    assert geom == "box"
    assert np.allclose(GLTF_FROM_OPENCV @ world_T_box, T)  # GLTF_FROM_OPENCV is its own inverse
    cloud_T, _ = scene.graph["observed_points"]
    assert np.allclose(
        trimesh.transform_points(scene.geometry["observed_points"].vertices, cloud_T),
        pts @ np.diag([1, -1, -1]),
    )
    assert np.array_equal(np.asarray(scene.geometry["box"].visual.vertex_colors)[:, :3], c)


def test_empty_scene_glb_loads(tmp_path):
    path = write_scene_glb(tmp_path / "empty.glb", [])
    scene = trimesh.load(path)
    assert len(scene.geometry) == 0
