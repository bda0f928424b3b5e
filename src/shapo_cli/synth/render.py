"""Headless CPU renderer: one Open3D ray cast per frame gives depth, instance ids, triangle ids and barycentrics.

Everything else is exact arithmetic on those: the NOCS map interpolates canonical vertices with the hit's
barycentrics (so it is exactly the canonical point under the pixel), colours interpolate vertex colours or UVs,
shading uses smoothly interpolated vertex normals (Open3D returns flat face normals only), and optional shadow
rays give cast shadows. Rays go through pixel centres at integer coordinates (u, v) with direction z = 1, so the
hit distance *is* the z-depth (Open3D's own pinhole helper would put centres at u + 0.5).

Per-pixel arithmetic is column-wise: x, y, z (or r, g, b) as separate (N,) arrays, never (N, 3) arrays
broadcast against 3-vectors, which NumPy runs several times slower per element; and the rays of a pinhole grid
are separable (``x[u]``, ``y[v]``), so the rays of an image window are a row term plus a column term.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import open3d as o3d

from shapo_cli.mesh import ObjectMesh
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

    def image(
        self, K: np.ndarray, width: int, height: int, window: tuple[int, int, int, int] | None = None
    ) -> np.ndarray:
        """The tiled texture as seen through camera K: (height, width, 3) uint8, defined wherever the plane is.

        ``window`` (v0, v1, u0, u1): only rows v0..v1-1 and columns u0..u1-1 of that image, (v1-v0, u1-u0, 3).
        """
        # pixel ~ K [axis_u axis_v origin] (a, b, 1): invert it, then scale metres to texture pixels.
        plane_to_pixel = K @ np.stack([self.axis_u, self.axis_v, self.origin], axis=1)
        th, tw = self.texture.shape[:2]
        metres_to_texel = np.array([[tw / self.tile, 0, -0.5], [0, th / self.tile, -0.5], [0, 0, 1]])
        pixel_to_texel = metres_to_texel @ np.linalg.inv(plane_to_pixel)
        if window is not None:
            v0, v1, u0, u1 = window
            pixel_to_texel = pixel_to_texel @ np.array([[1.0, 0.0, u0], [0.0, 1.0, v0], [0.0, 0.0, 1.0]])
            width, height = u1 - u0, v1 - v0
        return cv2.warpPerspective(
            np.ascontiguousarray(self.texture),
            pixel_to_texel,
            (width, height),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_WRAP,
        )


@dataclass(frozen=True)
class Lighting:
    """Directional light + ambient term, in the camera frame, and an optional shadowless fill light.

    direction: (3,) unit vector pointing *towards* the light; color: (3,) linear RGB multiplier; fill: the
    fill light's diffuse weight (0: none) from ``fill_direction`` (a second lamp, a window, a bounce).
    """

    direction: tuple[float, float, float] = (0.3, -0.8, -0.5)
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    ambient: float = 0.35
    diffuse: float = 0.75
    specular: float = 0.15
    shininess: float = 24.0
    shadows: bool = True
    shadow_strength: float = 0.6
    fill: float = 0.0
    fill_direction: tuple[float, float, float] = (0.0, -1.0, 0.0)


@dataclass(frozen=True)
class Material:
    """How an object's surface reflects (the wide library sets one per object in ``mesh.meta["material"]``).

    specular, shininess: the Blinn-Phong highlight's weight and exponent, in place of the light's own;
    metallic in [0, 1]: highlights take the surface colour and the diffuse part dims (polished metal);
    transparency in [0, 1]: the share of the colour that is the backdrop seen through the object, tinted by
    it and shifted by its normal (a look of glass or PET: no real refraction, and objects behind are not seen
    through). Objects without a material shade with the light's specular and shininess, as before.
    """

    specular: float
    shininess: float
    metallic: float = 0.0
    transparency: float = 0.0


def material_of(mesh: ObjectMesh) -> Material | None:
    """The ``Material`` in ``mesh.meta["material"]`` (a dict of its fields, plus a ``kind`` name), or None."""
    m = mesh.meta.get("material")
    if m is None:
        return None
    return Material(
        float(m["specular"]), float(m["shininess"]), float(m["metallic"]), float(m["transparency"])
    )


#: Highlight weight of the matte print (paper labels, caps) where ``meta["material_mask"]`` is 0.
PRINT_SPECULAR = 0.05
#: Pixels a fully transparent object shifts what is seen through it, per unit of its normal's image slope.
REFRACTION_SHIFT_PX = 6.0


@dataclass(eq=False)
class RenderOutput:
    """Per-pixel outputs, all (H, W[, C]).

    color: uint8 RGB; depth: float32 metres (0 where no surface); instance: int32 ids (0 = no object);
    nocs: float32 canonical coordinates in [-0.5, 0.5]^3 of the object under each pixel (0 elsewhere);
    visible_pixels: {instance_id: count}; pixels: {instance_id: its pixels' sorted flat (row-major) indices}.
    """

    color: np.ndarray
    depth: np.ndarray
    instance: np.ndarray
    nocs: np.ndarray
    visible_pixels: dict[int, int]
    pixels: dict[int, np.ndarray] | None = None


def _unit(v) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    return a / max(float(np.linalg.norm(a)), 1e-12)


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


Columns = tuple[np.ndarray, np.ndarray, np.ndarray]


@dataclass(frozen=True, eq=False)
class _ShadingTables:
    """A mesh's arrays for column-wise interpolation: one contiguous (V,) or (F,) array per component."""

    corners: Columns  # faces[:, k], (F,) int32
    position: Columns  # canonical x, y, z, (V,) float64: the NOCS map
    normal: Columns  # unit vertex normals in the canonical frame, (V,) float32
    albedo: Columns | None  # vertex colours r, g, b in [0, 1], (V,) float32; None: UV texture or none
    bounds: tuple[np.ndarray, np.ndarray]  # canonical bbox min, max (3,)


def _shading_tables(mesh: ObjectMesh) -> _ShadingTables:
    """The mesh's ``_ShadingTables``, built once and cached on ``mesh.meta``."""
    cached = mesh.meta.get("_shading_tables")
    if cached is None:
        v = np.asarray(mesh.vertices, dtype=np.float64)
        n = vertex_normals(mesh)
        albedo = None
        if mesh.vertex_colors is not None and (mesh.uv is None or mesh.texture is None):
            c = np.asarray(mesh.vertex_colors).astype(np.float32) / np.float32(255.0)
            albedo = tuple(np.ascontiguousarray(c[:, k]) for k in range(3))
        cached = _ShadingTables(
            corners=tuple(np.ascontiguousarray(mesh.faces[:, k], dtype=np.int32) for k in range(3)),
            position=tuple(np.ascontiguousarray(v[:, k]) for k in range(3)),
            normal=tuple(np.ascontiguousarray(n[:, k]) for k in range(3)),
            albedo=albedo,
            bounds=(v.min(axis=0), v.max(axis=0)),
        )
        mesh.meta["_shading_tables"] = cached
    return cached


def _object_frame(obj: RenderObject) -> tuple[np.ndarray, np.ndarray]:
    """(A (3, 3), b (3,)) float32 with canonical point = A p + b for a camera-frame point p.

    p -> R^T (p - t) / s is affine, so a ray's parameter ``t_hit`` is the same in both frames (in units of the
    camera-frame direction's length).
    """
    R, t = obj.camera_T_object[:3, :3], obj.camera_T_object[:3, 3]
    A = R.T / obj.scale
    return A.astype(np.float32), (-(A @ t)).astype(np.float32)


def _cast(obj: RenderObject, rays: np.ndarray, threads: int) -> dict[str, np.ndarray]:
    """Cast object-frame rays (..., 6) float32 against the object's mesh; Open3D's hits as flat NumPy arrays."""
    hit = mesh_scene(obj.mesh).cast_rays(o3d.core.Tensor(rays.reshape(-1, 6)), nthreads=threads)
    return {k: hit[k].numpy() for k in ("t_hit", "primitive_ids", "primitive_uvs")}


@dataclass(frozen=True, eq=False)
class _FrameBuffers:
    """Flat (H*W, ...) views of a frame's per-pixel buffers, read and written by the per-object passes."""

    prim: np.ndarray  # (H*W,) uint32 triangle id of the nearest hit
    bary1: np.ndarray  # (H*W,) float32 barycentric weight of the triangle's corner 1
    bary2: np.ndarray  # (H*W,) float32 weight of corner 2
    visibility: np.ndarray | None  # (H*W,) float32 light reaching the point; None without shadows
    color: np.ndarray  # (H*W, 3) uint8 RGB, written
    nocs: np.ndarray  # (H*W, 3) float32, written


class Renderer:
    """Renders frames of one camera; reuse it across frames to keep the ray grid.

    ``render(objects, backdrops, lighting)`` casts each object's rays against its mesh's cached BVH.
    """

    def __init__(self, intrinsics: Intrinsics, threads: int = 0):
        self.intrinsics = intrinsics
        self.threads = threads
        K = intrinsics.K
        W, H = intrinsics.width, intrinsics.height
        # The ray of pixel (u, v) is (x[u], y[v], 1).
        self._x = ((np.arange(W, dtype=np.float64) - K[0, 2]) / K[0, 0]).astype(np.float32)
        self._y = ((np.arange(H, dtype=np.float64) - K[1, 2]) / K[1, 1]).astype(np.float32)
        self._dx = np.ascontiguousarray(np.broadcast_to(self._x[None, :], (H, W))).reshape(-1)
        self._dy = np.ascontiguousarray(np.broadcast_to(self._y[:, None], (H, W))).reshape(-1)
        self._inv_norm = np.float32(1.0) / np.sqrt(
            self._dx * self._dx + self._dy * self._dy + np.float32(1.0)
        )

    def depth(self, objects: list[RenderObject], backdrops: list[Backdrop]) -> np.ndarray:
        """z-depth (H, W) float32 metres of the nearest surface (0 where none): the geometry pass of ``render``.

        What a second camera of the same intrinsics sees (a stereo pair's other imager, a projector): pass the
        objects and backdrops moved into that camera's frame.
        """
        t_hit, geom, *_ = self._nearest_surfaces(objects, backdrops)
        return np.where(geom >= 0, t_hit, np.float32(0.0))

    def _nearest_surfaces(
        self, objects: list[RenderObject], backdrops: list[Backdrop]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, list]:
        """Per pixel (H, W): hit distance, what was hit, triangle id, barycentrics; plus each object's window.

        What was hit: object k -> k, backdrop k -> len(objects) + k, nothing -> -1 (int16).
        """
        H, W = self.intrinsics.height, self.intrinsics.width
        n_obj = len(objects)
        t_hit = np.full((H, W), np.inf, dtype=np.float32)
        geom = np.full((H, W), -1, dtype=np.int16)
        # Backdrops are planar: their depth is an exact ray-plane intersection, no ray casting needed.
        for k, backdrop in enumerate(backdrops):
            t = backdrop.ray_depth(self._x, self._y).reshape(H, W)
            nearer = t < t_hit
            np.copyto(t_hit, t, where=nearer)
            geom[nearer] = n_obj + k
        # Objects: the rays of the image window that holds the projection of the object's bbox.
        prim = np.zeros((H, W), dtype=np.uint32)
        bary1 = np.zeros((H, W), dtype=np.float32)
        bary2 = np.zeros((H, W), dtype=np.float32)
        windows = [self._object_window(obj) for obj in objects]
        for gid, (obj, win) in enumerate(zip(objects, windows)):
            if win is None:
                continue
            v0, v1, u0, u1 = win
            hit = _cast(obj, self._window_rays(obj, win), self.threads)
            shape = (v1 - v0, u1 - u0)
            t_obj = hit["t_hit"].reshape(shape)
            front = t_obj < t_hit[v0:v1, u0:u1]  # inf (a miss) is never in front
            np.copyto(t_hit[v0:v1, u0:u1], t_obj, where=front)
            geom[v0:v1, u0:u1][front] = gid
            np.copyto(prim[v0:v1, u0:u1], hit["primitive_ids"].reshape(shape), where=front)
            np.copyto(bary1[v0:v1, u0:u1], hit["primitive_uvs"][:, 0].reshape(shape), where=front)
            np.copyto(bary2[v0:v1, u0:u1], hit["primitive_uvs"][:, 1].reshape(shape), where=front)
        return t_hit, geom, prim, bary1, bary2, windows

    def render(
        self,
        objects: list[RenderObject],
        backdrops: list[Backdrop],
        lighting: Lighting | None = None,
    ) -> RenderOutput:
        lighting = lighting or Lighting()
        H, W = self.intrinsics.height, self.intrinsics.width
        n_obj = len(objects)
        t_hit, geom, prim, bary1, bary2, windows = self._nearest_surfaces(objects, backdrops)
        depth = np.where(geom >= 0, t_hit, np.float32(0.0))

        light = np.array(lighting.direction, dtype=np.float64)
        light /= np.linalg.norm(light)
        visibility = None  # (H, W): 1 where lit, 1 - shadow_strength in shadow
        if lighting.shadows:
            strength = np.float32(lighting.shadow_strength)
            visibility = np.float32(1.0) - strength * (
                np.float32(1.0) - self._shadow_visibility(depth, light, objects)
            )

        color = np.zeros((H, W, 3), dtype=np.uint8)
        instance = np.zeros((H, W), dtype=np.int32)
        nocs = np.zeros((H, W, 3), dtype=np.float32)
        buffers = _FrameBuffers(
            prim.reshape(-1),
            bary1.reshape(-1),
            bary2.reshape(-1),
            None if visibility is None else visibility.reshape(-1),
            color.reshape(-1, 3),
            nocs.reshape(-1, 3),
        )
        visible: dict[int, int] = {}
        pixels: dict[int, np.ndarray] = {}
        # Objects: exact per-pixel interpolation of canonical position, colour and smooth normal.
        for gid, (obj, win) in enumerate(zip(objects, windows)):
            idx = np.zeros(0, dtype=np.intp)
            if win is not None:
                v0, v1, u0, u1 = win
                wv, wu = np.divmod(np.flatnonzero(geom[v0:v1, u0:u1] == gid), u1 - u0)
                idx = (wv + v0) * W + (wu + u0)
            visible[obj.instance_id] = len(idx)
            pixels[obj.instance_id] = idx
            if len(idx):
                instance.reshape(-1)[idx] = obj.instance_id
                self._shade_object(obj, idx, buffers, light, lighting, backdrops)

        # Backdrops: planar, so their texture is one homography warp (of the window where they show) and
        # their shading one normal.
        tint = [float(c) for c in lighting.color]
        for k, backdrop in enumerate(backdrops):
            region = geom == n_obj + k
            rows = np.flatnonzero(region.any(axis=1))
            if len(rows) == 0:
                continue
            cols = np.flatnonzero(region.any(axis=0))
            v0, v1, u0, u1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
            n = backdrop.normal
            if n @ backdrop.origin > 0:  # make the normal face the camera (at the origin)
                n = -n
            ndotl = max(float(n @ light), 0.0)
            texels = backdrop.image(self.intrinsics.K, W, H, (v0, v1, u0, u1))
            # colour = texel * tint * light, rounded and saturated to 0..255 by cv2.multiply.
            if visibility is None:
                lit = lighting.ambient + lighting.diffuse * ndotl
                if lighting.fill > 0:
                    lit += lighting.fill * max(float(n @ _unit(lighting.fill_direction)), 0.0)
                shaded = cv2.multiply(texels, (lit * tint[0], lit * tint[1], lit * tint[2], 0.0))
            else:
                lit = (
                    np.float32(lighting.ambient)
                    + np.float32(lighting.diffuse * ndotl) * visibility[v0:v1, u0:u1]
                )
                if lighting.fill > 0:
                    lit += np.float32(lighting.fill * max(float(n @ _unit(lighting.fill_direction)), 0.0))
                shaded = cv2.multiply(texels, cv2.merge([lit * np.float32(c) for c in tint]), dtype=cv2.CV_8U)
            np.copyto(color[v0:v1, u0:u1], shaded, where=region[v0:v1, u0:u1, None])
        return RenderOutput(color, depth, instance, nocs, visible, pixels)

    def _object_window(self, obj: RenderObject) -> tuple[int, int, int, int] | None:
        """Image window (v0, v1, u0, u1) holding every pixel whose ray can hit ``obj``; None when off-screen.

        The projection of the object's bbox is the hull of its 8 projected corners (when all lie in front of
        the camera), and a pixel, centred at integer coordinates, can see the object only inside that hull.
        """
        K = self.intrinsics.K
        H, W = self.intrinsics.height, self.intrinsics.width
        lo, hi = _shading_tables(obj.mesh).bounds
        corners = np.array(
            [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
        )
        cam = corners @ (obj.camera_T_object[:3, :3] * obj.scale).T + obj.camera_T_object[:3, 3]
        if cam[:, 2].min() <= 1e-3:  # the box reaches the camera plane: every pixel may see it
            return 0, H, 0, W
        u = K[0, 0] * cam[:, 0] / cam[:, 2] + K[0, 2]
        v = K[1, 1] * cam[:, 1] / cam[:, 2] + K[1, 2]
        u0, v0 = max(int(np.floor(u.min())) - 1, 0), max(int(np.floor(v.min())) - 1, 0)
        u1, v1 = min(int(np.ceil(u.max())) + 2, W), min(int(np.ceil(v.max())) + 2, H)
        if u0 >= u1 or v0 >= v1:
            return None
        return v0, v1, u0, u1

    def _window_rays(self, obj: RenderObject, win: tuple[int, int, int, int]) -> np.ndarray:
        """Object-frame rays (h, w, 6) float32 of an image window's pixels (camera rays from the origin)."""
        v0, v1, u0, u1 = win
        A, b = _object_frame(obj)
        rays = np.empty((v1 - v0, u1 - u0, 6), dtype=np.float32)
        x, y = self._x[u0:u1], self._y[v0:v1]
        for i in range(3):
            rays[:, :, i] = b[i]
            np.add((A[i, 0] * x)[None, :], (A[i, 1] * y + A[i, 2])[:, None], out=rays[:, :, 3 + i])
        return rays

    def _shade_object(
        self,
        obj: RenderObject,
        idx: np.ndarray,
        buf: _FrameBuffers,
        light: np.ndarray,
        lighting: Lighting,
        backdrops: list[Backdrop] = (),
    ) -> None:
        """Write the NOCS coordinates and shaded colour of one object's pixels (flat indices ``idx``) into ``buf``.

        An object with a ``Material`` shades with its highlight, metal and transparency (``backdrops``: what a
        transparent-looking object shows through).
        """
        tables = _shading_tables(obj.mesh)
        mat = material_of(obj.mesh)
        f = buf.prim[idx]
        b1, b2 = buf.bary1[idx], buf.bary2[idx]
        b0 = np.float32(1.0) - b1 - b2
        i0, i1, i2 = (corner[f] for corner in tables.corners)

        def lerp(values: np.ndarray, w0: np.ndarray, w1: np.ndarray, w2: np.ndarray) -> np.ndarray:
            return values[i0] * w0 + values[i1] * w1 + values[i2] * w2

        # NOCS: float64 interpolation of the canonical vertices, the point under the pixel.
        w64 = (b0.astype(np.float64), b1.astype(np.float64), b2.astype(np.float64))
        for k in range(3):
            buf.nocs[idx, k] = lerp(tables.position[k], *w64)
        # Smooth normal, rotated into the camera frame.
        m = [lerp(tables.normal[k], b0, b1, b2) for k in range(3)]
        R = obj.camera_T_object[:3, :3].astype(np.float32)
        n = [R[k, 0] * m[0] + R[k, 1] * m[1] + R[k, 2] * m[2] for k in range(3)]
        if tables.albedo is not None:
            albedo = [lerp(tables.albedo[k], b0, b1, b2) for k in range(3)]
        else:
            colors = obj.mesh.colors_at(f.astype(np.int64), np.stack([b0, b1, b2], axis=1))
            albedo = [colors[:, k] for k in range(3)]
        # Unit vector towards the camera.
        inv_norm = self._inv_norm[idx]
        view = (-self._dx[idx] * inv_norm, -self._dy[idx] * inv_norm, -inv_norm)
        # Normalize; faces seen from behind (open rims, the inside of bowls) shade with the flipped normal.
        length = np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
        scale = np.float32(1.0) / np.maximum(length, np.float32(1e-12))
        scale = np.where(n[0] * view[0] + n[1] * view[1] + n[2] * view[2] < 0, -scale, scale)
        n = [c * scale for c in n]
        lx, ly, lz = (np.float32(c) for c in light)
        ndotl = np.maximum(n[0] * lx + n[1] * ly + n[2] * lz, np.float32(0.0))
        half = (view[0] + lx, view[1] + ly, view[2] + lz)
        half_len = np.sqrt(half[0] * half[0] + half[1] * half[1] + half[2] * half[2])
        ndoth = (n[0] * half[0] + n[1] * half[1] + n[2] * half[2]) / np.maximum(half_len, np.float32(1e-12))
        shininess = lighting.shininess if mat is None else mat.shininess
        spec = np.maximum(ndoth, np.float32(0.0)) ** np.float32(shininess) * (ndotl > 0)
        vis = buf.visibility[idx] if buf.visibility is not None else np.float32(1.0)
        lit = np.float32(lighting.ambient) + np.float32(lighting.diffuse) * ndotl * vis
        if lighting.fill > 0:
            fx, fy, fz = (np.float32(c) for c in _unit(lighting.fill_direction))
            lit = lit + np.float32(lighting.fill) * np.maximum(
                n[0] * fx + n[1] * fy + n[2] * fz, np.float32(0)
            )
        highlight = np.float32(lighting.specular if mat is None else mat.specular) * spec * vis
        if mat is None:
            for k in range(3):
                value = albedo[k] * (lit * np.float32(lighting.color[k])) + highlight
                buf.color[idx, k] = (np.clip(value, 0.0, 1.0) * np.float32(255.0) + np.float32(0.5)).astype(
                    np.uint8
                )
            return
        metal, clear = np.float32(mat.metallic), np.float32(mat.transparency)
        mask = obj.mesh.meta.get("material_mask")
        if mask is not None:  # where the material shows (1) and where a matte print covers it (0)
            share = lerp(np.asarray(mask, dtype=np.float32), b0, b1, b2)
            metal, clear = metal * share, clear * share
            highlight = highlight * share + np.float32(PRINT_SPECULAR) * spec * vis * (
                np.float32(1.0) - share
            )
        behind = None
        if mat.transparency > 0 and backdrops:
            shift = np.float32(REFRACTION_SHIFT_PX) * clear
            behind = self._backdrop_behind(idx, n[0] * shift, n[1] * shift, backdrops, light, lighting)
        for k in range(3):
            tint = np.float32(lighting.color[k])
            value = albedo[k] * (lit * tint) * (np.float32(1.0) - np.float32(0.5) * metal)
            value = value + highlight * tint * (
                (np.float32(1.0) - metal) + metal * albedo[k] * np.float32(1.5)
            )
            if behind is not None:
                seen = behind[:, k] * (np.float32(0.3) + np.float32(0.7) * albedo[k])
                value = (np.float32(1.0) - clear) * value + clear * seen + highlight * clear
            buf.color[idx, k] = (np.clip(value, 0.0, 1.0) * np.float32(255.0) + np.float32(0.5)).astype(
                np.uint8
            )

    def _backdrop_behind(
        self,
        idx: np.ndarray,
        du: np.ndarray,
        dv: np.ndarray,
        backdrops: list[Backdrop],
        light: np.ndarray,
        lighting: Lighting,
    ) -> np.ndarray:
        """Shaded colour (N, 3) float32 in [0, 1] of the nearest backdrop at pixels ``idx`` shifted by (du, dv).

        What a transparent-looking object shows: the table or wall behind it (unshadowed), looked up a few
        pixels off along the surface normal's image direction, which bends straight lines as glass does.
        """
        H, W = self.intrinsics.height, self.intrinsics.width
        v, u = np.divmod(idx, W)
        u = np.clip(np.rint(u + du).astype(np.intp), 0, W - 1)
        v = np.clip(np.rint(v + dv).astype(np.intp), 0, H - 1)
        v0, v1, u0, u1 = int(v.min()), int(v.max()) + 1, int(u.min()), int(u.max()) + 1
        best = np.full((v1 - v0, u1 - u0), np.inf, dtype=np.float32)
        out = np.zeros((v1 - v0, u1 - u0, 3), dtype=np.float32)
        tint = np.asarray(lighting.color, dtype=np.float32)
        for backdrop in backdrops:
            t = backdrop.ray_depth(self._x[u0:u1], self._y[v0:v1]).reshape(best.shape)
            nearer = t < best
            if not nearer.any():
                continue
            nrm = backdrop.normal
            if nrm @ backdrop.origin > 0:
                nrm = -nrm
            lit = lighting.ambient + lighting.diffuse * max(float(nrm @ light), 0.0)
            if lighting.fill > 0:
                lit += lighting.fill * max(float(nrm @ _unit(lighting.fill_direction)), 0.0)
            texels = backdrop.image(self.intrinsics.K, W, H, (v0, v1, u0, u1)).astype(np.float32)
            out[nearer] = texels[nearer] * (np.float32(lit / 255.0) * tint)
            best = np.minimum(best, t)
        return out[v - v0, u - u0]

    def _shadow_visibility(
        self, depth: np.ndarray, light: np.ndarray, objects: list[RenderObject]
    ) -> np.ndarray:
        """Light visibility (H, W) float32 in [0, 1] (1 = lit), from shadow rays on a half-resolution grid.

        Per object, only points whose ray towards the light passes its bounding sphere are cast against it
        (backdrops cast no shadows); the half-resolution result is upsampled bilinearly, softening shadow edges.
        The sphere test uses coordinates of the light's frame: (a, b) across the light direction, s along it.
        """
        H, W = self.intrinsics.height, self.intrinsics.width
        z_grid = depth[::2, ::2]
        Hs, Ws = z_grid.shape
        cand = np.flatnonzero(z_grid > 0)
        z = z_grid.reshape(-1)[cand]
        gv, gu = np.divmod(cand, Ws)
        p = (self._x[::2][gu] * z, self._y[::2][gv] * z, z)  # camera-frame points of the grid
        e1 = np.cross(light, [1.0, 0.0, 0.0] if abs(light[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(light, e1)

        def coordinate(axis: np.ndarray) -> np.ndarray:
            ax, ay, az = (np.float32(c) for c in axis)
            return p[0] * ax + p[1] * ay + p[2] * az

        pa, pb, ps = coordinate(e1), coordinate(e2), coordinate(light)
        light32 = light.astype(np.float32)
        occluded = np.zeros(len(cand), dtype=bool)
        for obj in objects:
            centre = obj.camera_T_object[:3, 3]
            radius = 0.5 * obj.scale * float(np.linalg.norm(mesh_extents(obj.mesh)))
            da = pa - np.float32(centre @ e1)
            db = pb - np.float32(centre @ e2)
            near = (da * da + db * db < np.float32(radius * radius)) & (
                ps < np.float32(centre @ light + radius)
            )
            near = np.flatnonzero(near & ~occluded)
            if len(near) == 0:
                continue
            A, b = _object_frame(obj)
            b = b + A @ (light32 * np.float32(3e-3))  # origins nudged towards the light, off their surface
            d = A @ light32
            q = (p[0][near], p[1][near], p[2][near])
            rays = np.empty((len(near), 6), dtype=np.float32)
            for i in range(3):
                rays[:, i] = A[i, 0] * q[0] + A[i, 1] * q[1] + A[i, 2] * q[2] + b[i]
                rays[:, 3 + i] = d[i]
            hit = _cast(obj, rays, self.threads)
            occluded[near[np.isfinite(hit["t_hit"])]] = True
        lit_grid = np.ones((Hs, Ws), dtype=np.float32)
        lit_grid.reshape(-1)[cand[occluded]] = 0.0
        return cv2.resize(lit_grid, (Ws * 2, Hs * 2), interpolation=cv2.INTER_LINEAR)[:H, :W]
