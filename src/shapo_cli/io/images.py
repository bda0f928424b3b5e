"""Image-file helpers for every reader/writer in ``io/``: PNG/JPG/EXR/NPY in and out, with one-line errors.

Files are read as bytes and decoded with ``cv2.imdecode``, so a missing file and a file that is not
an image get different messages, and non-ASCII paths work. Writes encode to bytes with fixed parameters
and go through ``io/atomic.py``: the same array always gives byte-identical files (for one OpenCV build).

EXR: OpenCV reads EXR only when built with OpenEXR and ``OPENCV_IO_ENABLE_OPENEXR`` is set before its first
EXR decode; the variable is set here, but this project's opencv-python-headless wheel has no OpenEXR at
all. So single-part scanline EXR (uncompressed, ZIPS, ZIP; half/float/uint channels) is decoded and
encoded here directly, checked against files written by the reference OpenEXR library; other EXR codecs
(PIZ, DWA, ...) are passed to OpenCV, which reads them only where it has OpenEXR.
"""

from __future__ import annotations

import io
import os
import struct
import zlib

os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")

from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from shapo_cli.errors import ShapoError  # noqa: E402
from shapo_cli.io.atomic import write_bytes_atomic  # noqa: E402
from shapo_cli.io.limits import check_image_header, check_pixels, header_size, read_regular_file  # noqa: E402

#: Fixed PNG settings, so that output bytes are reproducible (for one OpenCV build): zlib level 1 (the fastest;
#: colour PNGs dominate synth time) with libpng's SUB row filter only, instead of its per-row adaptive choice
#: among all five filters: half the encoding time of the default on synth's colour/depth/mask/NOCS images,
#: and the files come out about the same size. OpenCV before 4.11 has no filter option and keeps libpng's default.
_PNG_FILTER: tuple[int, ...] = (
    (cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_SUB) if hasattr(cv2, "IMWRITE_PNG_FILTER") else ()
)
PNG_PARAMS: tuple[int, ...] = (cv2.IMWRITE_PNG_COMPRESSION, 1, *_PNG_FILTER)
#: Colour photographs: run-length matching on top of the SUB filter is faster still, and smaller (~10%).
COLOR_PNG_PARAMS: tuple[int, ...] = (
    *PNG_PARAMS,
    cv2.IMWRITE_PNG_STRATEGY,
    cv2.IMWRITE_PNG_STRATEGY_RLE,
)
JPG_PARAMS: tuple[int, ...] = (cv2.IMWRITE_JPEG_QUALITY, 95)
IMAGE_SUFFIXES: frozenset[str] = frozenset({".png", ".jpg", ".jpeg"})


def read_text(path: str | os.PathLike, source: str | None = None) -> str:
    """The file's UTF-8 text; ShapoError naming it (or ``source``) when it is missing, unreadable, not a
    regular file or above the input size limit (``io/limits.py``)."""
    name = source or str(path)
    data = read_regular_file(path, name)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ShapoError(f"{name}: cannot read ({exc})") from None


def read_bytes(path: str | os.PathLike) -> bytes:
    """The file's bytes; ShapoError naming it when it is missing, a folder, not a regular file (a FIFO or
    device), unreadable or above the input size limit."""
    path = Path(path)
    try:
        return read_regular_file(path)
    except ShapoError as exc:
        if str(exc) == f"{path}: is a folder, expected a file":
            raise ShapoError(f"{path}: is a folder, expected an image file") from None
        raise


def decode_image(data: bytes, source: str, flags: int = cv2.IMREAD_UNCHANGED) -> np.ndarray:
    """Decode encoded image bytes (cv2 channel order, native bit depth) after checking the header's size.

    The pixel count the header declares is checked against ``io.limits.max_image_pixels()`` before any pixel
    is decoded, so a small file that would expand to gigabytes (a decompression bomb) costs nothing.
    """
    if not data:
        raise ShapoError(f"{source}: empty file")
    check_image_header(data, source)
    try:
        img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), flags)
    except cv2.error:
        img = None
    if img is None:
        raise ShapoError(f"{source}: not a readable image (corrupt or unsupported format)")
    return img


