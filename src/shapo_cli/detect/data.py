"""Detector training data: NOCS-layout folders (``shapo synth``'s or the published CAMERA25 / REAL275) -> cached,
augmented tensors.

Ground truth: a frame's ``_poses.json`` when there is one, else what the release ships (object-deformnet's
``_label.pkl``, else the NOCS map aligned to depth; ``io.nocs_labels.GroundTruthReader``).

Frames are read once (``io.nocs``), resized to the network's input size with the intrinsics scaled alike, and
kept in memory as uint8 / uint16 arrays. Augmentation (colour jitter, depth noise and holes, random zoom/shift)
changes only the image and the intrinsics: the 3-D poses stay as they are. Every sample's randomness is a
function of (seed, epoch, index), so a data-parallel run and a single process see identical samples.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch

from shapo_cli.categories import CATEGORIES
from shapo_cli.detect.config import OUTPUT_STRIDE, AugmentConfig, DetectConfig
from shapo_cli.detect.losses import IGNORE_INDEX
from shapo_cli.detect.model import reference_depth_np
from shapo_cli.detect.targets import ObjectTarget, build_targets, mirror_target, object_target
from shapo_cli.errors import ShapoError
from shapo_cli.io.nocs import list_frames, poses_path, read_nocs_frame
from shapo_cli.io.nocs_labels import GroundTruthReader, GTWarnings, LabelFileError
from shapo_cli.types import FramePoses, Intrinsics, RGBDFrame


# ------------------------------------------------------------------------------------------------ codes
@dataclass(frozen=True, eq=False)
class CodeTable:
    """Shape and appearance code targets of the training instances: name -> (z_sdf (D,), z_tex (D,))."""

    codes: dict[str, tuple[np.ndarray, np.ndarray]]
    source: str = "<codes>"

    @classmethod
    def from_prior(cls, prior, source: str = "<prior>") -> CodeTable:
        """Every instance of a ``prior.database.Prior``."""
        return cls(
            {
                n: (prior.z_sdf[i].numpy().copy(), prior.z_tex[i].numpy().copy())
                for i, n in enumerate(prior.names)
            },
            source,
        )

    @classmethod
    def from_file(cls, path: str | Path | None = None) -> CodeTable:
        """The instance codes of a prior database file (None: the shipped default prior)."""
        from shapo_cli.prior.database import default_prior_path, load_prior

        return cls.from_prior(load_prior(path), str(path or default_prior_path()))

    @property
    def latent_dim(self) -> int:
        return int(next(iter(self.codes.values()))[0].shape[0]) if self.codes else 0

    def missing(self, names: set[str]) -> list[str]:
        return sorted(n for n in names if n not in self.codes)

    def resolve(self, model_id: str | None, category: str) -> str | None:
        """The code name of a ground-truth ``model_id``: itself, else ``CATEGORY_MODELID`` (how ``fit-prior
        --meshes`` names ShapeNet models whose ids do not start with their category); None if neither is known."""
        if model_id is None:
            return None
        for name in (model_id, f"{category}_{model_id}"):
            if name in self.codes:
                return name
        return None

    def stats(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per-dimension mean and std of z_sdf and z_tex (std floored at 1e-3)."""
        s = np.stack([v[0] for v in self.codes.values()])
        t = np.stack([v[1] for v in self.codes.values()])
        return s.mean(0), np.maximum(s.std(0), 1e-3), t.mean(0), np.maximum(t.std(0), 1e-3)


# ---------------------------------------------------------------------------------------------- frames
def resize_intrinsics(K: Intrinsics, width: int, height: int) -> Intrinsics:
    """Intrinsics of the image resized to (width, height); pixel centres stay at integer coordinates."""
    sx, sy = width / K.width, height / K.height
    return Intrinsics(K.fx * sx, K.fy * sy, (K.cx + 0.5) * sx - 0.5, (K.cy + 0.5) * sy - 0.5, width, height)


