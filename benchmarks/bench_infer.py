"""End-to-end benchmark (not a timed test): seconds per 640x480 frame split into detection / refinement / export,
and the synth test split in ShAPO's Table-1 layout, single-shot vs refined.

    .venv/bin/python benchmarks/bench_infer.py --speed-only                     # the example capture (5 objects)
    .venv/bin/python benchmarks/bench_infer.py --test DATA/test --frames 80 --workers 2 [--json OUT.json]

Every run first prints the machine: CPU model, cores, torch's capability string and whether bfloat16 is native.
Speed runs, side by side for each of ``--precisions`` (default fp32,bf16), the shipped engine on
``examples/captures/real275_640x480`` (640x480, 5 objects) in this process, ``--repeats`` times after a warm-up,
and prints medians (wall and CPU seconds); then ``--cold`` times (default 1) the `make demo` command itself in
a fresh process (model loading included) with the default ``--precision auto``. Accuracy runs the engine on the first
``--frames`` frames of a test folder (made by ``shapo synth --split test``: instances never seen in training)
and scores the single-shot detections and the refined poses of the same runs with ``shapo evaluate``. A refined
object's score is its detection score times its fit (``RefineConfig.score``); two reference rows split the gain:
the refined poses with their detection scores back, and the single-shot estimates ranked by their fit at the
start (``refine.run.score_by_fit``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "captures" / "real275_640x480"
#: Column label of each headline point (``evaluate.benchmark.HEADLINE`` keys).
LABELS = {
    "iou25": "IoU25",
    "iou50": "IoU50",
    "iou75": "IoU75",
    "5deg5cm": "5°5cm",
    "5deg10cm": "5°10cm",
    "10deg5cm": "10°5cm",
    "10deg10cm": "10°10cm",
}
POINTS = ("iou25", "iou50", "5deg5cm", "5deg10cm", "10deg5cm", "10deg10cm")  # the paper's Table 1
CLASS_POINTS = tuple(LABELS)  # the per-class table adds IoU75
HEADERS = tuple(LABELS[k] for k in POINTS)
#: ShAPO Table 1, CAMERA25 (mAP %).
PAPER = {
    "CenterSnap (paper, CAMERA25)": [93.2, 92.3, 63.0, 69.5, 79.5, 87.9],
    "ShAPO (paper, CAMERA25)": [94.5, 93.5, 66.6, 75.9, 81.9, 89.2],
}


def _engine(args, threads: int | None, precision: str | None = None):
    from shapo_cli.infer.engine import Shapo
    from shapo_cli.infer.scene_priors import ScenePriorConfig
    from shapo_cli.refine.config import load_refine_config

    refine = load_refine_config(args.refine_config, args.preset)
    return Shapo.load(
        args.detector,
        args.prior,
        refine,
        threads=threads,
        mesh_resolution=args.mesh_resolution,
        scene_priors=ScenePriorConfig(
            upright=args.upright,
            mug_handle=not args.no_mug_handle,
            box_faces=not args.no_box_faces,
            closed_top=not args.no_closed_top,
            size_check=not args.no_size_check,
            handle_half_thickness=args.handle_half_thickness,
            handle_circle=args.handle_circle,
            settle=not args.no_settle,
            handle_agreement=not args.no_handle_agreement,
        ),
        precision=precision or args.precision,
        flip_average={"on": True, "off": False, "detector": None}[args.flip_average],
    )


def _cold_demo(precision: str) -> float:
    """Wall seconds of the `make demo` command in a fresh process (imports and model loading included)."""
    import subprocess

    shapo = Path(sys.executable).with_name("shapo")
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [
            str(shapo),
            "infer",
            str(EXAMPLE / "color.jpg"),
            "--depth",
            str(EXAMPLE / "depth.png"),
            "--intrinsics",
            str(EXAMPLE / "intrinsics.yaml"),
            "--out",
            tmp,
            "--precision",
            precision,
        ]
        t = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        return time.perf_counter() - t


def speed(args) -> dict:
    from shapo_cli.infer.batch import Capture, load_capture
    from shapo_cli.infer.outputs import write_frame_outputs

    frame = load_capture(
        Capture("example", EXAMPLE / "color.jpg", EXAMPLE / "depth.png", EXAMPLE / "intrinsics.yaml")
    )
    record = {}
    for precision in args.precisions.split(","):
        engine = _engine(args, args.threads, precision)
        rows = []
        with tempfile.TemporaryDirectory() as tmp:
            for i in range(args.repeats + 1):
                c0, w0 = time.process_time(), time.perf_counter()
                res = engine.infer_frame(frame, iterations=args.iters)
                w1 = time.perf_counter()
                write_frame_outputs(Path(tmp) / f"r{i}", res)
                w2, c2 = time.perf_counter(), time.process_time()
                if i == 0:
                    continue  # warm-up
                rows.append(
                    {
                        **res.timings,
                        "write_s": w2 - w1,
                        "total_s": w2 - w0,
                        "cpu_s": c2 - c0,
                        "objects": len(res.objects),
                    }
                )
        med = {k: float(np.median([r[k] for r in rows])) for k in rows[0]}
        print(
            f"end to end, {EXAMPLE.name} (640x480), {int(med['objects'])} objects, {engine.runtime.describe()}, "
            f"median of {len(rows)} (load {os.getloadavg()[0]:.2f}):"
        )
        print(
            f"  detect {med['detect_s']:.2f} s | refine {med['refine_s']:.2f} s | meshes {med['mesh_s']:.2f} s | "
            f"write {med['write_s']:.2f} s | total {med['total_s']:.2f} s wall, {med['cpu_s']:.2f} s CPU"
        )
        record[precision] = med
    if args.cold:
        walls = [_cold_demo("auto") for _ in range(args.cold)]
        print(
            f"cold `make demo` command (fresh process, loading included, --precision auto): median "
            f"{np.median(walls):.2f} s wall of {len(walls)} (load {os.getloadavg()[0]:.2f})"
        )
        record["cold_demo_s"] = float(np.median(walls))
    return record


_W: dict = {}


def _init(args) -> None:
    _W["engine"] = _engine(args, 1)  # one thread per worker


def _one(job):
    from shapo_cli.infer.batch import load_capture
    from shapo_cli.refine.run import score_by_fit

    cap, iters = job
    engine = _W["engine"]
    frame = load_capture(cap)
    t = time.perf_counter()
    res = engine.infer_frame(frame, iterations=iters, meshes=False)
    sec = time.perf_counter() - t
    # outside the timing: a reference, not a stage of `shapo infer`
    fit_start = score_by_fit(frame, res.detections, engine.prior, engine.refine_cfg, source=str(cap.color))
    return cap.frame_id, res.detections, res.poses, res.timings, sec, fit_start


#: The refined poses with their detection scores back (``extras.refine.score.detection``): what the refined
#: poses alone are worth, without the fit-scored ranking (``RefineConfig.score``).
DETECTION_SCORED = "refined_detection_scores"
#: The single-shot estimates ranked by their fit at the start (``refine.run.score_by_fit``, no refinement): what
#: the fit-scored ranking alone gives, so that the refinement's gain can be read without it.
FIT_SCORED_START = "single_shot_fit_scored"


def _detection_scored(poses):
    from dataclasses import replace

    from shapo_cli.refine.run import detection_score

    return replace(poses, objects=tuple(replace(o, score=detection_score(o)) for o in poses.objects))


def accuracy(args) -> dict:
    from shapo_cli.evaluate.run import evaluate_dataset
    from shapo_cli.infer.batch import find_captures
    from shapo_cli.io.poses import write_poses

    caps = find_captures(args.test)[: args.frames]
    out = Path(args.keep or tempfile.mkdtemp(prefix="bench_infer_"))
    t0 = time.perf_counter()
    jobs = [(c, args.iters) for c in caps]
    timings = []
    # in the order of ``caps`` (pool.map keeps it)
    preds: dict[str, list] = {"single_shot": [], "refined": []}
    with ProcessPoolExecutor(args.workers, initializer=_init, initargs=(args,)) as pool:
        for i, (fid, det, ref, tm, sec, fit_start) in enumerate(pool.map(_one, jobs)):
            write_poses(out / "single_shot" / fid / "poses.json", det)
            write_poses(out / FIT_SCORED_START / fid / "poses.json", fit_start)
            write_poses(out / "refined" / fid / "poses.json", ref)
            write_poses(out / DETECTION_SCORED / fid / "poses.json", _detection_scored(ref))
            preds["single_shot"].append(det)
            preds["refined"].append(ref)
            timings.append({**tm, "seconds": sec, "objects": len(ref.objects)})
            if (i + 1) % 10 == 0:
                print(f"  {i + 1}/{len(jobs)} frames, {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    wall = time.perf_counter() - t0
    rows, per_ap, present = {}, {}, None
    for name in ("single_shot", "refined", DETECTION_SCORED, FIT_SCORED_START):
        res = evaluate_dataset(out / name, args.test, only_predicted=True)
        rows[name] = [100 * res.point(k) for k in POINTS]
        per_ap[name] = np.stack([100 * res.benchmark.point(k)[1] for k in CLASS_POINTS], axis=1)  # (6, K)
        present = res.benchmark.n_gt > 0
    print(
        f"\nsynth test split {args.test} ({len(caps)} frames, {sum(t['objects'] for t in timings)} detections, "
        f"{wall / 60:.1f} min with {args.workers} workers), mAP %:"
    )
    print(f"  {'':32s}" + "".join(f"{h:>9s}" for h in HEADERS))
    for label, vals in [
        *PAPER.items(),
        ("shapo single-shot", rows["single_shot"]),
        ("shapo refined", rows["refined"]),
        ("  refined, detection scores", rows[DETECTION_SCORED]),
    ]:
        print(f"  {label:32s}" + "".join(f"{v:9.1f}" for v in vals))
    gain = np.array(rows["refined"]) - np.array(rows["single_shot"])
    print(f"  {'refinement gain':32s}" + "".join(f"{v:+9.1f}" for v in gain))
    pose_gain = np.array(rows[DETECTION_SCORED]) - np.array(rows["single_shot"])
    print(f"  {'  of it, the poses alone':32s}" + "".join(f"{v:+9.1f}" for v in pose_gain))
    print(f"  {'single-shot, fit-scored start':32s}" + "".join(f"{v:9.1f}" for v in rows[FIT_SCORED_START]))
    fit_gain = np.array(rows["refined"]) - np.array(rows[FIT_SCORED_START])
    print(f"  {'  refined over it':32s}" + "".join(f"{v:+9.1f}" for v in fit_gain))
    _print_per_class(per_ap, present)
    from shapo_cli.evaluate.errors import format_per_class, per_class_errors
    from shapo_cli.io.poses import read_poses

    gts = [read_poses(f"{c.color}_poses.json") for c in caps]
    per_class = {}
    for name in ("single_shot", "refined"):
        per_class[name] = per_class_errors(gts, preds[name])
        print(
            f"\n  {name}: same-class prediction within 5 cm of a GT centre, median rotation / translation error"
        )
        print(format_per_class(per_class[name], "    "))
    med_refine = float(np.median([t["refine_s"] for t in timings]))
    print(f"  median refine {med_refine:.2f} s/frame (1 thread per worker); predictions kept in {out}")
    return {
        "frames": len(caps),
        "single_shot": dict(zip(POINTS, rows["single_shot"])),
        "refined": dict(zip(POINTS, rows["refined"])),
        DETECTION_SCORED: dict(zip(POINTS, rows[DETECTION_SCORED])),
        FIT_SCORED_START: dict(zip(POINTS, rows[FIT_SCORED_START])),
        "per_class": per_class,
        "per_class_ap": {"points": list(CLASS_POINTS), **{k: v.round(2).tolist() for k, v in per_ap.items()}},
        "median_refine_s": med_refine,
        "minutes": wall / 60,
    }


def _print_per_class(per_ap: dict[str, np.ndarray], present: np.ndarray) -> None:
    """Per-class AP single-shot -> refined; and, where a class has no ground truth (the published mean above
    counts it as 0), the mean over the classes that have some."""
    from shapo_cli.categories import CATEGORIES

    heads = [LABELS[k] for k in CLASS_POINTS]
    print(f"\n  per class, single-shot / refined AP %:\n  {'':10s}" + "".join(f"{h:>15s}" for h in heads))
    for i, cat in enumerate(CATEGORIES):
        if present[i]:
            cells = (f"{a:6.1f} /{b:6.1f}" for a, b in zip(per_ap["single_shot"][i], per_ap["refined"][i]))
            print(f"  {cat:10s}" + "".join(f"{c:>15s}" for c in cells))
    if not present.all():
        a, b = per_ap["single_shot"][present].mean(axis=0), per_ap["refined"][present].mean(axis=0)
        cells = (f"{x:6.1f} /{y:6.1f}" for x, y in zip(a, b))
        print(f"  {'mean*':10s}" + "".join(f"{c:>15s}" for c in cells) + "   (* over the classes with GT)")


def main(argv: list[str] | None = None) -> int:
    from shapo_cli.geometry.handle import BODY_CIRCLES  # NumPy only

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--detector", help="Detector weights (default: shipped).")
    ap.add_argument("--prior", help="Prior (default: shipped).")
    ap.add_argument("--preset", default="infer", help="Refinement preset.")
    ap.add_argument("--refine-config", help="YAML of refine options over the preset.")
    ap.add_argument("--iters", type=int, default=None, help="Refinement budget (default: the preset's).")
    ap.add_argument("--upright", default="plane", help="Upright prior: plane | objects | off.")
    ap.add_argument(
        "--flip-average",
        choices=("detector", "on", "off"),
        default="detector",
        help="Detector flip averaging: the detector file's choice (default), on or off.",
    )
    ap.add_argument("--no-mug-handle", action="store_true", help="Keep the detector's mug headings.")
    ap.add_argument(
        "--no-size-check",
        action="store_true",
        help="Keep every detection's class whatever its box's proportions.",
    )
    ap.add_argument(
        "--no-closed-top",
        action="store_true",
        help="Keep mugs whose depth shows a lid (no relabelling as cans).",
    )
    ap.add_argument(
        "--handle-half-thickness",
        type=float,
        default=0.0,
        help="How far a seen handle's mean is moved away from the camera's side (canonical units; 0: not moved; "
        "0.0125 suits the procedural mugs).",
    )
    ap.add_argument(
        "--handle-circle",
        choices=BODY_CIRCLES,
        default="seen",
        help="How a mug's body circle is fitted before its handle is read (geometry.handle.BODY_CIRCLES).",
    )
    ap.add_argument(
        "--no-settle",
        action="store_true",
        help="Keep refined boxes where the refinement left them (no growing down onto the table).",
    )
    ap.add_argument(
        "--no-handle-agreement",
        action="store_true",
        help="Keep refined mugs' scores where their shape disagrees with their handle read.",
    )
    ap.add_argument(
        "--no-box-faces", action="store_true", help="Keep the detector's camera and laptop headings."
    )
    ap.add_argument("--mesh-resolution", type=int, default=64)
    ap.add_argument(
        "--threads", type=int, default=None, help="Threads of the speed run (default: all cores)."
    )
    ap.add_argument("--precision", default="auto", help="Precision of the accuracy run: auto | fp32 | bf16.")
    ap.add_argument("--precisions", default="fp32,bf16", help="Precisions of the speed run, side by side.")
    ap.add_argument("--cold", type=int, default=1, help="Cold runs of the demo command (0: none).")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--speed-only", action="store_true")
    ap.add_argument("--skip-speed", action="store_true")
    ap.add_argument("--test", type=Path, help="Test folder for the Table-1 rows.")
    ap.add_argument("--frames", type=int, default=80)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--keep", help="Folder to keep the predictions in.")
    ap.add_argument("--json", type=Path, help="Write the figures here.")
    args = ap.parse_args(argv)
    from shapo_cli.runtime import cpu_info

    print(f"machine: {cpu_info().describe()}", flush=True)
    record = {"machine": cpu_info().to_dict()}
    record |= {} if args.skip_speed else {"speed": speed(args)}
    if args.test and not args.speed_only:
        record["accuracy"] = accuracy(args)
    if args.json:
        args.json.write_text(json.dumps(record, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
