"""Benchmark of the synthetic data engine: frames/s for 640x480 frames with 5 objects, single process.

Prints the median over repeated runs (wall-clock frames/s and CPU seconds per frame, which other work on a
shared machine disturbs less) of (a) rendering only (colour + depth + mask + NOCS map + GT records) and
(b) rendering plus writing every file of the NOCS layout, with and without shadows, and with each depth model
(Kinect-like noise; active stereo: two more depth passes, the IR pair and semi-global matching). With
``--library both`` every mode runs on the classic and the wide object library side by side, and the vertex
counts of both libraries' instance pools are printed. Not a timed test.

    python benchmarks/bench_synth.py [--frames 24] [--repeats 3] [--library classic|wide|both]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from shapo_cli.synth.config import SynthConfig
from shapo_cli.synth.dataset import FrameWriter, render_scene_frames
from shapo_cli.synth.render import Renderer
from shapo_cli.synth.scene import ObjectSource
from shapo_cli.synth.shapes import generate_object


def run(cfg: SynthConfig, frames: int, write: bool, root: Path) -> tuple[float, float]:
    """(frames per wall-clock second, CPU seconds per frame) of the steady state."""
    source = ObjectSource(cfg, "train")
    renderer = Renderer(cfg.intrinsics)
    # Warm the mesh cache with the split's whole instance pool, and the renderer's and textures' caches, so
    # that the figure is the steady-state rate of a long run (which makes each mesh once).
    rng = np.random.default_rng(123)
    for category in cfg.categories:
        seen: set[str] = set()
        while len(seen) < len(source.instances(category)):
            seen.add(source.sample(category, rng).name)
    for scene in range(4):
        render_scene_frames(cfg, "train", 123, scene, 1, source, renderer)
    writer = FrameWriter()  # as `shapo synth` writes: PNG encoding on threads, overlapping the rendering
    start, cpu_start = time.perf_counter(), time.process_time()
    done = 0
    scene = 0
    while done < frames:
        writer.drain()
        for frame, meta in render_scene_frames(
            cfg, "train", 0, scene, cfg.frames_per_scene, source, renderer
        ):
            if write:
                writer.submit(root, frame, meta, cfg)
            done += 1
        scene += 1
    writer.drain()
    return done / (time.perf_counter() - start), (time.process_time() - cpu_start) / done


def cpu_line() -> str:
    """The CPU the figures came from: model name, logical cores, torch's vector capability."""
    import torch

    model = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"CPU: {model}, {os.cpu_count()} logical cores, torch capability {torch.backends.cpu.get_cpu_capability()}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=24)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--library", choices=("classic", "wide", "both"), default="classic")
    args = parser.parse_args()
    libraries = ("classic", "wide") if args.library == "both" else (args.library,)
    rows = []
    modes = []
    for library in libraries:
        base = replace(SynthConfig(), objects_per_frame=(5, 5), instances_per_category=8, library=library)
        tag = f"[{library}] " if len(libraries) > 1 else ""
        modes += [
            (tag + "render only, shadows", base, False),
            (tag + "render + write, shadows", base, True),
            (tag + "render + write, no shadows", replace(base, shadows=False), True),
            (tag + "render + write, kinect noise", replace(base, depth_noise="kinect"), True),
            (tag + "render + write, stereo depth", replace(base, depth_noise="stereo"), True),
        ]
    for label, cfg, write in modes:
        rates, cpu = [], []
        for _ in range(args.repeats):
            with tempfile.TemporaryDirectory() as tmp:
                fps, cpu_s = run(cfg, args.frames, write, Path(tmp))
            rates.append(fps)
            cpu.append(cpu_s)
        rows.append((label, statistics.median(rates), min(rates), max(rates), statistics.median(cpu)))
    load = os.getloadavg()[0]
    print(
        f"synth benchmark: 640x480, 5 objects/frame, {args.frames} frames x {args.repeats} repeats, 1 process"
    )
    print(cpu_line())
    print(
        f"load average at the end: {load:.2f} on {os.cpu_count()} CPUs (other work slows the wall-clock rate)"
    )
    print(f"{'mode':42s} {'median fps':>10s} {'min':>7s} {'max':>7s} {'CPU s/frame':>12s}")
    for label, med, lo, hi, cpu_s in rows:
        print(f"{label:42s} {med:10.2f} {lo:7.2f} {hi:7.2f} {cpu_s:12.3f}")
    if len(libraries) > 1:
        print("vertices per object over the 8-instance train pools (min / median / max):")
        for category in SynthConfig().categories:
            cells = []
            for library in libraries:
                n = [len(generate_object(category, s, library).vertices) for s in range(8)]
                cells.append(f"{library} {min(n):6d} {int(np.median(n)):6d} {max(n):6d}")
            print(f"  {category:8s} " + " | ".join(cells))


if __name__ == "__main__":
    main()
