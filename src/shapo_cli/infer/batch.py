"""``shapo infer`` on files: find the captures, split them into shards, run the engine, record failures.

Inputs (``find_captures``):

- a colour image with ``depth`` (and ``intrinsics``): one user capture;
- a NOCS-layout frame prefix (``…/0000`` or ``…/0000_color.png``; intrinsics from its ``_poses.json``, the
  path's CAMERA/Real folder, or ``intrinsics``);
- a folder: every NOCS-layout frame under it (``*_color.png`` + ``*_depth.png``, any depth; frame id = the
  prefix relative to the folder), or else ``rgb/`` (or ``color/``, ``image/``…) and ``depth/`` subfolders with
  files of matching stems; intrinsics from ``intrinsics`` or an ``intrinsics.{yaml,yml,json,txt}`` in the
  folder.

Run bookkeeping (in OUT): ``errors.json`` (one record per failed frame: frame, file, reason; ``[]`` when all
succeeded), ``summary.json`` (counts, timings, throughput) and ``infer_config.yaml``; with ``--shard K/N`` their
names carry ``.shard-K-of-N``. Runs into one OUT merge their records by frame id (under a lock file): the
frames a run does not attempt keep the records of the run that last did. A frame counts as done when its ``poses.json`` (written last) and every file it
lists exist, so ``resume`` skips finished frames and redoes interrupted ones.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import time
import traceback
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from shapo_cli.errors import ShapoError
from shapo_cli.infer.outputs import (
    DEFAULT_FORMATS,
    MESHES_DIR,
    POSES_NAME,
    frame_dir,
    is_complete,
    write_frame_outputs,
)
from shapo_cli.io.atomic import write_text_atomic
from shapo_cli.io.nocs import COLOR_SUFFIX, DEPTH_SUFFIX, list_frames
from shapo_cli.types import RGBDFrame

COLOR_DIRS = ("rgb", "color", "colour", "image", "images")
DEPTH_DIRS = ("depth",)
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
DEPTH_FILE_SUFFIXES = (".png", ".npy", ".exr")
INTRINSICS_NAMES = ("intrinsics.yaml", "intrinsics.yml", "intrinsics.json", "intrinsics.txt")


@dataclass(frozen=True)
class Capture:
    """One frame to process: NOCS prefix (``depth`` None) or a colour/depth pair, and where its intrinsics are."""

    frame_id: str
    color: Path  # a NOCS frame prefix, or the colour image of a pair
    depth: Path | None = None
    intrinsics: Path | None = None

    @property
    def source(self) -> str:
        return str(self.color) if self.depth is not None else str(self.color) + COLOR_SUFFIX


# ----------------------------------------------------------------------------------------- discovery
def _folder_intrinsics(folder: Path) -> Path | None:
    return next((folder / n for n in INTRINSICS_NAMES if (folder / n).is_file()), None)


def _pairs_in(folder: Path) -> list[tuple[str, Path, Path]]:
    cdir = next((folder / d for d in COLOR_DIRS if (folder / d).is_dir()), None)
    ddir = next((folder / d for d in DEPTH_DIRS if (folder / d).is_dir()), None)
    if cdir is None or ddir is None:
        return []
    depths = {p.stem: p for p in ddir.iterdir() if p.suffix.lower() in DEPTH_FILE_SUFFIXES and p.is_file()}
    pairs = []
    for c in sorted(cdir.iterdir()):
        if c.suffix.lower() in IMAGE_SUFFIXES and not c.name.startswith(".") and c.stem in depths:
            pairs.append((c.stem, c, depths[c.stem]))
    return pairs


#: Colour file names too generic to name a capture: its folder names it instead (``scene3/color.jpg`` -> scene3).
GENERIC_STEMS = ("color", "colour", "rgb", "image", "img", "frame")


def capture_id(color: Path) -> str:
    """A single capture's frame id: the colour file's stem, or its folder's name when the stem is generic."""
    stem = color.stem
    if stem.lower() in GENERIC_STEMS and color.resolve().parent.name:
        return color.resolve().parent.name
    return stem


