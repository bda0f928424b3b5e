"""Read and write frames in the NOCS dataset layout (CAMERA25 / REAL275), byte-compatible with the authors' loader.

A frame is five files sharing a prefix, e.g. ``CAMERA/val/00000/0003``: ``0003_color.png``, ``0003_depth.png``,
``0003_mask.png``, ``0003_coord.png``, ``0003_meta.txt``; our synthetic folders add ``0003_poses.json`` (the
project's pose JSON, ground truth; see io/poses.py).

Encodings on disk, established by reading the NOCS authors' loaders (``hughw19/NOCS_CVPR2019`` ``dataset.py``:
``NOCSDataset.load_image``, ``load_depth``, ``load_mask``, ``process_data``, ``load_camera_scenes``,
``load_objs``; and ``mentian/object-deformnet`` ``lib/utils.py: load_depth`` and
``preprocess/pose_data.py: process_data``). Channel indices below are in cv2's BGR order:

- colour ``_color.png``: 8-bit, 3 channels; read with ``cv2.imread(p)[:, :, :3][:, :, ::-1]`` -> RGB.
- depth ``_depth.png``, millimetres. REAL: one channel uint16 mm. CAMERA: 3-channel 8-bit where
  ``depth_mm = img[:, :, 1] * 256 + img[:, :, 2]`` (high byte in G, low byte in R; B unused, written 0).
  object-deformnet also maps the CAMERA renderer's "no depth" value 32001 to 0; we do the same on read and
  always write 0 for "no measurement" (which both loaders read as 0).
- mask ``_mask.png``: read with ``cv2.imread(p)[:, :, 2]`` (R channel; a grey PNG reads the same through
  cv2's colour conversion); 255 = background, other values = instance ids, one-indexed, matching the first
  field of the meta lines. We write 3 equal channels, so every channel and every read mode gives the id.
- coord ``_coord.png``: 8-bit, 3 channels; the loader reads ``cv2.imread(p)[:, :, :3][:, :, (2, 1, 0)]``
  (-> R, G, B), divides by 255, then flips z: ``c[:, :, 2] = 1 - c[:, :, 2]``; its aligners then use
  ``c - 0.5`` as the canonical point. So R = x + 0.5, G = y + 0.5, B = 1 - (z + 0.5) = 0.5 - z, each
  times 255. Background pixels are written (0, 0, 0); the loader multiplies by the instance mask anyway.
- meta ``_meta.txt``: one line per instance, fields separated by one space, each line ending in ``\\n``
  (``load_objs`` strips the last character of each line). REAL: ``inst_id class_id model_id`` (3 fields);
  CAMERA: ``inst_id class_id synset_id model_id`` (4 fields; the model lives at
  ``obj_models/<subset>/<synset_id>/<model_id>/model.obj``). ``class_id`` 0 marks a distractor object.
  ``process_data`` looks up an instance's scale by ``inst_id - 1`` as a line index, so line k must be
  instance k + 1: we write rows sorted and require ids 1..N.

In memory (``RGBDFrame``): colour RGB uint8; depth float32 metres (0 = none); mask int32 with 0 =
background (disk 255 <-> memory 0; ids 1..254 as on disk); ``nocs`` float32 (H, W, 3) canonical object
coordinates in [-0.5, 0.5] - the frame of ``ObjectMesh`` (centred on the tight bbox, y up, diagonal 1) - and
0 where the mask is background. ``nocs_to_unit`` / ``unit_to_nocs`` convert to/from the loader's
[0, 1] form (canonical + 0.5, after its z flip).
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from shapo_cli.errors import ShapoError
from shapo_cli.io.atomic import write_bytes_atomic
from shapo_cli.io.images import COLOR_PNG_PARAMS, encode_image, read_bgr, read_color, read_raw, read_text
from shapo_cli.io.poses import read_poses, write_poses
from shapo_cli.types import (
    CAMERA25_INTRINSICS,
    REAL275_INTRINSICS,
    FramePoses,
    Intrinsics,
    MetaRow,
    RGBDFrame,
)

__all__ = [
    "MetaRow",
    "write_nocs_frame",
    "read_nocs_frame",
    "list_frames",
    "frame_id_of",
    "poses_path",
    "frame_paths",
    "encode_depth",
    "decode_depth",
    "encode_coord",
    "decode_coord",
    "encode_mask",
    "decode_mask",
    "format_meta",
    "parse_meta",
    "read_meta",
    "nocs_to_unit",
    "unit_to_nocs",
]

COLOR_SUFFIX = "_color.png"
DEPTH_SUFFIX = "_depth.png"
MASK_SUFFIX = "_mask.png"
COORD_SUFFIX = "_coord.png"
META_SUFFIX = "_meta.txt"
POSES_SUFFIX = "_poses.json"
#: Mask PNG value of background pixels.
MASK_BACKGROUND = 255
#: CAMERA renderer's "no depth" value (mm) in the 3-channel encoding; read as 0.
CAMERA_NO_DEPTH_MM = 32001
DEPTH_ENCODINGS = ("real", "camera")
MAX_CLASS_ID = 6


def frame_paths(prefix: str | os.PathLike) -> dict[str, Path]:
    """The frame's files by role: color, depth, mask, coord, meta, poses."""
    p = str(prefix)
    return {
        "color": Path(p + COLOR_SUFFIX),
        "depth": Path(p + DEPTH_SUFFIX),
        "mask": Path(p + MASK_SUFFIX),
        "coord": Path(p + COORD_SUFFIX),
        "meta": Path(p + META_SUFFIX),
        "poses": Path(p + POSES_SUFFIX),
    }


