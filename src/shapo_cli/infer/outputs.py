"""The per-frame output layout of ``shapo infer`` (layout version 1), written atomically, ``poses.json`` last.

``OUT/<frame_id>/``:

- ``poses.json`` — the project's pose file (``schemas/poses.schema.json``): intrinsics and per object id,
  category, score, ``camera_T_object``, ``size`` (m), ``scale`` (m), ``z_sdf``, ``z_tex``, ``bbox_2d``,
  ``mask`` (id in ``mask.png``, or an RLE when no mask PNG is written) and ``extras``: ``meshes`` (format ->
  file, relative to the frame folder), ``refine`` (iterations, loss trajectory, flags, the single-shot pose).
  Frame ``extras.infer``: ``layout`` (1), shapo version, stage (refined | single-shot), timings (s), the files
  written (``outputs``) and the weights used. Being written last, it marks the frame complete.
- ``meshes/NNN_<category>.glb|.ply|.obj`` — each object's vertex-coloured mesh in its object frame (metres:
  the canonical mesh times ``scale``), so ``camera_T_object`` places it in the camera.
- ``scene.glb`` — all objects placed in the camera frame (plus the observed point cloud with ``points``),
  under glTF's y-up convention (see ``extract.export.write_scene_glb``).
- ``overlay.png`` — projected 3-D boxes, axes and labels on the colour image.
- ``mask.png`` — instance ids in the NOCS convention (255 = background), matching ``instance_id``.

``shapo optimize`` writes its folder through ``write_refined_outputs``: ``poses.json`` (written last),
``refine_config.yaml`` (the refinement config used) and, on request, ``meshes/NNN_<category>.ply`` in the camera
frame (metres) or the canonical frame.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from shapo_cli.errors import ShapoError
from shapo_cli.types import MaskRef

LAYOUT_VERSION = 1
POSES_NAME = "poses.json"
SCENE_NAME = "scene.glb"
OVERLAY_NAME = "overlay.png"
MASK_NAME = "mask.png"
MESHES_DIR = "meshes"
REFINE_CONFIG_NAME = "refine_config.yaml"
#: Every output kind; ``json`` is always written.
FORMATS = ("json", "glb", "ply", "obj", "scene", "overlay", "mask")
DEFAULT_FORMATS = ("json", "glb", "ply", "scene", "overlay", "mask")
MESH_SUFFIXES = {"glb": ".glb", "ply": ".ply", "obj": ".obj"}
#: The frames ``shapo optimize`` writes meshes in (``infer.engine.mesh_in_frame``).
REFINED_MESH_FRAMES = ("camera", "canonical")


def mesh_stem(obj) -> str:
    """An object's mesh file name without suffix: ``NNN_<category>`` (instance id, three digits)."""
    return f"{obj.instance_id:03d}_{obj.category}"


def parse_formats(text: str | None) -> tuple[str, ...]:
    """``"glb,overlay"`` / ``"all"`` / None (the default set) -> the formats, ``json`` always included."""
    if text is None or text.strip() == "":
        return DEFAULT_FORMATS
    items = [t.strip().lower() for t in text.split(",") if t.strip()]
    if items == ["all"]:
        return FORMATS
    bad = [t for t in items if t not in FORMATS]
    if bad:
        raise ShapoError(
            f"--format {text!r}: unknown {', '.join(bad)}; choose from {', '.join(FORMATS)} or all"
        )
    return tuple(f for f in FORMATS if f == "json" or f in items)


def frame_dir(out: str | Path, frame_id: str) -> Path:
    """``OUT/<frame_id>`` (frame ids are relative POSIX paths; ``..`` and absolute ids are refused)."""
    parts = Path(frame_id).parts
    if not parts or Path(frame_id).is_absolute() or ".." in parts:
        raise ShapoError(f"frame id {frame_id!r} cannot name an output folder")
    return Path(out) / Path(*parts)


