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

    def ray_depth(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """z-depth (H*W,) float32 where the pixel rays meet the rectangle, else inf.

        The rays of a pinhole grid are ``d = (x[u], y[v], 1)`` (x (W,), y (H,)). A hit ``t d = origin + a axis_u +
        b axis_v`` gives ``[a, b, 1] = t M^-1 d`` with ``M = [axis_u axis_v origin]``, and ``M^-1 d`` separates
        into a row term plus a column term, so the whole frame costs a few (H, W) additions.
        """
        M_inv = np.linalg.inv(np.stack([self.axis_u, self.axis_v, self.origin], axis=1)).astype(np.float32)
        q = [(M_inv[i, 0] * x + M_inv[i, 2])[None, :] + (M_inv[i, 1] * y)[:, None] for i in range(3)]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.float32(1.0) / q[2]
            a, b = q[0] * t, q[1] * t
        keep = (t > 0) & (a >= 0) & (a <= self.width) & (b >= 0) & (b <= self.height)
        return np.where(keep, t, np.float32(np.inf)).reshape(-1)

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


def rows_times(x: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``x @ M.T`` for x (N, 3), M (3, 3), as three broadcast multiply-adds (NumPy's matmul is slow for K = 3)."""
    M = np.asarray(M, dtype=x.dtype)
    return x[:, 0:1] * M[:, 0] + x[:, 1:2] * M[:, 1] + x[:, 2:3] * M[:, 2]


def rows_dot(x: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``x @ v`` for x (N, 3), v (3,)."""
    v = np.asarray(v, dtype=x.dtype)
    return x[:, 0] * v[0] + x[:, 1] * v[1] + x[:, 2] * v[2]


def mesh_scene(mesh: ObjectMesh) -> o3d.t.geometry.RaycastingScene:
    """An Open3D ray-casting scene of the mesh in its canonical frame, built once and cached on ``mesh.meta``.

    Building the BVH costs more than casting a frame's rays, so rays are moved into each object's frame
    instead of moving the mesh into the camera's.
    """
    scene = mesh.meta.get("_o3d_scene")
    if scene is None:
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(
            o3d.core.Tensor(mesh.vertices.astype(np.float32)), o3d.core.Tensor(mesh.faces.astype(np.uint32))
        )
        mesh.meta["_o3d_scene"] = scene
    return scene


def cast_in_object(obj: RenderObject, origins: np.ndarray, dirs: np.ndarray, threads: int = 0) -> dict:
    """Cast camera-frame rays (origins, dirs (N, 3)) against one object; returns Open3D's hit dict as NumPy.

    Rays map to the canonical frame by p -> R^T (p - t) / s, an affine map, so the ray parameter ``t_hit`` is the
    same in both frames (in units of the camera-frame direction's length).
    """
    R, t = obj.camera_T_object[:3, :3], obj.camera_T_object[:3, 3]
    inv = (R.T / obj.scale).astype(np.float32)
    rays = np.empty((len(origins), 6), dtype=np.float32)
    rays[:, :3] = rows_times(origins - t.astype(np.float32), inv)
    rays[:, 3:] = rows_times(dirs, inv)
    hit = mesh_scene(obj.mesh).cast_rays(o3d.core.Tensor(rays), nthreads=threads)
    return {k: v.numpy() for k, v in hit.items() if k in ("t_hit", "primitive_ids", "primitive_uvs")}


def mesh_extents(mesh: ObjectMesh) -> np.ndarray:
    """``mesh.extents`` (3,), read-only, cached on ``mesh.meta``: the property is a min/max over every vertex."""
    cached = mesh.meta.get("_extents")
    if cached is None:
        cached = np.array(mesh.extents, dtype=np.float64)
        cached.setflags(write=False)
        mesh.meta["_extents"] = cached
    return cached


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


def _sphere_bounds(c: np.ndarray, r: float, K: np.ndarray) -> tuple[float, float, float, float]:
    """Pixel bounds (u0, u1, v0, v1) of a sphere (centre c (3,), radius r, in front of the camera) in the image.

    Per image axis, the extreme rays are the tangents in the plane through that axis and z: for the x-z plane
    the tangent slopes are (x z +- r sqrt(x^2 + z^2 - r^2)) / (z^2 - r^2).
    """
    x, y, z = c
    out = []
    for lateral, f, centre in ((x, K[0, 0], K[0, 2]), (y, K[1, 1], K[1, 2])):
        d2 = lateral * lateral + z * z - r * r
        root = np.sqrt(max(d2, 0.0))
        denom = z * z - r * r
        lo = (lateral * z - r * root) / denom
        hi = (lateral * z + r * root) / denom
        out += [centre + f * lo, centre + f * hi]
    return out[0], out[1], out[2], out[3]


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
        dirs_flat = self._dirs.reshape(-1, 3)
        # Backdrops are planar: their depth is an exact ray-plane intersection, no ray casting needed.
        t_hit = np.full(H * W, np.inf, dtype=np.float32)
        geom_full = np.full(H * W, -1, dtype=np.int64)  # object k -> k, backdrop k -> len(objects) + k
        for k, backdrop in enumerate(backdrops):
            t = backdrop.ray_depth(self._dirs[0, :, 0], self._dirs[:, 0, 1])
            nearer = t < t_hit
            t_hit[nearer] = t[nearer]
            geom_full[nearer] = len(objects) + k
        # Objects: rays of the pixels inside each object's projected bounding sphere, cast in its own frame.
        prim = np.zeros(H * W, dtype=np.int64)
        uvs = np.zeros((H * W, 2), dtype=np.float32)
        for gid, obj in enumerate(objects):
            cand = self._sphere_pixels(obj)
            if len(cand) == 0:
                continue
            hit = cast_in_object(obj, np.zeros_like(dirs_flat[cand]), dirs_flat[cand], self.threads)
            front = hit["t_hit"] < t_hit[cand]  # inf (a miss) is never in front
            sel = cand[front]
            t_hit[sel] = hit["t_hit"][front]
            geom_full[sel] = gid
            prim[sel] = hit["primitive_ids"][front].astype(np.int64)
            uvs[sel] = hit["primitive_uvs"][front]
        valid = np.isfinite(t_hit)
        depth = np.where(valid, t_hit, 0.0).astype(np.float32)

        light = np.array(lighting.direction, dtype=np.float64)
        light /= np.linalg.norm(light)
        light32 = light.astype(np.float32)
        visibility = None
        if lighting.shadows:
            visibility = 1.0 - lighting.shadow_strength * (
                1.0 - self._shadow_visibility(depth, valid, light, objects)
            )

        color = np.zeros((H * W, 3), dtype=np.float32)
        instance = np.zeros(H * W, dtype=np.int32)
        nocs = np.zeros((H * W, 3), dtype=np.float32)
        visible: dict[int, int] = {}

        # Objects: exact per-pixel interpolation of canonical position, colour and smooth normal.
        obj_pix = np.flatnonzero(valid & (geom_full >= 0) & (geom_full < len(objects)))
        geom = geom_full[obj_pix]
        prim = prim[obj_pix]
        uvs = uvs[obj_pix]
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
            normal[sel] = rows_times(interpolate(b, vertex_normals(obj.mesh), tri), R)
            instance[obj_pix[sel]] = obj.instance_id
            nocs[obj_pix[sel]] = interpolate(b.astype(np.float64), obj.mesh.vertices, tri)
        if len(obj_pix):
            normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
            view = -self._dirs.reshape(-1, 3)[obj_pix] * self._inv_norm.reshape(-1, 1)[obj_pix]
            # Faces seen from behind (open rims, the inside of bowls) shade with the flipped normal.
            normal = np.where(np.sum(normal * view, axis=1, keepdims=True) < 0, -normal, normal)
            ndotl = np.clip(rows_dot(normal, light32), 0.0, None)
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

    def _sphere_pixels(self, obj: RenderObject) -> np.ndarray:
        """Sorted flat indices of the pixels whose rays can hit ``obj``: inside its projected bounding sphere's box."""
        K = self.intrinsics.K
        H, W = self.intrinsics.height, self.intrinsics.width
        c = obj.camera_T_object[:3, 3]
        r = 0.5 * obj.scale * float(np.linalg.norm(mesh_extents(obj.mesh))) * 1.01
        if c[2] - r <= 1e-3:  # the sphere reaches the camera plane: every pixel may see it
            return np.arange(H * W)
        u0, u1, v0, v1 = _sphere_bounds(c, r, K)
        u0, v0 = max(int(np.floor(u0)), 0), max(int(np.floor(v0)), 0)
        u1, v1 = min(int(np.ceil(u1)) + 1, W), min(int(np.ceil(v1)) + 1, H)
        if u0 >= u1 or v0 >= v1:
            return np.zeros(0, dtype=np.int64)
        return (np.arange(v0, v1)[:, None] * W + np.arange(u0, u1)[None, :]).reshape(-1)

    def _shadow_visibility(
        self, depth: np.ndarray, valid: np.ndarray, light: np.ndarray, objects: list[RenderObject]
    ) -> np.ndarray:
        """Per-pixel light visibility (H*W,) float32 in [0, 1] (1 = lit), from shadow rays on a half-resolution grid.

        Per object, only points whose ray towards the light passes its bounding sphere are cast against it
        (backdrops cast no shadows); the half-resolution result is upsampled bilinearly, softening shadow edges.
        """
        import cv2

        H, W = self.intrinsics.height, self.intrinsics.width
        sub = np.zeros((H, W), dtype=bool)
        sub[::2, ::2] = True
        cand = np.flatnonzero(valid & sub.reshape(-1))
        points = self._dirs.reshape(-1, 3)[cand] * depth[cand, None]
        light32 = light.astype(np.float32)
        occluded = np.zeros(len(cand), dtype=bool)
        for obj in objects:
            centre = obj.camera_T_object[:3, 3].astype(np.float32)
            radius = 0.5 * obj.scale * float(np.linalg.norm(mesh_extents(obj.mesh)))
            rel = centre - points
            along = rows_dot(rel, light32)
            near = np.flatnonzero(
                ~occluded & (along > -radius) & (np.einsum("nc,nc->n", rel, rel) - along**2 < radius**2)
            )
            if len(near):
                origins = points[near] + light32 * 3e-3
                hit = cast_in_object(obj, origins, np.broadcast_to(light32, origins.shape), self.threads)
                occluded[near[np.isfinite(hit["t_hit"])]] = True
        lit_grid = np.ones((H + 1) // 2 * ((W + 1) // 2), dtype=np.float32)
        v, u = np.divmod(cand[occluded], W)
        lit_grid[(v // 2) * ((W + 1) // 2) + u // 2] = 0.0
        grid = lit_grid.reshape((H + 1) // 2, (W + 1) // 2)
        full = cv2.resize(grid, ((W + 1) // 2 * 2, (H + 1) // 2 * 2), interpolation=cv2.INTER_LINEAR)[:H, :W]
        return full.reshape(-1)