def poses_path(prefix: str | os.PathLike) -> Path:
    """``PREFIX_poses.json``: the frame's ground-truth pose JSON (our synthetic folders)."""
    return Path(str(prefix) + POSES_SUFFIX)


# ---------------------------------------------------------------------------------------------- depth


def encode_depth(depth_m: np.ndarray, encoding: str = "real", source: str = "depth") -> np.ndarray:
    """Depth (H, W) metres -> the array to store: uint16 mm (real) or (H, W, 3) uint8 BGR (camera).

    Non-finite values are "no measurement" and become 0, like 0 itself. Negative depth is an error.
    """
    if encoding not in DEPTH_ENCODINGS:
        raise ShapoError(f"{source}: unknown depth encoding {encoding!r}; expected one of {DEPTH_ENCODINGS}")
    d = np.asarray(depth_m, dtype=np.float64)
    if d.ndim != 2:
        raise ShapoError(f"{source}: depth must be (H, W) metres, got shape {d.shape}")
    if not np.isfinite(d).all():
        d = np.where(np.isfinite(d), d, 0.0)
    if d.min(initial=0.0) < 0:
        raise ShapoError(f"{source}: negative depth ({d.min():.3f} m)")
    limit = 65535 if encoding == "real" else CAMERA_NO_DEPTH_MM - 1
    if np.rint(d.max(initial=0.0) * 1000.0) > limit:  # rint is monotonic: the largest value decides
        raise ShapoError(
            f"{source}: depth {d.max():.3f} m exceeds the {encoding} encoding's range ({limit / 1000:.3f} m)"
        )
    mm = np.rint(d * 1000.0).astype(np.uint16)
    if encoding == "real":
        return mm
    out = np.zeros(mm.shape + (3,), dtype=np.uint8)
    out[:, :, 1] = mm >> 8  # G: high byte
    out[:, :, 2] = mm & 0xFF  # R: low byte
    return out


def decode_depth(img: np.ndarray, encoding: str = "auto", source: str = "depth") -> np.ndarray:
    """Stored depth (as cv2 decodes it, IMREAD_UNCHANGED) -> (H, W) float32 metres.

    ``auto`` picks CAMERA for 3/4-channel 8-bit images and REAL for one-channel uint16.
    """
    if encoding == "auto":
        if img.ndim == 3 and img.shape[2] >= 3:
            encoding = "camera"
        elif img.ndim == 2 or img.shape[2] == 1:
            encoding = "real"
        else:
            raise ShapoError(f"{source}: depth image with {img.shape[2]} channels is neither REAL nor CAMERA")
    if encoding == "camera":
        if img.ndim != 3 or img.shape[2] < 3 or img.dtype != np.uint8:
            raise ShapoError(
                f"{source}: CAMERA depth must be 3-channel 8-bit, got {img.dtype} shape {img.shape}"
            )
        mm = img[:, :, 1].astype(np.uint32) * 256 + img[:, :, 2].astype(np.uint32)
        mm[mm == CAMERA_NO_DEPTH_MM] = 0
    elif encoding == "real":
        if img.ndim == 3:
            img = img[:, :, 0]
        if img.dtype != np.uint16:
            raise ShapoError(f"{source}: REAL depth must be 16-bit (millimetres), got {img.dtype}")
        mm = img
    else:
        raise ShapoError(f"{source}: unknown depth encoding {encoding!r}; expected auto, real or camera")
    return (mm.astype(np.float32) / np.float32(1000.0)).astype(np.float32)


