"""Loading what ``shapo evaluate`` compares: ground truth and predictions, as per-frame ``FrameResult`` records.

Sources understood:

- **pose JSON folders** (our format, ``io/poses.py``) — ground truth from ``shapo synth`` (``<frame>_poses.json``
  beside ``<frame>_color.png``) and predictions from ``shapo infer`` (``<frame_id>/poses.json`` or
  ``<frame>_poses.json``, any depth). A frame's id is the file's ``frame_id`` field, else its path relative to
  the folder (``io.nocs.frame_id_of``). Predictions are matched to ground-truth frames by id, then by the id
  with ``/`` read as ``_``, then by a unique ``_``-separated suffix (``scene_1/0000`` matches
  ``real_test_scene_1_0000``).
- **result pickles** (NOCS / object-deformnet / CenterSnap: one dict, or a list of dicts, per file, with
  ``gt_class_ids, gt_RTs, gt_scales, gt_handle_visibility, pred_class_ids, pred_RTs, pred_scales, pred_scores``)
  — files or folders (``results_*.pkl``, sorted by path as the published scripts do). As ground truth only the
  ``gt_*`` fields are used (the community's ``gts/real_test/results_*.pkl``).
- **object-deformnet labels**: ``<frame>_label.pkl`` files of a NOCS folder carrying ``poses`` (sRT),
  ``size`` (canonical extents) and ``handle_visibility`` (its test-set labels), as ground truth, as published
  (mugs in its re-centred frame).
- **published NOCS image folders** without any of those (or with object-deformnet's training labels): ground
  truth read frame by frame through ``io.nocs_labels.GroundTruthReader`` (training labels, else the NOCS map
  aligned to depth), in shapo's NOCS frame for every class.

Every pickle goes through ``io.safe_pickle``. Bad input is an error naming the file and field (NaN, a rotation
block that is not a scaled rotation, a last row other than [0, 0, 0, 1] — on which the published code exits),
or, where the published code silently ignores something, a counted warning (class ids outside 1..6, a missing
``gt_handle_visibility``, which it reads as all visible).

Handle visibility of ground-truth mugs: from the pose JSON's ``handle_visible`` (False -> hidden -> the mug is
scored as y-symmetric; True or None -> visible), from ``gt_handle_visibility`` (or NOCS's ``handle_visibility``)
in pickles. Note that NOCS's ``detect_eval.py`` sets it to 1 for every instance of frames without a GT pickle
(its synthetic CAMERA val set), so mugs are never symmetric there; the GT pickles decide.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shapo_cli.categories import CATEGORIES
from shapo_cli.errors import ShapoError
from shapo_cli.evaluate.benchmark import FrameResult
from shapo_cli.io.poses import read_poses
from shapo_cli.io.safe_pickle import load_pickle
from shapo_cli.types import FramePoses

POSES_FILE_SUFFIX = "_poses.json"
POSES_FILE_NAME = "poses.json"
RESULT_PICKLE_GLOB = "results_*.pkl"
LABEL_PICKLE_SUFFIX = "_label.pkl"
#: Largest |R R^T - I| accepted for the rotation block of an sRT after dividing out cbrt(det).
ROTATION_ATOL = 1e-3


# --------------------------------------------------------------------------------------------- warnings
@dataclass
class WarningLog:
    """Counted warnings by kind: each kind keeps a message, a count and a few example locations."""

    entries: dict[str, dict[str, Any]] = field(default_factory=dict)

    def add(self, kind: str, message: str, example: str | None = None, count: int = 1) -> None:
        e = self.entries.setdefault(kind, {"kind": kind, "message": message, "count": 0, "examples": []})
        e["count"] += count
        if example is not None and len(e["examples"]) < 5:
            e["examples"].append(example)

    def as_list(self) -> list[dict[str, Any]]:
        return [dict(v) for v in self.entries.values()]


# --------------------------------------------------------------------------------------------- pose JSON
def _is_pose_file(p: Path) -> bool:
    return (
        p.is_file()
        and not p.name.startswith(".")
        and (p.name.endswith(POSES_FILE_SUFFIX) or p.name == POSES_FILE_NAME)
    )


def list_pose_files(root: str | os.PathLike) -> list[Path]:
    """Every pose JSON (``*_poses.json`` or ``poses.json``) under ``root``, at any depth, sorted by path."""
    root = Path(root)
    if root.is_file():
        return [root]
    if not root.is_dir():
        raise ShapoError(f"{root}: no such file or folder")
    found = [
        p
        for p in root.rglob("*.json")
        if _is_pose_file(p) and not any(part.startswith(".") for part in p.relative_to(root).parts)
    ]
    return sorted(found, key=lambda p: p.relative_to(root).parts)


def pose_file_frame_id(path: Path, root: Path, frame: FramePoses) -> str:
    """The frame id of a pose file: its ``frame_id`` field, else its prefix relative to ``root``."""
    if frame.frame_id:
        return frame.frame_id.strip("/")
    if root.is_file():
        return path.stem
    if path.name == POSES_FILE_NAME:
        rel = path.parent.relative_to(root).as_posix()
        return rel if rel != "." else path.parent.name
    from shapo_cli.io.nocs import frame_id_of

    return frame_id_of(path.with_name(path.name[: -len(POSES_FILE_SUFFIX)]), root)


def read_pose_folder(root: str | os.PathLike) -> dict[str, tuple[Path, FramePoses]]:
    """Pose JSONs under ``root`` -> {frame id: (path, FramePoses)} in path order; duplicate ids are an error."""
    root = Path(root)
    out: dict[str, tuple[Path, FramePoses]] = {}
    for path in list_pose_files(root):
        frame = read_poses(path)
        fid = pose_file_frame_id(path, root, frame)
        if fid in out:
            raise ShapoError(f"{path}: frame id {fid!r} already read from {out[fid][0]}")
        out[fid] = (path, frame)
    return out


def _objects_arrays(frame: FramePoses | None, with_scores: bool) -> dict[str, np.ndarray]:
    objs = frame.objects if frame is not None else ()
    return {
        "class_ids": np.array([o.class_id for o in objs], dtype=np.int64),
        "RTs": np.array([o.sRT() for o in objs]).reshape(-1, 4, 4),
        "scales": np.array([o.canonical_size for o in objs]).reshape(-1, 3),
        "handle_visibility": np.array([0 if o.handle_visible is False else 1 for o in objs], dtype=np.int64),
        "scores": np.array([o.score for o in objs], dtype=np.float64) if with_scores else np.zeros(0),
    }


def frame_result_from_poses(frame_id: str, gt: FramePoses | None, pred: FramePoses | None) -> FrameResult:
    """Ground-truth and predicted pose files of one frame -> FrameResult (sRT, canonical extents).

    Ground-truth ``handle_visible``: False -> handle hidden (symmetric mug), True or None -> visible.
    """
    g = _objects_arrays(gt, with_scores=False)
    p = _objects_arrays(pred, with_scores=True)
    return FrameResult(
        frame_id,
        g["class_ids"],
        g["RTs"],
        g["scales"],
        g["handle_visibility"],
        p["class_ids"],
        p["RTs"],
        p["scales"],
        p["scores"],
    )


# --------------------------------------------------------------------------------------------- pickles
def list_pickles(paths: Iterable[str | os.PathLike], pattern: str = RESULT_PICKLE_GLOB) -> list[Path]:
    """Files as given, folders expanded to ``pattern`` (else ``*.pkl``), each folder's files sorted by path."""
    out: list[Path] = []
    for raw in paths:
        p = Path(raw)
        if p.is_file():
            out.append(p)
        elif p.is_dir():
            found = sorted(p.glob(pattern)) or sorted(p.glob("*.pkl"))
            if not found:
                raise ShapoError(f"{p}: no result pickles ({pattern}) in this folder")
            out.extend(found)
        else:
            raise ShapoError(f"{p}: no such file or folder")
    return out


