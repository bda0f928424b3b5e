"""Benchmark of surface extraction and test-time refinement (ShAPO Table 4, appendix D table, and our modes).

Three tables, printed as markdown:

1. **Table 4** — latent fitting of novel objects (procedural test-split instances, canonical frame, whole-object
   surface points with colours), codes from the category mean, fields frozen, Adam lr 1e-3 in raw code units,
   weights 1 (Chamfer) and 0.3 (colour), a fixed number of iterations: ordinary grid 40/50/60 (band 0.03) and
   octree LoD5/6/7 re-extracted every iteration, plus shapo's fast mode (SDF at the object's points) with its
   default learning rates and early stopping. Columns: points evaluated per extraction ("input"), surface points
   kept ("output"), seconds per object, peak memory above the loaded prior (each row in a fresh process), and
   the fitted shape's Chamfer distance (x 10^-2, 2048 points) and texture PSNR against held-out GT samples.
Times: wall-clock seconds and CPU seconds (``process_time``; on a shared machine the CPU time is the
better estimate of an idle machine's wall time at one thread).

2. **Extraction time vs point count** (appendix D): one extraction (search + differentiable projection +
   colours) by the dense grid 40/50/60 and the octree at LoD 4..8 (about 600 to 270,000 points).
3. **Refinement** on synthetic RGB-D frames (REAL275 camera, noise-free or Kinect depth): ground truth perturbed
   by 10 deg / 3 cm / 15 % scale with category-mean codes, refined by each mode. Median errors (rotation about
   the symmetry axis ignored for symmetric objects), Chamfer/PSNR of the refined codes against the GT mesh, and
   seconds per object.

Run: ``.venv/bin/python benchmarks/bench_optimize.py [--prior PATH] [--objects 3] [--iterations 200]``.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time
from dataclasses import replace

import numpy as np
import torch

TABLE4_ROWS = [
    ("Ordinary", "40", dict(extractor="dense", dense_resolution=40)),
    ("Ordinary", "50", dict(extractor="dense", dense_resolution=50)),
    ("Ordinary", "60", dict(extractor="dense", dense_resolution=60)),
    ("OctGrid", "LoD5", dict(extractor="octree", end_lod=5)),
    ("OctGrid", "LoD6", dict(extractor="octree", end_lod=6)),
    ("OctGrid", "LoD7", dict(extractor="octree", end_lod=7)),
    ("shapo fast", "G(x_obs)", None),
]
CATEGORY_CYCLE = ("mug", "camera", "bottle", "laptop", "bowl", "can")


#: The SDF precision of every table (``--precision``, resolved in ``main``).
PRECISION = "fp32"


def _objects(n: int, seed: int = 0):
    """n procedural test-split instances: (category, mesh, fit points/colours, eval points/colours)."""
    from shapo_cli.shape_metrics import sample_surface
    from shapo_cli.synth.shapes import generate_object
    from shapo_cli.synth.splits import split_seed_range

    out = []
    start = split_seed_range("test").start
    for i in range(n):
        cat = CATEGORY_CYCLE[i % len(CATEGORY_CYCLE)]
        mesh = generate_object(cat, start + seed + i)
        p, f, b = sample_surface(mesh, 4096, seed=1)
        q, g, c = sample_surface(mesh, 2048, seed=2)
        out.append((cat, mesh, p, mesh.colors_at(f, b), q, mesh.colors_at(g, c)))
    return out


def _table4_config(opts, iterations: int):
    from shapo_cli.refine.config import RefineConfig

    if opts is None:  # shapo's fast mode, its own learning rates and early stopping
        return RefineConfig().override(
            mode="fast",
            iterations=iterations,
            finish_iterations=0,
            optimize=("z_sdf", "z_tex"),
            w_free=0.0,
            n_surface_points=1024,
        )
    return RefineConfig().override(
        mode="paper",
        iterations=iterations,
        min_iterations=iterations,
        optimize=("z_sdf", "z_tex"),
        whiten_codes=False,
        lr_z_sdf=1e-3,
        lr_z_tex=1e-3,
        lr_final_factor=1.0,
        w_free=0.0,
        w_code_sdf=0.0,
        w_code_tex=0.0,
        visible_only=False,
        start_lod=3,
        extract_every=1,
        max_model_points=10**7,
        n_surface_points=2048,
        confidence_lr=False,
        **opts,
    )


def _status_mb(field: str) -> float:
    """A memory figure of this process from /proc/self/status (Linux), in MB."""
    with open("/proc/self/status", encoding="ascii") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"/proc/self/status has no {field}")


def _reset_peak_rss() -> float:
    """Reset the peak resident set size to the current one (``5`` > clear_refs) and return that size in MB: the
    process's start-up peak (imports, loading) would otherwise hide a smaller peak of the work that follows."""
    with open("/proc/self/clear_refs", "w", encoding="ascii") as f:
        f.write("5")
    return _status_mb("VmRSS")


