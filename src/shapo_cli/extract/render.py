"""Turntable previews of a vertex-coloured mesh: ray-cast with Open3D (embree), Lambert-shaded, white background."""

from __future__ import annotations

import numpy as np


def render_turntable(
    vertices: np.ndarray,
    faces: np.ndarray,
    colors: np.ndarray,
    n_views: int = 8,
    size: int = 256,
    elevation_deg: float = 25.0,
    fov_deg: float = 35.0,
) -> list[np.ndarray]:
    """``n_views`` images (size, size, 3) uint8 of a canonical-frame mesh, the camera circling the y axis.

    vertices (V, 3), faces (F, 3), colors (V, 3) uint8. The camera looks at the origin from a distance that
    fits the unit-diagonal box; light comes from the camera.
    """
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.asarray(vertices, dtype=np.float32)),
        o3d.core.Tensor(np.asarray(faces, dtype=np.uint32)),
    )
    cols = np.asarray(colors, dtype=np.float32)[:, :3] / 255.0
    faces = np.asarray(faces, dtype=np.int64)
    dist = 0.5 / np.tan(np.radians(fov_deg) / 2) * 1.1
    el = np.radians(elevation_deg)
    images = []
    for k in range(n_views):
        az = 2 * np.pi * k / n_views
        eye = dist * np.array([np.cos(el) * np.sin(az), np.sin(el), np.cos(el) * np.cos(az)])
        rays = o3d.t.geometry.RaycastingScene.create_rays_pinhole(
            fov_deg=fov_deg, center=[0, 0, 0], eye=eye.tolist(), up=[0, 1, 0], width_px=size, height_px=size
        )
        hit = scene.cast_rays(rays)
        t = hit["t_hit"].numpy()
        ok = np.isfinite(t)
        img = np.ones((size, size, 3), dtype=np.float32)
        if ok.any():
            fid = hit["primitive_ids"].numpy()[ok].astype(np.int64)
            uv = hit["primitive_uvs"].numpy()[ok]
            bary = np.stack([1 - uv[:, 0] - uv[:, 1], uv[:, 0], uv[:, 1]], axis=1)
            rgb = np.einsum("nk,nkc->nc", bary, cols[faces[fid]])
            n = hit["primitive_normals"].numpy()[ok]
            d = rays.numpy()[ok][:, 3:]
            d = d / np.linalg.norm(d, axis=1, keepdims=True)
            shade = 0.35 + 0.65 * np.abs(np.einsum("nc,nc->n", n, d))
            img[ok] = rgb * shade[:, None]
        # Open3D's pinhole rays put the image origin at the bottom right: turn it upright (y up, x right).
        images.append((np.clip(img[::-1, ::-1], 0, 1) * 255).round().astype(np.uint8))
    return images


def contact_sheet(images: list[np.ndarray], columns: int = 4) -> np.ndarray:
    """Tile equally sized images (H, W, 3) into one image, row by row (missing tiles white)."""
    h, w = images[0].shape[:2]
    rows = -(-len(images) // columns)
    sheet = np.full((rows * h, columns * w, 3), 255, dtype=np.uint8)
    for i, img in enumerate(images):
        r, c = divmod(i, columns)
        sheet[r * h : (r + 1) * h, c * w : (c + 1) * w] = img
    return sheet


def render_view(
    meshes: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
    K: np.ndarray,
    width: int,
    height: int,
    view_T_camera: np.ndarray | None = None,
    points: np.ndarray | None = None,
    point_colors: np.ndarray | None = None,
    background: tuple[int, int, int] = (255, 255, 255),
) -> np.ndarray:
    """(height, width, 3) uint8 image of vertex-coloured meshes (and a point cloud) seen by a pinhole camera.

    ``meshes``: (vertices (V, 3) in the OpenCV camera frame, metres; faces (F, 3); colours (V, 3) uint8);
    ``K`` (3, 3); ``view_T_camera`` (4, 4) moves the viewpoint (identity: the capture's own camera);
    ``points`` (N, 3) camera frame with ``point_colors`` (N, 3) uint8 are splatted where no mesh is nearer.
    Lambert shading with light from the viewer.
    """
    import open3d as o3d

    T = np.eye(4) if view_T_camera is None else np.asarray(view_T_camera, dtype=np.float64)
    img = np.empty((height, width, 3), np.float32)
    img[:] = np.asarray(background, np.float32) / 255.0
    zbuf = np.full((height, width), np.inf, np.float32)
    scene = o3d.t.geometry.RaycastingScene()
    cols, faces_all = [], []
    for v, f, c in meshes:
        vv = np.asarray(v, np.float64) @ T[:3, :3].T + T[:3, 3]
        scene.add_triangles(o3d.core.Tensor(vv.astype(np.float32)), o3d.core.Tensor(np.asarray(f, np.uint32)))
        cols.append(np.asarray(c, np.float32)[:, :3] / 255.0)
        faces_all.append(np.asarray(f, np.int64))
    if meshes:
        rays = o3d.t.geometry.RaycastingScene.create_rays_pinhole(
            o3d.core.Tensor(np.asarray(K, np.float64)), o3d.core.Tensor(np.eye(4)), width, height
        )
        hit = scene.cast_rays(rays)
        t = hit["t_hit"].numpy()
        ok = np.isfinite(t)
        gid = hit["geometry_ids"].numpy()[ok].astype(np.int64)
        fid = hit["primitive_ids"].numpy()[ok].astype(np.int64)
        uv = hit["primitive_uvs"].numpy()[ok]
        bary = np.stack([1 - uv[:, 0] - uv[:, 1], uv[:, 0], uv[:, 1]], axis=1)
        rgb = np.zeros((len(fid), 3), np.float32)
        for g in np.unique(gid):
            sel = gid == g
            rgb[sel] = np.einsum("nk,nkc->nc", bary[sel], cols[g][faces_all[g][fid[sel]]])
        n = hit["primitive_normals"].numpy()[ok]
        d = rays.numpy()[ok][:, 3:]
        d = d / np.linalg.norm(d, axis=1, keepdims=True)
        shade = 0.35 + 0.65 * np.abs(np.einsum("nc,nc->n", n, d))
        img[ok] = rgb * shade[:, None]
        zbuf[ok] = t[ok] * rays.numpy()[ok][:, 5]  # hit = origin + t * direction: depth along z
    if points is not None and len(points):
        p = np.asarray(points, np.float64) @ T[:3, :3].T + T[:3, 3]
        front = p[:, 2] > 1e-3
        p, pc = p[front], np.asarray(point_colors, np.float32)[front] / 255.0
        u = np.round(K[0, 0] * p[:, 0] / p[:, 2] + K[0, 2]).astype(np.int64)
        v = np.round(K[1, 1] * p[:, 1] / p[:, 2] + K[1, 2]).astype(np.int64)
        inside = (u >= 0) & (u < width - 1) & (v >= 0) & (v < height - 1)
        u, v, z, pc = u[inside], v[inside], p[inside, 2].astype(np.float32), pc[inside]
        order = np.argsort(-z)  # far to near: nearer points overwrite
        for du in (0, 1):
            for dv in (0, 1):
                uu, vv = u[order] + du, v[order] + dv
                vis = z[order] < zbuf[vv, uu]
                img[vv[vis], uu[vis]] = pc[order][vis]
    return (np.clip(img, 0, 1) * 255).round().astype(np.uint8)


__all__ = ["contact_sheet", "render_turntable", "render_view"]
