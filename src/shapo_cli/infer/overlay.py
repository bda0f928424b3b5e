"""Overlay image: every object's projected 3-D box, its axes and a label, drawn on the colour image."""

from __future__ import annotations

import cv2
import numpy as np

from shapo_cli.geometry.boxes import BOX_EDGES, box_corners
from shapo_cli.types import FramePoses, ObjectPose

#: Box colour per category (RGB).
CATEGORY_COLORS: dict[str, tuple[int, int, int]] = {
    "bottle": (230, 25, 75),
    "bowl": (60, 180, 75),
    "camera": (255, 225, 25),
    "can": (0, 130, 200),
    "laptop": (245, 130, 48),
    "mug": (145, 30, 180),
}
_AXIS_COLORS = ((255, 0, 0), (0, 255, 0), (0, 0, 255))  # x red, y green, z blue (RGB)
_NEAR = 1e-3  # metres: points closer to (or behind) the camera are not drawn


def box_corners_camera(obj: ObjectPose) -> np.ndarray:
    """The 8 corners (8, 3) of the object's metric 3-D box in the camera frame (``box_corners`` order)."""
    T = np.asarray(obj.camera_T_object, dtype=np.float64)
    return box_corners(obj.size) @ T[:3, :3].T + T[:3, 3]


def project_points(points: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points (N, 3) -> pixel coordinates (N, 2) and a mask of those in front of the camera."""
    z = points[:, 2]
    front = z > _NEAR
    zz = np.where(front, z, 1.0)
    uv = np.stack([K[0, 0] * points[:, 0] / zz + K[0, 2], K[1, 1] * points[:, 1] / zz + K[1, 2]], axis=1)
    return uv, front


def _overlaps(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> bool:
    return a[0] < b[0] + b[2] and b[0] < a[0] + a[2] and a[1] < b[1] + b[3] and b[1] < a[1] + a[3]


def place_labels(
    anchors: list[tuple[float, float]], sizes: list[tuple[int, int]], image_size: tuple[int, int]
) -> list[tuple[int, int, int, int]]:
    """Greedy label placement: ``(x, y, w, h)`` per label, inside the image and covering no earlier label.

    Each label of size ``(w, h)`` wants its bottom-left corner at its anchor (x, y) pixels (just above the
    object's box). Labels are placed in the order given; each takes the first of a list of candidate positions
    (its anchor, then steps of one label height up and down alternately, each also shifted left by half and a
    whole width) that overlaps no label placed before it. When none is free (a crowded image) it keeps the
    candidate that overlaps the fewest.
    """
    W, H = image_size
    placed: list[tuple[int, int, int, int]] = []
    for (ax, ay), (w, h) in zip(anchors, sizes):
        w, h = int(w), int(h)

        def clip(x: float, y: float, w: int = w, h: int = h) -> tuple[int, int, int, int]:
            return (int(np.clip(round(x), 0, max(W - w, 0))), int(np.clip(round(y), 0, max(H - h, 0))), w, h)

        offsets = [0]
        for k in range(1, H // max(h, 1) + 1):
            offsets += [-k * h, k * h]  # up first: the label stays above its object where it can
        candidates = [clip(ax + dx, ay - h + dy) for dy in offsets for dx in (0.0, -w / 2, -w)]
        best = candidates[0]
        best_hits = len(placed) + 1
        for r in candidates:
            hits = sum(_overlaps(r, p) for p in placed)
            if hits < best_hits:
                best, best_hits = r, hits
                if hits == 0:
                    break
        placed.append(best)
    return placed


def draw_overlay(color: np.ndarray, poses: FramePoses, mask: np.ndarray | None = None) -> np.ndarray:
    """(H, W, 3) uint8 RGB with boxes, axes and ``category score`` labels; ``mask`` (H, W) ids tints objects."""
    img = np.ascontiguousarray(color.copy())
    K = poses.intrinsics.K
    scale = max(1.0, img.shape[1] / 640.0)
    thick = max(1, int(round(2 * scale)))
    if mask is not None:
        tint = np.zeros_like(img)
        for obj in poses.objects:
            tint[mask == obj.instance_id] = CATEGORY_COLORS.get(obj.category, (255, 255, 255))
        m = mask > 0
        img[m] = (0.65 * img[m] + 0.35 * tint[m]).astype(np.uint8)
    labels: list[tuple[str, tuple[int, int, int], tuple[float, float]]] = []
    for obj in poses.objects:
        col = CATEGORY_COLORS.get(obj.category, (255, 255, 255))
        uv, front = project_points(box_corners_camera(obj), K)
        for i, j in BOX_EDGES:
            if front[i] and front[j]:
                p, q = (tuple(int(round(c)) for c in uv[k]) for k in (i, j))
                cv2.line(img, p, q, col, thick, cv2.LINE_AA)
        T = np.asarray(obj.camera_T_object, dtype=np.float64)
        length = 0.5 * float(np.min(obj.size))
        axes = np.vstack([T[:3, 3], T[:3, 3] + length * T[:3, :3].T])
        auv, afront = project_points(axes, K)
        if afront[0]:
            o = tuple(int(round(c)) for c in auv[0])
            for a in range(3):
                if afront[a + 1]:
                    e = tuple(int(round(c)) for c in auv[a + 1])
                    cv2.arrowedLine(img, o, e, _AXIS_COLORS[a], thick, cv2.LINE_AA, tipLength=0.15)
        if front.any():
            top = uv[front][np.argmin(uv[front][:, 1])]
            labels.append((f"{obj.instance_id}:{obj.category} {obj.score:.2f}", col, (top[0], top[1] - 4)))
    # Labels last, so that no box is drawn over one, and placed so that none covers another.
    font = 0.45 * scale
    metrics = [cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, font, 1) for text, _, _ in labels]
    sizes = [(w, h + base + base // 2) for (w, h), base in metrics]  # box: the text, its descent, a margin
    rects = place_labels([a for _, _, a in labels], sizes, (img.shape[1], img.shape[0]))
    for (text, col, _), ((_, h), base), (x, y, w, bh) in zip(labels, metrics, rects):
        cv2.rectangle(img, (x, y), (x + w, y + bh), col, -1)
        cv2.putText(img, text, (x, y + h + base), cv2.FONT_HERSHEY_SIMPLEX, font, (0, 0, 0), 1, cv2.LINE_AA)
    return img


__all__ = ["CATEGORY_COLORS", "box_corners_camera", "draw_overlay", "place_labels", "project_points"]
