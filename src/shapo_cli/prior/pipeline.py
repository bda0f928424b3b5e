"""The `fit-prior` and `export` stages as plain functions (the CLI parses options and calls these; so do tests).

``fit_prior`` gathers training instances (procedural or a CAD folder), samples them (cached), trains with a
resumable checkpoint beside the output, evaluates per category on the training set and on held-out
instances, and writes the database atomically. ``export_codes`` decodes codes to a mesh file, optional
turntable renders, and a latent-space plot.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from shapo_cli.categories import CATEGORIES, class_id_of
from shapo_cli.errors import ShapoError
from shapo_cli.io.meshes import is_nocs_models
from shapo_cli.prior.config import PriorConfig
from shapo_cli.prior.database import Prior, load_prior, save_prior
from shapo_cli.prior.decode import decode_mesh, reconstruction_quality
from shapo_cli.prior.latent import fit_latent
from shapo_cli.prior.sampling import (
    InstanceSamples,
    MeshSource,
    folder_sources,
    load_or_sample,
    synth_sources,
)
from shapo_cli.prior.train import ProgressFn, train_prior

#: Default folder of cached samples (override with SHAPO_CACHE or --cache).
DEFAULT_CACHE = Path(os.environ.get("SHAPO_CACHE", Path.home() / ".cache" / "shapo")) / "prior_samples"


def checkpoint_path(out: str | os.PathLike) -> Path:
    """Where a fit writing ``out`` keeps its resumable checkpoint."""
    out = Path(out)
    return out.with_name(out.name + ".ckpt")


@dataclass
class FitPriorResult:
    prior: Prior
    path: Path
    report: dict[str, Any] = field(default_factory=dict)
    seconds: float = 0.0


def synth_split_sources(
    n_per_category: int, split: str, categories: Sequence[str] = CATEGORIES, library: str = "classic"
) -> list[MeshSource]:
    """The first ``n_per_category`` procedural instances of ``library`` of each category in ``split``'s seed
    range."""
    from shapo_cli.synth.splits import split_seed_range

    seeds = list(split_seed_range(split)[:n_per_category])
    return synth_sources(categories, seeds, library)


def split_holdout(sources: list[MeshSource], holdout: int) -> tuple[list[MeshSource], list[MeshSource]]:
    """Hold out the last ``holdout`` instances of each category (by name order) of a CAD folder."""
    train, held = [], []
    for cat in dict.fromkeys(s.category for s in sources):
        group = [s for s in sources if s.category == cat]
        k = min(holdout, max(0, len(group) - 1))
        train += group[: len(group) - k]
        held += group[len(group) - k :]
    return train, held


def evaluate_prior(
    prior: Prior,
    train: Sequence[InstanceSamples],
    held_out: Sequence[InstanceSamples],
    max_train_per_category: int = 5,
    resolution: int = 64,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Per-category quality: training codes decoded as they are, held-out instances after latent fitting.

    Returns {"train": {cat: {cd, psnr, n}}, "held_out": {cat: {cd, psnr, cd_mean_code, fit_seconds, n}},
    "mean": {...}}; CD in the evaluate convention (multiply by 100 for the papers' tables).
    """
    rows: dict[str, dict[str, list[float]]] = {"train": {}, "held_out": {}}
    per_cat: dict[str, int] = {}
    todo_train = []
    for s in train:
        if per_cat.get(s.category, 0) < max_train_per_category:
            per_cat[s.category] = per_cat.get(s.category, 0) + 1
            todo_train.append(s)
    total, done = len(todo_train) + len(held_out), 0
    index = {n: i for i, n in enumerate(prior.names)}
    for s in todo_train:
        i = index[s.name]
        q = reconstruction_quality(
            prior, prior.z_sdf[i], prior.z_tex[i], s.surface_points, s.surface_colors, resolution
        )
        r = rows["train"].setdefault(s.category, {})
        for k, v in q.items():
            r.setdefault(k, []).append(v)
        done += 1
        if progress:
            progress(done, total)
    for s in held_out:
        fit = fit_latent(prior, s.surface_points, s.surface_colors, s.category)
        q = reconstruction_quality(
            prior, fit.z_sdf, fit.z_tex, s.surface_points, s.surface_colors, resolution
        )
        q0 = reconstruction_quality(
            prior, *prior.category_codes(s.category), s.surface_points, s.surface_colors, resolution
        )
        r = rows["held_out"].setdefault(s.category, {})
        for k, v in {
            **q,
            "cd_mean_code": q0["cd"],
            "psnr_mean_code": q0["psnr"],
            "fit_seconds": fit.seconds,
        }.items():
            r.setdefault(k, []).append(v)
        done += 1
        if progress:
            progress(done, total)
    report: dict[str, Any] = {part: _category_summary(cats) for part, cats in rows.items()}
    report["resolution"] = resolution
    return report


