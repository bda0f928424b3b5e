"""Dataset writer: renders scenes into a folder in the NOCS layout, deterministically, optionally in parallel.

Layout: ``OUT/<scene:05d>/<frame:04d>_{color,depth,mask,coord}.png``, ``_meta.txt`` and ``_poses.json`` (the
project's pose JSON, ground truth), plus ``OUT/manifest.yaml`` (parameters, counts, instances per split) and
``OUT/contact_sheet.png`` (and, when asked, ``OUT/objects_<category>.png``: object sheets of the instance pools).
Every scene draws from its own seed sequence (seed, split, scene), so the files do not
depend on the number of workers or on scheduling: the same seed gives byte-identical files.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from collections import Counter
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from shapo_cli import __version__
from shapo_cli.categories import class_id_of
from shapo_cli.errors import ShapoError
from shapo_cli.io.atomic import atomic_dir, write_text_atomic
from shapo_cli.io.nocs import write_nocs_frame
from shapo_cli.synth.config import SynthConfig
from shapo_cli.synth.render import Renderer
from shapo_cli.synth.scene import ObjectSource, SynthFrame, compose_scene, render_scene, sample_camera
from shapo_cli.synth.splits import SPLITS
from shapo_cli.types import MetaRow

MANIFEST_NAME = "manifest.yaml"
CONTACT_SHEET_NAME = "contact_sheet.png"


@dataclass(frozen=True)
class SceneResult:
    """What one scene contributed to the dataset (for the manifest)."""

    scene: int
    frames: int
    objects: int  # ground-truth objects summed over the scene's frames
    per_category: dict[str, int]
    instances: tuple[str, ...]


def scene_rng(seed: int, split: str, scene: int, frame: int | None = None) -> np.random.Generator:
    """The generator of a scene's layout (frame None) or of one of its views (frame >= 0)."""
    key = [int(seed), SPLITS.index(split), int(scene)] + ([] if frame is None else [int(frame) + 1])
    return np.random.default_rng(np.random.SeedSequence(key))


def render_scene_frames(
    cfg: SynthConfig,
    split: str,
    seed: int,
    scene: int,
    n_frames: int,
    source: ObjectSource,
    renderer: Renderer,
) -> list[tuple[SynthFrame, list[MetaRow]]]:
    """Compose scene ``scene`` and render its ``n_frames`` views (frame ids ``SSSSS/FFFF``)."""
    layout_rng = scene_rng(seed, split, scene)
    placed = compose_scene(source, cfg, layout_rng)
    meta = [MetaRow(p.instance_id, class_id_of(p.mesh.category), p.mesh.name) for p in placed]
    frames = []
    for f in range(n_frames):
        rng = scene_rng(seed, split, scene, f)
        camera_T_world = sample_camera(placed, cfg, rng)
        frame = render_scene(placed, camera_T_world, cfg, renderer, rng, frame_id=f"{scene:05d}/{f:04d}")
        frames.append((frame, meta))
    return frames


def write_frame(root: Path, frame: SynthFrame, meta: list[MetaRow], cfg: SynthConfig) -> None:
    """Write one synthetic frame under ``root`` in the NOCS layout plus its pose JSON.

    ``root`` is a dataset's temporary folder (``atomic_dir``), renamed into place only once complete, so the
    files are written in place rather than one by one atomically. The pose records are built here from exact
    geometry, so only their invariants are checked, not the JSON Schema (which ``read_poses`` applies).
    """
    write_nocs_frame(
        root / frame.poses.frame_id,
        frame.color,
        frame.depth,
        frame.mask,
        frame.nocs,
        meta,
        depth_encoding=cfg.depth_encoding,
        poses=frame.poses,
        atomic=False,
        pose_schema=False,
    )


