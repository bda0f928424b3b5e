"""Ground truth of the published NOCS folders (CAMERA25, REAL275), which ship no pose JSON: read in one place.

For a frame ``PREFIX`` without ``PREFIX_poses.json`` the ground truth comes, in this order, from

1. **object-deformnet's label** ``PREFIX_label.pkl`` (``mentian/object-deformnet``
   ``preprocess/pose_data.py``): a pickled dict with ``class_ids`` (list of int 1..6), ``instance_ids`` (list
   of mask ids), ``model_list`` (list of model ids), ``scales`` (N,) float32, ``rotations`` (N, 3, 3),
   ``translations`` (N, 3) metres, ``bboxes`` (N, 4) ``[y1, x1, y2, x2]``; its test labels add ``size`` (N, 3,
   the model's extents ``2 max |p|``), ``poses`` (N, 4, 4 sRT) and ``handle_visibility`` (N,). A model point p
   lands at ``scale * R @ p + t`` in the OpenCV camera. Read through ``io.safe_pickle`` (plain data only).
2. **the NOCS authors' derivation** from the frame's own images: each instance's NOCS coordinates (the coord
   map, ``io.nocs.decode_coord``) aligned to its back-projected depth points by a similarity transform,
   Umeyama (1991) inside RANSAC as in object-deformnet ``lib/align.py: estimateSimilarityTransform`` (5-point
   samples, inliers within a tenth of the NOCS points' diameter times the sample's scale, at most 128
   iterations, stopping at 99 % confidence, refused under 10 % inliers, the final fit on the inliers).
   Instances with fewer than 64 pixels of valid depth are left out (``process_data``: "not enough valid depth
   observation"); a frame where an instance with enough depth has too few NOCS pixels, or no consistent
   alignment, is skipped whole (object-deformnet drops such frames too).

Frames: shapo's canonical frame is NOCS's, centred on the tight box with diagonal 1. object-deformnet re-centres
**mugs** on their body (``obj_models/mug_meta.pkl``: per model a shift ``t0`` (3,) and a factor ``s0``, the model
point being ``p' = s0 (p + t0)``), and writes their labels in that frame: ``t' = t - s R t0``, ``s' = s / s0``.
Labels are mapped back with the inverse (``s = s' s0``, ``t = t' + s R t0``), so the pose JSON records hold the
NOCS frame for every class. Without ``mug_meta.pkl`` mugs keep the label's frame (a counted warning).

Sizes (``size`` = metric extents) need each model's canonical extents: from ``obj_models`` (``ModelExtents``:
CAMERA ``train|val/SYNSET/MODEL/model.obj`` vertices, REAL ``real_*/NAME.txt`` box dimensions divided by their
norm, NOCS's own normalisation), else the test label's ``size`` (not for mugs whose frame was mapped back), else
the extents of the instance's observed NOCS points (a counted warning: a partial view underestimates them).
"""

from __future__ import annotations

import dataclasses
import os
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shapo_cli.categories import CATEGORIES, category_of
from shapo_cli.errors import ShapoError
from shapo_cli.io.safe_pickle import load_pickle
from shapo_cli.types import FramePoses, MaskRef, ObjectPose, RGBDFrame

__all__ = [
    "LABEL_SUFFIX",
    "LabelFileError",
    "NocsLabel",
    "label_path",
    "read_label",
    "parse_label",
    "read_mug_meta",
    "find_obj_models",
    "ModelExtents",
    "umeyama",
    "ransac_similarity",
    "GroundTruthReader",
    "GTWarnings",
    "write_ground_truth_poses",
]

