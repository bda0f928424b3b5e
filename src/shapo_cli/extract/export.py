"""Vertex-coloured triangle meshes to PLY, GLB or OBJ (trimesh), picked by the file suffix; written atomically."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from shapo_cli.errors import ShapoError
from shapo_cli.io.atomic import atomic_path

#: Suffix -> trimesh file type.
MESH_FORMATS: dict[str, str] = {".ply": "ply", ".glb": "glb", ".obj": "obj"}


def write_colored_mesh(
    path: str | os.PathLike, vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray
) -> Path:
    """Write vertices (V, 3), faces (F, 3), colours (V, 3) uint8 to ``path`` (.ply binary, .glb, .obj + v colours)."""
    import trimesh

    path = Path(path)
    kind = MESH_FORMATS.get(path.suffix.lower())
    if kind is None:
        raise ShapoError(f"{path}: unknown mesh format {path.suffix!r}; use one of {', '.join(MESH_FORMATS)}")
    colors = np.asarray(colors, dtype=np.uint8)
    rgba = np.concatenate([colors[:, :3], np.full((len(colors), 1), 255, np.uint8)], axis=1)
    mesh = trimesh.Trimesh(np.asarray(vertices), np.asarray(faces), vertex_colors=rgba, process=False)
    if kind == "obj":
        data = trimesh.exchange.obj.export_obj(
            mesh, include_color=True, include_normals=False, include_texture=False
        )
    else:
        data = mesh.export(file_type=kind)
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
    import trimesh

    path = Path(path)
    scene = trimesh.Scene()
    for name, v, f, c, T in objects:
        rgba = np.concatenate([np.asarray(c, np.uint8)[:, :3], np.full((len(c), 1), 255, np.uint8)], axis=1)
        mesh = trimesh.Trimesh(np.asarray(v), np.asarray(f), vertex_colors=rgba, process=False)
        scene.add_geometry(mesh, node_name=name, geom_name=name, transform=GLTF_FROM_OPENCV @ np.asarray(T))
    if points is not None and len(points):
        pc = np.asarray(
            point_colors if point_colors is not None else np.full((len(points), 3), 128), np.uint8
        )
        rgba = np.concatenate([pc[:, :3], np.full((len(pc), 1), 255, np.uint8)], axis=1)
        cloud = trimesh.PointCloud(np.asarray(points, dtype=np.float64), colors=rgba)
        scene.add_geometry(
            cloud, node_name="observed_points", geom_name="observed_points", transform=GLTF_FROM_OPENCV
        )
    if not scene.geometry:  # an empty but valid scene: glTF needs no mesh, trimesh needs one node
        scene.add_geometry(trimesh.PointCloud(np.zeros((1, 3))), node_name="empty", geom_name="empty")
    data = scene.export(file_type="glb")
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