def read_raw(path: str | os.PathLike, flags: int = cv2.IMREAD_UNCHANGED) -> np.ndarray:
    """Decode an image exactly as stored (cv2 channel order BGR/BGRA, native bit depth)."""
    return decode_image(read_bytes(path), str(path), flags)


def read_bgr(path: str | os.PathLike) -> np.ndarray:
    """Decode as cv2.imread(path) does by default: (H, W, 3) uint8 BGR (grey replicated, alpha dropped)."""
    return read_raw(path, cv2.IMREAD_COLOR)


def image_size(path: str | os.PathLike) -> tuple[int, int]:
    """(width, height) of a PNG/JPG from its header, without decoding the pixels."""
    size = header_size(read_bytes(path), str(path))
    if size is None:
        raise ShapoError(f"{path}: not a readable image (no PNG/JPEG header)")
    return size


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


def encode_image(img: np.ndarray, suffix: str = ".png", png_params: tuple[int, ...] = PNG_PARAMS) -> bytes:
    """Encode an array (cv2 channel order) to PNG/JPG/EXR bytes with fixed parameters."""
    suffix = suffix.lower()
    params: tuple[int, ...] = ()
    if suffix == ".png":
        params = png_params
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
    path = Path(path)
    write_bytes_atomic(path, encode_image(rgb[:, :, ::-1], path.suffix, COLOR_PNG_PARAMS))


def read_npy(path: str | os.PathLike) -> np.ndarray:
    """Load a .npy array (no pickles); its header's shape is checked against the data and the pixel limit
    before anything is allocated."""
    data = read_bytes(path)
    buf = io.BytesIO(data)
    try:
        version = np.lib.format.read_magic(buf)
        if version == (1, 0):
            shape, _fortran, dtype = np.lib.format.read_array_header_1_0(buf)
        else:
            shape, _fortran, dtype = np.lib.format.read_array_header_2_0(buf)
    except (ValueError, TypeError, SyntaxError) as exc:
        raise ShapoError(f"{path}: not a readable .npy array ({exc})") from None
    count = int(np.prod(shape, dtype=object)) if shape else 1
    if dtype.hasobject or count * dtype.itemsize > len(data) - buf.tell():
        raise ShapoError(
            f"{path}: not a readable .npy array (its header declares {shape} {dtype}, more than the file holds)"
        )
    if len(shape) >= 2:
        check_pixels(int(shape[0]), int(shape[1]), str(path))
    try:
        return np.load(io.BytesIO(data), allow_pickle=False)
    except ValueError as exc:
        raise ShapoError(f"{path}: not a readable .npy array ({exc})") from None


def write_npy(path: str | os.PathLike, array: np.ndarray) -> None:
    buf = io.BytesIO()
    np.save(buf, np.asarray(array), allow_pickle=False)
    write_bytes_atomic(path, buf.getvalue())


# ------------------------------------------------------------------------------------------------ OpenEXR
# OpenCV's wheels may be built without OpenEXR (this project's is), so single-part scanline EXR files are
# decoded here directly (OpenEXR file layout: magic, version, attribute header, chunk offset table, chunks of
# scanlines with channels stored in name order). Uncompressed, ZIPS and ZIP chunks are handled - what depth
# exporters write by default; other codecs (PIZ, PXR24, B44, DWA) go to OpenCV if it can, else a clear error.

_EXR_MAGIC = 20000630
_EXR_TYPES = {0: np.dtype("<u4"), 1: np.dtype("<f2"), 2: np.dtype("<f4")}
_EXR_CODECS = {
    0: "NONE",
    1: "RLE",
    2: "ZIPS",
    3: "ZIP",
    4: "PIZ",
    5: "PXR24",
    6: "B44",
    7: "B44A",
    8: "DWAA",
    9: "DWAB",
}
_EXR_LINES_PER_CHUNK = {0: 1, 2: 1, 3: 16}