LABEL_SUFFIX = "_label.pkl"
MUG_META_NAME = "mug_meta.pkl"
OBJ_MODELS_NAME = "obj_models"
#: object-deformnet ``process_data``: instances with fewer valid depth pixels are left out of the labels.
MIN_DEPTH_PIXELS = 64
#: object-deformnet drops frames with an object box over 600 x 440 of 640 x 480 px (CAMERA rendering errors).
FULL_FRAME_SHARE = (600 / 640, 440 / 480)
#: The CAMERA train mug that object-deformnet leaves out everywhere ("improper mug model").
IMPROPER_MODELS = frozenset({"b9be7cfe653740eb7633a2dd89cec754"})
#: NOCS coord-map pixels written (0, 0, 0) carry no coordinate; they decode to this canonical point.
_NO_COORD = np.array([-0.5, -0.5, 0.5], dtype=np.float32)
#: CAMERA subsets of ``obj_models`` (ShapeNet models, SYNSET/MODEL/model.obj) and REAL ones (NAME.obj + NAME.txt).
CAMERA_SUBSETS = ("train", "val")
REAL_SUBSETS = ("real_train", "real_test")
_MUG = CATEGORIES.index("mug") + 1


class LabelFileError(ShapoError):
    """A label or mug_meta pickle that is not one, or holds objects the data-only unpickler refuses: fatal."""


def label_path(prefix: str | os.PathLike) -> Path:
    """``PREFIX_label.pkl``: object-deformnet's label of the frame."""
    return Path(str(prefix) + LABEL_SUFFIX)


# ---------------------------------------------------------------------------------------------- labels


@dataclass(frozen=True, eq=False)
class NocsLabel:
    """One object-deformnet label file: N instances, poses in the OpenCV camera (metres).

    scales (N,): model -> camera scale (the bbox diagonal of a unit-diagonal model, metres); rotations (N, 3, 3);
    translations (N, 3); bboxes (N, 4) ``[y1, x1, y2, x2]`` or None; sizes (N, 3) canonical extents (test
    labels) or None; handle_visibility (N,) or None.
    """

    source: str
    class_ids: np.ndarray
    instance_ids: np.ndarray
    model_ids: tuple[str, ...]
    scales: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray
    bboxes: np.ndarray | None = None
    sizes: np.ndarray | None = None
    handle_visibility: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.class_ids)


def _numeric(d: dict, key: str, source: str, tail: tuple[int, ...], n: int | None, required: bool = True):
    value = d.get(key)
    if value is None:
        if required:
            raise ShapoError(f"{source}: label field {key!r} missing")
        return None
    try:
        arr = np.asarray(value)
        if arr.dtype == object:
            raise ValueError
        arr = arr.astype(np.float64).reshape((-1, *tail)) if arr.size else np.zeros((0, *tail))
    except (TypeError, ValueError):
        raise ShapoError(
            f"{source}: label field {key!r} is not an array of numbers of shape (N, {tail})"
        ) from None
    if n is not None and len(arr) != n:
        raise ShapoError(f"{source}: label field {key!r} has {len(arr)} entries for {n} instances")
    if not np.all(np.isfinite(arr)):
        raise ShapoError(f"{source}: label field {key!r} contains NaN or inf")
    return arr


