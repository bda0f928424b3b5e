"""User RGB-D captures: a colour image, a depth image and the camera intrinsics, checked into an RGBDFrame.

Depth formats (by suffix): ``.png`` 16-bit, integer units times ``depth_scale`` (default 0.001: millimetres);
``.npy`` and ``.exr`` hold metres (``depth_scale`` default 1). 0, NaN and inf mean "no measurement".

Intrinsics files (``read_intrinsics``), by suffix:
- ``.yaml`` / ``.yml`` / ``.json``: ``fx, fy, cx, cy, width, height``; or a 3x3 matrix under ``K``,
  ``camera_matrix`` or ``intrinsic_matrix`` (nested rows, 9 numbers, or ``{rows, cols, data}`` as in ROS
  ``camera_info`` and OpenCV FileStorage YAML) with ``width``/``height`` (or ``image_width``/``image_height``,
  or ``image_size: [w, h]``); the same keys may sit under an ``intrinsics`` mapping (our pose JSON).
- anything else (``.txt``): a whitespace-separated 3x3 matrix (or 9 numbers); the size comes from the image.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from shapo_cli.errors import ShapoError, warn
from shapo_cli.io.atomic import write_text_atomic
from shapo_cli.io.images import read_color, read_exr, read_npy, read_raw, read_text
from shapo_cli.io.poses import parse_json
from shapo_cli.types import Intrinsics, RGBDFrame

DEPTH_SUFFIXES = (".png", ".npy", ".exr")
#: A capture whose median valid depth is outside this range (metres) almost surely has the wrong unit.
PLAUSIBLE_MEDIAN_DEPTH_M = (0.01, 20.0)
#: Depth whose distinct values lie this far apart or more (metres) is too coarse for poses: warned about.
COARSE_DEPTH_STEP_M = 0.02
#: The largest image side an intrinsics file may declare (pixels).
MAX_IMAGE_SIDE = 65535
_MATRIX_KEYS = ("K", "camera_matrix", "intrinsic_matrix", "intrinsics_matrix")
_EXR_DEPTH_CHANNELS = ("Z", "depth", "Depth.V", "Depth.Z", "Y", "R", "V")


def read_capture(
    color: str | os.PathLike,
    depth: str | os.PathLike,
    intrinsics: str | os.PathLike | Intrinsics,
    depth_scale: float | None = None,
) -> RGBDFrame:
    """Read and check one user capture -> RGBDFrame (colour RGB uint8, depth float32 metres).

    ``depth_scale`` multiplies the stored depth values to get metres; None picks 0.001 for 16-bit PNG and 1
    for ``.npy``/``.exr``. Raises ShapoError naming the file for: a missing/unreadable file, colour and
    depth of different sizes, intrinsics for another image size, depth without a valid pixel, and depth
    whose median looks like the wrong unit.
    """
    color_path, depth_path = Path(color), Path(depth)
    rgb = read_color(color_path)
    depth_m = read_depth(depth_path, depth_scale)
    if depth_m.shape != rgb.shape[:2]:
        raise ShapoError(
            f"{depth_path}: depth is {depth_m.shape[1]}x{depth_m.shape[0]} but the colour image {color_path} "
            f"is {rgb.shape[1]}x{rgb.shape[0]}"
        )
    h, w = depth_m.shape
    if isinstance(intrinsics, Intrinsics):
        K, k_source = intrinsics, "intrinsics"
    else:
        K, k_source = read_intrinsics(intrinsics, image_size=(w, h)), str(intrinsics)
    if (K.width, K.height) != (w, h):
        raise ShapoError(f"{k_source}: intrinsics are for {K.width}x{K.height} but the image is {w}x{h}")
    return RGBDFrame(color=rgb, depth=depth_m, intrinsics=K, frame_id=color_path.stem, source=str(color_path))


def read_depth(path: str | os.PathLike, depth_scale: float | None = None) -> np.ndarray:
    """Read a depth image (16-bit PNG, .npy or .exr) -> (H, W) float32 metres, with the unit checks.

    Depth stays float32 throughout (no float64 full-frame copy). Depth quantised coarsely (steps of
    ``COARSE_DEPTH_STEP_M`` or more, e.g. whole metres read with ``depth_scale`` 1) gives a ShapoWarning.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    integer_step = None  # stored integers: one unit is this many metres
    if suffix == ".png":
        raw = read_raw(path)
        if raw.dtype == np.uint8:
            raise ShapoError(
                f"{path}: 8-bit PNG, expected a 16-bit depth PNG (8 bits cannot hold depth; "
                "re-export as 16-bit millimetres)"
            )
        if raw.dtype != np.uint16 or (raw.ndim == 3 and raw.shape[2] != 1):
            shape = "x".join(str(s) for s in raw.shape)
            raise ShapoError(f"{path}: depth PNG must be one 16-bit channel, got {raw.dtype} {shape}")
        raw = raw.reshape(raw.shape[:2])
        scale = 0.001 if depth_scale is None else float(depth_scale)
        values = raw.astype(np.float32)
        integer_step = scale
    elif suffix == ".npy":
        values = read_npy(path)
        if values.ndim == 3 and values.shape[2] == 1:
            values = values[:, :, 0]
        if values.ndim != 2 or not (
            np.issubdtype(values.dtype, np.floating) or np.issubdtype(values.dtype, np.integer)
        ):
            raise ShapoError(f"{path}: depth array must be (H, W) numbers, got {values.dtype} {values.shape}")
        scale = 1.0 if depth_scale is None else float(depth_scale)
        if np.issubdtype(values.dtype, np.integer):
            integer_step = scale
        values = values.astype(np.float32)
    elif suffix == ".exr":
        channels = read_exr(path)
        name = next((c for c in _EXR_DEPTH_CHANNELS if c in channels), None)
        if name is None and len(channels) == 1:
            name = next(iter(channels))
        if name is None:
            raise ShapoError(f"{path}: no depth channel among {sorted(channels)} (expected one of Z, Y, R)")
        values = channels[name].astype(np.float32)
        scale = 1.0 if depth_scale is None else float(depth_scale)
    else:
        raise ShapoError(
            f"{path}: unsupported depth format {suffix!r}; expected one of {', '.join(DEPTH_SUFFIXES)}"
        )
    if not np.isfinite(scale) or scale <= 0:
        raise ShapoError(f"{path}: depth scale must be a positive number, got {depth_scale}")
    if integer_step is None:  # floats may hold NaN / inf: "no measurement"
        values[~np.isfinite(values)] = 0.0
    if values.min(initial=0.0) < 0:
        raise ShapoError(f"{path}: depth has negative values (min {values.min():.4g})")
    if scale != 1.0:
        values *= np.float32(scale)
    check_depth_units(values, path, scale)
    step = depth_step(values, integer_step)
    if step >= COARSE_DEPTH_STEP_M:
        warn(
            f"{path}: depth is quantised in steps of {step:.3g} m (depth scale {scale:g}); "
            "poses will be off by centimetres. Store depth in millimetres (16-bit PNG) or as float metres"
        )
    return values


