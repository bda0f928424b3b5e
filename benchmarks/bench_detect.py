"""Detector benchmark (not a timed test): training images/s, single-shot latency per 640x480 frame, and a
detector's test-split mAP in the layout of ShAPO's Table 1 (CAMERA25 columns).

    .venv/bin/python benchmarks/bench_detect.py                       # speed only (random inputs), default preset
    .venv/bin/python benchmarks/bench_detect.py --train-data DIR      # training speed on real, augmented frames
    .venv/bin/python benchmarks/bench_detect.py --weights RUN/detector.pt --test DIR [--json OUT.json]

The synth test split holds object instances never seen in training (``shapo synth --split test``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

from shapo_cli.categories import CATEGORIES
from shapo_cli.detect.config import load_detect_config
from shapo_cli.detect.data import CodeTable, collate, load_dataset, make_sample, sample_rng
from shapo_cli.detect.decode import detect_rgbd
from shapo_cli.detect.losses import detection_losses
from shapo_cli.detect.model import ShapoDetector, count_parameters
from shapo_cli.detect.validation import evaluate_detector
from shapo_cli.detect.weights import load_detector
from shapo_cli.evaluate.errors import format_per_class, per_class_errors
from shapo_cli.runtime import autocast, cpu_info, resolve_precision
from shapo_cli.types import REAL275_INTRINSICS, RGBDFrame

#: ShAPO Table 1, CAMERA25 (single-shot CenterSnap and final ShAPO), mAP %.
PAPER_ROWS = {
    "CenterSnap (paper, CAMERA25)": [93.2, 92.3, 63.0, 69.5, 79.5, 87.9],
    "ShAPO (paper, CAMERA25)": [94.5, 93.5, 66.6, 75.9, 81.9, 89.2],
}
POINTS = ("iou25", "iou50", "5deg5cm", "5deg10cm", "10deg5cm", "10deg10cm")
HEADERS = ("IoU25", "IoU50", "5°5cm", "5°10cm", "10°5cm", "10°10cm")


def _random_batch(cfg, n: int) -> dict[str, torch.Tensor]:
    """A batch of random inputs with real-looking targets (for speed without data)."""
    g = torch.Generator().manual_seed(0)
    H, W = cfg.train.input_height, cfg.train.input_width
    h, w = H // 8, W // 8
    heat = torch.zeros(n, 1, h, w)
    heat[:, :, h // 2 - 1 : h // 2 + 2, w // 2 - 1 : w // 2 + 2] = 0.8
    return {
        "color": torch.rand(n, 3, H, W, generator=g),
        "depth": 0.5 + torch.rand(n, 1, H, W, generator=g),
        "heatmap": heat,
        "weight": (heat > 0.3).float(),
        "z_sdf": torch.randn(n, cfg.model.latent_dim, h, w, generator=g),
        "z_tex": torch.randn(n, cfg.model.latent_dim, h, w, generator=g),
        "pose": torch.randn(n, 16, h, w, generator=g),
        "semantic": torch.randint(0, 7, (n, H, W), generator=g),
    }


def train_speed(cfg, dataset=None, steps: int = 8, precision: str = "fp32") -> tuple[float, float]:
    """(wall-clock images/s, CPU-seconds per image) of full training steps (data preparation and augmentation
    included when ``dataset`` is given). CPU time is what a shared machine cannot hide: on ``T`` free cores
    the wall-clock rate approaches ``T / cpu_seconds_per_image``."""
    model = ShapoDetector(cfg.model)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.train.lr)
    B = cfg.train.batch_size
    times, cpu = [], []
    for s in range(steps + 1):
        t, c = time.perf_counter(), time.process_time()
        if dataset is not None:
            idx = [(s * B + i) % len(dataset) for i in range(B)]
            batch = collate([make_sample(dataset.frames[i], cfg, sample_rng(0, 0, i + s)) for i in idx])
        else:
            batch = _random_batch(cfg, B)
        with autocast(precision):
            out = model(batch["color"], batch["depth"])
        loss = detection_losses(out, batch, cfg.loss)["total"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return B / float(np.median(times[1:])), float(np.median(cpu[1:])) / B


def latency(
    model,
    cfg,
    frame: RGBDFrame | None = None,
    runs: int = 10,
    upright: str = "plane",
    precision: str = "fp32",
) -> tuple[float, float, float]:
    """Median (wall seconds, CPU seconds) per 640x480 frame of the network's decoding (resize, network, peaks,
    instance masks, poses), and the median wall seconds of infer's scene priors on its output
    (``apply_scene_priors`` with ``upright``; 0 when off)."""
    from shapo_cli.infer.scene_priors import ScenePriorConfig, apply_scene_priors

    if frame is None:
        rng = np.random.default_rng(0)
        frame = RGBDFrame(
            rng.integers(0, 255, (480, 640, 3), dtype=np.uint8),
            rng.uniform(0.5, 1.5, (480, 640)).astype(np.float32),
            REAL275_INTRINSICS,
        )
    size = (cfg.train.input_width, cfg.train.input_height)
    times, cpu, prior_times = [], [], []
    for _ in range(runs + 1):
        t, c = time.perf_counter(), time.process_time()
        poses = detect_rgbd(
            model,
            frame,
            size,
            cfg.decode,
            precision,
            cfg.train.focal,
            rotation_frame=cfg.targets.rotation_frame,
        )
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
        t = time.perf_counter()
        if upright != "off":
            apply_scene_priors(poses, frame.depth, ScenePriorConfig(upright=upright))
        prior_times.append(time.perf_counter() - t)
    return float(np.median(times[1:])), float(np.median(cpu[1:])), float(np.median(prior_times[1:]))


def _benchmark(test, preds):
    """The NOCS benchmark (``evaluate.benchmark.BenchmarkResult``) of ``preds`` against ``test``'s ground truth."""
    from shapo_cli.evaluate.benchmark import evaluate_frames
    from shapo_cli.evaluate.sources import frame_result_from_poses

    return evaluate_frames(
        [frame_result_from_poses(f.frame_id, f.gt, p) for f, p in zip(test.frames, preds, strict=True)]
    )