# ------------------------------------------------------------------------------------------ mask / coord


def encode_mask(mask: np.ndarray, source: str = "mask") -> np.ndarray:
    """(H, W) int instance ids, 0 = background -> (H, W, 3) uint8 with background 255, ids 1..254."""
    m = np.asarray(mask)
    if m.ndim != 2 or not np.issubdtype(m.dtype, np.integer):
        raise ShapoError(f"{source}: mask must be (H, W) integer instance ids, got {m.dtype} shape {m.shape}")
    if m.size and (m.min() < 0 or m.max() >= MASK_BACKGROUND):
        raise ShapoError(
            f"{source}: instance ids must be in 1..{MASK_BACKGROUND - 1} (0 = background), "
            f"got {m.min()}..{m.max()}"
        )
    disk = np.where(m == 0, MASK_BACKGROUND, m).astype(np.uint8)
    return cv2.merge([disk, disk, disk]) if disk.size else np.repeat(disk[:, :, None], 3, axis=2)


def decode_mask(img: np.ndarray, source: str = "mask") -> np.ndarray:
    """Stored mask (cv2 IMREAD_UNCHANGED) -> (H, W) int32 ids with 0 = background (disk 255).

    A disk value 0 is not an instance id (ids are one-indexed); it also reads as background, which is what
    the NOCS loader makes of it (an id with no meta line is skipped).
    """
    if img.ndim == 3:
        img = img[:, :, 2] if img.shape[2] >= 3 else img[:, :, 0]
    if img.dtype != np.uint8:
        raise ShapoError(f"{source}: mask must be 8-bit, got {img.dtype}")
    m = img.astype(np.int32)
    m[m == MASK_BACKGROUND] = 0
    return m


def nocs_to_unit(nocs: np.ndarray) -> np.ndarray:
    """Canonical coordinates in [-0.5, 0.5] -> the NOCS loader's [0, 1] form (after its z flip): nocs + 0.5."""
    return np.asarray(nocs, dtype=np.float32) + np.float32(0.5)


def unit_to_nocs(unit: np.ndarray) -> np.ndarray:
    """Inverse of ``nocs_to_unit``."""
    return np.asarray(unit, dtype=np.float32) - np.float32(0.5)


#: Affine map (3, 4) from canonical (x, y, z) to the coord PNG's 8-bit levels in cv2 order (B, G, R).
_COORD_TO_LEVELS = np.array([[0, 0, -255, 127.5], [0, 255, 0, 127.5], [255, 0, 0, 127.5]], dtype=np.float32)


def encode_coord(nocs: np.ndarray, mask: np.ndarray, source: str = "coord") -> np.ndarray:
    """(H, W, 3) canonical coords + (H, W) mask -> (H, W, 3) uint8 in cv2 order: B = 0.5 - z, G = y + .5, R = x + .5.

    Values are clipped to [-0.5, 0.5]; background (mask 0) is written (0, 0, 0).
    """
    c = np.asarray(nocs, dtype=np.float32)
    if c.ndim != 3 or c.shape[2] != 3 or c.shape[:2] != np.shape(mask):
        raise ShapoError(f"{source}: nocs must be (H, W, 3) matching the mask, got {c.shape}")
    fg = np.asarray(mask) != 0
    if not np.isfinite(c).all():
        if not np.all(np.isfinite(c[fg])):
            raise ShapoError(f"{source}: nocs has non-finite values inside the mask")
        c = np.where(np.isfinite(c), c, np.float32(0.0))  # background NaN/inf: written 0 like all background
    if c.size == 0:
        return np.zeros(c.shape, dtype=np.uint8)
    # Whole-frame arithmetic in OpenCV (cheaper than gathering the mask's pixels): one affine map per pixel to
    # the three 8-bit levels in cv2 order (B = 127.5 - 255 z, G = 127.5 + 255 y, R = 127.5 + 255 x), clipped,
    # rounded to nearest; then the background is zeroed. (Rounding happens once, after the affine map, so a
    # level can differ by one from rounding (c + 0.5) * 255 where float32 puts the two on either side of .5.)
    q = cv2.transform(np.ascontiguousarray(c), _COORD_TO_LEVELS)
    np.clip(q, 0.0, 255.0, out=q)
    out = cv2.convertScaleAbs(q)  # q >= 0, so this only rounds and converts to uint8
    return cv2.bitwise_and(out, out, mask=fg.astype(np.uint8))