@dataclass(frozen=True)
class InputGeometry:
    """How a frame becomes the network input: resized by ``scale`` to ``resized`` (W, H), then cropped / padded
    to the input size, ``input[y, x] = resized[y + oy, x + ox]`` (negative offsets pad).

    With a canonical focal length the scale is ``focal / fx``: every camera then shows objects at the apparent
    size the network was trained with, which is what makes metric scale and depth cues camera-agnostic.
    """

    frame: Intrinsics
    resized: tuple[int, int]
    offset: tuple[int, int]
    input: Intrinsics

    @classmethod
    def of(cls, K: Intrinsics, width: int, height: int, focal: float | None = None) -> InputGeometry:
        if focal is None:
            W1, H1 = width, height
        else:
            s = float(focal) / K.fx
            W1, H1 = max(1, round(K.width * s)), max(1, round(K.height * s))
        ox, oy = (W1 - width) // 2, (H1 - height) // 2
        R = resize_intrinsics(K, W1, H1)
        return cls(K, (W1, H1), (ox, oy), Intrinsics(R.fx, R.fy, R.cx - ox, R.cy - oy, width, height))

    def _place(self, img: np.ndarray, fill) -> np.ndarray:
        (ox, oy), W, H = self.offset, self.input.width, self.input.height
        if (ox, oy) == (0, 0) and img.shape[:2] == (H, W):
            return img
        out = np.full((H, W) + img.shape[2:], fill, dtype=img.dtype)
        x0, y0 = max(0, -ox), max(0, -oy)
        x1, y1 = min(W, img.shape[1] - ox), min(H, img.shape[0] - oy)
        if x1 > x0 and y1 > y0:
            out[y0:y1, x0:x1] = img[y0 + oy : y1 + oy, x0 + ox : x1 + ox]
        return out

    def to_input(self, img: np.ndarray, nearest: bool, fill=0) -> np.ndarray:
        """A frame-sized image -> input-sized (area-averaged colour, or nearest for depth / labels)."""
        if (img.shape[1], img.shape[0]) != self.resized:
            interp = cv2.INTER_NEAREST if nearest else cv2.INTER_AREA
            img = cv2.resize(img, self.resized, interpolation=interp)
        return self._place(img, fill)

    def to_frame(self, labels: np.ndarray, fill=-1) -> np.ndarray:
        """An input-sized label map -> frame-sized (nearest), ``fill`` where the input did not reach."""
        (ox, oy), (W1, H1) = self.offset, self.resized
        back = np.full((H1, W1), fill, dtype=labels.dtype)
        H, W = labels.shape
        x0, y0 = max(0, ox), max(0, oy)
        x1, y1 = min(W1, W + ox), min(H1, H + oy)
        if x1 > x0 and y1 > y0:
            back[y0:y1, x0:x1] = labels[y0 - oy : y1 - oy, x0 - ox : x1 - ox]
        if (W1, H1) != (self.frame.width, self.frame.height):
            back = cv2.resize(back, (self.frame.width, self.frame.height), interpolation=cv2.INTER_NEAREST)
        return back


