"""Benchmark of the synthetic data engine: frames/s for 640x480 frames with 5 objects, single process.

Prints the median over repeated runs of (a) rendering only (colour + depth + mask + NOCS map + GT records) and
(b) rendering plus writing every file of the NOCS layout, with and without shadows. Not a timed test.

    python benchmarks/bench_synth.py [--frames 24] [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from shapo_cli.synth.config import SynthConfig
from shapo_cli.synth.dataset import render_scene_frames, write_frame
from shapo_cli.synth.render import Renderer
from shapo_cli.synth.scene import ObjectSource


def run(cfg: SynthConfig, frames: int, write: bool, root: Path) -> float:
    source = ObjectSource(cfg, "train")
    renderer = Renderer(cfg.intrinsics)
    # Warm the mesh cache so that the figure is the steady-state rate of a long run.
    for scene in range(4):
        render_scene_frames(cfg, "train", 123, scene, 1, source, renderer)
    start = time.perf_counter()
    done = 0
    scene = 0
    while done < frames:
        for frame, meta in render_scene_frames(cfg, "train", 0, scene, cfg.frames_per_scene, source, renderer):
            if write:
                write_frame(root, frame, meta, cfg)
            done += 1
        scene += 1
    return done / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=24)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    base = replace(SynthConfig(), objects_per_frame=(5, 5), instances_per_category=8)
    rows = []
    for label, cfg, write in [
        ("render only, shadows", base, False),
        ("render + write, shadows", base, True),
        ("render + write, no shadows", replace(base, shadows=False), True),
        ("render + write, kinect noise", replace(base, depth_noise="kinect"), True),
    ]:
        rates = []
        for _ in range(args.repeats):
            with tempfile.TemporaryDirectory() as tmp:
                rates.append(run(cfg, args.frames, write, Path(tmp)))
        rows.append((label, statistics.median(rates), min(rates), max(rates)))
    print(f"synth benchmark: 640x480, 5 objects/frame, {args.frames} frames x {args.repeats} repeats, 1 process")
    print(f"{'mode':32s} {'median fps':>10s} {'min':>7s} {'max':>7s}")
    for label, med, lo, hi in rows:
        print(f"{label:32s} {med:10.2f} {lo:7.2f} {hi:7.2f}")


if __name__ == "__main__":
    main()
