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


__all__ = ["MESH_FORMATS", "read_colored_mesh", "write_colored_mesh"]