def _category_summary(cats: dict[str, dict[str, list[float]]]) -> dict[str, dict[str, float]]:
    """Per-instance figures by category ({cat: {key: [values]}}) -> {cat: {key: mean, "n": count}}, plus "mean":
    the mean of the category means of each key (when there is a category)."""
    out: dict[str, dict[str, float]] = {
        c: {k: float(np.mean(v)) for k, v in vals.items()} | {"n": len(next(iter(vals.values())))}
        for c, vals in cats.items()
    }
    if cats:
        keys = next(iter(cats.values())).keys()
        out["mean"] = {k: float(np.mean([out[c][k] for c in cats])) for k in keys}
    return out


def fit_prior(
    out: str | os.PathLike,
    cfg: PriorConfig,
    synth_per_category: int | None = None,
    meshes: str | os.PathLike | None = None,
    held_out_per_category: int = 3,
    categories: Sequence[str] = CATEGORIES,
    cache_dir: str | os.PathLike | None = None,
    workers: int = 2,
    sample_progress: Callable[[int, int, str], None] | None = None,
    train_progress: ProgressFn | None = None,
    eval_progress: Callable[[int, int], None] | None = None,
    command: str | None = None,
    precision: str = "auto",
    nocs_subsets: Sequence[str] | None = None,
    library: str = "classic",
    threads: int = 1,
) -> FitPriorResult:
    """Train a prior on procedural instances (TRAIN seeds; held-out from TEST seeds) or a CAD folder
    (held-out: the last instances of each category) and write it to ``out``.

    A NOCS release ``obj_models`` folder as ``meshes`` trains on ``nocs_subsets`` (default: train and
    real_train, the detector's training models) in the models' own NOCS normalisation, holds out the first
    instances of each category of val / real_test, and leaves out models that cannot be sampled (ShapeNet
    models too open to sign), listed in the report (``meta.data.unsampled``). ``library`` picks the
    procedural object library of ``synth_per_category`` (``synth.shapes.LIBRARIES``); ``threads``: torch CPU
    threads of the training."""
    t0 = time.perf_counter()
    for c in categories:
        class_id_of(c)
    if (synth_per_category is None) == (meshes is None):
        raise ShapoError("fit-prior: give exactly one of --synth N and --meshes DIR")
    if synth_per_category is not None:
        if synth_per_category < 1:
            raise ShapoError(f"--synth: need at least 1 instance per category, got {synth_per_category}")
        from shapo_cli.synth.shapes import check_library

        check_library(library)
        train_src = synth_split_sources(synth_per_category, "train", categories, library)
        held_src = (
            synth_split_sources(held_out_per_category, "test", categories, library)
            if held_out_per_category
            else []
        )
        data = {"source": "synth", "train_split": "train", "held_out_split": "test"}
        if library != "classic":
            data["library"] = library
    elif is_nocs_models(meshes):
        train_src = [s for s in folder_sources(meshes, nocs_subsets) if s.category in categories]
        if not train_src:
            raise ShapoError(f"{meshes}: no instances of the categories {', '.join(categories)}")
        held_subsets = [h for h in ("val", "real_test") if (Path(meshes) / h).is_dir()]
        trained = {s.name for s in train_src}
        pool = (
            [s for s in folder_sources(meshes, held_subsets) if s.category in categories]
            if held_subsets
            else []
        )
        held_src = []
        for cat in categories:
            held_src += [s for s in pool if s.category == cat and s.name not in trained][
                :held_out_per_category
            ]
        data = {
            "source": "nocs_obj_models",
            "folder": str(meshes),
            "subsets": sorted({*(nocs_subsets or [])}),
        }
    else:
        all_src = [s for s in folder_sources(meshes) if s.category in categories]
        if not all_src:
            raise ShapoError(f"{meshes}: no instances of the categories {', '.join(categories)}")
        train_src, held_src = split_holdout(all_src, held_out_per_category)
        data = {"source": "meshes", "folder": str(meshes)}
    cache = Path(cache_dir) if cache_dir else DEFAULT_CACHE
    t_s = time.perf_counter()
    failures: list[tuple[str, str]] | None = [] if data["source"] == "nocs_obj_models" else None
    samples = load_or_sample(train_src + held_src, cfg.sampling, cache, workers, sample_progress, failures)
    sample_seconds = time.perf_counter() - t_s
    held_names = {s.name for s in held_src}
    train = [s for s in samples if s.name not in held_names]
    held = [s for s in samples if s.name in held_names]
    if failures:
        data["unsampled"] = [{"name": n, "reason": r} for n, r in failures]
    if not train:
        raise ShapoError(f"{meshes}: none of the training meshes could be sampled (first: {failures[0][1]})")
    data.update(
        {
            "train_instances": [s.name for s in train],
            "held_out_instances": [s.name for s in held],
            "categories": list(dict.fromkeys(s.category for s in train)),
        }
    )
    if synth_per_category is not None:
        from shapo_cli.prior.sampling import synth_code_hash

        data["train_seeds"] = sorted({int(s.seed) for s in train_src})
        data["held_out_seeds"] = sorted({int(s.seed) for s in held_src})
        data["synth_code_hash"] = synth_code_hash()
    meta = {"data": data, "command": command, "sample_seconds": round(sample_seconds, 1)}
    prior = train_prior(train, cfg, checkpoint_path(out), train_progress, meta, precision, threads)
    prior.meta["quality"] = evaluate_prior(prior, train, held, progress=eval_progress)
    prior.meta["total_seconds"] = round(time.perf_counter() - t0, 1)
    path = save_prior(prior, out)
    checkpoint_path(out).unlink(missing_ok=True)
    return FitPriorResult(prior, path, prior.meta["quality"], time.perf_counter() - t0)