class FrameWriter:
    """Writes frames on background threads, so PNG encoding (which releases the GIL) overlaps rendering.

    ``drain()`` waits for every pending write and re-raises the first error, so a failed write still fails
    the dataset (and its temporary folder is removed).
    """

    def __init__(self, threads: int = 2):
        self._pool = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="shapo-write")
        self._pending: list[Future] = []

    def submit(self, root: Path, frame: SynthFrame, meta: list[MetaRow], cfg: SynthConfig) -> None:
        self._pending.append(self._pool.submit(write_frame, root, frame, meta, cfg))

    def drain(self) -> None:
        pending, self._pending = self._pending, []
        for future in pending:
            future.result()


# Worker state: one ObjectSource (mesh cache), Renderer (ray grid) and FrameWriter per process.
_WORKER: dict[str, Any] = {}


def _init_worker(
    cfg: SynthConfig, split: str, seed: int, root: str, threads: int, overlap_scenes: bool
) -> None:
    _WORKER.update(
        cfg=cfg,
        split=split,
        seed=seed,
        root=Path(root),
        source=ObjectSource(cfg, split),
        renderer=Renderer(cfg.intrinsics, threads),
        writer=FrameWriter(),
        # In a single process the writes of one scene may overlap the next scene's rendering (drained at the
        # end); a pool worker drains before reporting its scene done.
        overlap_scenes=overlap_scenes,
    )


def _run_scene(job: tuple[int, int]) -> SceneResult:
    scene, n_frames = job
    w = _WORKER
    w["writer"].drain()  # bound memory to one scene of pending frames
    frames = render_scene_frames(w["cfg"], w["split"], w["seed"], scene, n_frames, w["source"], w["renderer"])
    per_category: Counter[str] = Counter()
    for frame, meta in frames:
        w["writer"].submit(w["root"], frame, meta, w["cfg"])
        per_category.update(o.category for o in frame.poses.objects)
    if not w["overlap_scenes"]:
        w["writer"].drain()
    instances = tuple(sorted({row.model_id for row in frames[0][1]}))
    return SceneResult(scene, len(frames), sum(per_category.values()), dict(per_category), instances)


