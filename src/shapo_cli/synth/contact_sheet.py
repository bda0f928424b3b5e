"""Contact sheet of a dataset: colour, depth, instance mask and NOCS map of its first frames, side by side."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from shapo_cli.io.images import write_color
from shapo_cli.io.nocs import list_frames, read_nocs_frame
from shapo_cli.types import RGBDFrame


def _depth_vis(depth: np.ndarray) -> np.ndarray:
    valid = depth > 0
    if not valid.any():
        return np.zeros((*depth.shape, 3), np.uint8)
    lo, hi = np.percentile(depth[valid], [1, 99])
    t = np.clip((depth - lo) / max(hi - lo, 1e-6), 0, 1)
    vis = cv2.applyColorMap((255 - t * 255).astype(np.uint8), cv2.COLORMAP_TURBO)[:, :, ::-1]
    vis[~valid] = 0
    return vis


def _mask_vis(mask: np.ndarray) -> np.ndarray:
    palette = np.random.default_rng(7).integers(60, 255, size=(256, 3)).astype(np.uint8)
    palette[0] = 0
    return palette[np.clip(mask, 0, 255)]


def frame_panels(frame: RGBDFrame) -> np.ndarray:
    """One row (H, 4W, 3) uint8: colour | depth | mask | NOCS map (canonical xyz + 0.5 as RGB)."""
    h, w = frame.depth.shape
    mask = frame.mask if frame.mask is not None else np.zeros((h, w), np.int32)
    nocs = frame.nocs if frame.nocs is not None else np.zeros((h, w, 3), np.float32)
    nocs_vis = np.where((mask > 0)[..., None], np.clip((nocs + 0.5) * 255, 0, 255), 0).astype(np.uint8)
    return np.hstack([frame.color, _depth_vis(frame.depth), _mask_vis(mask), nocs_vis])


def write_contact_sheet(
    root: str | Path, out: str | Path, max_frames: int = 6, thumb_width: int = 240
) -> None:
    """Write a PNG with one row per frame (the first ``max_frames`` frames of the dataset under ``root``)."""
    rows = []
    for prefix in list_frames(root)[:max_frames]:
        row = frame_panels(read_nocs_frame(prefix, root=root))
        scale = 4 * thumb_width / row.shape[1]
        row = cv2.resize(row, (4 * thumb_width, round(row.shape[0] * scale)), interpolation=cv2.INTER_AREA)
        cv2.putText(
            row,
            Path(prefix).relative_to(root).as_posix(),
            (6, 18),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.5,
            (255, 255, 255),
            1,
            cv2.LINE_AA,
        )
        rows.append(row)
    if rows:
        write_color(out, np.vstack(rows))


# ---------------------------------------------------------------------------------------- object sheets


def object_sheet(
    meshes: list, tile: int = 200, columns: int = 6, labels: list[str] | None = None
) -> np.ndarray:
    """A grid (rows*tile, columns*tile, 3) uint8 of objects, each alone on a table seen from 35 deg above.

    Each object is shown at its real size where it has one (``meta["size_m"]``, the wide library), else at a
    0.2 m diagonal, from a distance that fits the largest object of the sheet, with its material and a fixed
    key light plus fill, on a checker table that transparent-looking objects show through, so the sheet
    compares sizes and looks across a library.
    """
    from shapo_cli.geometry.rotations import look_at, rotation_about_y
    from shapo_cli.geometry.se3 import invert_rigid, make_transform
    from shapo_cli.synth.render import Backdrop, Lighting, Renderer, RenderObject, mesh_extents
    from shapo_cli.types import Intrinsics

    K = Intrinsics(tile * 1.2, tile * 1.2, (tile - 1) / 2, (tile - 1) / 2, tile, tile)
    renderer = Renderer(K)
    sizes = [float(m.meta.get("size_m", 0.2)) for m in meshes]
    distance = 1.9 * max(sizes)
    tallest = max(s * float(mesh_extents(m)[1]) for m, s in zip(meshes, sizes))
    elevation = np.radians(35.0)
    eye = np.array([0.0, np.sin(elevation), np.cos(elevation)]) * distance
    # a light checker table: transparent-looking objects show it through them
    check = (np.indices((8, 8)).sum(0) % 2).astype(np.uint8)
    grey = np.repeat((135 + 40 * check)[:, :, None], 3, axis=2).astype(np.uint8)
    rows, row = [], []
    for i, (mesh, size) in enumerate(zip(meshes, sizes)):
        height = size * mesh_extents(mesh)[1]
        target = np.array([0.0, 0.45 * tallest, 0.0])
        world_T_cam = make_transform(look_at(eye + target, target, np.array([0.0, 1.0, 0.0])), eye + target)
        cam_T_world = invert_rigid(world_T_cam)
        R, t = cam_T_world[:3, :3], cam_T_world[:3, 3]
        world_T_obj = make_transform(rotation_about_y(np.radians(-30.0)), np.array([0.0, height / 2, 0.0]))
        obj = RenderObject(mesh, 1, cam_T_world @ world_T_obj, size)
        table = Backdrop(R @ np.array([-10.0, 0.0, 10.0]) + t, R @ np.array([1.0, 0, 0]), R @ np.array([0, 0, -1.0]),
                         20.0, 20.0, grey, 0.8)  # fmt: skip
        light = Lighting(
            direction=tuple(R @ (np.array([0.4, 1.0, 0.6]) / np.linalg.norm([0.4, 1.0, 0.6]))),
            ambient=0.35,
            diffuse=0.7,
            shadows=True,
            shadow_strength=0.4,
            fill=0.25,
            fill_direction=tuple(R @ np.array([-0.7, 0.3, 0.64])),
        )
        img = renderer.render([obj], [table], light).color.copy()
        if labels:
            cv2.putText(
                img, labels[i], (4, tile - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.33, (255, 255, 255), 1, cv2.LINE_AA
            )
        row.append(img)
        if len(row) == columns:
            rows.append(np.hstack(row))
            row = []
    if row:
        row += [np.zeros_like(row[0])] * (columns - len(row))
        rows.append(np.hstack(row))
    return np.vstack(rows)


def write_object_sheet(
    out: str | Path, category: str, seeds, library: str = "classic", tile: int = 160, columns: int = 6
) -> None:
    """Write ``object_sheet`` of ``library``'s ``category`` instances ``seeds`` as a PNG, labelled by format."""
    from shapo_cli.synth.shapes import generate_object

    meshes = [generate_object(category, int(s), library) for s in seeds]
    labels = [str(m.meta.get("format", m.meta.get("style", m.name)))[:34] for m in meshes]
    write_color(out, object_sheet(meshes, tile, columns, labels))