def fitted_input_size(
    K: Intrinsics, width: int, height: int, focal: float | None = None, multiple: int = 16
) -> tuple[int, int]:
    """The network input (W, H) for a frame: the training size, grown (to a ``multiple``) along any side that
    the frame, resized to the canonical focal length, would overflow - so inference never crops a camera."""
    g = InputGeometry.of(K, width, height, focal)
    W1, H1 = g.resized

    def grow(n: int, base: int) -> int:
        return base if n <= base else -(-n // multiple) * multiple

    return grow(W1, width), grow(H1, height)


def prepare_rgbd(
    color: np.ndarray, depth: np.ndarray, K: Intrinsics, width: int, height: int, focal: float | None = None
) -> tuple[np.ndarray, np.ndarray, InputGeometry]:
    """Colour (area-averaged) and depth (nearest: no mixed depths at edges) at the input size; see InputGeometry."""
    geo = InputGeometry.of(K, width, height, focal)
    c = geo.to_input(color, nearest=False)
    d = geo.to_input(depth.astype(np.float32), nearest=True, fill=0.0)
    return c, d, geo


def semantic_map(frame: RGBDFrame) -> np.ndarray:
    """(H, W) uint8 class ids (0 = background); IGNORE_INDEX on objects without ground truth (e.g. tiny ones)."""
    out = np.zeros(frame.depth.shape, dtype=np.uint8)
    if frame.mask is None:
        return out
    classes = {o.instance_id: o.class_id for o in frame.poses.objects} if frame.poses else {}
    distractors = {r.instance_id for r in frame.meta if r.class_id == 0}
    for iid in np.unique(frame.mask):
        if iid == 0 or iid in distractors:
            continue
        out[frame.mask == iid] = classes.get(int(iid), IGNORE_INDEX)
    return out


@dataclass(frozen=True, eq=False)
class CachedFrame:
    """One frame at the network's input size, with its regression targets' ingredients."""

    frame_id: str
    color: np.ndarray  # (H, W, 3) uint8 RGB
    depth_mm: np.ndarray  # (H, W) uint16 millimetres, 0 = none
    semantic: np.ndarray  # (H, W) uint8
    intrinsics: Intrinsics  # of the cached (input-size) image
    objects: tuple[ObjectTarget, ...]
    gt: FramePoses  # at the frame's own resolution (for evaluation)
    geometry: InputGeometry  # frame -> input (masks map back through it)


@dataclass
class DetectionDataset:
    """Cached frames of one folder plus what was skipped (prefix, reason)."""

    root: Path
    frames: list[CachedFrame]
    skipped: list[tuple[str, str]] = field(default_factory=list)
    warnings: GTWarnings = field(default_factory=GTWarnings)  # counted: derived GT, instances without codes

    def __len__(self) -> int:
        return len(self.frames)


def _check_annotations(prefix: Path, reader: GroundTruthReader) -> str | None:
    """Raw checks of a frame's pose JSON that must stop training (bad class ids); None if fine.

    Returns the missing-GT marker ``"no-gt"`` when there is no pose JSON and nothing ``reader`` can derive ground
    truth from (a label pickle or a coord map), ``"derived"`` when there is no pose JSON but one of those.
    """
    path = poses_path(prefix)
    if not path.exists():
        return "derived" if reader.available(prefix) else "no-gt"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError):
        return None  # unreadable: a corrupt frame, skipped when read
    for i, obj in enumerate(data.get("objects", []) if isinstance(data, dict) else []):
        cid = obj.get("class_id") if isinstance(obj, dict) else None
        cat = obj.get("category") if isinstance(obj, dict) else None
        if cid is not None and not (isinstance(cid, int) and 1 <= cid <= len(CATEGORIES)):
            raise ShapoError(f"{path}: objects/{i}: class id {cid!r} outside 1..{len(CATEGORIES)}")
        if cat is not None and cat not in CATEGORIES:
            raise ShapoError(
                f"{path}: objects/{i}: unknown category {cat!r}; expected one of {', '.join(CATEGORIES)}"
            )
    return None


def _read_one(
    prefix: Path,
    root: Path,
    width: int,
    height: int,
    focal: float | None,
    reader: GroundTruthReader,
    codes: CodeTable | None,
    warnings: GTWarnings,
):
    frame = read_nocs_frame(prefix, root=root)
    for r in frame.meta:
        if not 0 <= r.class_id <= len(CATEGORIES):
            raise ShapoError(
                f"{prefix}_meta.txt: instance {r.instance_id}: class id {r.class_id} outside 0..6"
            )
    if frame.poses is None:
        poses = reader.read(prefix, frame)
        if poses is None:
            return None  # skipped; counted in reader.warnings
        frame = dataclasses.replace(frame, poses=poses)
    if codes is not None:
        # Instances whose model has no codes are left out of the targets; their pixels become IGNORE_INDEX.
        kept = []
        for o in frame.poses.objects:
            name = codes.resolve(o.model_id, o.category)
            if name is None:
                warnings.add(
                    "no_codes",
                    f"instances whose model has no codes in {codes.source} (left out of the targets)",
                    f"{frame.frame_id} #{o.instance_id} ({o.model_id})",
                )
            else:
                kept.append(dataclasses.replace(o, model_id=name))
        warnings.tally("instances", len(frame.poses.objects))
        frame = dataclasses.replace(frame, poses=dataclasses.replace(frame.poses, objects=tuple(kept)))
    color, depth, geo = prepare_rgbd(frame.color, frame.depth, frame.intrinsics, width, height, focal)
    sem = geo.to_input(semantic_map(frame), nearest=True, fill=IGNORE_INDEX)
    depth_mm = np.clip(np.rint(depth * 1000.0), 0, 65535).astype(np.uint16)
    # Keep only the annotations of the full-size frame: its images (~7 MB with the NOCS map) would otherwise
    # stay alive until every frame is read (measured: 10 GB per process for 3400 frames, OOM under torchrun).
    light = RGBDFrame(
        np.zeros((1, 1, 3), np.uint8),
        np.zeros((1, 1), np.float32),
        frame.intrinsics,
        frame.frame_id,
        poses=frame.poses,
    )
    return light, np.ascontiguousarray(color), depth_mm, np.ascontiguousarray(sem), geo