def decode_coord(img: np.ndarray, mask: np.ndarray | None = None, source: str = "coord") -> np.ndarray:
    """Stored coord map (cv2 BGR) -> (H, W, 3) float32 canonical coords; 0 outside ``mask`` when given."""
    if img.ndim != 3 or img.shape[2] < 3 or img.dtype != np.uint8:
        raise ShapoError(f"{source}: coord map must be 3-channel 8-bit, got {img.dtype} shape {img.shape}")
    unit = img[:, :, (2, 1, 0)].astype(np.float32) / np.float32(255.0)
    unit[:, :, 2] = 1.0 - unit[:, :, 2]
    nocs = unit_to_nocs(unit)
    if mask is not None:
        nocs[np.asarray(mask) == 0] = 0.0
    return nocs


# --------------------------------------------------------------------------------------------------- meta


def format_meta(meta: list[MetaRow] | tuple[MetaRow, ...], source: str = "meta") -> str:
    """Meta rows -> ``_meta.txt`` text, lines sorted by instance id, which must be exactly 1..N."""
    rows = sorted(meta, key=lambda r: int(r.instance_id))
    ids = [int(r.instance_id) for r in rows]
    if ids != list(range(1, len(rows) + 1)):
        raise ShapoError(
            f"{source}: meta instance ids must be 1..N without gaps (the NOCS loader indexes lines by id - 1), "
            f"got {ids}"
        )
    lines = []
    for r in rows:
        if not 0 <= int(r.class_id) <= MAX_CLASS_ID:
            raise ShapoError(
                f"{source}: instance {r.instance_id}: class id {r.class_id} outside 0..{MAX_CLASS_ID}"
            )
        fields = [str(int(r.instance_id)), str(int(r.class_id))]
        if r.synset_id is not None:
            fields.append(str(r.synset_id))
        fields.append(str(r.model_id))
        for f in fields[2:]:
            if not f or any(ch.isspace() for ch in f):
                raise ShapoError(f"{source}: instance {r.instance_id}: id {f!r} is empty or has whitespace")
        lines.append(" ".join(fields) + "\n")
    return "".join(lines)


def parse_meta(text: str, source: str = "meta") -> tuple[MetaRow, ...]:
    """``_meta.txt`` text -> rows (3 fields: REAL, 4 fields: CAMERA with synset id)."""
    rows = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        if len(fields) not in (3, 4):
            raise ShapoError(
                f"{source}: line {lineno}: expected 'inst_id class_id model_id' or "
                f"'inst_id class_id synset_id model_id', got {len(fields)} fields"
            )
        try:
            inst, cls = int(fields[0]), int(fields[1])
        except ValueError:
            raise ShapoError(f"{source}: line {lineno}: instance and class ids must be integers") from None
        if len(fields) == 3:
            rows.append(MetaRow(inst, cls, fields[2]))
        else:
            rows.append(MetaRow(inst, cls, fields[3], synset_id=fields[2]))
    return tuple(rows)


def read_meta(path: str | os.PathLike) -> tuple[MetaRow, ...]:
    return parse_meta(read_text(path), str(path))


# -------------------------------------------------------------------------------------------------- frames