def depth_step(depth_m: np.ndarray, integer_step: float | None = None) -> float:
    """The depth resolution of a map (H, W) metres: the smallest gap between its distinct valid values.

    ``integer_step``: the stored values were integers of this many metres, so the step is at least that (a map
    with a single distinct value has no gap to measure). 0 when nothing tells a step. Costs one sort of at most
    ~250 k valid values (a regular subsample of larger maps). Maps of fewer than 1000 valid pixels (test
    patterns, crops) tell nothing: 0.
    """
    valid = depth_m[depth_m > 0]
    if valid.size < 1000:
        return 0.0
    if valid.size > 250_000:
        valid = valid[:: valid.size // 250_000 + 1]
    distinct = np.unique(valid)
    step = float(np.min(np.diff(distinct))) if distinct.size > 1 else 0.0
    if integer_step is not None:
        step = max(step, float(integer_step))
    return step


def check_depth_units(depth_m: np.ndarray, path: str | os.PathLike, scale: float = 0.001) -> None:
    """Raise ShapoError when no pixel has depth, or when the median valid depth suggests the wrong unit.

    ``scale`` is the factor that was applied (stored value * scale = metres); it picks the hint.
    """
    valid = depth_m[depth_m > 0]
    if valid.size == 0:
        raise ShapoError(f"{path}: depth has no valid pixel (all zero)")
    median = float(np.median(valid))
    lo, hi = PLAUSIBLE_MEDIAN_DEPTH_M
    if median < lo:
        hint = "pass --depth-scale 1" if scale != 1 else "check the unit it was saved in"
        raise ShapoError(
            f"{path}: median depth {median:.4g} m is implausibly small; the stored values look like "
            f"metres, not millimetres ({hint})"
        )
    if median > hi:
        hint = "pass --depth-scale 0.001" if scale == 1 else "check --depth-scale"
        raise ShapoError(
            f"{path}: median depth {median:.4g} m is implausibly large; the values look like millimetres ({hint})"
        )


# -------------------------------------------------------------------------------------------- intrinsics


def _load_mapping(path: Path) -> Any:
    text = read_text(path)
    if path.suffix.lower() == ".json":
        return parse_json(text, str(path))
    # OpenCV FileStorage YAML: a "%YAML:1.0" directive and "!!opencv-matrix" tags that safe_load rejects
    text = re.sub(r"^%YAML[: ]1\.0\s*$", "", text, flags=re.M).replace("!!opencv-matrix", "")
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ShapoError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    except RecursionError:
        raise ShapoError(f"{path}: not valid YAML here (nested too deeply)") from None


def _matrix(value: Any, source: str) -> np.ndarray:
    if isinstance(value, dict):
        value = value.get("data")
    try:
        K = np.asarray(value, dtype=np.float64).reshape(3, 3)
    except (TypeError, ValueError):
        raise ShapoError(f"{source}: camera matrix must be 3x3 numbers") from None
    return K


def _pixels(value: Any, source: str, key: str) -> int:
    """An image dimension: a positive whole number (640 or 640.0; not 640.7, NaN, true or "640")."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ShapoError(f"{source}: {key} must be a whole number of pixels, got {value!r}")
    if isinstance(value, float) and not (math.isfinite(value) and value.is_integer()):
        raise ShapoError(f"{source}: {key} must be a whole number of pixels, got {value!r}")
    if not 0 < value <= MAX_IMAGE_SIDE:
        raise ShapoError(f"{source}: {key} must be between 1 and {MAX_IMAGE_SIDE} pixels, got {value!r}")
    return int(value)


def _size_from(d: dict[str, Any], source: str = "intrinsics") -> tuple[int, int] | None:
    for wk, hk in (("width", "height"), ("image_width", "image_height"), ("w", "h")):
        if wk in d and hk in d:
            return _pixels(d[wk], source, wk), _pixels(d[hk], source, hk)
    for key in ("image_size", "resolution", "size"):
        if isinstance(d.get(key), list | tuple) and len(d[key]) == 2:
            return _pixels(d[key][0], source, f"{key}[0]"), _pixels(d[key][1], source, f"{key}[1]")
    return None


def check_camera_matrix(K: np.ndarray, source: str) -> None:
    """ShapoError naming ``source`` unless K (3, 3) is a finite, zero-skew pinhole matrix with positive focals."""
    if not np.all(np.isfinite(K)):
        raise ShapoError(f"{source}: camera matrix has non-finite values")
    if not np.allclose(K[2], [0, 0, 1]) or abs(K[1, 0]) > 1e-9 or abs(K[2, 0]) > 1e-9:
        raise ShapoError(f"{source}: camera matrix must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]")
    if abs(K[0, 1]) > 1e-6 * max(abs(K[0, 0]), 1.0):
        raise ShapoError(f"{source}: camera matrix has skew {K[0, 1]}; only zero skew is supported")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ShapoError(f"{source}: focal lengths must be positive, got fx={K[0, 0]}, fy={K[1, 1]}")


def read_intrinsics(path: str | os.PathLike, image_size: tuple[int, int] | None = None) -> Intrinsics:
    """Read camera intrinsics (formats in the module docstring). ``image_size`` (w, h) fills a missing size."""
    path = Path(path)
    source = str(path)
    if path.suffix.lower() in (".yaml", ".yml", ".json"):
        data = _load_mapping(path)
        if isinstance(data, dict) and isinstance(data.get("intrinsics"), dict):
            outer, data = data, dict(data["intrinsics"])
            if _size_from(data, source) is None and _size_from(outer, source) is not None:
                data["width"], data["height"] = _size_from(outer, source)
        if not isinstance(data, dict):
            raise ShapoError(f"{source}: expected a mapping with fx, fy, cx, cy (or K) and width, height")
        key = next((k for k in _MATRIX_KEYS if k in data), None)
        if key is not None:
            K = _matrix(data[key], f"{source}: {key}")
        elif all(k in data for k in ("fx", "fy", "cx", "cy")):
            try:
                K = np.array(
                    [
                        [float(data["fx"]), 0, float(data["cx"])],
                        [0, float(data["fy"]), float(data["cy"])],
                        [0, 0, 1],
                    ]
                )
            except (TypeError, ValueError):
                raise ShapoError(f"{source}: fx, fy, cx, cy must be numbers") from None
        else:
            raise ShapoError(
                f"{source}: no intrinsics found (expected fx, fy, cx, cy or one of {', '.join(_MATRIX_KEYS)})"
            )
        size = _size_from(data, source) or image_size
    else:
        text = read_text(path, source)
        try:
            values = [float(x) for x in text.replace(",", " ").replace("[", " ").replace("]", " ").split()]
        except ValueError:
            raise ShapoError(f"{source}: expected a 3x3 matrix of numbers") from None
        if len(values) != 9:
            raise ShapoError(f"{source}: expected a 3x3 matrix (9 numbers), got {len(values)} numbers")
        K = np.asarray(values).reshape(3, 3)
        size = image_size
    check_camera_matrix(K, source)
    if size is None:
        raise ShapoError(f"{source}: intrinsics give no image size (width, height)")
    if size[0] <= 0 or size[1] <= 0:
        raise ShapoError(f"{source}: image size must be positive, got {size[0]}x{size[1]}")
    return Intrinsics.from_K(K, size[0], size[1])


def write_intrinsics(path: str | os.PathLike, K: Intrinsics) -> None:
    """Write intrinsics as YAML (``fx, fy, cx, cy, width, height``), atomically; ``read_intrinsics`` reads it."""
    text = "# shapo camera intrinsics: pixels, OpenCV convention, pixel centres at integer coordinates\n"
    text += yaml.safe_dump(
        {
            "fx": float(K.fx),
            "fy": float(K.fy),
            "cx": float(K.cx),
            "cy": float(K.cy),
            "width": int(K.width),
            "height": int(K.height),
        },
        sort_keys=False,
    )
    write_text_atomic(path, text)
