"""Binary PLY and glTF 2.0 binary (GLB) encoders for vertex-coloured triangle meshes and point clouds.

Pure NumPy and the standard library: the files `shapo infer` writes for every object need no mesh library at
run time (importing trimesh alone takes over a second, more than writing all of a frame's files). Readers stay
with trimesh (``extract.export.read_colored_mesh``), which also checks in the tests that what is written here
loads as intended.

PLY: ``binary_little_endian 1.0``; vertex x, y, z float32 and red, green, blue, alpha uchar; faces as a
``list uchar int`` — the layout trimesh, Open3D, MeshLab and Blender read.

GLB (glTF 2.0, https://registry.khronos.org/glTF/specs/2.0/glTF-2.0.html): one buffer in the BIN chunk; per
mesh a triangle primitive (mode 4) with POSITION (float32 VEC3, min/max given as the spec requires), COLOR_0
(normalised uint8 VEC4) and uint32 indices; a point cloud as a POINTS primitive (mode 0). No normals: glTF
viewers compute flat normals where none are given. Every buffer view starts on a 4-byte boundary.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass

import numpy as np

_GLB_MAGIC = 0x46546C67  # "glTF"
_CHUNK_JSON = 0x4E4F534A  # "JSON"
_CHUNK_BIN = 0x004E4942  # "BIN\0"
_FLOAT, _UBYTE, _UINT = 5126, 5121, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_TRIANGLES, _POINTS = 4, 0


def _rgba(colors: np.ndarray, n: int) -> np.ndarray:
    """(n, 3|4) colours -> (n, 4) uint8 with alpha 255 where none is given."""
    c = np.asarray(colors)
    if c.shape[0] != n or c.ndim != 2 or c.shape[1] not in (3, 4):
        raise ValueError(f"colours of shape {c.shape} for {n} vertices; expected ({n}, 3) or ({n}, 4)")
    out = np.full((n, 4), 255, np.uint8)
    out[:, : c.shape[1]] = np.clip(c, 0, 255).astype(np.uint8)
    return out


def ply_bytes(vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray) -> bytes:
    """Binary little-endian PLY of vertices (V, 3), triangle faces (F, 3) and vertex colours (V, 3|4) uint8."""
    v = np.ascontiguousarray(vertices, dtype="<f4").reshape(-1, 3)
    f = np.ascontiguousarray(faces, dtype="<i4").reshape(-1, 3)
    rgba = _rgba(colors, len(v))
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment shapo\n"
        f"element vertex {len(v)}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nproperty uchar alpha\n"
        f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode("ascii")
    vert = np.empty(len(v), dtype=[("xyz", "<f4", 3), ("rgba", "u1", 4)])
    vert["xyz"], vert["rgba"] = v, rgba
    face = np.empty(len(f), dtype=[("n", "u1"), ("idx", "<i4", 3)])
    face["n"], face["idx"] = 3, f
    return header + vert.tobytes() + face.tobytes()


@dataclass(frozen=True)
class GlbNode:
    """One node of a GLB scene: a triangle mesh (``faces`` (F, 3)) or, with ``faces`` None, a point cloud.

    ``vertices`` (V, 3) in the node's frame, ``colors`` (V, 3|4) uint8, ``matrix`` (4, 4) node-to-scene transform
    (None: identity).
    """

    name: str
    vertices: np.ndarray
    colors: np.ndarray
    faces: np.ndarray | None = None
    matrix: np.ndarray | None = None


class _Buffer:
    """The BIN chunk under construction: appends arrays as 4-byte aligned buffer views and their accessors."""

    def __init__(self) -> None:
        self.parts: list[bytes] = []
        self.size = 0
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def add(self, data: np.ndarray, component: int, kind: str, target: int, **extra) -> int:
        raw = np.ascontiguousarray(data).tobytes()
        self.views.append({"buffer": 0, "byteOffset": self.size, "byteLength": len(raw), "target": target})
        pad = (-len(raw)) % 4
        self.parts.append(raw + b"\0" * pad)
        self.size += len(raw) + pad
        count = len(data)
        self.accessors.append(
            {
                "bufferView": len(self.views) - 1,
                "componentType": component,
                "count": count,
                "type": kind,
                **extra,
            }
        )
        return len(self.accessors) - 1


def glb_bytes(nodes: list[GlbNode], generator: str = "shapo") -> bytes:
    """A GLB holding one scene with ``nodes`` (meshes and point clouds); an empty list gives a valid empty scene."""
    buf = _Buffer()
    gl_nodes, meshes = [], []
    for node in nodes:
        v = np.ascontiguousarray(node.vertices, dtype="<f4").reshape(-1, 3)
        attrs = {
            "POSITION": buf.add(
                v,
                _FLOAT,
                "VEC3",
                _ARRAY_BUFFER,
                min=v.min(axis=0).tolist() if len(v) else [0.0] * 3,
                max=v.max(axis=0).tolist() if len(v) else [0.0] * 3,
            ),
            "COLOR_0": buf.add(_rgba(node.colors, len(v)), _UBYTE, "VEC4", _ARRAY_BUFFER, normalized=True),
        }
        prim: dict = {"attributes": attrs, "mode": _POINTS}
        if node.faces is not None:
            idx = np.ascontiguousarray(node.faces, dtype="<u4").reshape(-1)
            prim["indices"] = buf.add(idx, _UINT, "SCALAR", _ELEMENT_ARRAY_BUFFER)
            prim["mode"] = _TRIANGLES
        meshes.append({"name": node.name, "primitives": [prim]})
        gl_node: dict = {"name": node.name, "mesh": len(meshes) - 1}
        if node.matrix is not None:
            m = np.asarray(node.matrix, dtype=np.float64).reshape(4, 4)
            if not np.allclose(m, np.eye(4)):
                gl_node["matrix"] = m.T.reshape(-1).tolist()  # glTF matrices are column-major
        gl_nodes.append(gl_node)
    doc: dict = {
        "asset": {"version": "2.0", "generator": generator},
        "scene": 0,
        "scenes": [{"nodes": list(range(len(gl_nodes)))}],
    }
    if gl_nodes:
        doc.update(nodes=gl_nodes, meshes=meshes, accessors=buf.accessors, bufferViews=buf.views)
        doc["buffers"] = [{"byteLength": buf.size}]
    text = json.dumps(doc, separators=(",", ":")).encode("utf-8")
    text += b" " * ((-len(text)) % 4)
    body = b"".join(buf.parts)
    chunks = struct.pack("<II", len(text), _CHUNK_JSON) + text
    if body:
        chunks += struct.pack("<II", len(body), _CHUNK_BIN) + body
    return struct.pack("<III", _GLB_MAGIC, 2, 12 + len(chunks)) + chunks


__all__ = ["GlbNode", "glb_bytes", "ply_bytes"]