def observed_points(frame, step: int = 4, max_depth: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """Every ``step``-th pixel with depth, back-projected: camera-frame points (N, 3) m and colours (N, 3)."""
    d = frame.depth[::step, ::step]
    v, u = np.nonzero((d > 0) & (d < max_depth))
    z = d[v, u].astype(np.float64)
    K = frame.intrinsics
    x = (u * step - K.cx) / K.fx * z
    y = (v * step - K.cy) / K.fy * z
    return np.stack([x, y, z], axis=1), frame.color[::step, ::step][v, u]


def write_frame_outputs(
    out_dir: str | Path,
    result,
    formats: tuple[str, ...] = DEFAULT_FORMATS,
    points: bool = True,
    info: dict[str, Any] | None = None,
) -> Path:
    """Write one ``InferResult`` into ``out_dir`` (created); returns the ``poses.json`` path, written last."""
    from shapo_cli.extract.export import write_colored_mesh, write_scene_glb
    from shapo_cli.infer.overlay import draw_overlay
    from shapo_cli.io.images import write_color, write_image
    from shapo_cli.io.nocs import encode_mask
    from shapo_cli.io.poses import write_poses

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    frame = result.frame
    written: dict[str, str] = {}
    ids = np.zeros(frame.depth.shape, np.int32)
    for o in result.objects:
        ids[o.mask & (ids == 0)] = o.instance_id
    if "mask" in formats:
        if ids.max(initial=0) > 254:
            raise ShapoError(f"{out_dir}: more than 254 objects do not fit the NOCS mask PNG")
        write_image(out_dir / MASK_NAME, encode_mask(ids, str(out_dir / MASK_NAME)))
        written["mask"] = MASK_NAME
    objects = []
    scene_items = []
    for o in result.objects:
        pose = o.pose
        extras = dict(pose.extras)
        mesh_files: dict[str, str] = {}
        if o.mesh is not None:
            v, f, c = o.mesh_arrays("object")
            stem = mesh_stem(o)
            for kind, suffix in MESH_SUFFIXES.items():
                if kind in formats:
                    rel = f"{MESHES_DIR}/{stem}{suffix}"
                    write_colored_mesh(out_dir / rel, v, f, c)
                    mesh_files[kind] = rel
            scene_items.append((stem, v, f, c, np.asarray(pose.camera_T_object)))
        extras["meshes"] = mesh_files
        mask = MaskRef(id=o.instance_id, file=MASK_NAME) if "mask" in formats else pose.mask
        objects.append(replace(pose, mask=mask, extras=extras))
    if "scene" in formats:
        pts = observed_points(frame) if points else (None, None)
        write_scene_glb(out_dir / SCENE_NAME, scene_items, *pts)
        written["scene"] = SCENE_NAME
    if "overlay" in formats:
        write_color(out_dir / OVERLAY_NAME, draw_overlay(frame.color, result.poses, ids))
        written["overlay"] = OVERLAY_NAME
    from shapo_cli import __version__

    meta = {
        "layout": LAYOUT_VERSION,
        "shapo_version": __version__,
        "stage": "refined" if result.refined else "single-shot",
        "timings_s": {k: round(float(v), 4) for k, v in result.timings.items()},
        "outputs": written,
        **(info or {}),
    }
    extras = {k: v for k, v in result.poses.extras.items() if k != "stage"}
    poses = replace(result.poses, objects=tuple(objects), extras={**extras, "infer": meta})
    path = out_dir / POSES_NAME
    write_poses(path, poses)
    return path


def listed_files(poses_path: Path) -> list[Path]:
    """Every file a frame's ``poses.json`` says was written (frame outputs and meshes)."""
    data = json.loads(poses_path.read_text(encoding="utf-8"))
    meta = (data.get("extras") or {}).get("infer") or {}
    names = list((meta.get("outputs") or {}).values())
    for obj in data.get("objects", []):
        names += list(((obj.get("extras") or {}).get("meshes") or {}).values())
    return [poses_path.parent / n for n in names]


def is_complete(out_dir: str | Path, formats: tuple[str, ...] | None = None) -> bool:
    """True when ``out_dir/poses.json`` is readable, of this layout, and every file it lists exists.

    With ``formats``, the frame must also hold the frame-level outputs those formats ask for.
    """
    path = Path(out_dir) / POSES_NAME
    if not path.is_file():
        return False
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        meta = data["extras"]["infer"]
        if meta.get("layout") != LAYOUT_VERSION:
            return False
        files = listed_files(path)
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return False
    if formats is not None:
        wanted = {"scene", "overlay", "mask"} & set(formats)
        if not wanted <= set(meta.get("outputs") or {}):
            return False
    return all(f.is_file() for f in files)


def export_from_poses(
    poses_path: str | Path,
    out_dir: str | Path,
    prior,
    resolution: int = 128,
    fmt: str = "glb",
    frame: str = "object",
    precision: str = "auto",
) -> list[Path]:
    """Re-decode every object of a ``poses.json`` (its z_sdf / z_tex) into ``out_dir/NNN_<category>.<fmt>``.

    ``frame``: object (metres, object axes) | camera (placed by ``camera_T_object``) | canonical (unit diagonal).
    With ``fmt`` glb and ``frame`` camera, ``scene.glb`` with every object is written as well.
    """
    import torch

    from shapo_cli.extract.export import write_colored_mesh, write_scene_glb
    from shapo_cli.infer.engine import mesh_in_frame
    from shapo_cli.io.poses import read_poses
    from shapo_cli.prior.decode import decode_mesh

    if fmt not in MESH_SUFFIXES:
        raise ShapoError(f"export format {fmt!r}: expected one of {', '.join(MESH_SUFFIXES)}")
    poses = read_poses(poses_path)
    out_dir = Path(out_dir)
    files: list[Path] = []
    scene = []
    for i, obj in enumerate(poses.objects):
        if obj.z_sdf is None or obj.z_tex is None:
            raise ShapoError(f"{poses_path}: objects/{i} has no z_sdf / z_tex codes to decode")
        try:
            z_sdf = prior.check_code("z_sdf", torch.as_tensor(obj.z_sdf))
            z_tex = prior.check_code("z_tex", torch.as_tensor(obj.z_tex))
        except ShapoError as exc:
            raise ShapoError(f"{poses_path}: objects/{i}: {exc}") from None
        try:
            mesh = decode_mesh(prior, z_sdf, z_tex, resolution, precision)
        except ShapoError:
            continue  # an empty shape has no mesh (as in ``shapo infer``)
        v, f, c = mesh_in_frame(mesh, obj, frame)
        stem = mesh_stem(obj)
        files.append(write_colored_mesh(out_dir / f"{stem}{MESH_SUFFIXES[fmt]}", v, f, c))
        if frame == "camera":
            scene.append((stem, *mesh_in_frame(mesh, obj, "object"), np.asarray(obj.camera_T_object)))
    if fmt == "glb" and frame == "camera":
        files.append(write_scene_glb(out_dir / SCENE_NAME, scene))
    return files


def check_refined_mesh_frame(frame: str) -> None:
    """ShapoError unless ``frame`` is one of ``REFINED_MESH_FRAMES``."""
    if frame not in REFINED_MESH_FRAMES:
        raise ShapoError(f"mesh frame {frame!r}: expected {' or '.join(REFINED_MESH_FRAMES)}")


def write_refined_outputs(
    out_dir: str | Path,
    poses,
    refine_config: dict[str, Any],
    meshes: list | None = None,
    mesh_frame: str = "camera",
) -> Path:
    """``shapo optimize``'s folder (see the module docstring): one PLY per decoded mesh of ``meshes`` (canonical
    DecodedMesh per object of ``poses``, None where there is none; None: no meshes) in ``mesh_frame``, the config
    as YAML, then ``poses.json``; returns the ``poses.json`` path."""
    import yaml

    from shapo_cli.extract.export import write_colored_mesh
    from shapo_cli.infer.engine import mesh_in_frame
    from shapo_cli.io.atomic import write_text_atomic
    from shapo_cli.io.poses import write_poses

    check_refined_mesh_frame(mesh_frame)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    for obj, mesh in zip(poses.objects, meshes or [None] * len(poses.objects), strict=True):
        if mesh is not None:
            path = out_dir / MESHES_DIR / f"{mesh_stem(obj)}.ply"
            path.parent.mkdir(parents=True, exist_ok=True)
            write_colored_mesh(path, *mesh_in_frame(mesh, obj, mesh_frame))
    write_text_atomic(out_dir / REFINE_CONFIG_NAME, yaml.safe_dump(refine_config, sort_keys=False))
    path = out_dir / POSES_NAME
    write_poses(path, poses)
    return path


__all__ = [
    "DEFAULT_FORMATS",
    "FORMATS",
    "LAYOUT_VERSION",
    "MASK_NAME",
    "MESHES_DIR",
    "OVERLAY_NAME",
    "POSES_NAME",
    "REFINED_MESH_FRAMES",
    "REFINE_CONFIG_NAME",
    "SCENE_NAME",
    "check_refined_mesh_frame",
    "export_from_poses",
    "frame_dir",
    "is_complete",
    "listed_files",
    "mesh_stem",
    "observed_points",
    "parse_formats",
    "write_frame_outputs",
    "write_refined_outputs",
]
