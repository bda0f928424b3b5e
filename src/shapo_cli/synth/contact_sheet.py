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
