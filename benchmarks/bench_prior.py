"""Benchmark of the shape/appearance prior on held-out procedural instances (ShAPO Table 4 protocol).

For every category, the first N instances of the TEST seed range (never used in training) are sampled, their
codes fitted with both networks frozen (category-mean start, Adam lr 1e-3, 200 iterations), decoded by sparse
marching cubes and compared with the ground-truth surface: Chamfer distance (evaluate convention, printed
x10^-2 as in the paper), texture PSNR, fitting time per object. Also prints how long `fit-prior` took to
train the prior (from its metadata). Not a timed test.

    python benchmarks/bench_prior.py [--prior DB] [--per-category 5] [--resolution 128]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import replace

import numpy as np
import torch

from shapo_cli.categories import CATEGORIES
from shapo_cli.prior.database import default_prior_path, load_prior
from shapo_cli.prior.decode import reconstruction_quality
from shapo_cli.prior.latent import fit_latent
from shapo_cli.prior.pipeline import DEFAULT_CACHE, synth_split_sources
from shapo_cli.prior.sampling import load_or_sample
from shapo_cli.shape_metrics import REPORT_SCALE


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--prior", default=None, help="prior database (default: the shipped one)")
    ap.add_argument("--per-category", type=int, default=5)
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--cache", default=str(DEFAULT_CACHE))
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    ap.add_argument("--timing-only", action="store_true", help="only time the latent fits (no decoding)")
    ap.add_argument(
        "--points", type=int, default=None, help="points per iteration (default: the prior's config)"
    )
    args = ap.parse_args()

    torch.set_num_threads(1)
    prior = load_prior(args.prior)
    cats = [c for c in CATEGORIES if c in prior.category_mean_sdf]
    trained_on = set(prior.meta.get("data", {}).get("train_instances", []))
    sources = synth_split_sources(args.per_category, "test", cats)
    assert not trained_on & {s.name for s in sources}, "held-out instances overlap the training set"
    samples = load_or_sample(sources, prior.config.sampling, args.cache, workers=2)

    latent_cfg = prior.config.latent
    if args.points:
        latent_cfg = replace(latent_cfg, points_per_iteration=args.points)
    rows: dict[str, dict[str, list[float]]] = {}
    for s in samples:
        t0 = time.perf_counter()
        fit = fit_latent(prior, s.surface_points, s.surface_colors, s.category, latent_cfg)
        fit_s = time.perf_counter() - t0
        if args.timing_only:
            rows.setdefault(s.category, {}).setdefault("t", []).append(fit_s)
            rows[s.category].setdefault("cpu", []).append(fit.cpu_seconds)
            continue
        q = reconstruction_quality(
            prior, fit.z_sdf, fit.z_tex, s.surface_points, s.surface_colors, args.resolution
        )
        q0 = reconstruction_quality(
            prior, *prior.category_codes(s.category), s.surface_points, s.surface_colors, args.resolution
        )
        r = rows.setdefault(s.category, {})
        vals = {
            "cd": q["cd"],
            "psnr": q["psnr"],
            "cd0": q0["cd"],
            "psnr0": q0["psnr"],
            "t": fit_s,
            "cpu": fit.cpu_seconds,
        }
        for k, v in vals.items():
            r.setdefault(k, []).append(v)

    from shapo_cli.runtime import cpu_info

    print(f"machine: {cpu_info().describe()}; latent fits in fp32, 1 thread")
    print(f"prior: {args.prior or default_prior_path()}  ({len(prior.names)} training instances)")
    if args.timing_only:
        t = [x for r in rows.values() for x in r["t"]]
        c = [x for r in rows.values() for x in r["cpu"]]
        print(
            f"latent fitting of {len(t)} objects ({latent_cfg.iterations} iterations x "
            f"{latent_cfg.points_per_iteration} points, 1 thread): wall {np.mean(t):.3f} s/object mean, median "
            f"{np.median(t):.3f}; CPU {np.mean(c):.3f} s mean, median {np.median(c):.3f}; "
            f"load average {os.getloadavg()[0]:.1f}"
        )
        return
    print(
        f"held-out: {args.per_category} TEST-split instances per category, resolution {args.resolution}, "
        f"{latent_cfg.iterations} iterations x {latent_cfg.points_per_iteration} points, lr {latent_cfg.lr}"
    )
    print(
        f"{'category':<9} {'CD x1e-2':>9} {'(mean code)':>11} {'PSNR dB':>8} {'(mean code)':>11} {'fit s':>6}"
    )
    means = {k: [] for k in ("cd", "cd0", "psnr", "psnr0", "t")}
    for c in cats:
        r = rows[c]
        m = {k: float(np.mean(v)) for k, v in r.items()}
        for k in means:
            means[k].append(m[k])
        print(
            f"{c:<9} {m['cd'] * REPORT_SCALE:>9.3f} {m['cd0'] * REPORT_SCALE:>11.3f} {m['psnr']:>8.2f} "
            f"{m['psnr0']:>11.2f} {m['t']:>6.2f}"
        )
    mm = {k: float(np.mean(v)) for k, v in means.items()}
    print(
        f"{'mean':<9} {mm['cd'] * REPORT_SCALE:>9.3f} {mm['cd0'] * REPORT_SCALE:>11.3f} {mm['psnr']:>8.2f} "
        f"{mm['psnr0']:>11.2f} {mm['t']:>6.2f}"
    )
    all_t = [t for r in rows.values() for t in r["t"]]
    all_cpu = [t for r in rows.values() for t in r["cpu"]]
    print(
        f"latent fitting (200 iterations, 1 thread): wall {np.mean(all_t):.3f} s/object mean "
        f"({np.max(all_t):.3f} max), CPU {np.mean(all_cpu):.3f} s/object mean ({np.max(all_cpu):.3f} max); "
        f"load average during the run {os.getloadavg()[0]:.1f}"
    )
    secs = prior.meta.get("train_seconds", {})
    total = prior.meta.get("total_seconds")
    results = {
        "seeds": f"test split, first {args.per_category} per category",
        "points_per_iteration": latent_cfg.points_per_iteration,
        "cd_x1e-2": round(mm["cd"] * REPORT_SCALE, 4),
        "cd_mean_code_x1e-2": round(mm["cd0"] * REPORT_SCALE, 4),
        "psnr_db": round(mm["psnr"], 2),
        "psnr_mean_code_db": round(mm["psnr0"], 2),
        "fit_seconds_wall": round(float(np.mean(all_t)), 3),
        "fit_seconds_cpu": round(float(np.mean(all_cpu)), 3),
        "per_category_cd_x1e-2": {c: round(float(np.mean(rows[c]["cd"])) * REPORT_SCALE, 4) for c in cats},
        "per_category_psnr_db": {c: round(float(np.mean(rows[c]["psnr"])), 2) for c in cats},
    }
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(results, fh, indent=1)
    print(
        f"fit-prior: {total / 60 if total else float('nan'):.1f} min total "
        f"(sampling {prior.meta.get('sample_seconds', float('nan'))} s, SDF {secs.get('sdf', float('nan'))} s, "
        f"texture {secs.get('texture', float('nan'))} s); command: {prior.meta.get('command')}"
    )


if __name__ == "__main__":
    main()
