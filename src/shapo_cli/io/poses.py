"""The project's one pose format: a per-frame JSON for ground truth and predictions alike.

Schema: ``shapo_cli/schemas/poses.schema.json`` (version 1). Every stage reads and writes frames through
``read_poses`` / ``write_poses``; nothing else parses these files. See docs/formats.md, "Pose JSON".
"""

from __future__ import annotations

import json
import math
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from shapo_cli.categories import class_id_of
from shapo_cli.errors import ShapoError
from shapo_cli.geometry.se3 import is_rotation
from shapo_cli.io.atomic import write_text_atomic
from shapo_cli.io.images import read_text
from shapo_cli.types import FramePoses, Intrinsics, MaskRef, ObjectPose

SCHEMA_NAME = "shapo.poses"
SCHEMA_VERSION = 1
#: More objects than this in one frame is not a scene but a broken or hostile file.
MAX_OBJECTS = 1000


@lru_cache(maxsize=1)
def pose_schema() -> dict[str, Any]:
    """The JSON Schema (dict) of the pose file."""
    text = resources.files("shapo_cli").joinpath("schemas/poses.schema.json").read_text(encoding="utf-8")
    return json.loads(text)


@lru_cache(maxsize=1)
def _validator():
    import jsonschema

    return jsonschema.Draft202012Validator(pose_schema())


def _code(value: np.ndarray | None) -> list[float] | None:
    return None if value is None else [float(x) for x in np.asarray(value).reshape(-1)]


def object_to_dict(obj: ObjectPose) -> dict[str, Any]:
    mask = None
    if obj.mask is not None:
        mask = {"id": obj.mask.id, "file": obj.mask.file, "rle": obj.mask.rle}
    return {
        "instance_id": int(obj.instance_id),
        "category": obj.category,
        "class_id": obj.class_id,
        "score": float(obj.score),
        "camera_T_object": [[float(x) for x in row] for row in np.asarray(obj.camera_T_object)],
        "size": [float(x) for x in obj.size],
        "scale": float(obj.scale),
        "z_sdf": _code(obj.z_sdf),
        "z_tex": _code(obj.z_tex),
        "mask": mask,
        "model_id": obj.model_id,
        "handle_visible": obj.handle_visible,
        "visible_pixels": None if obj.visible_pixels is None else int(obj.visible_pixels),
        "bbox_2d": None if obj.bbox_2d is None else [int(x) for x in obj.bbox_2d],
        "extras": obj.extras,
    }


def frame_to_dict(frame: FramePoses) -> dict[str, Any]:
    K = frame.intrinsics
    return {
        "schema": SCHEMA_NAME,
        "version": SCHEMA_VERSION,
        "frame_id": frame.frame_id,
        "image_size": [K.width, K.height],
        "intrinsics": K.to_dict(),
        "objects": [object_to_dict(o) for o in frame.objects],
        "extras": frame.extras,
    }


def _fail(source: str, what: str) -> ShapoError:
    return ShapoError(f"{source}: {what}")