def load_dataset(
    root: str | Path,
    codes: CodeTable | None,
    cfg: DetectConfig,
    progress: Callable[[int, int], None] | None = None,
    max_frames: int | None = None,
    workers: int = 2,
    ground_truth: GroundTruthReader | None = None,
) -> DetectionDataset:
    """Read and cache every frame under ``root`` (NOCS layout; ground truth from ``_poses.json``, else from the
    release's label pickles or NOCS maps through ``ground_truth``, default ``GroundTruthReader()``).

    Fatal (ShapoError before training): no frames, frames without any ground truth, class ids outside 1..6, a
    label pickle that is not one, and more than ``cfg.train.max_missing_codes`` of the instances without codes
    in ``codes`` (None: codes are not needed, e.g. evaluation); instances without codes under that share are
    left out with a counted warning (``warnings``). Frames that cannot be read (corrupt PNG, truncated JSON) are
    skipped and listed in ``skipped``; frames whose ground truth cannot be derived are skipped and counted.
    """
    root = Path(root)
    reader = ground_truth if ground_truth is not None else GroundTruthReader()
    prefixes = list_frames(root)
    if max_frames is not None:
        prefixes = prefixes[:max_frames]
    if not prefixes:
        raise ShapoError(f"{root}: no frames (no *_color.png at any depth)")
    no_gt = [p for p in prefixes if _check_annotations(p, reader) == "no-gt"]
    if no_gt:
        raise ShapoError(
            f"{root}: {len(no_gt)} of {len(prefixes)} frames have no ground truth (e.g. {no_gt[0]}: no "
            f"{no_gt[0].name}_poses.json, _label.pkl or _coord.png); the detector trains on frames with the "
            "project's pose JSON (see docs/formats.md, 'Pose JSON') or the published NOCS layout's labels or NOCS maps"
        )
    tr = cfg.train
    read = []
    skipped: list[tuple[str, str]] = []
    warnings = reader.warnings

    def job(p: Path):
        try:
            res = _read_one(p, root, tr.input_width, tr.input_height, tr.focal, reader, codes, warnings)
            return p, res, None
        except LabelFileError:
            raise
        except ShapoError as exc:
            if "class id" in str(exc):
                raise
            return p, None, str(exc)
        except (OSError, ValueError, cv2.error) as exc:
            return p, None, f"{type(exc).__name__}: {exc}"

    with ThreadPoolExecutor(max(1, workers)) as pool:
        for k, (p, res, err) in enumerate(pool.map(job, prefixes)):
            if err is not None:
                skipped.append((str(p), err))
            elif res is not None:
                read.append(res)
            if progress:
                progress(k + 1, len(prefixes))
    if not read:
        first = skipped[0][1] if skipped else "; ".join(warnings.lines()[:2])
        raise ShapoError(f"{root}: none of its {len(prefixes)} frames could be read (first: {first})")
    if codes is not None:
        n_all, n_missing = warnings.count("instances"), warnings.count("no_codes")
        if n_missing > tr.max_missing_codes * max(n_all, 1):
            examples = ", ".join(warnings.entries["no_codes"]["examples"][:3])
            raise ShapoError(
                f"{root}: {n_missing} of {n_all} instances ({100 * n_missing / max(n_all, 1):.1f} %, more than "
                f"the {100 * tr.max_missing_codes:g} % allowed by train.max_missing_codes) have no "
                f"shape/appearance codes in {codes.source} (e.g. {examples}); train the detector on the "
                "instances the prior was fitted on, or fit their codes into the prior first"
            )
        stats = codes.stats()
    frames = []
    for frame, color, depth_mm, sem, geo in read:
        objs = []
        for o in frame.poses.objects:
            if codes is not None:
                zs, zt = codes.codes[o.model_id]
                zs = (zs - stats[0]) / stats[1]
                zt = (zt - stats[2]) / stats[3]
            else:
                zs = zt = np.zeros(cfg.model.latent_dim, dtype=np.float32)
            objs.append(object_target(o, zs, zt))
        frames.append(
            CachedFrame(frame.frame_id, color, depth_mm, sem, geo.input, tuple(objs), frame.poses, geo)
        )
    return DetectionDataset(root, frames, skipped, warnings)