def find_captures(
    input_path: str | os.PathLike,
    depth: str | os.PathLike | None = None,
    intrinsics: str | os.PathLike | None = None,
) -> list[Capture]:
    """The captures INPUT names (see the module docstring), sorted; ShapoError when it names none."""
    path = Path(input_path)
    K = Path(intrinsics) if intrinsics is not None else None
    if depth is not None:
        if path.is_dir():
            raise ShapoError(f"{path}: --depth goes with a colour image, not a folder")
        if not path.is_file():
            raise ShapoError(f"{path}: no such colour image")
        if K is None:
            raise ShapoError(
                f"{path}: a colour/depth capture needs --intrinsics (a YAML/JSON/txt camera file)"
            )
        return [Capture(capture_id(path), path, Path(depth), K)]
    if path.is_dir():
        frames = list_frames(path)
        if frames:
            return [Capture(p.relative_to(path).as_posix(), p, None, K) for p in frames]
        pairs = _pairs_in(path)
        if pairs:
            K = K or _folder_intrinsics(path)
            if K is None:
                raise ShapoError(
                    f"{path}: rgb/depth folder without intrinsics; pass --intrinsics or add "
                    f"{INTRINSICS_NAMES[0]}"
                )
            return [Capture(stem, c, d, K) for stem, c, d in pairs]
        raise ShapoError(
            f"{path}: no captures found (expected NOCS-layout *{COLOR_SUFFIX} + *{DEPTH_SUFFIX} frames, "
            f"or {'/'.join(COLOR_DIRS[:2])}/ and depth/ subfolders)"
        )
    name = path.name
    prefix = path.parent / name[: -len(COLOR_SUFFIX)] if name.endswith(COLOR_SUFFIX) else path
    if Path(str(prefix) + COLOR_SUFFIX).is_file():
        return [Capture(prefix.name, prefix, None, K)]
    if path.is_file():
        raise ShapoError(
            f"{path}: a colour image needs --depth (and --intrinsics), or give a NOCS frame prefix"
        )
    raise ShapoError(f"{path}: no such file, folder or NOCS frame (no {prefix.name}{COLOR_SUFFIX})")


def parse_shard(text: str | None) -> tuple[int, int] | None:
    """``"K/N"`` -> (K, N) with 0 <= K < N; None passes through."""
    if text is None:
        return None
    try:
        k, n = (int(x) for x in text.split("/", 1))
    except ValueError:
        raise ShapoError(f"--shard {text!r}: expected K/N, e.g. 0/4") from None
    if n < 1 or not 0 <= k < n:
        raise ShapoError(f"--shard {text!r}: need N >= 1 and 0 <= K < N")
    return k, n


def select_shard(captures: list[Capture], shard: tuple[int, int] | None) -> list[Capture]:
    """Shard K of N: the captures at sorted positions K, K + N, K + 2N, … (every machine sees the same list)."""
    if shard is None:
        return list(captures)
    k, n = shard
    return [c for i, c in enumerate(sorted(captures, key=lambda c: c.frame_id)) if i % n == k]


def load_capture(cap: Capture, depth_scale: float | None = None) -> RGBDFrame:
    """Read one capture -> RGBDFrame (no ground truth kept), with the unit and size checks of ``io``."""
    from shapo_cli.io.rgbd import read_capture, read_intrinsics

    if cap.depth is not None:
        frame = read_capture(cap.color, cap.depth, cap.intrinsics, depth_scale)
        return replace(frame, frame_id=cap.frame_id)
    from shapo_cli.io.nocs import read_nocs_frame

    K = None
    if cap.intrinsics is not None:
        from shapo_cli.io.images import image_size

        K = read_intrinsics(cap.intrinsics, image_size=image_size(str(cap.color) + COLOR_SUFFIX))
    frame = read_nocs_frame(cap.color, intrinsics=K)
    if K is not None:
        frame = replace(frame, intrinsics=K)
    if depth_scale is not None:
        frame = replace(frame, depth=(frame.depth * np.float32(depth_scale / 0.001)).astype(np.float32))
    return RGBDFrame(
        color=frame.color,
        depth=frame.depth,
        intrinsics=frame.intrinsics,
        frame_id=cap.frame_id,
        source=cap.source,
    )


# ----------------------------------------------------------------------------------------- running
@dataclass(frozen=True)
class InferOptions:
    """What to compute and write per frame."""

    refine: bool = True
    iterations: int | None = None
    formats: tuple[str, ...] = DEFAULT_FORMATS
    points: bool = True
    mesh_resolution: int = 64
    depth_scale: float | None = None


@dataclass(frozen=True)
class EngineSpec:
    """How to build a ``Shapo`` (in this process or in a worker)."""

    detector: str | None = None
    prior: str | None = None
    refine: Any = None  # RefineConfig | preset name | None
    device: str = "cpu"
    threads: int | None = None
    min_score: float = 0.0
    upright: str = "plane"
    mug_handle: bool = True
    box_faces: bool = True
    precision: str = "auto"

    def build(self, mesh_resolution: int = 64):
        from shapo_cli.infer.engine import Shapo

        return Shapo.load(
            self.detector,
            self.prior,
            self.refine,
            self.device,
            self.threads,
            mesh_resolution,
            self.min_score,
            self.upright,
            self.mug_handle,
            self.box_faces,
            self.precision,
        )