def _array(
    d: dict, key: str, source: str, shape_tail: tuple[int, ...], required: bool = True
) -> np.ndarray | None:
    if key not in d or d[key] is None:
        if required:
            raise ShapoError(f"{source}: field {key!r} missing")
        return None
    try:
        arr = np.asarray(d[key])
        if arr.size == 0:
            arr = arr.reshape((0, *shape_tail))
        arr = arr.reshape((-1, *shape_tail)) if shape_tail else arr.reshape(-1)
    except (ValueError, TypeError):
        raise ShapoError(
            f"{source}: field {key!r} has shape {np.shape(d[key])}, expected (N, {shape_tail})"
        ) from None
    if arr.dtype.kind not in "biuf":
        raise ShapoError(f"{source}: field {key!r} is not numeric (dtype {arr.dtype})")
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        raise ShapoError(f"{source}: field {key!r} contains NaN or inf")
    return arr


def check_srt(sRT: np.ndarray, source: str, key: str) -> None:
    """Raise ShapoError unless every (4, 4) is a positive similarity with last row exactly [0, 0, 0, 1]."""
    for i, m in enumerate(sRT):
        if not np.array_equal(m[3], [0, 0, 0, 1]):
            raise ShapoError(f"{source}: {key}[{i}] last row is {m[3].tolist()}, expected [0, 0, 0, 1]")
        A = m[:3, :3].astype(np.float64)
        det = np.linalg.det(A)
        if not det > 0:
            raise ShapoError(
                f"{source}: {key}[{i}] rotation block has determinant {det:.3g} (expected s^3 > 0)"
            )
        R = A / np.cbrt(det)
        if not np.allclose(R @ R.T, np.eye(3), atol=ROTATION_ATOL):
            raise ShapoError(f"{source}: {key}[{i}] rotation block is not a scaled orthonormal rotation")