def generate_dataset(
    out: str | Path,
    cfg: SynthConfig,
    frames: int,
    seed: int = 0,
    split: str = "train",
    workers: int = 1,
    overwrite: bool = False,
    progress: Callable[[int], None] | None = None,
    contact_sheet: bool = True,
    object_sheets: int = 0,
) -> dict[str, Any]:
    """Render ``frames`` frames of ``split`` into ``out`` (written to a temporary folder, renamed at the end).

    Returns the manifest (also written to ``out/manifest.yaml``). ``progress(n)`` is called after each scene
    with the number of frames it added. ``object_sheets`` > 0 also writes, per category, an object sheet of the
    split's first that many procedural instances (``contact_sheet.write_object_sheet``). Raises ShapoError for an
    existing ``out`` without ``overwrite``.
    """
    out = Path(out)
    if split not in SPLITS:
        raise ShapoError(f"unknown split {split!r}; expected one of {', '.join(SPLITS)}")
    if frames < 1:
        raise ShapoError(f"--frames must be >= 1, got {frames}")
    if out.exists() and not overwrite:
        raise ShapoError(f"{out}: already exists (pass --overwrite to replace it)")
    if object_sheets and cfg.meshes is not None:
        raise ShapoError("--object-sheets shows procedural objects; it cannot be used with --meshes")
    source = ObjectSource(cfg, split)  # validates a CAD folder before any rendering
    n_scenes = -(-frames // cfg.frames_per_scene)
    jobs = [(s, min(cfg.frames_per_scene, frames - s * cfg.frames_per_scene)) for s in range(n_scenes)]
    start = time.perf_counter()
    results: list[SceneResult] = []
    with atomic_dir(out, overwrite=overwrite) as tmp:
        if workers <= 1:
            _init_worker(cfg, split, seed, str(tmp), 0, overlap_scenes=True)
            _WORKER["source"] = source
            try:
                for job in jobs:
                    results.append(_run_scene(job))
                    if progress:
                        progress(results[-1].frames)
            finally:
                _WORKER["writer"].drain()
        else:
            ctx = mp.get_context("fork")
            with ctx.Pool(
                workers, initializer=_init_worker, initargs=(cfg, split, seed, str(tmp), 1, False)
            ) as pool:
                for result in pool.imap(_run_scene, jobs):
                    results.append(result)
                    if progress:
                        progress(result.frames)
        elapsed = time.perf_counter() - start
        manifest = _manifest(cfg, source, split, seed, results, elapsed, workers)
        write_text_atomic(tmp / MANIFEST_NAME, _manifest_text(manifest))
        if contact_sheet:
            from shapo_cli.synth.contact_sheet import write_contact_sheet

            write_contact_sheet(tmp, tmp / CONTACT_SHEET_NAME)
        if object_sheets > 0:
            from shapo_cli.synth.contact_sheet import write_object_sheet
            from shapo_cli.synth.splits import split_seed_range

            seeds = split_seed_range(split)[: min(object_sheets, cfg.instances_per_category)]
            for category in cfg.categories:
                write_object_sheet(tmp / f"objects_{category}.png", category, seeds, cfg.library)
    return manifest


def synth_code_digest() -> str:
    """sha256 (16 hex) over the synth package's source and the pose/NOCS writers: which renderer made a dataset."""
    import hashlib

    import shapo_cli.io.nocs as nocs_mod
    import shapo_cli.synth as synth_pkg

    h = hashlib.sha256()
    root = Path(synth_pkg.__file__).parent
    for f in sorted(root.rglob("*.py")) + [Path(nocs_mod.__file__)]:
        h.update(f.relative_to(root.parent).as_posix().encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _manifest(
    cfg, source, split, seed, results: list[SceneResult], elapsed: float, workers: int
) -> dict[str, Any]:
    per_category: Counter[str] = Counter()
    used: dict[str, set[str]] = {c: set() for c in cfg.categories}
    for r in results:
        per_category.update(r.per_category)
        for name in r.instances:
            used[name.rpartition("_")[0] if cfg.meshes is None else _category_of_cad(source, name)].add(name)
    n_frames = sum(r.frames for r in results)
    return {
        "format": "shapo.synth",
        "format_version": 1,
        "shapo_version": __version__,
        "synth_code": synth_code_digest(),
        "layout": "NOCS: <scene:05d>/<frame:04d>_{color,depth,mask,coord}.png + _meta.txt + _poses.json",
        "split": split,
        "seed": int(seed),
        "frames": n_frames,
        "scenes": len(results),
        "objects": int(sum(per_category.values())),
        "objects_per_category": {c: int(per_category.get(c, 0)) for c in cfg.categories},
        "instance_pool": {c: source.instances(c) for c in cfg.categories},
        "instances_used": {c: sorted(v) for c, v in used.items()},
        "config": cfg.to_dict(),
        "render_seconds": round(elapsed, 3),
        "frames_per_second": round(n_frames / max(elapsed, 1e-9), 3),
        "workers": int(workers),
    }


def _category_of_cad(source: ObjectSource, name: str) -> str:
    for category in source.cfg.categories:
        if name in source.instances(category):
            return category
    raise ShapoError(f"instance {name!r} is in no category of {source.cfg.meshes}")


def _manifest_text(manifest: dict[str, Any]) -> str:
    header = "# shapo synthetic dataset manifest (written by `shapo synth`; read with yaml.safe_load)\n"
    return header + yaml.safe_dump(manifest, sort_keys=False, default_flow_style=None, width=120)


def read_manifest(root: str | Path) -> dict[str, Any]:
    """The manifest of a synth dataset folder."""
    path = Path(root) / MANIFEST_NAME
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ShapoError(f"{path}: no such file (not a `shapo synth` dataset?)") from None
    except (OSError, yaml.YAMLError) as exc:
        raise ShapoError(f"{path}: cannot read manifest ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != "shapo.synth":
        raise ShapoError(f"{path}: not a shapo synth manifest")
    return data