_NO_CLASS_CHECKS = dict(size_check=False, closed_top=False)
#: The scene priors that ``shapo infer`` applies to the detector's estimates, one more per row: (label,
#: ScenePriorConfig keywords); the last row is what ``shapo infer --no-refine`` returns.
STAGES = (
    ("+ upright prior ({mode})", dict(mug_handle=False, box_faces=False, **_NO_CLASS_CHECKS)),
    ("+ box faces (cameras, laptops)", dict(mug_handle=False, box_faces=True, **_NO_CLASS_CHECKS)),
    ("+ mug handles", dict(mug_handle=True, box_faces=True, **_NO_CLASS_CHECKS)),
    ("+ class checks (as infer returns them)", dict(mug_handle=True, box_faces=True)),
)


def _scene_priors(root: Path, test, preds, mode: str) -> list[tuple[str, dict[str, float], np.ndarray]]:
    """The detections with the scene priors of ``STAGES`` added one by one (full-resolution depth read again from
    ``root``) -> [(label, {point: mAP fraction}, per-class 10°10cm AP (6,))]."""
    from shapo_cli.infer.scene_priors import ScenePriorConfig, apply_scene_priors
    from shapo_cli.io.nocs import read_nocs_frame

    depths = [read_nocs_frame(root / f.frame_id).depth for f in test.frames]
    rows = []
    for label, kw in STAGES:
        bench = _benchmark(
            test,
            [
                apply_scene_priors(p, d, ScenePriorConfig(upright=mode, **kw)).poses
                for p, d in zip(preds, depths, strict=True)
            ],
        )
        rows.append(
            (label.format(mode=mode), {k: bench.point(k)[0] for k in POINTS}, bench.point("10deg10cm")[1])
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--weights", type=Path, help="Detector file (RUN/detector.pt); default: untrained preset."
    )
    ap.add_argument("--preset", default="default")
    ap.add_argument("--test", type=Path, help="Test folder (synth test split) for the Table-1 numbers.")
    ap.add_argument(
        "--train-data", type=Path, help="A training folder: measure speed on augmented real frames."
    )
    ap.add_argument("--prior", type=Path, help="Prior with the training folder's codes (default: shipped).")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--precision", default="auto", help="auto | fp32 | bf16 (auto: bf16 only where native).")
    ap.add_argument("--steps", type=int, default=8)
    ap.add_argument("--json", type=Path, help="Write the figures here.")
    ap.add_argument(
        "--upright",
        default="plane",
        help="Also score the detections with infer's scene priors added one by one: the upright prior (plane | "
        "objects), box faces, mug handles; or off (skip).",
    )
    ap.add_argument(
        "--predictions",
        type=Path,
        help="Write the test predictions here (pose JSONs for `shapo evaluate PRED GT`).",
    )
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    precision = resolve_precision(args.precision)
    print(f"machine: {cpu_info().describe()}; precision {precision}, {args.threads} threads", flush=True)

    if args.weights:
        model, cfg = load_detector(args.weights)
    else:
        cfg = load_detect_config(args.preset)
        model = ShapoDetector(cfg.model).eval()
    record: dict = {
        "threads": args.threads,
        "cpu_count": os.cpu_count(),
        "load_average": os.getloadavg(),
        "parameters": count_parameters(model),
        "input_size": [cfg.train.input_width, cfg.train.input_height],
        "precision": precision,
        "cpu": cpu_info().to_dict(),
    }
    ds = None
    if args.train_data:
        codes = CodeTable.from_file(args.prior)
        ds = load_dataset(args.train_data, codes, cfg, max_frames=64)
    record["train_images_per_s"], record["train_cpu_s_per_image"] = train_speed(
        cfg, ds, args.steps, precision
    )
    print(
        f"training: {record['train_images_per_s']:.1f} images/s wall, {record['train_cpu_s_per_image']:.3f} "
        f"CPU-s/image (batch {cfg.train.batch_size}, {args.threads} threads, load {record['load_average'][0]:.1f})"
    )

    frame = None
    if args.test:
        from shapo_cli.io.nocs import list_frames, read_nocs_frame

        frame = read_nocs_frame(list_frames(args.test)[0])
    lat, lat_cpu, priors = latency(model, cfg, frame, upright=args.upright)
    record["latency_s_per_frame"], record["latency_cpu_s_per_frame"] = lat, lat_cpu
    record["scene_priors_s_per_frame"] = priors
    print(
        f"single-shot inference: {1000 * lat:.0f} ms wall ({1000 * lat_cpu:.0f} CPU-ms) per 640x480 frame, "
        f"+ {1000 * priors:.0f} ms for the scene priors = {1000 * (lat + priors):.0f} ms (goal <= 500 ms)"
    )

    if args.test:
        test = load_dataset(args.test, None, cfg)
        t = time.perf_counter()
        scores, preds = evaluate_detector(model, test, cfg)
        if args.predictions:
            from shapo_cli.io.poses import write_poses

            for f, p in zip(test.frames, preds, strict=True):
                write_poses(args.predictions / f"{f.frame_id}_poses.json", p)
        record["test_frames"] = len(test)
        record["test_seconds"] = time.perf_counter() - t
        record["test_map"] = {k: 100 * scores[k] for k in POINTS}
        rows = {**PAPER_ROWS, "shapo detector (single-shot, synth test)": [100 * scores[k] for k in POINTS]}
        width = max(len(r) for r in rows)
        print(f"\n{'mAP %':<{width}}  " + "  ".join(f"{h:>7}" for h in HEADERS))
        for name, vals in rows.items():
            print(f"{name:<{width}}  " + "  ".join(f"{v:7.1f}" for v in vals))
        per_class_ap = {
            "shapo detector (single-shot, synth test)": 100 * _benchmark(test, preds).point("10deg10cm")[1]
        }
        if args.upright != "off":
            record["upright"] = args.upright
            record["test_map_scene_priors"] = {}
            for label, scores_k, ap in _scene_priors(args.test, test, preds, args.upright):
                record["test_map_scene_priors"][label] = {k: 100 * scores_k[k] for k in POINTS}
                per_class_ap[label] = 100 * ap
                print(f"{label:<{width}}  " + "  ".join(f"{100 * scores_k[k]:7.1f}" for k in POINTS))
            record["test_map_upright"] = record["test_map_scene_priors"][label]  # what infer returns
        record["test_10deg10cm_ap_per_class"] = {
            k: [round(float(x), 1) for x in v] for k, v in per_class_ap.items()
        }
        print(
            f"\n10°10cm AP % per class{'':<{max(width - 22, 0)}}  " + "  ".join(f"{c:>7}" for c in CATEGORIES)
        )
        for label, ap in per_class_ap.items():
            print(f"{label:<{width}}  " + "  ".join(f"{x:7.1f}" for x in ap))
        record["per_class"] = per_class_errors([f.gt for f in test.frames], preds)
        print(
            "\nper class: same-class detection within 5 cm of a GT centre, median rotation / translation error"
        )
        print(format_per_class(record["per_class"]))
    if args.json:
        args.json.write_text(json.dumps(record, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
