"""Headless CPU renderer: one Open3D ray cast per frame gives depth, instance ids, triangle ids and barycentrics.

Everything else is exact arithmetic on those: the NOCS map interpolates canonical vertices with the hit's
barycentrics (so it is exactly the canonical point under the pixel), colours interpolate vertex colours or UVs,
shading uses smoothly interpolated vertex normals (Open3D returns flat face normals only), and optional shadow
rays give cast shadows. Rays go through pixel centres at integer coordinates (u, v) with direction z = 1, so the
hit distance *is* the z-depth (Open3D's own pinhole helper would put centres at u + 0.5).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from shapo_cli.geometry.camera import pixel_rays
from shapo_cli.mesh import ObjectMesh, interpolate
from shapo_cli.types import Intrinsics


@dataclass(frozen=True, eq=False)
class RenderObject:
    """An object placed in the camera frame: canonical mesh, rigid pose and scale (bbox diagonal, metres)."""

    mesh: ObjectMesh
    instance_id: int
    camera_T_object: np.ndarray  # (4, 4)
    scale: float


@dataclass(frozen=True, eq=False)
class Backdrop:
    """A textured planar rectangle (support plane, wall) in the camera frame (metres); not an instance.

    The rectangle is ``origin + a * axis_u + b * axis_v`` for a in [0, width], b in [0, height] (axes unit and
    orthogonal). Its texture tiles every ``tile`` metres along both axes (texture row 0 at b = 0). Being planar,
    its image is a homography of the texture, so its colour is one ``cv2.warpPerspective`` for the whole frame.
    """

    origin: np.ndarray  # (3,)
    axis_u: np.ndarray  # (3,) unit
    axis_v: np.ndarray  # (3,) unit, orthogonal to axis_u
    width: float
    height: float
    texture: np.ndarray  # (h, w, 3) uint8
    tile: float  # metres per texture repeat

    @property
    def normal(self) -> np.ndarray:
        return np.cross(self.axis_u, self.axis_v)

    def triangles(self) -> tuple[np.ndarray, np.ndarray]:
        """Vertices (4, 3) float32 and faces (2, 3) uint32 of the rectangle, for ray casting."""
        o, u, v = self.origin, self.axis_u * self.width, self.axis_v * self.height
        verts = np.array([o, o + u, o + u + v, o + v], dtype=np.float32)
        return verts, np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32)

    def image(self, K: np.ndarray, width: int, height: int) -> np.ndarray:
        """The tiled texture as seen through camera K: (height, width, 3) uint8, defined wherever the plane is."""
        import cv2

        # pixel ~ K [axis_u axis_v origin] (a, b, 1): invert it, then scale metres to texture pixels.
        plane_to_pixel = K @ np.stack([self.axis_u, self.axis_v, self.origin], axis=1)
        th, tw = self.texture.shape[:2]
        metres_to_texel = np.array([[tw / self.tile, 0, -0.5], [0, th / self.tile, -0.5], [0, 0, 1]])
        pixel_to_texel = metres_to_texel @ np.linalg.inv(plane_to_pixel)
        return cv2.warpPerspective(
            self.texture,
            pixel_to_texel,
            (width, height),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_WRAP,
        )


@dataclass(frozen=True)
class Lighting:
    """Directional light + ambient term, in the camera frame.

    direction: (3,) unit vector pointing *towards* the light; color: (3,) linear RGB multiplier.
    """

    direction: tuple[float, float, float] = (0.3, -0.8, -0.5)
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    ambient: float = 0.35
    diffuse: float = 0.75
    specular: float = 0.15
    shininess: float = 24.0
    shadows: bool = True
    shadow_strength: float = 0.6


@dataclass(eq=False)
class RenderOutput:
    """Per-pixel outputs, all (H, W[, C]).

    color: uint8 RGB; depth: float32 metres (0 where no surface); instance: int32 ids (0 = no object);
    nocs: float32 canonical coordinates in [-0.5, 0.5]^3 of the object under each pixel (0 elsewhere);
    visible_pixels: {instance_id: count}.
    """

    color: np.ndarray
    depth: np.ndarray
    instance: np.ndarray
    nocs: np.ndarray
    visible_pixels: dict[int, int]


def vertex_normals(mesh: ObjectMesh) -> np.ndarray:
    """Area-weighted unit vertex normals (V, 3) of a mesh in its own frame; cached on ``mesh.meta``."""
    cached = mesh.meta.get("_vertex_normals")
    if cached is not None:
        return cached
    v, f = mesh.vertices, mesh.faces
    face_n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # length = 2 * area
    normals = np.zeros_like(v)
    for k in range(3):
        np.add.at(normals, f[:, k], face_n)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    normals = normals.astype(np.float32)
    mesh.meta["_vertex_normals"] = normals
    return normals


class Renderer:
    """Renders frames of one camera; reuse it across frames to keep the ray grid.

    ``render(objects, backdrops, lighting)`` builds a fresh Open3D scene each call (building is cheap: a few ms).
    """

    def __init__(self, intrinsics: Intrinsics, threads: int = 0):
        self.intrinsics = intrinsics
        self.threads = threads
        dirs = pixel_rays(intrinsics.K, intrinsics.width, intrinsics.height).astype(np.float32)
        self._dirs = dirs
        self._inv_norm = (1.0 / np.linalg.norm(dirs, axis=-1)).astype(np.float32)
        self._rays = np.concatenate([np.zeros_like(dirs), dirs], axis=-1)

    def render(
        self,
        objects: list[RenderObject],
        backdrops: list[Backdrop],
        lighting: Lighting | None = None,
    ) -> RenderOutput:
        lighting = lighting or Lighting()
        H, W = self.intrinsics.height, self.intrinsics.width
        scene = o3d.t.geometry.RaycastingScene()
        # Geometry ids: objects first (0..n-1), then backdrops (n..n+k-1).
        for obj in objects:
            R, t = obj.camera_T_object[:3, :3], obj.camera_T_object[:3, 3]
            verts_cam = (obj.mesh.vertices * obj.scale) @ R.T + t
            scene.add_triangles(
                o3d.core.Tensor(verts_cam.astype(np.float32)),
                o3d.core.Tensor(obj.mesh.faces.astype(np.uint32)),
            )
        for backdrop in backdrops:
            verts, faces = backdrop.triangles()
            scene.add_triangles(o3d.core.Tensor(verts), o3d.core.Tensor(faces))
        hit = scene.cast_rays(o3d.core.Tensor(self._rays), nthreads=self.threads)
        t_hit = hit["t_hit"].numpy().reshape(-1)
        geom_full = hit["geometry_ids"].numpy().reshape(-1)
        valid = np.isfinite(t_hit)
        depth = np.where(valid, t_hit, 0.0).astype(np.float32)

        light = np.array(lighting.direction, dtype=np.float64)
        light /= np.linalg.norm(light)
        light32 = light.astype(np.float32)
        visibility = None
        if lighting.shadows:
            visibility = 1.0 - lighting.shadow_strength * (
                1.0 - self._shadow_visibility(scene, depth, valid, light, objects)
            )

        color = np.zeros((H * W, 3), dtype=np.float32)
        instance = np.zeros(H * W, dtype=np.int32)
        nocs = np.zeros((H * W, 3), dtype=np.float32)
        visible: dict[int, int] = {}

        # Objects: exact per-pixel interpolation of canonical position, colour and smooth normal.
        obj_pix = np.flatnonzero(valid & (geom_full < len(objects)))
        geom = geom_full[obj_pix].astype(np.int64)
        prim = hit["primitive_ids"].numpy().reshape(-1)[obj_pix].astype(np.int64)
        uvs = hit["primitive_uvs"].numpy().reshape(-1, 2)[obj_pix]
        bary = np.stack([1.0 - uvs[:, 0] - uvs[:, 1], uvs[:, 0], uvs[:, 1]], axis=1)
        order = np.argsort(geom, kind="stable")
        bounds = np.searchsorted(geom[order], np.arange(len(objects) + 1))
        albedo = np.zeros((len(obj_pix), 3), dtype=np.float32)
        normal = np.zeros((len(obj_pix), 3), dtype=np.float32)
        for gid, obj in enumerate(objects):
            sel = order[bounds[gid] : bounds[gid + 1]]
            visible[obj.instance_id] = len(sel)
            if len(sel) == 0:
                continue
            f, b = prim[sel], bary[sel]
            tri = obj.mesh.faces[f]
            albedo[sel] = obj.mesh.colors_at(f, b)
            R = obj.camera_T_object[:3, :3].astype(np.float32)
            normal[sel] = interpolate(b, vertex_normals(obj.mesh), tri) @ R.T
            instance[obj_pix[sel]] = obj.instance_id
            nocs[obj_pix[sel]] = interpolate(b.astype(np.float64), obj.mesh.vertices, tri)
        if len(obj_pix):
            normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
            view = -self._dirs.reshape(-1, 3)[obj_pix] * self._inv_norm.reshape(-1, 1)[obj_pix]
            # Faces seen from behind (open rims, the inside of bowls) shade with the flipped normal.
            normal = np.where(np.sum(normal * view, axis=1, keepdims=True) < 0, -normal, normal)
            ndotl = np.clip(normal @ light32, 0.0, None)
            vis = visibility[obj_pix] if visibility is not None else 1.0
            half = light32 + view
            half /= np.maximum(np.linalg.norm(half, axis=1, keepdims=True), 1e-12)
            spec = np.clip(np.sum(normal * half, axis=1), 0.0, None) ** lighting.shininess * (ndotl > 0)
            lit = (lighting.ambient + lighting.diffuse * ndotl * vis)[:, None]
            color[obj_pix] = (
                albedo * lit * np.asarray(lighting.color, np.float32)
                + (lighting.specular * spec * vis)[:, None]
            )

        # Backdrops: planar, so their texture is one homography warp and their shading one normal.
        for k, backdrop in enumerate(backdrops):
            sel = np.flatnonzero(valid & (geom_full == len(objects) + k))
            if len(sel) == 0:
                continue
            n = backdrop.normal
            if n @ backdrop.origin > 0:  # make the normal face the camera (at the origin)
                n = -n
            ndotl = max(float(n @ light), 0.0)
            vis = visibility[sel] if visibility is not None else 1.0
            lit = (lighting.ambient + lighting.diffuse * ndotl * vis) * np.float32(1.0 / 255.0)
            texels = backdrop.image(self.intrinsics.K, W, H).reshape(-1, 3)[sel]
            color[sel] = (
                texels * np.asarray(lighting.color, np.float32) * (lit[:, None] if np.ndim(lit) else lit)
            )
        rgb = (np.clip(color, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
        return RenderOutput(
            rgb.reshape(H, W, 3), depth.reshape(H, W), instance.reshape(H, W), nocs.reshape(H, W, 3), visible
        )

    def _shadow_visibility(
        self, scene, depth: np.ndarray, valid: np.ndarray, light: np.ndarray, objects: list[RenderObject]
    ) -> np.ndarray:
        """Per-pixel light visibility (H*W,) float32 in [0, 1] (1 = lit), from shadow rays on a half-resolution grid.

        Only points whose ray towards the light passes an object's bounding sphere are tested (backdrops cast no
        shadows); the half-resolution result is upsampled bilinearly, which also softens shadow edges.
        """
        import cv2

        H, W = self.intrinsics.height, self.intrinsics.width
        sub = np.zeros((H, W), dtype=bool)
        sub[::2, ::2] = True
        cand = np.flatnonzero(valid & sub.reshape(-1))
        points = self._dirs.reshape(-1, 3)[cand] * depth[cand, None]
        light32 = light.astype(np.float32)
        near = np.zeros(len(cand), dtype=bool)
        for obj in objects:
            centre = obj.camera_T_object[:3, 3].astype(np.float32)
            radius = 0.5 * obj.scale * float(np.linalg.norm(obj.mesh.extents))
            rel = centre - points
            along = rel @ light32
            near |= (along > -radius) & (np.einsum("nc,nc->n", rel, rel) - along**2 < radius**2)
        cand, points = cand[near], points[near]
        lit_grid = np.ones((H + 1) // 2 * ((W + 1) // 2), dtype=np.float32)
        if len(cand):
            rays = np.empty((len(cand), 6), dtype=np.float32)
            rays[:, :3] = points + light32 * 3e-3
            rays[:, 3:] = light32
            occluded = np.isfinite(
                scene.cast_rays(o3d.core.Tensor(rays), nthreads=self.threads)["t_hit"].numpy()
            )
            v, u = np.divmod(cand, W)
            lit_grid[(v // 2) * ((W + 1) // 2) + u // 2] = np.where(occluded, 0.0, 1.0)
        grid = lit_grid.reshape((H + 1) // 2, (W + 1) // 2)
        full = cv2.resize(grid, ((W + 1) // 2 * 2, (H + 1) // 2 * 2), interpolation=cv2.INTER_LINEAR)[:H, :W]
        return full.reshape(-1)
