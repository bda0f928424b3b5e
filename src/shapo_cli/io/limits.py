"""Limits on what input files may cost, and safe opening of files that other files name.

Every reader in ``io/`` applies these before it spends memory or time on a file from elsewhere:

- images: the pixel count in the header (PNG IHDR, JPEG SOF, else Pillow's header parser), checked before any
  pixel is decoded, against ``max_image_pixels()`` (default 100 megapixels: well above 8K x 8K, far below a
  decompression bomb). ``SHAPO_MAX_IMAGE_PIXELS`` or ``shapo --max-image-pixels`` changes it;
- files: regular files only (no FIFOs, devices or folders), at most ``max_input_bytes()`` (default 1 GiB,
  ``SHAPO_MAX_INPUT_BYTES`` or ``shapo --max-input-bytes``);
- paths written inside an input file (a pose JSON's ``mask.file``, a mesh's MTL and textures): resolved against
  the naming file's folder and, after symlinks are resolved, kept inside it unless ``SHAPO_ALLOW_OUTSIDE_PATHS``
  is set (``shapo --allow-outside-paths``). Every refusal of such a path gives the same message, so that an
  input file cannot probe which paths exist or are readable.

The limits are environment variables so that worker processes started by ``spawn`` inherit them.
"""

from __future__ import annotations

import errno
import os
import stat
import struct
from pathlib import Path

from shapo_cli.errors import ShapoError

DEFAULT_MAX_IMAGE_PIXELS = 100_000_000
DEFAULT_MAX_INPUT_BYTES = 1 << 30
ENV_MAX_IMAGE_PIXELS = "SHAPO_MAX_IMAGE_PIXELS"
ENV_MAX_INPUT_BYTES = "SHAPO_MAX_INPUT_BYTES"
ENV_ALLOW_OUTSIDE_PATHS = "SHAPO_ALLOW_OUTSIDE_PATHS"


def _env_int(name: str, default: int) -> int:
    text = os.environ.get(name, "").strip()
    if not text:
        return default
    try:
        value = int(float(text))
    except ValueError:
        raise ShapoError(f"{name}={text!r}: expected a positive number") from None
    if value <= 0:
        raise ShapoError(f"{name}={text!r}: expected a positive number")
    return value


def max_image_pixels() -> int:
    """The largest width * height an image file may declare (``SHAPO_MAX_IMAGE_PIXELS``, default 100 M)."""
    return _env_int(ENV_MAX_IMAGE_PIXELS, DEFAULT_MAX_IMAGE_PIXELS)


def max_input_bytes() -> int:
    """The largest input file read into memory (``SHAPO_MAX_INPUT_BYTES``, default 1 GiB)."""
    return _env_int(ENV_MAX_INPUT_BYTES, DEFAULT_MAX_INPUT_BYTES)


def allow_outside_paths() -> bool:
    """True when paths named inside input files may point outside the naming file's folder."""
    return os.environ.get(ENV_ALLOW_OUTSIDE_PATHS, "").strip().lower() in ("1", "true", "yes", "on")


def check_pixels(width: int, height: int, source: str) -> None:
    """ShapoError naming ``source`` when a declared image size is empty or above ``max_image_pixels()``."""
    limit = max_image_pixels()
    if width <= 0 or height <= 0:
        raise ShapoError(f"{source}: image header declares an empty image ({width}x{height})")
    if width * height > limit:
        raise ShapoError(
            f"{source}: image header declares {width}x{height} pixels ({width * height / 1e6:.0f} megapixels), "
            f"more than the limit of {limit / 1e6:.0f} megapixels (a decompression bomb, or raise "
            f"{ENV_MAX_IMAGE_PIXELS} / shapo --max-image-pixels)"
        )


# ------------------------------------------------------------------------------------------ image headers

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
#: JPEG start-of-frame markers (baseline, progressive, lossless, arithmetic ...): not DHT C4, JPG C8, DAC CC.
_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    pos = 2
    while pos + 4 <= len(data):
        if data[pos] != 0xFF:
            return None
        marker = data[pos + 1]
        if marker == 0xFF:  # fill byte
            pos += 1
            continue
        if marker in (0x01, *range(0xD0, 0xD8)):  # markers without a length
            pos += 2
            continue
        (length,) = struct.unpack_from(">H", data, pos + 2)
        if marker in _JPEG_SOF:
            if pos + 9 > len(data):
                return None
            height, width = struct.unpack_from(">HH", data, pos + 5)
            return width, height
        pos += 2 + length
    return None


def header_size(data: bytes, source: str) -> tuple[int, int] | None:
    """(width, height) an encoded image declares, read from its header only; None when no header is found.

    PNG and JPEG are parsed here; other formats go to Pillow's header parser (it decodes no pixels).
    """
    if data.startswith(_PNG_MAGIC):
        if len(data) < 24 or data[12:16] != b"IHDR":
            return None
        width, height = struct.unpack_from(">II", data, 16)
        return int(width), int(height)
    if data.startswith(b"\xff\xd8"):
        return _jpeg_size(data)
    import io
    import warnings

    from PIL import Image

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(io.BytesIO(data)) as im:
                return int(im.width), int(im.height)
    except Image.DecompressionBombError:
        # Pillow refuses sizes above twice its own limit before telling them; treat that as over ours too
        raise ShapoError(
            f"{source}: image header declares more than {2 * (Image.MAX_IMAGE_PIXELS or 0) / 1e6:.0f} "
            "megapixels (a decompression bomb)"
        ) from None
    except Exception:  # not an image Pillow knows: the decoder gives the message
        return None


