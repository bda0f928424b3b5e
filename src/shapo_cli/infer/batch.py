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
frames a run does not attempt keep the records of the run that last did. A frame counts as done when its
``poses.json`` (written last) and every file it lists exist, so ``resume`` skips finished frames and redoes
interrupted ones; a failed or abandoned frame's partial files are removed.

Stopping (``run_batch``): with ``workers`` > 1 the frames run on worker processes this process owns
(``infer.pool``), one frame in flight per worker. SIGINT / SIGTERM stop dispatching; frames in flight get
``stop_grace_s`` to finish and are then abandoned; the run files are written and the summary says which signal
stopped it (the CLI exits 128 + signal). A full output disk stops the batch likewise; any other run file that
cannot be written is reported and the frames go on.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import time
import traceback
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from shapo_cli.errors import ShapoError
from shapo_cli.infer.outputs import (
    DEFAULT_FORMATS,
    MASK_NAME,
    MESHES_DIR,
    OVERLAY_NAME,
    POSES_NAME,
    SCENE_NAME,
    frame_dir,
    is_complete,
    write_frame_outputs,
)
from shapo_cli.infer.pool import FrameInterrupted, StopSignals, WorkerPool, WorkerStartError
from shapo_cli.infer.scene_priors import ScenePriorConfig
from shapo_cli.io.atomic import write_text_atomic
from shapo_cli.io.nocs import COLOR_SUFFIX, DEPTH_SUFFIX, list_frames
from shapo_cli.types import RGBDFrame

COLOR_DIRS = ("rgb", "color", "colour", "image", "images")
DEPTH_DIRS = ("depth",)
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
DEPTH_FILE_SUFFIXES = (".png", ".npy", ".exr")
INTRINSICS_NAMES = ("intrinsics.yaml", "intrinsics.yml", "intrinsics.json", "intrinsics.txt")
#: A frame's own files in its output folder, ``poses.json`` first (removing it first un-completes the frame).
FRAME_FILES = (POSES_NAME, SCENE_NAME, OVERLAY_NAME, MASK_NAME)
#: errnos of a full output disk (or quota): the batch stops rather than fail every frame after.
DISK_FULL = tuple(getattr(errno, n) for n in ("ENOSPC", "EDQUOT") if hasattr(errno, n))
#: Seconds a stopped batch waits for its frames in flight before it abandons them.
STOP_GRACE_S = 3.0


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
    # without refinement: each score times the estimate's fit at the start (refine.run.score_by_fit)
    fit_scores: bool = False


@dataclass(frozen=True, kw_only=True)
class EngineSpec:
    """How to build a ``Shapo`` (in this process or in a worker)."""

    detector: str | None = None
    prior: str | None = None
    refine: Any = None  # RefineConfig | preset name | None
    device: str = "cpu"
    threads: int | None = None
    min_score: float = 0.0
    scene_priors: ScenePriorConfig = field(default_factory=ScenePriorConfig)
    precision: str = "auto"
    flip_average: bool | None = None  # None: the detector file's decode.flip_average

    def build(self, mesh_resolution: int = 64):
        from shapo_cli.infer.engine import Shapo

        return Shapo.load(
            self.detector,
            self.prior,
            self.refine,
            device=self.device,
            threads=self.threads,
            mesh_resolution=mesh_resolution,
            min_score=self.min_score,
            scene_priors=self.scene_priors,
            precision=self.precision,
            flip_average=self.flip_average,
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
    interrupted: str | None = None  # the signal that stopped it (SIGINT | SIGTERM)
    stopped: str | None = None  # why it stopped by itself (a full disk)
    not_started: int = 0
    write_failures: list[str] = field(default_factory=list)

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [r for r in self.records if r["status"] == "failed"]

    @property
    def done(self) -> list[dict[str, Any]]:
        return [r for r in self.records if r["status"] == "ok"]

    @property
    def abandoned(self) -> list[dict[str, Any]]:
        return [r for r in self.records if r["status"] == "abandoned"]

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
            "frames_abandoned": len(self.abandoned),
            "frames_not_started": self.not_started,
            "interrupted": self.interrupted,
            "stopped": self.stopped,
            "write_failures": list(self.write_failures),
            "objects": objects,
            "objects_per_category": dict(sorted(per_cat.items())),
            "seconds": round(self.seconds, 3),
            "frames_per_s": round(len(ok) / self.seconds, 4) if self.seconds > 0 else None,
            "objects_per_s": round(objects / self.seconds, 4) if self.seconds > 0 else None,
            "median_s": {k: med(k) for k in ("detect_s", "refine_s", "mesh_s", "write_s", "total_s")},
        }


def _remove_temp_files(target: Path) -> None:
    """The temporary files (``io.atomic``) a killed writer left beside this frame's outputs."""
    stems = {Path(n).stem for n in FRAME_FILES}
    for p in target.glob(".*.tmp*") if target.is_dir() else ():
        if p.name.split(".")[1] in stems and p.is_file():
            p.unlink(missing_ok=True)