def frame_result_from_dict(
    d: Any, source: str, warnings: WarningLog, with_predictions: bool = True, frame_id: str | None = None
) -> FrameResult:
    """One result-pickle dict -> FrameResult, validated (errors name ``source`` and the field)."""
    if not isinstance(d, dict):
        raise ShapoError(f"{source}: expected a dict of result fields, got {type(d).__name__}")
    missing = [k for k in ("gt_class_ids", "gt_RTs", "gt_scales") if d.get(k) is None]
    if missing:
        raise ShapoError(
            f"{source}: no {', '.join(missing)} in this pickle. Ground truth needs class ids, sRTs and canonical "
            "extents per instance: use result pickles that carry all gt_* fields (e.g. object-deformnet's "
            "results/nocs_results/real_test/results_test_*.pkl) or its <frame>_label.pkl test labels"
        )
    gid = _array(d, "gt_class_ids", source, ())
    gRT = _array(d, "gt_RTs", source, (4, 4))
    gsc = _array(d, "gt_scales", source, (3,))
    n = len(gid)
    if len(gRT) != n or len(gsc) != n:
        raise ShapoError(
            f"{source}: gt_class_ids, gt_RTs, gt_scales have different lengths ({n}, {len(gRT)}, {len(gsc)})"
        )
    # NOCS's own gts/*.pkl spell it "handle_visibility" (detect_eval.py copies it into gt_handle_visibility)
    hv_key = "gt_handle_visibility" if d.get("gt_handle_visibility") is not None else "handle_visibility"
    hv = _array(d, hv_key, source, (), required=False)
    if hv is None:
        hv = np.ones(n, dtype=np.int64)
        warnings.add(
            "no_handle_visibility",
            "result files without gt_handle_visibility (read as all visible, as published)",
            source,
        )
    elif len(hv) != n:
        raise ShapoError(f"{source}: gt_handle_visibility has {len(hv)} entries for {n} ground truths")
    check_srt(gRT, source, "gt_RTs")
    if with_predictions:
        pid = _array(d, "pred_class_ids", source, ())
        pRT = _array(d, "pred_RTs", source, (4, 4))
        psc = _array(d, "pred_scales", source, (3,))
        pscore = _array(d, "pred_scores", source, ())
        m = len(pid)
        if not (len(pRT) == len(psc) == len(pscore) == m):
            raise ShapoError(
                f"{source}: pred_class_ids, pred_RTs, pred_scales, pred_scores have different lengths"
            )
        check_srt(pRT, source, "pred_RTs")
    else:
        pid, pRT, psc, pscore = np.zeros(0, np.int64), np.zeros((0, 4, 4)), np.zeros((0, 3)), np.zeros(0)
    for key, ids in (("gt_class_ids", gid), ("pred_class_ids", pid)):
        bad = ~np.isin(ids, np.arange(1, len(CATEGORIES) + 1))
        if bad.any():
            warnings.add(
                f"class_id_outside_{key}",
                f"{key} outside 1..6 (ignored, as the published evaluation does)",
                f"{source}: {sorted(set(ids[bad].tolist()))}",
                int(bad.sum()),
            )
    if frame_id is None:
        frame_id = _pickle_frame_id(d, source)
    return FrameResult(frame_id, gid, gRT, gsc, hv, pid, pRT, psc, pscore)