def extend_prior(
    base: str | os.PathLike | None,
    out: str | os.PathLike,
    synth_per_category: int | None = None,
    meshes: str | os.PathLike | None = None,
    categories: Sequence[str] = CATEGORIES,
    library: str = "classic",
    cache_dir: str | os.PathLike | None = None,
    workers: int = 2,
    fit_iterations: int = 600,
    sample_progress: Callable[[int, int, str], None] | None = None,
    fit_progress: Callable[[int, int], None] | None = None,
    command: str | None = None,
    threads: int = 1,
) -> FitPriorResult:
    """Add instances to a trained prior without retraining it: fit each new instance's codes with both fields
    frozen (``fit_latent``, ``fit_iterations`` steps from the category mean) and append them to the code table.

    The networks and the category-mean codes stay those of ``base`` (None: the shipped prior), so everything
    that decodes or refines with the prior behaves as before; the new codes serve as detector training targets
    for the added objects (``shapo train --prior OUT``). New instances come from ``synth_per_category`` TRAIN
    seeds of ``library`` or a CAD folder ``meshes`` (CATEGORY/INSTANCE...); instances the prior already has are
    left out. The fitted codes' reconstruction quality is ``meta["quality"]["extended"]`` and each extension is
    listed in ``meta["extensions"]``. Writes ``out`` atomically.
    """
    t0 = time.perf_counter()
    for c in categories:
        class_id_of(c)
    if (synth_per_category is None) == (meshes is None):
        raise ShapoError("fit-prior --extend: give exactly one of --synth N and --meshes DIR")
    if fit_iterations < 1:
        raise ShapoError(f"--fit-iterations: need at least 1, got {fit_iterations}")
    prior = load_prior(base)
    if synth_per_category is not None:
        from shapo_cli.synth.shapes import check_library

        if synth_per_category < 1:
            raise ShapoError(f"--synth: need at least 1 instance per category, got {synth_per_category}")
        sources = synth_split_sources(synth_per_category, "train", categories, check_library(library))
        source: dict[str, Any] = {"source": "synth", "library": library, "split": "train"}
    else:
        sources = [s for s in folder_sources(meshes) if s.category in categories]
        source = {"source": "meshes", "folder": str(meshes)}
    unknown = sorted({s.category for s in sources} - set(prior.category_mean_sdf))
    if unknown:
        raise ShapoError(
            f"{base or 'the shipped prior'}: has no codes of {', '.join(unknown)}; it knows "
            f"{', '.join(prior.category_mean_sdf)} (train a prior on these categories instead)"
        )
    known = set(prior.names)
    todo = [s for s in sources if s.name not in known]
    if not todo:
        raise ShapoError(
            f"{base or 'the shipped prior'}: already has every one of the {len(sources)} instances"
        )
    cache = Path(cache_dir) if cache_dir else DEFAULT_CACHE
    samples = load_or_sample(todo, prior.config.sampling, cache, workers, sample_progress)
    cfg = replace(prior.config.latent, iterations=int(fit_iterations))
    zs, zt, rows = [], [], {}
    for i, s in enumerate(samples):
        fit = fit_latent(prior, s.surface_points, s.surface_colors, s.category, cfg, seed=i, threads=threads)
        zs.append(fit.z_sdf)
        zt.append(fit.z_tex)
        q = reconstruction_quality(prior, fit.z_sdf, fit.z_tex, s.surface_points, s.surface_colors, 64)
        r = rows.setdefault(s.category, {})
        for k, v in {**q, "fit_seconds": fit.seconds}.items():
            r.setdefault(k, []).append(v)
        if fit_progress:
            fit_progress(i + 1, len(samples))
    report = _category_summary(rows)
    extended = Prior(
        prior.config,
        prior.sdf,
        prior.texture,
        prior.names + [s.name for s in samples],
        prior.categories + [s.category for s in samples],
        torch.cat([prior.z_sdf, torch.stack(zs)]),
        torch.cat([prior.z_tex, torch.stack(zt)]),
        {k: v.clone() for k, v in prior.category_mean_sdf.items()},
        {k: v.clone() for k, v in prior.category_mean_tex.items()},
        dict(prior.meta),
    )
    entry = source | {
        "instances": [s.name for s in samples],
        "skipped_known": len(sources) - len(todo),
        "fit_iterations": int(fit_iterations),
        "command": command,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    extended.meta["extensions"] = [*prior.meta.get("extensions", []), entry]
    quality = dict(prior.meta.get("quality", {}))
    quality["extended"] = report
    extended.meta["quality"] = quality
    path = save_prior(extended, out)
    return FitPriorResult(extended, path, {"extended": report}, time.perf_counter() - t0)


# ------------------------------------------------------------------------------------------------------ export


def read_codes_json(path: str | os.PathLike, prior: Prior) -> tuple[torch.Tensor, torch.Tensor, str | None]:
    """Codes from JSON: ``{"z_sdf": [64 floats], "z_tex": [64 floats], "category": "mug"}`` (z_tex and
    category optional; a missing z_tex takes the category's mean, or zeros without a category)."""
    from shapo_cli.io.images import read_text
    from shapo_cli.io.poses import parse_json

    path = Path(path)
    data = parse_json(read_text(path), str(path))
    if isinstance(data, dict) and "objects" in data and data["objects"]:
        data = data["objects"][0]  # a pose file: its first object
    if not isinstance(data, dict) or "z_sdf" not in data:
        raise ShapoError(f"{path}: expected an object with a 'z_sdf' list of {prior.latent_dim} numbers")
    category = data.get("category")
    if category is not None:
        prior.category_codes(category)
    try:
        z_sdf = prior.check_code(f"{path}: z_sdf", torch.tensor(data["z_sdf"], dtype=torch.float32))
        if data.get("z_tex") is not None:
            z_tex = prior.check_code(f"{path}: z_tex", torch.tensor(data["z_tex"], dtype=torch.float32))
        elif category is not None:
            z_tex = prior.category_codes(category)[1]
        else:
            z_tex = torch.zeros(prior.latent_dim)
    except (TypeError, ValueError) as exc:
        raise ShapoError(f"{path}: codes must be lists of numbers ({exc})") from None
    return z_sdf, z_tex, category


@dataclass
class ExportResult:
    files: list[Path]
    vertices: int = 0
    faces: int = 0
    watertight: bool | None = None


def export_codes(
    prior: Prior,
    out: str | os.PathLike | None,
    instance: str | None = None,
    category: str | None = None,
    codes: str | os.PathLike | None = None,
    resolution: int = 128,
    turntable: int = 0,
    turntable_size: int = 256,
    latent_png: str | os.PathLike | None = None,
    precision: str = "auto",
) -> ExportResult:
    """Decode one code pair (an instance's, a category mean, or from JSON) to ``out`` (.ply/.glb/.obj),
    optionally with ``turntable`` PNG views beside it; optionally the latent-space PNG."""
    from shapo_cli.extract.export import MESH_FORMATS, check_mesh_file, write_colored_mesh

    files: list[Path] = []
    result = ExportResult(files)
    chosen = [x for x in (instance, category, codes) if x is not None]
    if out is not None:
        if len(chosen) != 1:
            raise ShapoError("export: give exactly one of --instance, --category and --codes")
        if Path(out).suffix.lower() not in MESH_FORMATS:
            raise ShapoError(
                f"{out}: unknown mesh format {Path(out).suffix!r}; use one of {', '.join(MESH_FORMATS)}"
            )
        if instance is not None:
            z_sdf, z_tex = prior.instance_codes(instance)
        elif category is not None:
            class_id_of(category)
            z_sdf, z_tex = prior.category_codes(category)
        else:
            z_sdf, z_tex, _ = read_codes_json(codes, prior)
        mesh = decode_mesh(prior, z_sdf, z_tex, resolution, precision)
        files.append(write_colored_mesh(out, mesh.vertices, mesh.faces, mesh.colors))
        check = check_mesh_file(out)  # the file as written, loaded as a viewer loads it (vertices merged)
        result.vertices, result.faces, result.watertight = (
            check["vertices"],
            check["faces"],
            check["watertight"],
        )
        if turntable > 0:
            from shapo_cli.extract.render import contact_sheet, render_turntable
            from shapo_cli.io.images import write_color

            views = render_turntable(mesh.vertices, mesh.faces, mesh.colors, turntable, turntable_size)
            stem = Path(out).with_suffix("")
            for k, img in enumerate(views):
                p = Path(f"{stem}_turntable_{k:02d}.png")
                write_color(p, img)
                files.append(p)
            p = Path(f"{stem}_turntable.png")
            write_color(p, contact_sheet(views, columns=min(4, len(views))))
            files.append(p)
    elif chosen:
        raise ShapoError("export: --out FILE is needed to decode codes")
    if latent_png is not None:
        from shapo_cli.prior.embedding import plot_latent_space

        files.append(plot_latent_space(prior, latent_png))
    if not files:
        raise ShapoError("export: nothing to do; give --out FILE and/or --latent-png FILE")
    return result


def load_prior_or_default(path: str | os.PathLike | None) -> Prior:
    """The database at ``path``, or the shipped default prior."""
    return load_prior(path)


__all__ = [
    "DEFAULT_CACHE",
    "ExportResult",
    "FitPriorResult",
    "checkpoint_path",
    "evaluate_prior",
    "export_codes",
    "fit_prior",
    "read_codes_json",
    "synth_split_sources",
]