def parse_label(d: Any, source: str) -> NocsLabel:
    """An unpickled label dict -> NocsLabel, checked (one-line errors naming ``source`` and the field)."""
    if not isinstance(d, dict):
        raise ShapoError(f"{source}: not an object-deformnet label (a pickled dict), got {type(d).__name__}")
    missing = [k for k in ("class_ids", "instance_ids", "model_list") if k not in d]
    if missing:
        raise ShapoError(f"{source}: not an object-deformnet label (no {', '.join(missing)})")
    class_ids = _numeric(d, "class_ids", source, (), None)
    n = len(class_ids)
    if not np.all(class_ids == np.rint(class_ids)) or np.any((class_ids < 1) | (class_ids > len(CATEGORIES))):
        raise ShapoError(f"{source}: class_ids {class_ids.tolist()} outside 1..{len(CATEGORIES)}")
    instance_ids = _numeric(d, "instance_ids", source, (), n)
    models = d["model_list"]
    if (
        not isinstance(models, list | tuple)
        or len(models) != n
        or not all(isinstance(m, str) for m in models)
    ):
        raise ShapoError(f"{source}: model_list must be {n} strings (one model id per instance)")
    if "scales" in d or "rotations" in d or "translations" in d or "poses" not in d:
        scales = _numeric(d, "scales", source, (), n)
        rotations = _numeric(d, "rotations", source, (3, 3), n)
        translations = _numeric(d, "translations", source, (3,), n)
    else:  # a test label with only sRT poses
        poses = _numeric(d, "poses", source, (4, 4), n)
        scales = np.cbrt(np.linalg.det(poses[:, :3, :3])) if n else np.zeros(0)
        rotations = poses[:, :3, :3] / np.where(scales > 0, scales, 1.0)[:, None, None]
        translations = poses[:, :3, 3]
    for i in range(n):
        R = rotations[i]
        if not scales[i] > 0:
            raise ShapoError(f"{source}: instance {i}: scale {scales[i]} is not positive")
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-3) or np.linalg.det(R) < 0:
            raise ShapoError(f"{source}: instance {i}: rotation is not orthonormal with det +1")
        U, _, Vt = np.linalg.svd(R)  # the labels are float32: the nearest exact rotation
        rotations[i] = U @ Vt
    return NocsLabel(
        source,
        class_ids.astype(np.int64),
        instance_ids.astype(np.int64),
        tuple(models),
        scales,
        rotations,
        translations,
        bboxes=_numeric(d, "bboxes", source, (4,), n, required=False),
        sizes=_numeric(d, "size", source, (3,), n, required=False),
        handle_visibility=_numeric(d, "handle_visibility", source, (), n, required=False),
    )


def read_label(path: str | os.PathLike) -> NocsLabel:
    """Read ``PREFIX_label.pkl`` through the data-only unpickler; ShapoError naming the file when it is not one."""
    try:
        return parse_label(load_pickle(path), str(path))
    except LabelFileError:
        raise
    except ShapoError as exc:
        raise LabelFileError(str(exc)) from None


def read_mug_meta(path: str | os.PathLike) -> dict[str, tuple[np.ndarray, float]]:
    """object-deformnet's ``mug_meta.pkl`` -> {model id: (shift t0 (3,), factor s0)}."""
    d = load_pickle(path)
    if not isinstance(d, dict):
        raise ShapoError(
            f"{path}: expected a dict of model id -> [shift (3,), scale], got {type(d).__name__}"
        )
    out = {}
    for key, value in d.items():
        try:
            shift, s0 = value
            shift = np.asarray(shift, dtype=np.float64).reshape(3)
            s0 = float(s0)
        except (TypeError, ValueError):
            raise LabelFileError(f"{path}: entry {key!r} is not [shift (3,), scale]") from None
        if not (np.all(np.isfinite(shift)) and np.isfinite(s0) and s0 > 0):
            raise LabelFileError(f"{path}: entry {key!r} has a non-finite shift or a non-positive scale")
        out[str(key)] = (shift, s0)
    return out


def find_obj_models(start: str | os.PathLike) -> Path | None:
    """The release's ``obj_models`` folder beside a data folder: ``A/obj_models`` for the nearest ancestor A of
    ``start`` (itself included) that has one (``data/CAMERA/train`` -> ``data/obj_models``), else None."""
    p = Path(start).resolve()
    for a in (p, *p.parents):
        if a.name == OBJ_MODELS_NAME and a.is_dir():
            return a
        cand = a / OBJ_MODELS_NAME
        if cand.is_dir():
            return cand
    return None


# ------------------------------------------------------------------------------------------ model extents


def _obj_vertices(path: Path) -> np.ndarray:
    """The ``v x y z`` lines of a Wavefront OBJ -> (V, 3) float64 (faces and materials are not needed here)."""
    try:
        with open(path, "rb") as f:
            rows = [line[2:].split()[:3] for line in f if line.startswith(b"v ")]
        v = np.asarray(rows, dtype=np.float64).reshape(-1, 3)
    except OSError as exc:
        raise ShapoError(f"{path}: cannot read ({exc.strerror})") from None
    except ValueError:
        raise ShapoError(f"{path}: vertex lines are not 3 numbers each") from None
    if len(v) == 0 or not np.all(np.isfinite(v)):
        raise ShapoError(f"{path}: no finite vertices")
    return v