def _peak_rss() -> float:
    return _status_mb("VmHWM")


def _table4_worker(job):
    """One Table 4 row in a fresh process: (row, seconds/object, peak MB above baseline, CD, PSNR, in, out)."""
    prior_path, threads, objs, iterations, row, precision = job
    torch.set_num_threads(threads)
    from shapo_cli.extract.dense import dense_cells
    from shapo_cli.extract.octree import octree_cells
    from shapo_cli.prior.database import load_prior
    from shapo_cli.prior.decode import reconstruction_quality
    from shapo_cli.refine.observe import Observation
    from shapo_cli.refine.optimizer import ObjectInit, refine_objects

    prior = load_prior(prior_path)
    base = _reset_peak_rss()
    kind, res, opts = TABLE4_ROWS[row]
    cfg = _table4_config(opts, iterations)
    times, cpu, cds, psnrs, ins, outs, its = [], [], [], [], [], [], []
    for cat, p, c, q, qc in objs:
        zs = prior.category_codes(cat)[0][None]
        if opts is None:
            ins.append(cfg.observe.n_surface_points)
            outs.append(0)
        elif cfg.extract.extractor == "dense":
            cells, ev = dense_cells(prior.sdf, zs, cfg.extract.dense_resolution, cfg.extract.dense_band)
            ins.append(ev[0])
            outs.append(len(cells[0]))
        else:
            cells, ev, _ = octree_cells(prior.sdf, zs, cfg.extract.start_lod, cfg.extract.end_lod)
            ins.append(ev[0])
            outs.append(len(cells[0]))
        obs = Observation(
            p.astype(np.float32),
            c.astype(np.float32),
            np.zeros((0, cfg.free_space.free_samples_per_ray, 3)),
            len(p),
        )
        t0, c0 = time.perf_counter(), time.process_time()
        r = refine_objects(prior, [ObjectInit(cat, np.eye(4), 1.0)], [obs], cfg, precision=precision).objects[
            0
        ]
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        its.append(r.iterations)
        q_ = reconstruction_quality(prior, torch.as_tensor(r.z_sdf), torch.as_tensor(r.z_tex), q, qc)
        cds.append(q_["cd"])
        psnrs.append(q_["psnr"])
    peak = _peak_rss()
    return dict(
        kind=kind,
        res=res,
        input=int(np.mean(ins)),
        output=int(np.mean(outs)),
        seconds=float(np.mean(times)),
        cpu=float(np.mean(cpu)),
        iterations=float(np.mean(its)),
        memory=peak - base,
        cd=100 * float(np.mean(cds)),
        psnr=float(np.mean(psnrs)),
    )