@dataclass
class BatchSummary:
    """What a batch run did; ``records`` has one entry per processed frame (ok or failed)."""

    total: int
    skipped: int
    records: list[dict[str, Any]] = field(default_factory=list)
    seconds: float = 0.0
    errors_path: Path | None = None
    summary_path: Path | None = None

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [r for r in self.records if r["status"] == "failed"]

    @property
    def done(self) -> list[dict[str, Any]]:
        return [r for r in self.records if r["status"] == "ok"]

    def to_dict(self) -> dict[str, Any]:
        ok = self.done
        objects = sum(r["objects"] for r in ok)
        per_cat: dict[str, int] = {}
        for r in ok:
            for c in r["categories"]:
                per_cat[c] = per_cat.get(c, 0) + 1

        def med(key: str) -> float | None:
            vals = [r["timings_s"][key] for r in ok if key in r.get("timings_s", {})]
            return round(float(np.median(vals)), 4) if vals else None

        return {
            "frames_total": self.total,
            "frames_done": len(ok),
            "frames_failed": len(self.failed),
            "frames_skipped": self.skipped,
            "objects": objects,
            "objects_per_category": dict(sorted(per_cat.items())),
            "seconds": round(self.seconds, 3),
            "frames_per_s": round(len(ok) / self.seconds, 4) if self.seconds > 0 else None,
            "objects_per_s": round(objects / self.seconds, 4) if self.seconds > 0 else None,
            "median_s": {k: med(k) for k in ("detect_s", "refine_s", "mesh_s", "write_s", "total_s")},
        }


def process_capture(engine, cap: Capture, out: Path, opts: InferOptions, info: dict | None = None) -> dict:
    """Read, infer and write one capture; a record for the run summary. Raises on failure."""
    t0 = time.perf_counter()
    target = frame_dir(out, cap.frame_id)
    (target / POSES_NAME).unlink(missing_ok=True)  # the frame is incomplete until its poses.json is rewritten
    shutil.rmtree(target / MESHES_DIR, ignore_errors=True)  # no stale meshes of an earlier run's objects
    frame = load_capture(cap, opts.depth_scale)
    meshes = any(f in opts.formats for f in ("glb", "ply", "obj", "scene"))
    result = engine.infer_frame(frame, opts.refine, opts.iterations, meshes, opts.mesh_resolution)
    t1 = time.perf_counter()
    write_frame_outputs(target, result, opts.formats, opts.points, info)
    timings = dict(result.timings)
    timings["write_s"] = time.perf_counter() - t1
    timings["total_s"] = time.perf_counter() - t0
    return {
        "frame": cap.frame_id,
        "status": "ok",
        "objects": len(result.objects),
        "categories": [o.category for o in result.objects],
        "timings_s": {k: round(v, 4) for k, v in timings.items()},
        "output": str(target / POSES_NAME),
    }


def _failure(cap: Capture, exc: BaseException) -> dict:
    reason = str(exc) if isinstance(exc, ShapoError) else f"{type(exc).__name__}: {exc}"
    rec = {"frame": cap.frame_id, "status": "failed", "file": cap.source, "reason": reason}
    if not isinstance(exc, ShapoError):
        rec["traceback"] = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))[-4000:]
    return rec


_WORKER: dict[str, Any] = {}


def _worker_init(spec: EngineSpec, mesh_resolution: int) -> None:
    import torch

    torch.set_num_threads(spec.threads or 1)  # run_batch gives each worker its share of the cores
    _WORKER["engine"] = spec.build(mesh_resolution)


def _worker_run(cap: Capture, out: Path, opts: InferOptions, info: dict | None) -> dict:
    try:
        return process_capture(_WORKER["engine"], cap, out, opts, info)
    except Exception as exc:  # one bad frame is recorded, the others go on
        return _failure(cap, exc)


def run_names(shard: tuple[int, int] | None) -> tuple[str, str, str]:
    """File names of (errors, summary, config) for this run (shards get their own)."""
    tag = "" if shard is None else f".shard-{shard[0]}-of-{shard[1]}"
    return f"errors{tag}.json", f"summary{tag}.json", f"infer_config{tag}.yaml"


