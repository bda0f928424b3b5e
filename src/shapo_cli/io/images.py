"""Image-file helpers for every reader/writer in ``io/``: PNG/JPG/EXR/NPY in and out, with one-line errors.

Files are decoded from bytes (``np.fromfile`` + ``cv2.imdecode``), so a missing file and a file that is not
an image get different messages, and non-ASCII paths work. Writes encode to bytes with fixed parameters
and go through ``io/atomic.py``: the same array always gives byte-identical files (for one OpenCV build).

OpenCV reads EXR only when ``OPENCV_IO_ENABLE_OPENEXR`` is set; it is set here, before ``cv2`` is first
imported by this module. If another module imported cv2 earlier, OpenCV still reads the variable lazily on
its first EXR decode, so setting it here is enough in practice.
"""

from __future__ import annotations

import io
import os

os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")

from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from shapo_cli.errors import ShapoError  # noqa: E402
from shapo_cli.io.atomic import write_bytes_atomic  # noqa: E402

#: zlib level 3 with the default filter: fixed, so that output bytes are reproducible.
PNG_PARAMS: tuple[int, ...] = (cv2.IMWRITE_PNG_COMPRESSION, 3)
JPG_PARAMS: tuple[int, ...] = (cv2.IMWRITE_JPEG_QUALITY, 95)
IMAGE_SUFFIXES: frozenset[str] = frozenset({".png", ".jpg", ".jpeg"})


def read_bytes(path: str | os.PathLike) -> bytes:
    """The file's bytes; ShapoError naming it when it is missing, a folder or unreadable."""
    path = Path(path)
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise ShapoError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ShapoError(f"{path}: is a folder, expected an image file") from None
    except OSError as exc:
        raise ShapoError(f"{path}: cannot read ({exc.strerror or exc})") from None


def read_raw(path: str | os.PathLike, flags: int = cv2.IMREAD_UNCHANGED) -> np.ndarray:
    """Decode an image exactly as stored (cv2 channel order BGR/BGRA, native bit depth)."""
    data = read_bytes(path)
    if not data:
        raise ShapoError(f"{path}: empty file")
    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), flags)
    if img is None:
        raise ShapoError(f"{path}: not a readable image (corrupt or unsupported format)")
    return img


def read_bgr(path: str | os.PathLike) -> np.ndarray:
    """Decode as cv2.imread(path) does by default: (H, W, 3) uint8 BGR (grey replicated, alpha dropped)."""
    return read_raw(path, cv2.IMREAD_COLOR)


def read_color(path: str | os.PathLike) -> np.ndarray:
    """Read a colour PNG/JPG as (H, W, 3) uint8 RGB (grey is replicated, alpha dropped, 16-bit reduced)."""
    img = read_raw(path)
    if img.dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    elif img.dtype != np.uint8:
        raise ShapoError(f"{path}: colour image has sample type {img.dtype}, expected 8-bit")
    if img.ndim == 2:
        return np.ascontiguousarray(np.repeat(img[:, :, None], 3, axis=2))
    if img.shape[2] == 1:
        return np.ascontiguousarray(np.repeat(img, 3, axis=2))
    return np.ascontiguousarray(img[:, :, 2::-1])  # BGR(A) -> RGB


def encode_image(img: np.ndarray, suffix: str = ".png") -> bytes:
    """Encode an array (cv2 channel order) to PNG/JPG/EXR bytes with fixed parameters."""
    suffix = suffix.lower()
    params: tuple[int, ...] = ()
    if suffix == ".png":
        params = PNG_PARAMS
    elif suffix in (".jpg", ".jpeg"):
        params = JPG_PARAMS
    ok, buf = cv2.imencode(suffix, np.ascontiguousarray(img), list(params))
    if not ok:
        raise ShapoError(f"cannot encode a {img.dtype} array of shape {img.shape} as {suffix}")
    return buf.tobytes()


def write_image(path: str | os.PathLike, img: np.ndarray) -> None:
    """Write an array already in cv2 channel order (BGR); the format follows the suffix. Atomic."""
    path = Path(path)
    write_bytes_atomic(path, encode_image(img, path.suffix))


def write_color(path: str | os.PathLike, rgb: np.ndarray) -> None:
    """Write an (H, W, 3) uint8 RGB image as PNG or JPG (by suffix). Atomic, deterministic."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ShapoError(f"{path}: colour must be (H, W, 3) uint8 RGB, got {rgb.dtype} {rgb.shape}")
    write_image(path, rgb[:, :, ::-1])


def read_npy(path: str | os.PathLike) -> np.ndarray:
    """Load a .npy array (no pickles)."""
    data = read_bytes(path)
    try:
        return np.load(io.BytesIO(data), allow_pickle=False)
    except ValueError as exc:
        raise ShapoError(f"{path}: not a readable .npy array ({exc})") from None


def write_npy(path: str | os.PathLike, array: np.ndarray) -> None:
    buf = io.BytesIO()
    np.save(buf, np.asarray(array), allow_pickle=False)
    write_bytes_atomic(path, buf.getvalue())


def read_exr(path: str | os.PathLike) -> np.ndarray:
    """Read an OpenEXR image as float32 (H, W) or (H, W, C) in cv2 channel order."""
    data = read_bytes(path)
    try:
        img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    except cv2.error as exc:
        raise ShapoError(
            f"{path}: OpenCV cannot decode EXR here ({str(exc).strip().splitlines()[-1]}); "
            "set OPENCV_IO_ENABLE_OPENEXR=1 or save the depth as .npy"
        ) from None
    if img is None:
        raise ShapoError(f"{path}: not a readable EXR image")
    return img.astype(np.float32, copy=False)


def write_exr(path: str | os.PathLike, array: np.ndarray) -> None:
    """Write a float32 (H, W) or (H, W, 3) array as EXR. Atomic."""
    write_image(path, np.asarray(array, dtype=np.float32))