def discard_partial(target: Path) -> None:
    """Remove what a failed or abandoned frame left in its folder: ``poses.json`` first (the frame is no longer
    complete, so ``--resume`` redoes it), then its other outputs, meshes and temporary files; the folder too when
    that empties it. Nothing half-written is left to look like a result."""
    with contextlib.suppress(OSError):
        for name in FRAME_FILES:
            (target / name).unlink(missing_ok=True)
        shutil.rmtree(target / MESHES_DIR, ignore_errors=True)
        _remove_temp_files(target)
        if target.is_dir() and not any(target.iterdir()):
            target.rmdir()


def process_capture(engine, cap: Capture, out: Path, opts: InferOptions, info: dict | None = None) -> dict:
    """Read, infer and write one capture; a record for the run summary. Raises on failure."""
    t0 = time.perf_counter()
    target = frame_dir(out, cap.frame_id)
    (target / POSES_NAME).unlink(missing_ok=True)  # the frame is incomplete until its poses.json is rewritten
    shutil.rmtree(target / MESHES_DIR, ignore_errors=True)  # no stale meshes of an earlier run's objects
    _remove_temp_files(target)
    frame = load_capture(cap, opts.depth_scale)
    meshes = any(f in opts.formats for f in ("glb", "ply", "obj", "scene"))
    result = engine.infer_frame(
        frame, opts.refine, opts.iterations, meshes, opts.mesh_resolution, fit_scores=opts.fit_scores
    )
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


def is_disk_full(exc: BaseException) -> bool:
    return isinstance(exc, OSError) and exc.errno in DISK_FULL


def _failure(cap: Capture, exc: BaseException) -> dict:
    reason = str(exc) if isinstance(exc, ShapoError) else f"{type(exc).__name__}: {exc}"
    rec = {"frame": cap.frame_id, "status": "failed", "file": cap.source, "reason": reason}
    if is_disk_full(exc):
        rec["disk_full"] = True
    elif not isinstance(exc, ShapoError):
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


class _Run:
    """The bookkeeping of one ``run_batch``: records, abandoned frames, run files and the reasons to stop."""

    def __init__(self, out: Path, summary: BatchSummary, on_frame, on_warning, attempted: set[str]) -> None:
        self.out, self.summary = out, summary
        self.on_frame, self.on_warning = on_frame, on_warning
        self.attempted = (
            attempted  # frames of this run; the run files keep earlier runs' records of the others
        )

    @property
    def halted(self) -> bool:
        return self.summary.stopped is not None

    def write(self, path: Path, text: str) -> bool:
        """Write one run file; a failure is recorded and reported (a full disk also stops the batch)."""
        try:
            write_text_atomic(path, text)
            return True
        except OSError as exc:
            msg = f"{path}: cannot write ({exc.strerror or exc})"
            self.summary.write_failures.append(msg)
            if is_disk_full(exc) and self.summary.stopped is None:
                self.summary.stopped = f"{path.parent}: no space left on device"
            if self.on_warning:
                self.on_warning(msg)
            return False

    def write_errors(self) -> None:
        failed = [{k: r[k] for k in ("frame", "file", "reason")} for r in self.summary.failed]
        path = self.summary.errors_path
        with _run_files_lock(path.parent):
            rows = sorted(_earlier(path, self.attempted) + failed, key=lambda r: r["frame"])
            self.write(path, json.dumps(rows, indent=1) + "\n")

    def write_summary(self) -> None:
        """``summary.json``: this run's counts and timings; ``frames`` lists every frame's latest record, this
        run's and (``frames_from_earlier_runs`` of them) those of earlier runs into the same OUT that this one
        left alone."""
        path = self.summary.summary_path
        with _run_files_lock(path.parent):
            earlier = _earlier(path, self.attempted)
            frames = sorted(earlier + self.summary.records, key=lambda r: r["frame"])
            data = {**self.summary.to_dict(), "frames_from_earlier_runs": len(earlier), "frames": frames}
            self.write(path, json.dumps(data, indent=1) + "\n")

    def record(self, rec: dict) -> None:
        self.summary.records.append(rec)
        if rec["status"] == "failed":
            with contextlib.suppress(ShapoError):
                discard_partial(frame_dir(self.out, rec["frame"]))
            if rec.get("disk_full") and self.summary.stopped is None:
                self.summary.stopped = f"{self.out}: no space left on device (writing frame {rec['frame']})"
            self.write_errors()
        if self.on_frame:
            self.on_frame(rec)

    def abandon(self, cap: Capture, signame: str | None) -> None:
        """A frame stopped in flight: its partial outputs go (unless it completed after all)."""
        with contextlib.suppress(ShapoError):
            target = frame_dir(self.out, cap.frame_id)
            if not is_complete(target):
                discard_partial(target)
        self.summary.records.append(
            {
                "frame": cap.frame_id,
                "status": "abandoned",
                "file": cap.source,
                "reason": f"stopped by {signame}",
            }
        )