def _pickle_frame_id(d: dict, source: str) -> str:
    image_path = d.get("image_path")
    if isinstance(image_path, str) and image_path:
        parts = Path(image_path.replace("\\", "/")).parts
        return "/".join(parts[-2:])
    stem = Path(source.split("#")[0]).stem
    return stem[len("results_") :] if stem.startswith("results_") else stem


def read_result_pickles(
    paths: Sequence[str | os.PathLike], warnings: WarningLog, with_predictions: bool = True
) -> list[FrameResult]:
    """Result pickles (files or folders) -> FrameResults in file order (a file may hold a list of dicts)."""
    frames = []
    for path in list_pickles(paths):
        data = load_pickle(path)
        items = data if isinstance(data, list) else [data]
        for k, item in enumerate(items):
            src = str(path) if len(items) == 1 else f"{path}#{k}"
            frames.append(frame_result_from_dict(item, src, warnings, with_predictions))
    return frames


def read_label_pickles(root: Path, warnings: WarningLog) -> list[FrameResult]:
    """object-deformnet ``<frame>_label.pkl`` files (test-set form: poses, size, handle_visibility) -> GT frames."""
    out = []
    for path in sorted(root.rglob("*" + LABEL_PICKLE_SUFFIX), key=lambda p: p.relative_to(root).parts):
        d = load_pickle(path)
        if not isinstance(d, dict) or "poses" not in d or "size" not in d:
            raise ShapoError(
                f"{path}: an object-deformnet label without 'poses'/'size' (a training label); "
                "ground truth needs the test-set labels or the NOCS gts/*/results_*.pkl"
            )
        mapped = {
            "gt_class_ids": d.get("class_ids"),
            "gt_RTs": d["poses"],
            "gt_scales": d["size"],
            "gt_handle_visibility": d.get("handle_visibility"),
        }
        prefix = path.with_name(path.name[: -len(LABEL_PICKLE_SUFFIX)])
        fid = prefix.relative_to(root).as_posix()
        out.append(frame_result_from_dict(mapped, str(path), warnings, with_predictions=False, frame_id=fid))
    return out


# --------------------------------------------------------------------------------------------- GT dispatch
@dataclass
class GroundTruth:
    """Ground-truth frames by id (in order), what kind of source they came from, and pose files if any."""

    kind: str  # "poses" | "result_pickles" | "label_pickles" | "nocs_frames"
    frames: dict[str, FrameResult]
    poses: dict[str, FramePoses] = field(default_factory=dict)
    excluded: list[str] = field(default_factory=list)  # frames left out: their GT could not be derived


def _looks_like_nocs_images(root: Path) -> bool:
    for pattern in ("*_color.png", "*_meta.txt"):
        if next(root.rglob(pattern), None) is not None:
            return True
    return False


def _is_test_label(path: Path) -> bool:
    d = load_pickle(path)
    return isinstance(d, dict) and "poses" in d and "size" in d


def read_nocs_folder_ground_truth(
    root: Path, warnings: WarningLog, obj_models: str | os.PathLike | None = None
) -> GroundTruth:
    """GT of a published NOCS image folder, frame by frame (``io.nocs_labels.GroundTruthReader``); frames whose
    ground truth cannot be derived are left out with a counted warning."""
    from shapo_cli.io.nocs import frame_id_of, list_frames, read_nocs_frame
    from shapo_cli.io.nocs_labels import GroundTruthReader

    reader = GroundTruthReader(obj_models)
    frames: dict[str, FrameResult] = {}
    poses: dict[str, FramePoses] = {}
    excluded: list[str] = []
    listed = list_frames(root)
    prefixes = [p for p in listed if reader.available(p)]
    for p in listed:
        if not reader.available(p):
            excluded.append(frame_id_of(p, root))
            reader.warnings.add(
                "no_annotations", "frames without a label pickle, coord map or mask (skipped)", str(p)
            )
    if not prefixes:
        raise ShapoError(
            f"{root}: a NOCS image folder without ground-truth poses, label pickles or NOCS maps: pass the folder "
            "of GT pickles (gts/real_test/results_*.pkl or gts/val/ from the NOCS release), a folder with "
            "object-deformnet's labels (<frame>_label.pkl), frames with their _coord.png, or a folder converted "
            "to pose JSONs (<frame>_poses.json)"
        )
    for prefix in prefixes:
        frame = read_nocs_frame(prefix, root=root)
        fp = frame.poses if frame.poses is not None else reader.read(prefix, frame)
        fid = frame_id_of(prefix, root)
        if fp is None:
            excluded.append(fid)
            continue
        frames[fid] = frame_result_from_poses(fid, fp, None)
        poses[fid] = fp
    for e in reader.warnings.as_list():
        warnings.add("gt_" + e["kind"], e["message"], None, e["count"])
        for ex in e["examples"]:
            warnings.add("gt_" + e["kind"], e["message"], ex, 0)
    if not frames:
        raise ShapoError(f"{root}: no frame's ground truth could be read or derived")
    return GroundTruth("nocs_frames", frames, poses, excluded)