def parse_json(text: str, source: str) -> Any:
    """``json.loads`` with one-line ShapoErrors naming ``source``: bad JSON, nesting too deep for the parser."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise _fail(source, f"not valid JSON (line {exc.lineno}: {exc.msg})") from None
    except RecursionError:
        raise _fail(source, "not valid JSON here (nested too deeply)") from None


def _non_finite(data: Any) -> str | None:
    """The path (``a/0/b``) of the first NaN or infinity anywhere in parsed JSON ``data``; None when all are finite.

    Walked with an explicit stack, so that deeply nested input cannot exhaust Python's recursion limit.
    """
    stack: list[tuple[Any, str]] = [(data, "")]
    while stack:
        x, where = stack.pop()
        if isinstance(x, float):
            if not math.isfinite(x):
                return where or "(top level)"
        elif isinstance(x, dict):
            stack.extend((v, f"{where}/{k}" if where else str(k)) for k, v in x.items())
        elif isinstance(x, list | tuple):
            stack.extend((v, f"{where}/{i}" if where else str(i)) for i, v in enumerate(x))
    return None


def _finite_or_none(data: Any) -> Any:
    """A copy of JSON-like ``data`` with every NaN / infinity replaced by None (JSON has no NaN)."""
    if isinstance(data, float):
        return data if math.isfinite(data) else None
    if isinstance(data, dict):
        return {k: _finite_or_none(v) for k, v in data.items()}
    if isinstance(data, list | tuple):
        return [_finite_or_none(v) for v in data]
    return data


def validate_poses_dict(data: Any, source: str = "<poses>", schema: bool = True) -> None:
    """Check ``data`` against the JSON Schema and the invariants a schema cannot express.

    Raises ShapoError naming ``source`` and the offending field. Invariants: finite numbers everywhere (score,
    scale, size, pose, codes, intrinsics, extras), whole-number image sizes, at most ``MAX_OBJECTS`` objects,
    orthonormal rotation with det +1, last row [0 0 0 1], size > 0, image size equal to the intrinsics' size.
    ``schema=False`` checks the invariants only: for dicts that ``frame_to_dict`` built, whose layout is the
    schema's by construction (JSON Schema validation costs ~10 ms a frame, more than the rest of writing one).
    """
    if not isinstance(data, dict):
        raise _fail(source, f"expected a JSON object, got {type(data).__name__}")
    bad = _non_finite(data)
    if bad is not None:
        raise _fail(source, f"field {bad}: non-finite number (NaN or infinity)")
    if isinstance(data.get("objects"), list) and len(data["objects"]) > MAX_OBJECTS:
        raise _fail(source, f"{len(data['objects'])} objects, more than the {MAX_OBJECTS} a frame may hold")
    if schema:
        errors = sorted(_validator().iter_errors(data), key=lambda e: list(e.absolute_path))
        if errors:
            err = errors[0]
            where = "/".join(str(p) for p in err.absolute_path) or "(top level)"
            raise _fail(source, f"field {where}: {err.message}")
    if list(data["image_size"]) != [data["intrinsics"]["width"], data["intrinsics"]["height"]]:
        raise _fail(source, "image_size does not match intrinsics width/height")
    for i, obj in enumerate(data["objects"]):
        where = f"objects/{i}"
        T = np.asarray(obj["camera_T_object"], dtype=np.float64)
        if not np.all(np.isfinite(T)) or not all(math.isfinite(x) for x in obj["size"]):
            raise _fail(source, f"field {where}: non-finite number (NaN or inf) in pose or size")
        if not np.allclose(T[3], [0, 0, 0, 1]):
            raise _fail(source, f"field {where}/camera_T_object: last row must be [0, 0, 0, 1]")
        if not is_rotation(T[:3, :3], atol=1e-3):
            raise _fail(
                source, f"field {where}/camera_T_object: rotation block is not orthonormal with det +1"
            )
        if min(obj["size"]) <= 0:
            raise _fail(source, f"field {where}/size: extents must be positive")
        if "class_id" in obj and obj["class_id"] != class_id_of(obj["category"]):
            raise _fail(
                source, f"field {where}/class_id: {obj['class_id']} is not the id of {obj['category']!r}"
            )
        for key in ("z_sdf", "z_tex"):
            if obj.get(key) is not None and not all(math.isfinite(x) for x in obj[key]):
                raise _fail(source, f"field {where}/{key}: non-finite value")


def frame_from_dict(data: dict[str, Any], source: str = "<poses>") -> FramePoses:
    """Validated dict -> FramePoses."""
    validate_poses_dict(data, source)
    objects = []
    for obj in data["objects"]:
        mask = obj.get("mask")
        objects.append(
            ObjectPose(
                instance_id=int(obj["instance_id"]),
                category=obj["category"],
                camera_T_object=np.asarray(obj["camera_T_object"], dtype=np.float64),
                size=np.asarray(obj["size"], dtype=np.float64),
                scale=float(obj["scale"]),
                score=float(obj["score"]),
                z_sdf=None if obj.get("z_sdf") is None else np.asarray(obj["z_sdf"], dtype=np.float32),
                z_tex=None if obj.get("z_tex") is None else np.asarray(obj["z_tex"], dtype=np.float32),
                mask=None if mask is None else MaskRef(mask.get("id"), mask.get("file"), mask.get("rle")),
                model_id=obj.get("model_id"),
                handle_visible=obj.get("handle_visible"),
                visible_pixels=obj.get("visible_pixels"),
                bbox_2d=None if obj.get("bbox_2d") is None else tuple(obj["bbox_2d"]),
                extras=dict(obj.get("extras") or {}),
            )
        )
    K = data["intrinsics"]
    return FramePoses(
        intrinsics=Intrinsics(K["fx"], K["fy"], K["cx"], K["cy"], int(K["width"]), int(K["height"])),
        objects=tuple(objects),
        frame_id=data.get("frame_id"),
        extras=dict(data.get("extras") or {}),
    )


def write_poses(path: str | Path, frame: FramePoses, schema: bool = True, atomic: bool = True) -> None:
    """Write a frame's poses (validated first, so a bad record never reaches disk).

    ``schema=False`` skips the JSON Schema pass but keeps the invariant checks (see ``validate_poses_dict``):
    for writers such as the synth engine whose records are exact by construction and read back through
    ``read_poses``, which validates in full. ``atomic=False`` writes in place, for a file inside a folder that
    is itself made atomically (``io.atomic.atomic_dir``).
    """
    data = frame_to_dict(frame)
    # diagnostics (a diverged loss) may be infinite: null in JSON; the pose fields themselves must be finite
    data["extras"] = _finite_or_none(data["extras"])
    for obj in data["objects"]:
        obj["extras"] = _finite_or_none(obj["extras"])
    validate_poses_dict(data, str(path), schema=schema)
    text = json.dumps(data, indent=1, allow_nan=False) + "\n"
    if atomic:
        write_text_atomic(path, text)
    else:
        Path(path).write_text(text, encoding="utf-8")


def read_poses(path: str | Path) -> FramePoses:
    """Read and validate a pose JSON; errors name the file and the field."""
    path = Path(path)
    return frame_from_dict(parse_json(read_text(path), str(path)), str(path))