def read_real_box(path: str | os.PathLike) -> np.ndarray:
    """A REAL model's ``NAME.txt``: its box dimensions in metres (3,)."""
    try:
        dims = np.asarray(Path(path).read_text(encoding="utf-8").split(), dtype=np.float64)
    except (OSError, UnicodeDecodeError) as exc:
        raise ShapoError(f"{path}: cannot read ({exc})") from None
    except ValueError:
        raise ShapoError(f"{path}: expected three box dimensions in metres") from None
    if dims.shape != (3,) or not np.all(np.isfinite(dims)) or np.any(dims <= 0):
        raise ShapoError(f"{path}: expected three positive box dimensions in metres, got {dims.tolist()}")
    return dims


class ModelExtents:
    """Canonical extents (3,) of the release's models by model id, from ``obj_models`` (looked up lazily)."""

    def __init__(self, root: str | os.PathLike | None) -> None:
        self.root = None if root is None else Path(root)
        self._paths: dict[str, Path] | None = None
        self._cache: dict[str, np.ndarray | None] = {}
        self._lock = threading.Lock()

    def _index(self) -> dict[str, Path]:
        if self._paths is None:
            paths: dict[str, Path] = {}
            if self.root is not None and self.root.is_dir():
                for sub in CAMERA_SUBSETS:
                    for obj in sorted((self.root / sub).glob("*/*/model.obj")):
                        paths.setdefault(obj.parent.name, obj)
                for sub in REAL_SUBSETS:
                    for txt in sorted((self.root / sub).glob("*.txt")):
                        paths.setdefault(txt.stem, txt)
            self._paths = paths
        return self._paths

    def get(self, model_id: str) -> np.ndarray | None:
        with self._lock:
            if model_id in self._cache:
                return self._cache[model_id]
            path = self._index().get(model_id)
        ext = None
        if path is not None:
            if path.suffix == ".txt":
                dims = read_real_box(path)
                ext = dims / np.linalg.norm(dims)
            else:
                v = _obj_vertices(path)
                ext = v.max(0) - v.min(0)
        with self._lock:
            self._cache[model_id] = ext
        return ext


# ------------------------------------------------------------------------------------------ similarity