def _run_here(run: _Run, todo: list[Capture], out, spec, opts, engine, stop: StopSignals) -> list[Capture]:
    """Frames one after the other in this process; a signal abandons the frame in flight. Returns the unstarted."""
    pending = deque(todo)
    current = None
    try:
        stop.armed = stop.signum is None
        if engine is None and stop.armed:
            engine = spec.build(opts.mesh_resolution)
        info = {"weights": engine.sources} if engine is not None else None
        while pending and stop.signum is None and not run.halted:
            current = pending.popleft()
            try:
                rec = process_capture(engine, current, out, opts, info)
            except Exception as exc:  # one bad frame is recorded, the others go on
                rec = _failure(current, exc)
            stop.armed = False
            current = None
            run.record(rec)
            stop.armed = True
    except FrameInterrupted:
        pass
    finally:
        stop.armed = False
    if current is not None:
        run.abandon(current, stop.name)
    return list(pending)


def _run_pool(
    run: _Run, todo: list[Capture], out, spec, opts, workers: int, stop: StopSignals, grace_s: float
) -> list[Capture]:
    """Frames on ``workers`` processes, one in flight per worker; a signal stops dispatching, waits up to
    ``grace_s`` for the frames in flight (a second signal: not at all) and abandons the rest. Returns the unstarted."""
    pending = deque(todo)
    caps = {c.frame_id: c for c in todo}
    info = {"weights": {"detector": spec.detector or "default", "prior": spec.prior or "default"}}
    if spec.threads is None:  # each worker takes its share of the cores (one each on a 2-core machine)
        from shapo_cli.runtime import default_threads

        spec = replace(spec, threads=default_threads(workers))
    with WorkerPool(workers, _worker_run, _worker_init, (spec, opts.mesh_resolution)) as pool:
        while True:
            halted = stop.signum is not None or run.halted
            while pending and pool.idle and not halted:
                cap = pending.popleft()
                pool.submit(cap.frame_id, (cap, out, opts, info))
            if not pool.busy:
                break
            if stop.signum is not None and (stop.count > 1 or time.monotonic() - stop.at >= grace_s):
                for key in pool.abandon():
                    run.abandon(caps[key], stop.name)
                break
            try:
                finished = pool.wait(0.2, respawn=not halted)
            except WorkerStartError as exc:
                pool.abandon()
                raise ShapoError(f"a worker could not start: {exc}") from None
            for key, status, value in finished:
                cap = caps[key]
                if status == "ok":
                    run.record(value)
                elif status == "died" and (
                    stop.signum is not None or "SIGTERM" in value or "SIGINT" in value
                ):
                    run.abandon(cap, stop.name or value)  # a signal to the whole process group
                else:
                    reason = value if status == "died" else value[0]
                    run.record({"frame": key, "status": "failed", "file": cap.source, "reason": reason})
    return list(pending)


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
    on_warning: Callable[[str], None] | None = None,
    stop_grace_s: float = STOP_GRACE_S,
) -> BatchSummary:
    """Process ``captures`` (this shard's) into ``out``; failures go to ``errors.json``, never stop the run.

    SIGINT and SIGTERM stop it (when called in the main thread): no new frame starts, frames in flight get
    ``stop_grace_s`` to finish (in this process: none), and it returns with ``interrupted`` set after writing
    the run files. A full output disk stops it likewise (``stopped``). A run file that cannot be written is
    reported through ``on_warning`` and in ``write_failures``; the frames go on. Failed and abandoned frames'
    partial outputs are removed, so ``resume`` redoes exactly them.
    """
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
    try:
        write_text_atomic(out / config_name, yaml.safe_dump(config, sort_keys=False))
    except OSError as exc:
        raise ShapoError(f"{out / config_name}: cannot write ({exc.strerror or exc})") from None
    if on_start:
        on_start(len(todo), summary.skipped)
    t0 = time.perf_counter()
    run = _Run(out, summary, on_frame, on_warning, {c.frame_id for c in todo})
    with StopSignals() as stop:
        if todo and (workers <= 1 or len(todo) == 1):
            left = _run_here(run, todo, out, spec, opts, engine, stop)
        elif todo:
            left = _run_pool(run, todo, out, spec, opts, workers, stop, stop_grace_s)
        else:
            left = []
        summary.interrupted = stop.name
        summary.not_started = len(left)
        summary.seconds = time.perf_counter() - t0
        summary.records.sort(key=lambda r: r["frame"])
        run.write_errors()
        run.write_summary()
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


__all__ = [
    "BatchSummary",
    "Capture",
    "EngineSpec",
    "InferOptions",
    "capture_id",
    "discard_partial",
    "find_captures",
    "load_capture",
    "parse_shard",
    "process_capture",
    "run_batch",
    "run_names",
    "select_shard",
]