def write_nocs_frame(
    prefix: str | os.PathLike,
    color: np.ndarray,
    depth_m: np.ndarray,
    mask: np.ndarray,
    nocs: np.ndarray | None,
    meta: list[MetaRow] | tuple[MetaRow, ...],
    depth_encoding: str = "real",
    poses: FramePoses | None = None,
    atomic: bool = True,
    pose_schema: bool = True,
) -> dict[str, Path]:
    """Write one frame in the NOCS layout under ``prefix`` (e.g. ``DIR/00012/0003``); returns the paths.

    color (H, W, 3) uint8 RGB; depth_m (H, W) metres (0/NaN = none); mask (H, W) int ids, 0 = background;
    nocs (H, W, 3) canonical coords in [-0.5, 0.5] (None: no coord file); meta: one row per instance id
    1..N; ``depth_encoding``: ``real`` (uint16 mm) or ``camera`` (3-channel 8-bit). ``poses``: also
    write ``PREFIX_poses.json``. Everything is checked before the first file is written; each file is
    written atomically, and the same input gives byte-identical files.

    ``atomic=False`` writes each file in place, for frames inside a folder made atomically as a whole
    (``io.atomic.atomic_dir``, as ``shapo synth`` does): a temporary name and a rename per file cost more
    than writing it there. ``pose_schema=False``: see ``io.poses.write_poses``.
    """
    paths = frame_paths(prefix)
    color = np.asarray(color)
    if color.ndim != 3 or color.shape[2] != 3 or color.dtype != np.uint8:
        raise ShapoError(
            f"{paths['color']}: colour must be (H, W, 3) uint8 RGB, got {color.dtype} {color.shape}"
        )
    hw = color.shape[:2]
    for name, arr in (("depth", depth_m), ("mask", mask)):
        if np.shape(arr)[:2] != hw:
            raise ShapoError(f"{paths[name]}: {name} size {np.shape(arr)[:2]} differs from colour size {hw}")
    depth_img = encode_depth(depth_m, depth_encoding, str(paths["depth"]))
    mask_img = encode_mask(mask, str(paths["mask"]))
    coord_img = None if nocs is None else encode_coord(nocs, mask, str(paths["coord"]))
    meta_text = format_meta(meta, str(paths["meta"]))
    # A histogram of the disk values (ids 1..254, background 255), which encode_mask has range-checked.
    counts = cv2.calcHist([np.ascontiguousarray(mask_img[:, :, 0])], [0], None, [256], [0, 256]).reshape(-1)
    ids_in_mask = set(np.flatnonzero(counts[:MASK_BACKGROUND]).tolist())
    missing = sorted(ids_in_mask - {int(r.instance_id) for r in meta})
    if missing:
        raise ShapoError(f"{paths['meta']}: mask instance ids {missing} have no meta row")
    if poses is not None and (poses.intrinsics.width, poses.intrinsics.height) != (hw[1], hw[0]):
        raise ShapoError(f"{paths['poses']}: intrinsics size does not match the image size {hw[1]}x{hw[0]}")

    def put(path: Path, data: bytes) -> None:
        if atomic:
            write_bytes_atomic(path, data)
        else:
            path.write_bytes(data)

    if not atomic:
        paths["color"].parent.mkdir(parents=True, exist_ok=True)
    put(
        paths["color"],
        encode_image(cv2.cvtColor(np.ascontiguousarray(color), cv2.COLOR_RGB2BGR), ".png", COLOR_PNG_PARAMS),
    )
    put(paths["depth"], encode_image(depth_img))
    put(paths["mask"], encode_image(mask_img))
    if coord_img is not None:
        put(paths["coord"], encode_image(coord_img))
    put(paths["meta"], meta_text.encode("utf-8"))
    if poses is not None:
        write_poses(paths["poses"], poses, schema=pose_schema, atomic=atomic)
    return paths


def intrinsics_from_path(path: str | os.PathLike) -> Intrinsics | None:
    """CAMERA25 or REAL275 intrinsics from the nearest folder named CAMERA/CAMERA25 or Real/REAL275 (any case)."""
    for part in reversed(Path(path).resolve().parts):
        low = part.lower()
        if low in ("camera", "camera25"):
            return CAMERA25_INTRINSICS
        if low in ("real", "real275"):
            return REAL275_INTRINSICS
    return None