def umeyama(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares similarity (Umeyama 1991): dst ≈ s R src + t for src, dst (N, 3) -> (s, R (3, 3), t (3,))."""
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    cov = b.T @ a / len(src)
    U, D, Vt = np.linalg.svd(cov)
    S = np.ones(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[-1] = -1.0
    R = (U * S) @ Vt
    var = float((a * a).sum() / len(src))
    s = float((D * S).sum() / var) if var > 0 else 0.0
    return s, R, mu_d - s * R @ mu_s


def ransac_similarity(
    src: np.ndarray,
    dst: np.ndarray,
    rng: np.random.Generator,
    max_iterations: int = 128,
    confidence: float = 0.99,
    inlier_fraction_of_diameter: float = 0.1,
    min_inlier_ratio: float = 0.1,
) -> tuple[float, np.ndarray, np.ndarray, float] | None:
    """Umeyama inside RANSAC with object-deformnet's parameters -> (s, R, t, inlier ratio), or None when the best
    hypothesis explains under ``min_inlier_ratio`` of the points. src: NOCS points (N, 3); dst: camera points."""
    n = len(src)
    centred = src - src.mean(0)
    threshold = inlier_fraction_of_diameter * 2.0 * float(np.linalg.norm(centred, axis=1).max())
    best_ratio, best = 0.0, np.arange(n)
    for i in range(max_iterations):
        idx = rng.integers(0, n, size=5)
        s, R, t = umeyama(src[idx], dst[idx])
        resid = np.linalg.norm(dst - (s * src @ R.T + t), axis=1)
        inliers = np.flatnonzero(resid < s * threshold)
        ratio = len(inliers) / n
        if ratio > best_ratio:
            best_ratio, best = ratio, inliers
        if 1.0 - (1.0 - best_ratio**5) ** i > confidence:
            break
    if best_ratio < min_inlier_ratio or len(best) < 3:
        return None
    s, R, t = umeyama(src[best], dst[best])
    return s, R, t, best_ratio


# ---------------------------------------------------------------------------------------- ground truth


@dataclass
class GTWarnings:
    """Counted warnings of a ground-truth read, by kind: message, count, a few examples (frames, instances)."""

    entries: dict[str, dict[str, Any]] = field(default_factory=dict)
    totals: dict[str, int] = field(default_factory=dict)  # plain tallies beside the warnings (instances read)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def tally(self, kind: str, n: int = 1) -> None:
        with self._lock:
            self.totals[kind] = self.totals.get(kind, 0) + int(n)

    def add(self, kind: str, message: str, example: str | None = None, count: int = 1) -> None:
        with self._lock:
            e = self.entries.setdefault(kind, {"kind": kind, "message": message, "count": 0, "examples": []})
            e["count"] += count
            if example is not None and len(e["examples"]) < 5:
                e["examples"].append(example)

    def count(self, kind: str) -> int:
        return int(self.entries.get(kind, {}).get("count", self.totals.get(kind, 0)))

    def as_list(self) -> list[dict[str, Any]]:
        return [dict(v, examples=list(v["examples"])) for v in self.entries.values()]

    def lines(self) -> list[str]:
        return [
            f"{e['count']} x {e['message']}"
            + (f" (e.g. {', '.join(e['examples'])})" if e["examples"] else "")
            for e in self.entries.values()
        ]


def _bbox_2d(mask: np.ndarray) -> tuple[int, int, int, int]:
    ys, xs = np.nonzero(mask)
    return int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1


class GroundTruthReader:
    """Ground truth of NOCS-layout frames without a pose JSON: label pickle, else the coord-map derivation.

    ``obj_models``: the release's model folder (None: looked up beside each frame, ``find_obj_models``; False:
    none); its ``mug_meta.pkl`` and model extents are used as the module docstring says. ``seed`` fixes the
    RANSAC draws per frame. Warnings are counted in ``warnings``; safe to call from several threads.
    """

    def __init__(
        self,
        obj_models: str | os.PathLike | None | bool = None,
        mug_meta: str | os.PathLike | None = None,
        seed: int = 0,
        min_depth_pixels: int = MIN_DEPTH_PIXELS,
        use_labels: bool = True,
    ) -> None:
        self._obj_models_arg = obj_models
        self._mug_meta_arg = mug_meta
        self.seed = int(seed)
        self.min_depth_pixels = int(min_depth_pixels)
        self.use_labels = use_labels
        self.warnings = GTWarnings()
        self._lock = threading.Lock()
        self._resolved: dict[str, tuple[ModelExtents, dict | None]] = {}

    # -- context: obj_models and mug_meta for a frame
    def _context(self, prefix: Path) -> tuple[ModelExtents, dict[str, tuple[np.ndarray, float]] | None]:
        arg = self._obj_models_arg
        if arg is False:
            root = None
        elif arg is None or arg is True:
            root = find_obj_models(prefix.parent)
        else:
            root = Path(arg)
            if not root.is_dir():
                raise ShapoError(f"{root}: obj_models folder not found")
        key = str(root)
        with self._lock:
            if key in self._resolved:
                return self._resolved[key]
            meta_path = Path(self._mug_meta_arg) if self._mug_meta_arg else None
            if meta_path is None and root is not None and (root / MUG_META_NAME).is_file():
                meta_path = root / MUG_META_NAME
            mug_meta = read_mug_meta(meta_path) if meta_path is not None else None
            self._resolved[key] = (ModelExtents(root), mug_meta)
            return self._resolved[key]

    def available(self, prefix: str | os.PathLike) -> bool:
        """Whether the frame has something to derive ground truth from (a label pickle or a coord map)."""
        return (self.use_labels and label_path(prefix).is_file()) or Path(
            str(prefix) + "_coord.png"
        ).is_file()

    def read(self, prefix: str | os.PathLike, frame: RGBDFrame) -> FramePoses | None:
        """The frame's ground truth; None when the frame is to be skipped (counted in ``warnings``)."""
        prefix = Path(prefix)
        extents, mug_meta = self._context(prefix)
        if self.use_labels and label_path(prefix).is_file():
            return self._from_label(read_label(label_path(prefix)), frame, extents, mug_meta)
        if frame.nocs is None or frame.mask is None:
            self.warnings.add(
                "no_annotations", "frames without a label pickle, coord map or mask (skipped)", frame.source
            )
            return None
        return self._derive(prefix, frame, extents)

    # -- extents of one instance
    def _extents(
        self,
        model_id: str,
        extents: ModelExtents,
        label_size: np.ndarray | None,
        nocs_pts: np.ndarray | None,
        where: str,
    ) -> np.ndarray | None:
        ext = extents.get(model_id)
        if ext is None and label_size is not None:
            ext = np.asarray(label_size, dtype=np.float64)
        if ext is None and nocs_pts is not None and len(nocs_pts):
            ext = 2.0 * np.abs(nocs_pts).max(0)
            self.warnings.add(
                "extents_from_nocs_map",
                "instances whose model is not in obj_models: extents from the observed NOCS points "
                "(a partial view underestimates them)",
                where,
            )
        if ext is None or not np.all(ext > 0):
            return None
        return ext

    def _object(self, iid, cid, model_id, s, R, t, ext, mask, handle) -> ObjectPose:
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, t
        visible = None if mask is None else int(mask.sum())
        return ObjectPose(
            instance_id=int(iid),
            category=category_of(int(cid)),
            camera_T_object=T,
            size=np.asarray(ext, dtype=np.float64) * float(s),
            scale=float(s),
            mask=MaskRef(id=int(iid)),
            model_id=model_id,
            handle_visible=handle,
            visible_pixels=visible,
            bbox_2d=None if not visible else _bbox_2d(mask),
        )

    def _from_label(self, label: NocsLabel, frame: RGBDFrame, extents: ModelExtents, mug_meta) -> FramePoses:
        objects = []
        for i in range(len(label)):
            cid, model = int(label.class_ids[i]), label.model_ids[i]
            s, R, t = float(label.scales[i]), label.rotations[i], label.translations[i].copy()
            where = f"{label.source}#{i} ({model})"
            label_size = None if label.sizes is None else label.sizes[i]
            if cid == _MUG:
                if mug_meta is not None and model in mug_meta:
                    shift, s0 = mug_meta[model]
                    s = s * s0
                    t = t + s * R @ shift
                    label_size = None  # the label's size is of the re-centred model
                else:
                    self.warnings.add(
                        "mug_frame_recentred",
                        "mugs kept in object-deformnet's re-centred frame (no mug_meta.pkl entry)",
                        where,
                    )
            mask = None if frame.mask is None else frame.mask == int(label.instance_ids[i])
            pts = None
            if frame.nocs is not None and mask is not None:
                pts = frame.nocs[mask]
                pts = pts[np.any(pts != _NO_COORD, axis=1)]
            ext = self._extents(model, extents, label_size, pts, where)
            if ext is None:
                self.warnings.add("no_extents", "instances without known extents (skipped)", where)
                continue
            handle = None
            if label.handle_visibility is not None and cid == _MUG:
                handle = bool(label.handle_visibility[i])
            objects.append(self._object(label.instance_ids[i], cid, model, s, R, t, ext, mask, handle))
        return FramePoses(frame.intrinsics, tuple(objects), frame.frame_id, {"ground_truth": "label_pickle"})

    def _derive(self, prefix: Path, frame: RGBDFrame, extents: ModelExtents) -> FramePoses | None:
        K = frame.intrinsics
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, *str(frame.frame_id).encode()]))
        valid_depth = frame.depth > 0
        ids_present = set(np.unique(frame.mask).tolist()) - {0}
        objects = []
        for row in frame.meta:
            iid, cid = int(row.instance_id), int(row.class_id)
            if cid == 0 or iid not in ids_present or row.model_id in IMPROPER_MODELS:
                continue
            where = f"{frame.source} instance {iid} ({row.model_id})"
            inst = frame.mask == iid
            x0, y0, x1, y1 = _bbox_2d(inst)
            if x1 - x0 > FULL_FRAME_SHARE[0] * K.width or y1 - y0 > FULL_FRAME_SHARE[1] * K.height:
                self.warnings.add(
                    "full_frame_objects",
                    "frames with an object covering the whole image (a CAMERA rendering error; skipped)",
                    where,
                )
                return None
            sel = inst & valid_depth
            if int(sel.sum()) < self.min_depth_pixels:
                self.warnings.add(
                    "occluded_instances",
                    f"instances with fewer than {self.min_depth_pixels} pixels of valid depth (left out)",
                    where,
                )
                continue
            vs, us = np.nonzero(sel)
            nocs = frame.nocs[vs, us]
            has = np.any(nocs != _NO_COORD, axis=1)
            if int(has.sum()) < self.min_depth_pixels:
                self.warnings.add(
                    "sparse_nocs_frames",
                    "frames whose NOCS map is too sparse to derive a pose (skipped)",
                    f"{frame.source} (instance {iid}: {int(has.sum())} NOCS pixels)",
                )
                return None
            z = frame.depth[vs, us].astype(np.float64)[has]
            cam = np.stack([(us[has] - K.cx) * z / K.fx, (vs[has] - K.cy) * z / K.fy, z], axis=1)
            src = nocs[has].astype(np.float64)
            fit = ransac_similarity(src, cam, rng)
            if fit is None:
                self.warnings.add(
                    "unaligned_frames",
                    "frames where an instance's NOCS map and depth do not align (skipped)",
                    f"{frame.source} (instance {iid})",
                )
                return None
            s, R, t, _ = fit
            ext = self._extents(row.model_id, extents, None, src, where)
            if ext is None:
                self.warnings.add("no_extents", "instances without known extents (skipped)", where)
                continue
            objects.append(self._object(iid, cid, row.model_id, s, R, t, ext, inst, None))
        if not objects:
            self.warnings.add(
                "no_instances",
                "frames without an instance to derive ground truth for (skipped)",
                frame.source,
            )
            return None
        return FramePoses(K, tuple(objects), frame.frame_id, {"ground_truth": "nocs_alignment"})