def _zip_unpredict(raw: bytes) -> bytes:
    """Undo OpenEXR's ZIP pre-filter: running sum of (byte - 128), then re-interleave the even/odd halves."""
    d = np.frombuffer(raw, dtype=np.uint8).astype(np.int64)
    t = ((np.cumsum(d - 128) + 128) & 0xFF).astype(np.uint8)
    out = np.empty_like(t)
    half = (len(t) + 1) // 2
    out[0::2] = t[:half]
    out[1::2] = t[half:]
    return out.tobytes()


def _zip_predict(raw: bytes) -> bytes:
    """OpenEXR's ZIP pre-filter: even bytes then odd bytes, then deltas + 128 (first byte kept)."""
    b = np.frombuffer(raw, dtype=np.uint8)
    t = np.concatenate([b[0::2], b[1::2]]).astype(np.int64)
    d = t.copy()
    d[1:] = (t[1:] - t[:-1] + 128) & 0xFF
    return d.astype(np.uint8).tobytes()


def _parse_exr_header(data: bytes, source: str) -> tuple[dict, int]:
    if len(data) < 8 or struct.unpack_from("<i", data, 0)[0] != _EXR_MAGIC:
        raise ShapoError(f"{source}: not an OpenEXR file")
    version = struct.unpack_from("<i", data, 4)[0]
    if version & 0x1200 or version & 0x800:  # tiled / multi-part / deep
        raise ShapoError(f"{source}: tiled, deep or multi-part EXR is not supported; save the depth as .npy")
    pos, attrs = 8, {}
    while True:
        end = data.index(b"\0", pos)
        name = data[pos:end].decode("latin-1")
        pos = end + 1
        if not name:
            break
        end = data.index(b"\0", pos)
        kind = data[pos:end].decode("latin-1")
        (size,) = struct.unpack_from("<i", data, end + 1)
        value = data[end + 5 : end + 5 + size]
        pos = end + 5 + size
        if kind == "chlist":
            chans, q = [], 0
            while value[q : q + 1] != b"\0":
                e = value.index(b"\0", q)
                cname = value[q:e].decode("latin-1")
                ptype, _linear, xs, ys = struct.unpack_from("<iB3xii", value, e + 1)
                chans.append((cname, ptype, xs, ys))
                q = e + 1 + 16
            attrs[name] = chans
        elif kind == "compression":
            attrs[name] = value[0]
        elif kind == "box2i":
            attrs[name] = struct.unpack("<4i", value)
        else:
            attrs[name] = value
    for key in ("channels", "compression", "dataWindow"):
        if key not in attrs:
            raise ShapoError(f"{source}: EXR header lacks the required '{key}' attribute")
    return attrs, pos


def _decode_exr(data: bytes, source: str) -> dict[str, np.ndarray]:
    attrs, pos = _parse_exr_header(data, source)
    codec = attrs["compression"]
    x0, y0, x1, y1 = attrs["dataWindow"]
    w, h = x1 - x0 + 1, y1 - y0 + 1
    check_pixels(w, h, source)
    chans = sorted(attrs["channels"], key=lambda c: c[0].encode("latin-1"))
    for cname, ptype, xs, ys in chans:
        if ptype not in _EXR_TYPES or (xs, ys) != (1, 1):
            raise ShapoError(f"{source}: EXR channel {cname!r} is subsampled or of an unknown pixel type")
    if codec not in _EXR_LINES_PER_CHUNK:
        raise _ExrCodecUnsupported(_EXR_CODECS.get(codec, str(codec)))
    lines = _EXR_LINES_PER_CHUNK[codec]
    n_chunks = (h + lines - 1) // lines
    offsets = struct.unpack_from(f"<{n_chunks}Q", data, pos)
    out = {c[0]: np.zeros((h, w), dtype=np.float32) for c in chans}
    line_bytes = sum(_EXR_TYPES[c[1]].itemsize for c in chans) * w
    for off in offsets:
        y, size = struct.unpack_from("<ii", data, off)
        payload = data[off + 8 : off + 8 + size]
        n = min(lines, y1 + 1 - y)
        expected = n * line_bytes
        if codec != 0 and size < expected:
            payload = _zip_unpredict(zlib.decompress(payload))
        if len(payload) != expected:
            raise ShapoError(f"{source}: EXR chunk at line {y} is truncated or corrupt")
        q = 0
        for row in range(n):
            for cname, ptype, _, _ in chans:
                dt = _EXR_TYPES[ptype]
                vals = np.frombuffer(payload, dtype=dt, count=w, offset=q)
                out[cname][y - y0 + row] = vals.astype(np.float32)
                q += dt.itemsize * w
    return out