def run_batch(
    captures: list[Capture],
    out: str | os.PathLike,
    spec: EngineSpec,
    opts: InferOptions,
    resume: bool = False,
    workers: int = 1,
    shard: tuple[int, int] | None = None,
    engine=None,
    on_start: Callable[[int, int], None] | None = None,
    on_frame: Callable[[dict], None] | None = None,
) -> BatchSummary:
    """Process ``captures`` (this shard's) into ``out``; failures go to ``errors.json``, never stop the run."""
    import yaml

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    mine = select_shard(captures, shard)
    todo = [c for c in mine if not (resume and is_complete(frame_dir(out, c.frame_id), opts.formats))]
    errors_name, summary_name, config_name = run_names(shard)
    summary = BatchSummary(total=len(mine), skipped=len(mine) - len(todo))
    summary.errors_path, summary.summary_path = out / errors_name, out / summary_name
    config = {
        "options": {**opts.__dict__, "formats": list(opts.formats)},
        "engine": {k: (v.to_dict() if hasattr(v, "to_dict") else v) for k, v in spec.__dict__.items()},
        "shard": None if shard is None else list(shard),
        "workers": workers,
    }
    write_text_atomic(out / config_name, yaml.safe_dump(config, sort_keys=False))
    if on_start:
        on_start(len(todo), summary.skipped)
    t0 = time.perf_counter()

    attempted = {c.frame_id for c in todo}

    def record(rec: dict) -> None:
        summary.records.append(rec)
        if rec["status"] == "failed":
            _write_errors(summary, attempted)
        if on_frame:
            on_frame(rec)

    if todo and (workers <= 1 or len(todo) == 1):
        if engine is None:
            engine = spec.build(opts.mesh_resolution)
        info = {"weights": engine.sources}
        for cap in todo:
            try:
                rec = process_capture(engine, cap, out, opts, info)
            except Exception as exc:  # one bad frame is recorded, the others go on
                rec = _failure(cap, exc)
            record(rec)
    elif todo:
        import multiprocessing as mp

        info = {"weights": {"detector": spec.detector or "default", "prior": spec.prior or "default"}}
        if spec.threads is None:  # each worker takes its share of the cores (one each on a 2-core machine)
            from shapo_cli.runtime import default_threads

            spec = replace(spec, threads=default_threads(workers))
        with ProcessPoolExecutor(
            max_workers=workers,
            mp_context=mp.get_context("spawn"),
            initializer=_worker_init,
            initargs=(spec, opts.mesh_resolution),
        ) as pool:
            futures = {pool.submit(_worker_run, c, out, opts, info): c for c in todo}
            for fut in as_completed(futures):
                try:
                    rec = fut.result()
                except Exception as exc:  # a worker that died (e.g. killed for memory)
                    rec = _failure(futures[fut], exc)
                record(rec)
    summary.seconds = time.perf_counter() - t0
    summary.records.sort(key=lambda r: r["frame"])
    _write_errors(summary, attempted)
    _write_summary(summary, attempted)
    return summary


@contextlib.contextmanager
def _run_files_lock(out: Path):
    """Hold ``OUT/.run-files.lock`` while a run file is read, merged and rewritten (runs sharing one OUT)."""
    try:
        import fcntl
    except ImportError:  # no flock (Windows): the merge is still right for runs one after another
        yield
        return
    with open(out / ".run-files.lock", "a+b") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _earlier(path: Path, attempted: set[str]) -> list[dict]:
    """The records that an earlier run into the same OUT left in run file ``path``, for frames this run does not
    attempt (so single captures written one after another to one OUT keep each other's records)."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):
        return []
    rows = data.get("frames") if isinstance(data, dict) else data
    if not isinstance(rows, list):
        return []
    return [
        r
        for r in rows
        if isinstance(r, dict) and isinstance(r.get("frame"), str) and r["frame"] not in attempted
    ]


def _write_errors(summary: BatchSummary, attempted: set[str]) -> None:
    failed = [{k: r[k] for k in ("frame", "file", "reason")} for r in summary.failed]
    with _run_files_lock(summary.errors_path.parent):
        rows = sorted(_earlier(summary.errors_path, attempted) + failed, key=lambda r: r["frame"])
        write_text_atomic(summary.errors_path, json.dumps(rows, indent=1) + "\n")


def _write_summary(summary: BatchSummary, attempted: set[str]) -> None:
    """``summary.json``: this run's counts and timings; ``frames`` lists every frame's latest record, this run's
    and (``frames_from_earlier_runs`` of them) those of earlier runs into the same OUT that this one left alone."""
    with _run_files_lock(summary.summary_path.parent):
        earlier = _earlier(summary.summary_path, attempted)
        frames = sorted(earlier + summary.records, key=lambda r: r["frame"])
        data = {**summary.to_dict(), "frames_from_earlier_runs": len(earlier), "frames": frames}
        write_text_atomic(summary.summary_path, json.dumps(data, indent=1) + "\n")


__all__ = [
    "BatchSummary",
    "Capture",
    "EngineSpec",
    "InferOptions",
    "capture_id",
    "find_captures",
    "load_capture",
    "parse_shard",
    "process_capture",
    "run_batch",
    "run_names",
    "select_shard",
]
