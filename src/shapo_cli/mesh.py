"""The textured triangle mesh every stage passes around: the object library's output, the renderer's input.

Appearance is either dense per-vertex colours, or per-vertex UVs plus one texture image (OBJ+MTL from CAD
folders); ``colors_at`` evaluates either at barycentric points, so the renderer does not care which.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shapo_cli.errors import ShapoError


@dataclass(eq=False)
class ObjectMesh:
    """A mesh in the NOCS canonical frame (centred on its tight bbox, y up, bbox diagonal 1).

    vertices: (V, 3) float64; faces: (F, 3) int64, counter-clockwise seen from outside;
    vertex_colors: (V, 3) uint8 or None; uv: (V, 2) float64 in [0, 1] (v up, OBJ convention) or None;
    texture: (H, W, 3) uint8 or None (used with ``uv``); category: NOCS name; name: instance id string.
    """

    vertices: np.ndarray
    faces: np.ndarray
    category: str
    name: str
    vertex_colors: np.ndarray | None = None
    uv: np.ndarray | None = None
    texture: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int64)
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3 or len(self.vertices) == 0:
            raise ShapoError(f"mesh {self.name!r}: vertices must be a non-empty (V, 3) array")
        if self.faces.ndim != 2 or self.faces.shape[1] != 3 or len(self.faces) == 0:
            raise ShapoError(f"mesh {self.name!r}: faces must be a non-empty (F, 3) array")
        if self.faces.min() < 0 or self.faces.max() >= len(self.vertices):
            raise ShapoError(f"mesh {self.name!r}: face index out of range")
        if self.vertex_colors is not None:
            self.vertex_colors = np.ascontiguousarray(self.vertex_colors[:, :3], dtype=np.uint8)
        if self.uv is not None:
            self.uv = np.ascontiguousarray(self.uv, dtype=np.float64)

    @property
    def extents(self) -> np.ndarray:
        """(3,) tight bbox extents in canonical units."""
        return self.vertices.max(0) - self.vertices.min(0)

    def colors_at(self, face_ids: np.ndarray, bary: np.ndarray) -> np.ndarray:
        """Colour (N, 3) float32 in [0, 1] at points given by face ids (N,) and barycentrics (N, 3).

        ``bary[:, k]`` weighs vertex ``faces[f, k]``. UV textures are sampled bilinearly with wrap-around.
        """
        tri = self.faces[face_ids]
        if self.uv is not None and self.texture is not None:
            return sample_texture(self.texture, interpolate(bary, self.uv, tri))
        if self.vertex_colors is not None:
            cols = self.meta.get("_colors_f32")
            if cols is None:
                cols = self.meta["_colors_f32"] = self.vertex_colors.astype(np.float32) / 255.0
            return interpolate(bary, cols, tri)
        return np.full((len(face_ids), 3), 0.7, dtype=np.float32)

    def to_trimesh(self):
        """A trimesh.Trimesh with vertex colours (textures baked to vertices) for export and queries."""
        import trimesh

        colors = self.vertex_colors
        if colors is None and self.uv is not None and self.texture is not None:
            colors = (sample_texture(self.texture, self.uv) * 255).round().astype(np.uint8)
        return trimesh.Trimesh(self.vertices, self.faces, vertex_colors=colors, process=False)


def interpolate(bary: np.ndarray, values: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Barycentric interpolation: bary (N, 3), per-vertex values (V, C), triangle vertex ids (N, 3) -> (N, C).

    Three fused multiply-adds rather than an einsum over a length-3 axis, which NumPy runs slowly.
    """
    b = bary.astype(values.dtype, copy=False)
    return values[tri[:, 0]] * b[:, 0:1] + values[tri[:, 1]] * b[:, 1:2] + values[tri[:, 2]] * b[:, 2:3]


def sample_texture(texture: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear lookup: texture (H, W, 3) uint8, uv (N, 2) (v up, wrapped) -> colours (N, 3) float32 in [0, 1]."""
    import cv2

    h, w = texture.shape[:2]
    uv = np.asarray(uv, dtype=np.float64)
    n = len(uv)
    # cv2.remap wants maps of < 32767 rows and columns: lay the N lookups out as rows of 512.
    cols = 512
    rows = max(1, -(-n // cols))
    map_x = np.zeros(rows * cols, dtype=np.float32)
    map_y = np.zeros(rows * cols, dtype=np.float32)
    map_x[:n] = (uv[:, 0] % 1.0) * w - 0.5
    map_y[:n] = (1.0 - uv[:, 1] % 1.0) * h - 0.5
    tex = np.ascontiguousarray(texture[..., :3])
    out = cv2.remap(
        tex,
        map_x.reshape(rows, cols),
        map_y.reshape(rows, cols),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_WRAP,
    )
    return out.reshape(-1, 3)[:n].astype(np.float32) / 255.0


def normalize_to_canonical(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Centre vertices (V, 3) on their tight bbox and scale the bbox diagonal to 1.

    Returns (canonical vertices, original bbox centre (3,), original diagonal), so that
    ``original = canonical * diagonal + centre``.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    lo, hi = vertices.min(0), vertices.max(0)
    centre = (lo + hi) / 2.0
    diagonal = float(np.linalg.norm(hi - lo))
    if not np.isfinite(diagonal) or diagonal <= 0:
        raise ShapoError("mesh has a degenerate bounding box (all vertices coincide)")
    return (vertices - centre) / diagonal, centre, diagonal