class _ExrCodecUnsupported(Exception):
    pass


def read_exr(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read an OpenEXR image: channel name -> (H, W) float32 (OpenCV's decode names them B, G, R / Y)."""
    data = read_bytes(path)
    try:
        return _decode_exr(data, str(path))
    except _ExrCodecUnsupported as exc:
        codec = str(exc)
    except (struct.error, zlib.error, IndexError, ValueError, OverflowError):
        raise ShapoError(f"{path}: EXR file is truncated or corrupt") from None
    img = None
    try:
        img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    except cv2.error:
        pass
    if img is None:
        raise ShapoError(
            f"{path}: EXR compression {codec} is not supported here; re-save with ZIP or no compression, or as .npy"
        )
    img = img.astype(np.float32, copy=False)
    if img.ndim == 2:
        return {"Y": img}
    return {name: img[:, :, i] for i, name in enumerate("BGRA"[: img.shape[2]])}


def write_exr(
    path: str | os.PathLike, channels: np.ndarray | dict[str, np.ndarray], compress: bool = True
) -> None:
    """Write float32 channels as a scanline EXR (ZIP or no compression). A bare (H, W) array is channel ``Y``.

    Atomic and deterministic (fixed zlib level).
    """
    if not isinstance(channels, dict):
        channels = {"Y": np.asarray(channels)}
    chans = {
        k: np.asarray(v, dtype="<f4") for k, v in sorted(channels.items(), key=lambda kv: kv[0].encode())
    }
    shapes = {v.shape for v in chans.values()}
    if len(shapes) != 1 or len(next(iter(shapes))) != 2:
        raise ShapoError(f"{path}: EXR channels must be (H, W) arrays of one size, got {sorted(shapes)}")
    h, w = next(iter(shapes))
    codec = 3 if compress else 0

    def attr(name: str, kind: str, value: bytes) -> bytes:
        return name.encode() + b"\0" + kind.encode() + b"\0" + struct.pack("<i", len(value)) + value

    chlist = b"".join(k.encode() + b"\0" + struct.pack("<iB3xii", 2, 0, 1, 1) for k in chans) + b"\0"
    box = struct.pack("<4i", 0, 0, w - 1, h - 1)
    header = (
        struct.pack("<ii", _EXR_MAGIC, 2)
        + attr("channels", "chlist", chlist)
        + attr("compression", "compression", bytes([codec]))
        + attr("dataWindow", "box2i", box)
        + attr("displayWindow", "box2i", box)
        + attr("lineOrder", "lineOrder", b"\0")
        + attr("pixelAspectRatio", "float", struct.pack("<f", 1.0))
        + attr("screenWindowCenter", "v2f", struct.pack("<ff", 0.0, 0.0))
        + attr("screenWindowWidth", "float", struct.pack("<f", 1.0))
        + b"\0"
    )
    lines = _EXR_LINES_PER_CHUNK[codec]
    chunks = []
    for y in range(0, h, lines):
        raw = b"".join(v[row].tobytes() for row in range(y, min(y + lines, h)) for v in chans.values())
        if codec:
            packed = zlib.compress(_zip_predict(raw), 6)
            if len(packed) < len(raw):
                raw = packed
        chunks.append(struct.pack("<ii", y, len(raw)) + raw)
    table_end = len(header) + 8 * len(chunks)
    offsets, pos = [], table_end
    for c in chunks:
        offsets.append(pos)
        pos += len(c)
    write_bytes_atomic(path, header + struct.pack(f"<{len(chunks)}Q", *offsets) + b"".join(chunks))