# ----------------------------------------------------------------------------------------- augmentation
def sample_rng(seed: int, epoch: int, index: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(epoch), int(index)]))


def turn_hue(color: np.ndarray, turn: float) -> np.ndarray:
    """(H, W, 3) uint8 RGB with every hue turned by ``turn`` of the colour circle (HSV; value and saturation
    kept; OpenCV's 8-bit hue has 180 steps, so the turn is rounded to 2°)."""
    steps = int(round(turn * 180.0)) % 180
    if steps == 0:
        return color
    hsv = cv2.cvtColor(np.ascontiguousarray(color), cv2.COLOR_RGB2HSV)
    hsv[..., 0] = ((hsv[..., 0].astype(np.int16) + steps) % 180).astype(np.uint8)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)


def augment(
    color: np.ndarray, depth: np.ndarray, semantic: np.ndarray, K: Intrinsics, cfg: AugmentConfig, rng
) -> tuple[np.ndarray, np.ndarray, np.ndarray, Intrinsics]:
    """Random shift (intrinsics updated), colour jitter (hue turn where ``cfg.hue`` > 0) and noise, depth noise
    and holes.

    color (H, W, 3) uint8, depth (H, W) float32 metres, semantic (H, W) uint8 -> the same, plus new intrinsics.
    """
    H, W = depth.shape
    # No zoom (docs/experiments.md: it contradicts the metric scale the network learns); this draw stood for it
    # and stays, so that a seed gives the augmentations it gave before.
    rng.random()
    tx = rng.uniform(-cfg.max_shift, cfg.max_shift) * W
    ty = rng.uniform(-cfg.max_shift, cfg.max_shift) * H
    M = np.array([[1.0, 0.0, tx], [0.0, 1.0, ty]])
    color = cv2.warpAffine(color, M, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    depth = cv2.warpAffine(depth, M, (W, H), flags=cv2.INTER_NEAREST, borderValue=0.0)
    semantic = cv2.warpAffine(semantic, M, (W, H), flags=cv2.INTER_NEAREST, borderValue=IGNORE_INDEX)
    K = Intrinsics(K.fx, K.fy, K.cx + tx, K.cy + ty, W, H)

    if cfg.hue > 0:
        color = turn_hue(color, rng.uniform(-cfg.hue, cfg.hue))
    c = color.astype(np.float32)
    c *= 1.0 + rng.uniform(-cfg.brightness, cfg.brightness)
    mean = c.mean()
    c = (c - mean) * (1.0 + rng.uniform(-cfg.contrast, cfg.contrast)) + mean
    grey = c.mean(axis=2, keepdims=True)
    c = (c - grey) * (1.0 + rng.uniform(-cfg.saturation, cfg.saturation)) + grey
    if cfg.color_noise > 0:
        c += rng.normal(0.0, cfg.color_noise, c.shape).astype(np.float32)
    color = np.clip(c, 0, 255).astype(np.uint8)

    if cfg.depth_noise > 0:
        depth = depth * (1.0 + rng.normal(0.0, cfg.depth_noise, depth.shape)).astype(np.float32)
    if cfg.depth_holes > 0:
        field_ = rng.random((max(1, H // 16), max(1, W // 16))).astype(np.float32)
        field_ = cv2.resize(field_, (W, H), interpolation=cv2.INTER_LINEAR)
        depth = np.where(field_ < cfg.depth_holes * 2.0 * rng.random(), 0.0, depth).astype(np.float32)
    return color, depth, semantic, K


# --------------------------------------------------------------------------------------------- samples
def to_tensors(color: np.ndarray, depth: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """uint8 (H, W, 3) and metres (H, W) -> (3, H, W) float in [0, 1] and (1, H, W) float metres."""
    c = torch.from_numpy(np.ascontiguousarray(color)).permute(2, 0, 1).float() / 255.0
    d = torch.from_numpy(np.ascontiguousarray(depth, dtype=np.float32))[None]
    return c, d


def mirror_frame(
    color: np.ndarray,
    depth: np.ndarray,
    semantic: np.ndarray,
    K: Intrinsics,
    objects: tuple[ObjectTarget, ...],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, Intrinsics, tuple[ObjectTarget, ...]]:
    """The frame mirrored left-right: pixel u -> W - 1 - u, so cx -> W - 1 - cx; the camera frame is reflected in
    x and each target with it (``mirror_target``). Arrays as ``augment`` takes them."""
    W = depth.shape[1]
    K = Intrinsics(K.fx, K.fy, W - 1 - K.cx, K.cy, K.width, K.height)
    flip = (np.ascontiguousarray(a[:, ::-1]) for a in (color, depth, semantic))
    return (*flip, K, tuple(mirror_target(o) for o in objects))


def make_sample(
    frame: CachedFrame, cfg: DetectConfig, rng: np.random.Generator | None
) -> dict[str, torch.Tensor]:
    """One training sample: inputs and targets (augmented when ``rng`` is given and augmentation is enabled)."""
    color, depth, sem, K, objects = (
        frame.color,
        frame.depth_mm.astype(np.float32) / 1000.0,
        frame.semantic,
        frame.intrinsics,
        frame.objects,
    )
    if rng is not None and cfg.augment.enabled:
        if cfg.augment.flip > 0 and rng.random() < cfg.augment.flip:
            color, depth, sem, K, objects = mirror_frame(color, depth, sem, K, objects)
        color, depth, sem, K = augment(color, depth, sem, K, cfg.augment, rng)
    c, d = to_tensors(color, depth)
    t = build_targets(objects, K, reference_depth_np(depth, OUTPUT_STRIDE), cfg.targets, cfg.model.latent_dim)
    t["semantic"] = torch.from_numpy(np.ascontiguousarray(sem).astype(np.int64))
    return {"color": c, "depth": d, **t}


def collate(samples: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    return {k: torch.stack([s[k] for s in samples]) for k in samples[0]}


def epoch_batches(
    n: int, global_batch: int, epoch: int, seed: int, rank: int = 0, world: int = 1
) -> list[list[int]]:
    """This rank's batches of one epoch: a seeded permutation cut into global batches (the incomplete last one
    dropped), each split by striding over the ranks. The union over ranks of batch k is global batch k."""
    if global_batch % world:
        raise ShapoError(f"batch size {global_batch} is not divisible by the {world} processes")
    g = torch.Generator().manual_seed(int(seed) * 1000 + int(epoch))
    perm = torch.randperm(n, generator=g).tolist()
    n_batches = n // global_batch
    local = global_batch // world
    batches = []
    for k in range(n_batches):
        chunk = perm[k * global_batch : (k + 1) * global_batch]
        batches.append(chunk[rank::world][:local])
    return batches


def iterate_batches(
    dataset: DetectionDataset, cfg: DetectConfig, batches: list[list[int]], epoch: int, start: int = 0
) -> Iterator[tuple[int, dict[str, torch.Tensor]]]:
    """(batch index, collated batch) from batch ``start`` on."""
    for k in range(start, len(batches)):
        samples = [
            make_sample(dataset.frames[i], cfg, sample_rng(cfg.train.seed, epoch, i)) for i in batches[k]
        ]
        yield k, collate(samples)