def check_image_header(data: bytes, source: str) -> None:
    """ShapoError when the encoded image ``data`` declares more pixels than allowed (before decoding it), or
    when no header tells its size (a format that neither this module nor Pillow knows is never decoded)."""
    size = header_size(data, source)
    if size is None:
        raise ShapoError(f"{source}: not a readable image (no PNG, JPEG or other header that tells its size)")
    check_pixels(size[0], size[1], source)


# ----------------------------------------------------------------------------------------------- files


def read_regular_file(path: str | os.PathLike, source: str | None = None, limit: int | None = None) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes (default ``max_input_bytes()``).

    Opened without blocking (a FIFO does not hang) and checked on the open descriptor: FIFOs, devices
    (``/dev/zero``), sockets and folders are refused, as is a file that grows past the limit while read.
    Raises ShapoError naming ``source`` (default: the path) with what is wrong.
    """
    name = source or str(path)
    limit = max_input_bytes() if limit is None else limit
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
    except FileNotFoundError:
        raise ShapoError(f"{name}: no such file") from None
    except IsADirectoryError:
        raise ShapoError(f"{name}: is a folder, expected a file") from None
    except OSError as exc:
        if exc.errno == errno.ENXIO:  # a FIFO or socket without a writer
            raise ShapoError(f"{name}: not a regular file") from None
        raise ShapoError(f"{name}: cannot read ({exc.strerror or exc})") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise ShapoError(f"{name}: is a folder, expected a file")
        if not stat.S_ISREG(st.st_mode):
            raise ShapoError(f"{name}: not a regular file (a FIFO, device or socket)")
        if st.st_size > limit:
            raise ShapoError(
                f"{name}: {st.st_size / 2**20:.0f} MiB, more than the input limit of {limit / 2**20:.0f} MiB "
                f"(raise {ENV_MAX_INPUT_BYTES} / shapo --max-input-bytes)"
            )
        chunks, total, want = [], 0, st.st_size + 1  # os.read allocates what it is asked for
        while True:
            asked = max(1, min(want, limit + 1 - total))
            chunk = os.read(fd, asked)
            want = 1 << 20
            chunks.append(chunk)
            total += len(chunk)
            if total > limit:
                raise ShapoError(f"{name}: grew past the input limit of {limit / 2**20:.0f} MiB while read")
            if len(chunk) < asked:  # end of file (a regular file returns less only there)
                break
        return b"".join(chunks)
    except OSError as exc:
        raise ShapoError(f"{name}: cannot read ({exc.strerror or exc})") from None
    finally:
        os.close(fd)


def named_file_refusal(source: str, name: str, base_dir: str | os.PathLike) -> ShapoError:
    """The one message for every refused path named inside an input file (no existence oracle)."""
    return ShapoError(
        f"{source}: cannot use {name!r}: it must name a readable regular file of at most "
        f"{max_input_bytes() / 2**20:.0f} MiB inside {base_dir} (shapo --allow-outside-paths lifts the folder rule)"
    )


def resolve_named_file(
    name: str, base_dir: str | os.PathLike, source: str, allow_outside: bool | None = None
) -> Path:
    """The real path of ``name`` (written inside a file in ``base_dir``), or the refusal ShapoError.

    Relative names are taken from ``base_dir``; the result, after resolving symlinks, must lie inside
    ``base_dir`` (also resolved) unless ``allow_outside`` (default: ``allow_outside_paths()``).
    """
    if allow_outside is None:
        allow_outside = allow_outside_paths()
    base = Path(base_dir)
    text = str(name).strip()
    if not text or "\0" in text:
        raise named_file_refusal(source, str(name), base)
    try:
        root = base.resolve()
        real = (base / text).resolve()
    except (OSError, RuntimeError, ValueError):  # symlink loops, unreadable folders
        raise named_file_refusal(source, str(name), base) from None
    if not allow_outside and not real.is_relative_to(root):
        raise named_file_refusal(source, str(name), base)
    return real


def read_named_file(
    name: str,
    base_dir: str | os.PathLike,
    source: str,
    allow_outside: bool | None = None,
    limit: int | None = None,
) -> bytes:
    """The bytes of a file named inside an input file (see ``resolve_named_file``; size as ``read_regular_file``).

    Missing, unreadable, outside, not regular, too large: all get ``named_file_refusal``'s one message.
    """
    real = resolve_named_file(name, base_dir, source, allow_outside)
    try:
        return read_regular_file(real, source, limit)
    except ShapoError:
        raise named_file_refusal(source, str(name), base_dir) from None


__all__ = [
    "DEFAULT_MAX_IMAGE_PIXELS",
    "DEFAULT_MAX_INPUT_BYTES",
    "allow_outside_paths",
    "check_image_header",
    "check_pixels",
    "header_size",
    "max_image_pixels",
    "max_input_bytes",
    "named_file_refusal",
    "read_named_file",
    "read_regular_file",
    "resolve_named_file",
]