def read_ground_truth(
    path: str | os.PathLike, warnings: WarningLog, obj_models: str | os.PathLike | None = None
) -> GroundTruth:
    """GT from a ``shapo synth`` folder (pose JSONs), GT pickles, object-deformnet test labels, or a published
    NOCS image folder (``read_nocs_folder_ground_truth``; ``obj_models``: the release's model folder)."""
    root = Path(path)
    if not root.exists():
        raise ShapoError(f"{root}: ground truth not found")
    if root.is_file():
        if root.suffix == ".pkl":
            frames = read_result_pickles([root], warnings, with_predictions=False)
            return GroundTruth("result_pickles", {f.frame_id: f for f in frames})
        pose = read_poses(root)
        fid = pose.frame_id or root.stem
        return GroundTruth("poses", {fid: frame_result_from_poses(fid, pose, None)}, {fid: pose})
    poses = read_pose_folder(root)
    if poses:
        frames = {fid: frame_result_from_poses(fid, fp, None) for fid, (_, fp) in poses.items()}
        return GroundTruth("poses", frames, {fid: fp for fid, (_, fp) in poses.items()})
    pkls = sorted(root.glob(RESULT_PICKLE_GLOB))
    if pkls:
        frames = read_result_pickles(pkls, warnings, with_predictions=False)
        return GroundTruth("result_pickles", _unique_ids(frames))
    first_label = next(root.rglob("*" + LABEL_PICKLE_SUFFIX), None)
    images = _looks_like_nocs_images(root)
    if first_label is not None and (not images or _is_test_label(first_label)):
        return GroundTruth("label_pickles", _unique_ids(read_label_pickles(root, warnings)))
    if images:
        return read_nocs_folder_ground_truth(root, warnings, obj_models)
    raise ShapoError(f"{root}: no ground truth found (no *_poses.json, results_*.pkl or *_label.pkl)")


def _unique_ids(frames: list[FrameResult]) -> dict[str, FrameResult]:
    out: dict[str, FrameResult] = {}
    for f in frames:
        if f.frame_id in out:
            raise ShapoError(f"ground truth: frame id {f.frame_id!r} appears twice")
        out[f.frame_id] = f
    return out


# --------------------------------------------------------------------------------------------- frame ids
def _flat(key: str) -> str:
    return key.replace("\\", "/").strip("/").replace("/", "_")


class FrameMatcher:
    """Finds the ground-truth frame of a prediction id: exact, then ``/`` as ``_``, then a unique suffix."""

    def __init__(self, gt_ids: Iterable[str]) -> None:
        self.exact = {k: k for k in gt_ids}
        self.flat: dict[str, list[str]] = {}
        self.suffix: dict[str, set[str]] = {}
        for k in self.exact:
            f = _flat(k)
            self.flat.setdefault(f, []).append(k)
            tokens = f.split("_")
            for n in range(1, len(tokens)):
                self.suffix.setdefault("_".join(tokens[n:]), set()).add(k)

    def match(self, pred_id: str) -> str | None:
        if pred_id in self.exact:
            return pred_id
        f = _flat(pred_id)
        hits = self.flat.get(f)
        if hits and len(hits) == 1:
            return hits[0]
        cand = self.suffix.get(f)
        if cand:
            if len(cand) > 1:
                raise ShapoError(
                    f"prediction frame {pred_id!r} matches several ground-truth frames: {sorted(cand)[:3]}"
                )
            return next(iter(cand))
        tokens = f.split("_")
        for n in range(1, len(tokens)):
            hits = self.flat.get("_".join(tokens[n:]))
            if hits:
                if len(hits) > 1:
                    raise ShapoError(f"prediction frame {pred_id!r} matches several ground-truth frames")
                return hits[0]
        return None