def read_nocs_frame(
    prefix: str | os.PathLike,
    intrinsics: Intrinsics | None = None,
    depth_encoding: str = "auto",
    root: str | os.PathLike | None = None,
) -> RGBDFrame:
    """Read one NOCS-layout frame into an RGBDFrame (colour, depth metres, mask, nocs, meta, GT poses).

    Colour and depth are required; mask, coord, meta and poses files are optional (None / empty when absent).
    Intrinsics come from the pose JSON when there is one, else ``intrinsics``, else the path (a folder named
    CAMERA -> CAMERA25, Real -> REAL275); otherwise ShapoError. ``frame_id`` is the prefix relative to
    ``root`` when given, else ``FOLDER/XXXX`` (the last two components, e.g. ``00012/0003``).
    """
    paths = frame_paths(prefix)
    color = read_color(paths["color"])
    depth = decode_depth(read_raw(paths["depth"]), depth_encoding, str(paths["depth"]))
    if depth.shape != color.shape[:2]:
        raise ShapoError(
            f"{paths['depth']}: depth size {depth.shape} differs from colour size {color.shape[:2]}"
        )
    mask = None
    if paths["mask"].exists():
        mask = decode_mask(read_raw(paths["mask"]), str(paths["mask"]))
        if mask.shape != depth.shape:
            raise ShapoError(
                f"{paths['mask']}: mask size {mask.shape} differs from colour size {depth.shape}"
            )
    nocs = None
    if paths["coord"].exists():
        img = read_bgr(paths["coord"])
        if img.shape[:2] != depth.shape:
            raise ShapoError(
                f"{paths['coord']}: coord size {img.shape[:2]} differs from colour size {depth.shape}"
            )
        nocs = decode_coord(img, mask, str(paths["coord"]))
    meta = read_meta(paths["meta"]) if paths["meta"].exists() else ()
    poses = read_poses(paths["poses"]) if paths["poses"].exists() else None

    K = poses.intrinsics if poses is not None else intrinsics
    if K is None:
        K = intrinsics_from_path(paths["color"])
    if K is None:
        raise ShapoError(
            f"{paths['color']}: cannot tell the camera intrinsics (no {paths['poses'].name}, none given, "
            "and no CAMERA/Real folder in the path)"
        )
    h, w = depth.shape
    if (K.width, K.height) != (w, h):
        raise ShapoError(
            f"{paths['color']}: image is {w}x{h} but the intrinsics are for {K.width}x{K.height}"
        )
    if root is not None:
        frame_id = frame_id_of(prefix, root)
    else:
        frame_id = f"{Path(prefix).parent.name}/{Path(prefix).name}"
    return RGBDFrame(
        color=color,
        depth=depth,
        intrinsics=K,
        frame_id=frame_id,
        mask=mask,
        nocs=nocs,
        meta=meta,
        poses=poses,
        source=str(prefix),
    )


def list_frames(root: str | os.PathLike) -> list[Path]:
    """Every frame prefix (``.../XXXX`` of ``XXXX_color.png``) under ``root``, at any depth, sorted.

    Order: by path components relative to ``root``, as strings (the NOCS loaders' ``sorted(glob)`` order
    within a folder). Hidden files and folders (temporary files of atomic writes) are skipped.
    """
    root = Path(root)
    if not root.is_dir():
        raise ShapoError(f"{root}: not a folder")
    found = []
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = [d for d in dirnames if not d.startswith(".")]
        for name in filenames:
            if name.endswith(COLOR_SUFFIX) and not name.startswith(".") and len(name) > len(COLOR_SUFFIX):
                found.append(Path(dirpath) / name[: -len(COLOR_SUFFIX)])
    return sorted(found, key=lambda p: p.relative_to(root).parts)


def frame_id_of(prefix: str | os.PathLike, root: str | os.PathLike) -> str:
    """The frame's id: its prefix relative to ``root`` in POSIX form, e.g. ``"00012/0003"``."""
    try:
        return Path(prefix).relative_to(Path(root)).as_posix()
    except ValueError:
        try:
            return Path(prefix).resolve().relative_to(Path(root).resolve()).as_posix()
        except ValueError:
            raise ShapoError(f"{prefix}: frame is not under dataset root {root}") from None
