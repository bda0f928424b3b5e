"""Vertex-coloured triangle meshes to PLY, GLB or OBJ, picked by the file suffix; written atomically.

The encoders are ``io.mesh_files`` (no mesh library needed to write); reading back and viewer checks use trimesh.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from shapo_cli.errors import ShapoError
from shapo_cli.io.atomic import atomic_path

#: Suffix -> mesh file type.
MESH_FORMATS: dict[str, str] = {".ply": "ply", ".glb": "glb", ".obj": "obj"}


def obj_text(vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray) -> str:
    """Wavefront OBJ with per-vertex colours (``v x y z r g b``, colours in [0, 1]) and 1-based faces."""
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    c = np.asarray(colors, dtype=np.float64)[:, :3] / 255.0
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3) + 1
    lines = ["# shapo"]
    lines += [f"v {a:.8f} {b:.8f} {d:.8f} {r:.8f} {g:.8f} {bl:.8f}" for (a, b, d), (r, g, bl) in zip(v, c)]
    lines += [f"f {i} {j} {k}" for i, j, k in f]
    return "\n".join(lines) + "\n"


def write_colored_mesh(
    path: str | os.PathLike, vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray
) -> Path:
    """Write vertices (V, 3), faces (F, 3), colours (V, 3) uint8 to ``path`` (.ply binary, .glb, .obj + v colours)."""
    from shapo_cli.io.mesh_files import GlbNode, glb_bytes, ply_bytes

    path = Path(path)
    kind = MESH_FORMATS.get(path.suffix.lower())
    if kind is None:
        raise ShapoError(f"{path}: unknown mesh format {path.suffix!r}; use one of {', '.join(MESH_FORMATS)}")
    colors = np.asarray(colors, dtype=np.uint8)
    if kind == "ply":
        data: bytes | str = ply_bytes(vertices, faces, colors)
    elif kind == "glb":
        data = glb_bytes([GlbNode(path.stem, np.asarray(vertices), colors, faces=np.asarray(faces))])
    else:
        data = obj_text(vertices, faces, colors)
    with atomic_path(path) as tmp:
        if isinstance(data, str):
            tmp.write_text(data, encoding="utf-8")
        else:
            tmp.write_bytes(data)
    return path


def read_colored_mesh(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read back a file written by ``write_colored_mesh`` -> (vertices, faces, colours (V, 3) uint8)."""
    import trimesh

    path = Path(path)
    try:
        loaded = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:
        raise ShapoError(f"{path}: cannot read mesh ({exc})") from None
    colors = getattr(loaded.visual, "vertex_colors", None)
    if colors is None or len(colors) != len(loaded.vertices):
        raise ShapoError(f"{path}: mesh has no vertex colours")
    return np.asarray(loaded.vertices), np.asarray(loaded.faces), np.asarray(colors)[:, :3].astype(np.uint8)


def check_mesh_file(path: str | os.PathLike) -> dict[str, bool | int]:
    """What a viewer gets from ``path``: the file loaded with trimesh's defaults (vertices merged by position).

    Returns ``{"watertight", "winding_consistent", "pinched_vertices", "components", "vertices", "faces"}``;
    ``watertight`` is True only when every edge has two faces, the winding is consistent and no vertex is pinched.
    """
    import trimesh

    from shapo_cli.extract.cleanup import split_pinched_vertices

    path = Path(path)
    try:
        loaded = trimesh.load(path, force="mesh")
    except Exception as exc:
        raise ShapoError(f"{path}: cannot read mesh ({exc})") from None
    split, _ = split_pinched_vertices(loaded.vertices, loaded.faces)
    pinched = len(split) - len(loaded.vertices)
    return {
        "watertight": bool(loaded.is_watertight and loaded.is_winding_consistent and pinched == 0),
        "winding_consistent": bool(loaded.is_winding_consistent),
        "pinched_vertices": int(pinched),
        "components": int(len(loaded.split(only_watertight=False))),
        "vertices": int(len(loaded.vertices)),
        "faces": int(len(loaded.faces)),
    }


#: OpenCV camera frame (x right, y down, z forward) -> glTF's (x right, y up, -z forward): 180 deg about x.
GLTF_FROM_OPENCV = np.diag([1.0, -1.0, -1.0, 1.0])


def write_scene_glb(
    path: str | os.PathLike,
    objects: list[tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
    points: np.ndarray | None = None,
    point_colors: np.ndarray | None = None,
) -> Path:
    """One GLB with every object placed in the camera frame, and optionally the observed point cloud.

    ``objects``: (name, vertices (V, 3) object frame metres, faces (F, 3), colours (V, 3) uint8,
    camera_T_object (4, 4)); ``points`` (N, 3) camera frame metres with ``point_colors`` (N, 3) uint8. Each
    object is a node whose transform is ``GLTF_FROM_OPENCV @ camera_T_object``, so glTF viewers show the scene
    upright (y up) as the camera saw it; multiply a node's transform by ``GLTF_FROM_OPENCV`` (its own inverse)
    to get ``camera_T_object`` back.
    """
    from shapo_cli.io.mesh_files import GlbNode, glb_bytes

    path = Path(path)
    nodes = [
        GlbNode(
            name,
            np.asarray(v),
            np.asarray(c, np.uint8),
            faces=np.asarray(f),
            matrix=GLTF_FROM_OPENCV @ np.asarray(T),
        )
        for name, v, f, c, T in objects
    ]
    if points is not None and len(points):
        pc = np.asarray(
            point_colors if point_colors is not None else np.full((len(points), 3), 128), np.uint8
        )
        nodes.append(
            GlbNode("observed_points", np.asarray(points, dtype=np.float64), pc, matrix=GLTF_FROM_OPENCV)
        )
    data = glb_bytes(nodes)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return path


__all__ = [
    "GLTF_FROM_OPENCV",
    "MESH_FORMATS",
    "check_mesh_file",
    "read_colored_mesh",
    "write_colored_mesh",
    "write_scene_glb",
]