#: Warning kinds that mean a whole frame was skipped.
SKIPPED_FRAME_KINDS = (
    "no_annotations",
    "full_frame_objects",
    "sparse_nocs_frames",
    "unaligned_frames",
    "no_instances",
)


@dataclass
class ConversionSummary:
    """What ``write_ground_truth_poses`` did: frames written, already there, skipped, and the warnings."""

    written: int = 0
    existing: int = 0
    skipped: int = 0
    warnings: GTWarnings = field(default_factory=GTWarnings)


def write_ground_truth_poses(
    root: str | os.PathLike,
    reader: GroundTruthReader | None = None,
    overwrite: bool = False,
    progress: Any = None,
) -> ConversionSummary:
    """Write ``PREFIX_poses.json`` once for every frame under ``root`` that has none (``overwrite``: all of them),
    from its label pickle or NOCS map, so later reads skip the derivation. Each file is written atomically;
    frames whose ground truth cannot be derived get no file and are counted. ``progress(done, total)``."""
    from shapo_cli.io.nocs import list_frames, poses_path, read_nocs_frame
    from shapo_cli.io.poses import write_poses

    reader = reader if reader is not None else GroundTruthReader()
    prefixes = list_frames(root)
    if not prefixes:
        raise ShapoError(f"{root}: no frames (no *_color.png at any depth)")
    out = ConversionSummary(warnings=reader.warnings)
    for k, prefix in enumerate(prefixes):
        target = poses_path(prefix)
        if target.exists() and not overwrite:
            out.existing += 1
        else:
            frame = read_nocs_frame(prefix, root=root)
            frame = frame if not target.exists() else dataclasses.replace(frame, poses=None)
            poses = reader.read(prefix, frame)
            if poses is None:
                out.skipped += 1
            else:
                write_poses(target, poses)
                out.written += 1
        if progress is not None:
            progress(k + 1, len(prefixes))
    return out