def table4(prior_path, threads, n_objects, iterations) -> str:
    ctx = mp.get_context("spawn")
    # Objects are made here, so a worker's memory baseline is the loaded prior and its peak is the fitting's.
    objs = [(cat, p, c, q, qc) for cat, _mesh, p, c, q, qc in _objects(n_objects)]
    rows = []
    for i in range(len(TABLE4_ROWS)):
        with ctx.Pool(1) as pool:
            rows.append(pool.apply(_table4_worker, ((prior_path, threads, objs, iterations, i, PRECISION),)))
    lines = [
        f"Table 4 — latent fitting, {n_objects} novel objects, {iterations} iterations (fast: at most), "
        f"{threads} threads",
        "",
        "| Grid type | Resolution | Input | Output | Time (s/object) | CPU (s/object) | ms/iteration | Memory (MB) "
        "| CD (x10^-2) | PSNR |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        out = "-" if r["output"] == 0 else str(r["output"])
        lines.append(
            f"| {r['kind']} | {r['res']} | {r['input']} | {out} | {r['seconds']:.2f} | {r['cpu']:.2f} | "
            f"{1000 * r['seconds'] / max(1, r['iterations']):.0f} | {r['memory']:.0f} | "
            f"{r['cd']:.3f} | {r['psnr']:.2f} |"
        )
    return "\n".join(lines)


def extraction_table(prior, threads) -> str:
    from shapo_cli.extract.dense import dense_extract
    from shapo_cli.extract.octree import octree_extract
    from shapo_cli.refine.optimizer import _bf16_sdf

    torch.set_num_threads(threads)
    zs = torch.stack([prior.category_codes("mug")[0]])
    zt = torch.stack([prior.category_codes("mug")[1]])
    sdf = _bf16_sdf(prior.sdf) if PRECISION == "bf16" else prior.sdf
    lines = [
        f"Surface extraction (search + differentiable projection + colours), one mug, {PRECISION} SDF, "
        f"{threads} threads, best of 3",
        "",
        "| Extractor | Points | Evaluated | Time (s) | CPU (s) |",
        "|---|---:|---:|---:|---:|",
    ]
    runs = [
        (f"dense {r}", lambda r=r: dense_extract(sdf, zs, r, 0.03, prior.texture, zt)) for r in (40, 50, 60)
    ]
    runs += [
        (f"octree LoD{lod}", lambda lod=lod: octree_extract(sdf, zs, 3, lod, prior.texture, zt))
        for lod in (4, 5, 6, 7, 8)
    ]
    for name, fn in runs:
        best, best_cpu = np.inf, np.inf
        for _ in range(3 if "LoD8" not in name else 1):
            t0, c0 = time.perf_counter(), time.process_time()
            surf = fn()
            best = min(best, time.perf_counter() - t0)
            best_cpu = min(best_cpu, time.process_time() - c0)
        lines.append(f"| {name} | {surf.counts[0]} | {surf.evaluated[0]} | {best:.3f} | {best_cpu:.3f} |")
    return "\n".join(lines)


def refinement_table(prior, threads, scenes, noise, paper_iterations, paper_lod=5, repeats=1) -> str:
    from shapo_cli.evaluate.errors import rotation_error_deg
    from shapo_cli.geometry.rotations import axis_angle_to_matrix
    from shapo_cli.prior.decode import reconstruction_quality
    from shapo_cli.refine.config import PRESETS
    from shapo_cli.refine.run import refine_frame
    from shapo_cli.shape_metrics import sample_surface
    from shapo_cli.synth.config import SynthConfig
    from shapo_cli.synth.dataset import render_scene_frames
    from shapo_cli.synth.render import Renderer
    from shapo_cli.synth.scene import ObjectSource
    from shapo_cli.synth.shapes import generate_object
    from shapo_cli.types import REAL275_INTRINSICS, FramePoses, RGBDFrame

    torch.set_num_threads(threads)
    K = REAL275_INTRINSICS
    cs = SynthConfig(intrinsics=K, objects_per_frame=(3, 4), depth_noise=noise)
    source = ObjectSource(cs, "test")
    renderer = Renderer(K)
    frames = []
    rng = np.random.default_rng(0)
    for scene in range(scenes):
        [(f, _)] = render_scene_frames(cs, "test", 0, scene, 1, source, renderer)
        inits = []
        for o in f.poses.objects:
            axis = rng.normal(size=3)
            axis /= np.linalg.norm(axis)
            d = rng.normal(size=3)
            d /= np.linalg.norm(d)
            T = o.camera_T_object.copy()
            T[:3, :3] = axis_angle_to_matrix(axis * np.radians(10)) @ T[:3, :3]
            T[:3, 3] += 0.03 * d
            s = o.scale * (1.15 if rng.random() < 0.5 else 0.85)
            inits.append(
                replace(o, camera_T_object=T, scale=s, size=o.size / o.scale * s, z_sdf=None, z_tex=None)
            )
        frames.append((RGBDFrame(f.color, f.depth, K, mask=f.mask), f.poses, FramePoses(K, tuple(inits))))
    modes = [
        ("initial (perturbed GT, mean codes)", None),
        ("fast", PRESETS["fast"]),
        ("hybrid 60 it + 200 fast finishing it (default)", PRESETS["hybrid"]),
        (
            "hybrid 150 it, no finishing stage (the earlier default)",
            PRESETS["hybrid"].override(iterations=150, finish_iterations=0, extract_every=10),
        ),
        (
            f"paper (octree LoD{paper_lod} every iteration, {paper_iterations} it)",
            PRESETS["paper"].override(
                iterations=paper_iterations,
                min_iterations=paper_iterations,
                end_lod=paper_lod,
            ),
        ),
    ]
    refine_frame(
        *frames[0][::2], prior, PRESETS["hybrid"], precision=PRECISION
    )  # warm-up: the first timed mode pays no start-up
    gt_cache = {}
    lines = [
        f"Refinement on {scenes} synthetic frames ({sum(len(f[1].objects) for f in frames)} objects, 640x480, "
        f"depth noise {noise}), {threads} threads, times: median of {repeats} run(s) after a warm-up",
        "",
        "| Mode | Rot (deg) | Trans (cm) | Scale (%) | CD (x10^-2) | PSNR | Iterations | Time (s/object) "
        "| CPU (s/object) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, cfg in modes:
        errs, cds, psnrs, its, secs, cpu, n = [], [], [], [], 0.0, 0.0, 0
        for rgbd, gt, init in frames:
            if cfg is None:
                poses = init
                codes = [prior.category_codes(o.category) for o in init.objects]
            else:
                t0, c0 = time.perf_counter(), time.process_time()
                poses, _ = refine_frame(rgbd, init, prior, cfg, precision=PRECISION)
                secs += time.perf_counter() - t0
                cpu += time.process_time() - c0
                codes = [(torch.as_tensor(o.z_sdf), torch.as_tensor(o.z_tex)) for o in poses.objects]
                its += [o.extras["refine"]["iterations"] for o in poses.objects]
            n += len(poses.objects)
            for g, r, (zs, zt) in zip(gt.objects, poses.objects, codes):
                errs.append(
                    (
                        rotation_error_deg(r.rotation, g.rotation, g.category, g.handle_visible),
                        100 * np.linalg.norm(r.translation - g.translation),
                        100 * abs(r.scale / g.scale - 1),
                    )
                )
                if g.model_id not in gt_cache:
                    mesh = generate_object(g.category, int(g.model_id.rsplit("_", 1)[1]))
                    p, fi, b = sample_surface(mesh, 2048, seed=2)
                    gt_cache[g.model_id] = (p, mesh.colors_at(fi, b))
                q = reconstruction_quality(prior, zs, zt, *gt_cache[g.model_id])
                cds.append(100 * q["cd"])
                psnrs.append(q["psnr"])
        e = np.median(np.array(errs), axis=0)
        it = f"{np.mean(its):.0f}" if its else "-"
        t = "- | -"
        if cfg is not None:
            # Timing repeats of the same frames (the errors are the first run's): medians of the per-run rates.
            walls, cpus = [secs / n], [cpu / n]
            for _ in range(repeats - 1):
                t0, c0 = time.perf_counter(), time.process_time()
                for rgbd, _gt, init in frames:
                    refine_frame(rgbd, init, prior, cfg, precision=PRECISION)
                walls.append((time.perf_counter() - t0) / n)
                cpus.append((time.process_time() - c0) / n)
            t = f"{np.median(walls):.2f} | {np.median(cpus):.2f}"
        lines.append(
            f"| {name} | {e[0]:.2f} | {e[1]:.2f} | {e[2]:.2f} | {np.median(cds):.3f} | {np.median(psnrs):.2f} | "
            f"{it} | {t} |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--prior", default=None, help="prior database (default: the shipped one)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--precision", default="auto", help="auto | fp32 | bf16 (auto: bf16 only where native)")
    ap.add_argument("--objects", type=int, default=3, help="novel objects for Table 4")
    ap.add_argument("--iterations", type=int, default=200, help="Table 4 iterations (the paper: 200)")
    ap.add_argument("--scenes", type=int, default=3, help="synthetic frames for the refinement table")
    ap.add_argument("--noise", default="kinect", choices=["none", "kinect"])
    ap.add_argument("--paper-iterations", type=int, default=200)
    ap.add_argument(
        "--paper-lod",
        type=int,
        default=5,
        help="octree level of the paper mode in the refinement table; our LoD5 over the unit cube gives the "
        "surface point count of the paper's LoD6 (~3k points)",
    )
    ap.add_argument("--repeats", type=int, default=1, help="timing runs per refinement mode (median)")
    ap.add_argument("--skip", default="", help="comma list of tables to skip: table4,extraction,refine")
    args = ap.parse_args()
    from shapo_cli.prior.database import load_prior
    from shapo_cli.runtime import cpu_info, resolve_precision

    global PRECISION
    PRECISION = resolve_precision(args.precision)
    print(f"machine: {cpu_info().describe()}; precision {PRECISION}, {args.threads} threads\n", flush=True)

    skip = set(filter(None, args.skip.split(",")))
    prior = load_prior(args.prior)
    if "extraction" not in skip:
        print(extraction_table(prior, args.threads), "\n", flush=True)
    if "refine" not in skip:
        print(
            refinement_table(
                prior,
                args.threads,
                args.scenes,
                args.noise,
                args.paper_iterations,
                args.paper_lod,
                args.repeats,
            ),
            "\n",
            flush=True,
        )
    if "table4" not in skip:
        print(table4(args.prior, args.threads, args.objects, args.iterations), flush=True)


if __name__ == "__main__":
    main()
