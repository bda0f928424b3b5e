"""Instance masks: COCO uncompressed RLE and instance-id PNGs, resolved from a pose JSON's ``MaskRef``.

RLE (COCO "uncompressed"): ``{"size": [H, W], "counts": [n0, n1, ...]}``, run lengths over the image in
column-major (Fortran) order, alternating background / foreground and starting with background (n0 may be 0).
Instance PNGs: 8-bit in the NOCS convention (255 and 0 = background, ids 1..254), or 16-bit ids with 0 = background.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from shapo_cli.errors import ShapoError
from shapo_cli.io.images import decode_image, read_raw
from shapo_cli.io.limits import check_pixels, read_named_file, resolve_named_file
from shapo_cli.io.nocs import decode_mask
from shapo_cli.types import MaskRef


def rle_decode(rle: Any, source: str = "rle") -> np.ndarray:
    """COCO uncompressed RLE -> (H, W) bool; ShapoError naming ``source`` and the field on malformed input."""
    if not isinstance(rle, dict):
        raise ShapoError(f"{source}: expected a mapping with 'size' and 'counts', got {type(rle).__name__}")
    size, counts = rle.get("size"), rle.get("counts")
    if (
        not isinstance(size, (list, tuple))
        or len(size) != 2
        or not all(isinstance(v, int) and v > 0 for v in size)
    ):
        raise ShapoError(f"{source}/size: expected [H, W] positive integers, got {size!r}")
    if isinstance(counts, str):
        raise ShapoError(
            f"{source}/counts: compressed (string) RLE is not supported; give a list of run lengths"
        )
    if not isinstance(counts, (list, tuple)) or not all(isinstance(v, int) and v >= 0 for v in counts):
        raise ShapoError(f"{source}/counts: expected a list of non-negative integer run lengths")
    h, w = size
    check_pixels(w, h, f"{source}/size")
    total = int(sum(counts))
    if total != h * w:
        raise ShapoError(f"{source}/counts: run lengths sum to {total}, expected H*W = {h * w}")
    values = np.zeros(len(counts), dtype=bool)
    values[1::2] = True
    flat = np.repeat(values, np.asarray(counts, dtype=np.int64))
    return flat.reshape(w, h).T.copy()


def rle_encode(mask: np.ndarray) -> dict[str, Any]:
    """(H, W) bool -> COCO uncompressed RLE (column-major runs, background first)."""
    m = np.asarray(mask, dtype=bool)
    if m.ndim != 2:
        raise ShapoError(f"mask: expected (H, W), got shape {m.shape}")
    flat = m.T.reshape(-1)
    change = np.flatnonzero(flat[1:] != flat[:-1]) + 1
    edges = np.concatenate([[0], change, [flat.size]])
    runs = np.diff(edges).tolist()
    if flat.size and flat[0]:
        runs = [0] + runs
    return {"size": [int(m.shape[0]), int(m.shape[1])], "counts": [int(r) for r in runs]}


def read_instance_mask(path: str | os.PathLike) -> np.ndarray:
    """Instance-id PNG -> (H, W) int32 ids, 0 = background (8-bit: NOCS convention; 16-bit: 0 = background)."""
    return _instance_ids(read_raw(path), str(path))


def _instance_ids(img: np.ndarray, source: str) -> np.ndarray:
    if img.dtype == np.uint16:
        if img.ndim == 3:
            img = img[:, :, 0]
        return img.astype(np.int32)
    return decode_mask(img, source)


def resolve_mask(
    ref: MaskRef | None,
    instance_id: int,
    base_dir: str | os.PathLike,
    frame_mask: np.ndarray | None,
    shape: tuple[int, int],
    source: str = "mask",
    cache: dict[str, np.ndarray] | None = None,
    allow_outside: bool | None = None,
) -> np.ndarray:
    """The object's (H, W) bool mask from its MaskRef.

    An RLE wins; otherwise id ``ref.id`` (default: ``instance_id``) in ``ref.file`` or, without a file, in the
    frame's own instance mask. ``ref.file`` is relative to ``base_dir`` (the pose JSON's folder) and must stay
    inside it after symlinks are resolved (unless ``allow_outside``, default ``io.limits.allow_outside_paths()``),
    be a regular file under the input size limit and an image under the pixel limit: any refusal is the one
    message of ``io.limits.named_file_refusal``. ShapoError naming ``source`` when nothing gives a mask or its
    size differs from ``shape`` (H, W).
    """
    if ref is not None and ref.rle is not None:
        m = rle_decode(ref.rle, f"{source}/rle")
    else:
        ids = frame_mask
        if ref is not None and ref.file is not None:
            where = f"{source}/file"
            path = resolve_named_file(ref.file, base_dir, where, allow_outside)
            key = str(path)
            if cache is not None and key in cache:
                ids = cache[key]
            else:
                data = read_named_file(ref.file, base_dir, where, allow_outside)
                ids = _instance_ids(decode_image(data, f"{where} {ref.file!r}"), f"{where} {ref.file!r}")
                if cache is not None:
                    cache[key] = ids
        if ids is None:
            raise ShapoError(
                f"{source}: no mask (no RLE, no mask file, and the frame has no instance mask); "
                "give mask.rle or mask.file"
            )
        mid = instance_id if ref is None or ref.id is None else int(ref.id)
        m = np.asarray(ids) == mid
    if m.shape != tuple(shape):
        raise ShapoError(
            f"{source}: mask is {m.shape[1]}x{m.shape[0]} but the frame is {shape[1]}x{shape[0]}"
        )
    return m


__all__ = ["read_instance_mask", "resolve_mask", "rle_decode", "rle_encode"]
