"""The evaluation stage behind ``shapo evaluate``: load sources, run the benchmark, collect warnings.

``evaluate_dataset(PRED, GT)`` compares our per-frame pose JSONs with a ground-truth folder;
``evaluate_pickles(paths)`` re-scores the literature's per-image result pickles. Both return an
``EvaluationResult`` whose ``to_json()`` is the machine-readable record (see ``report.result_to_json``).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shapo_cli.categories import CATEGORIES
from shapo_cli.errors import ShapoError
from shapo_cli.evaluate.benchmark import FLAVORS, BenchmarkResult, FrameResult, evaluate_frames
from shapo_cli.evaluate.nocs_metrics import IOU_MODES
from shapo_cli.evaluate.sources import (
    FrameMatcher,
    WarningLog,
    frame_result_from_poses,
    read_ground_truth,
    read_pose_folder,
    read_result_pickles,
)
from shapo_cli.shape_metrics import REPORT_SCALE, chamfer_distance, colored_points_psnr
from shapo_cli.types import ObjectPose

#: ``shape_fn(frame_id, obj)`` -> canonical surface points (N, 3) and optional colours (N, 3) in [0, 1], or None.
ShapeFn = Callable[[str, ObjectPose], "tuple[np.ndarray, np.ndarray | None] | None"]


@dataclass
class ReconstructionResult:
    """Chamfer distance (canonical frame, squared, mean per direction, summed) and PSNR of IoU-gated pairs."""

    chamfer: dict[str, float | None]  # per class and "mean" (mean over classes with pairs), raw (not x100)
    psnr: dict[str, float | None]
    n_pairs: dict[str, int]
    n_points_note: str = "points as returned by the shape functions (2048 per shape in ShAPO/CenterSnap)"


@dataclass
class EvaluationResult:
    """Everything one run of ``shapo evaluate`` computed; ``to_json()`` gives the record written by ``--json``."""

    benchmark: BenchmarkResult
    warnings: list[dict[str, Any]]
    sources: dict[str, Any]
    reconstruction: ReconstructionResult | None = None
    label: str | None = None
    extras: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        from shapo_cli.evaluate.report import result_to_json

        return result_to_json(self)

    def point(self, key: str) -> float:
        """Mean AP (fraction) of a headline point, e.g. ``"iou50"`` or ``"10deg5cm"``."""
        return self.benchmark.point(key)[0]


def _check_modes(flavor: str, iou_mode: str) -> None:
    if flavor not in FLAVORS:
        raise ShapoError(f"unknown flavour {flavor!r}; expected one of {', '.join(FLAVORS)}")
    if iou_mode not in IOU_MODES:
        raise ShapoError(f"unknown IoU mode {iou_mode!r}; expected one of {', '.join(IOU_MODES)}")


def _class_warnings(bench: BenchmarkResult, log: WarningLog) -> None:
    for k, name in enumerate(CATEGORIES):
        if bench.n_gt[k] == 0 and bench.n_pred[k] == 0:
            log.add(
                "class_absent",
                "classes with neither ground truth nor predictions: AP 0, counted in the mean over six classes "
                "(as the published code does; see mean_present for the mean over classes with ground truth)",
                name,
            )
        elif bench.n_gt[k] == 0:
            log.add(
                "class_without_gt",
                "classes with predictions but no ground truth: AP NaN (0/0 recall, as published), so the mean is NaN",
                name,
            )


def _finish(
    bench: BenchmarkResult, log: WarningLog, sources: dict, recon: ReconstructionResult | None
) -> EvaluationResult:
    _class_warnings(bench, log)
    return EvaluationResult(bench, log.as_list(), sources, recon)


def evaluate_pickles(
    paths: Sequence[str | os.PathLike], flavor: str = "spd", iou_mode: str = "benchmark"
) -> EvaluationResult:
    """Score result pickles (files or folders of ``results_*.pkl``) exactly as the published scripts do."""
    _check_modes(flavor, iou_mode)
    log = WarningLog()
    frames = read_result_pickles(paths, log)
    if not frames:
        raise ShapoError("no result pickles given")
    bench = evaluate_frames(frames, flavor=flavor, iou_mode=iou_mode)
    sources = {"kind": "result_pickles", "paths": [str(p) for p in paths], "n_frames": len(frames)}
    return _finish(bench, log, sources, None)


def evaluate_dataset(
    pred: str | os.PathLike,
    gt: str | os.PathLike,
    flavor: str = "spd",
    iou_mode: str = "benchmark",
    ignore_unknown_frames: bool = False,
    only_predicted: bool = False,
    shape_fn: ShapeFn | None = None,
    gt_shape_fn: ShapeFn | None = None,
    obj_models: str | os.PathLike | None = None,
) -> EvaluationResult:
    """Compare a folder of prediction pose JSONs with a ground-truth folder (see ``sources``; ``obj_models``:
    the NOCS release's model folder, for published image folders without pose JSONs).

    Frames are evaluated in ground-truth order. A ground-truth frame without a prediction file counts as a
    frame with no detections (its objects are misses; a counted warning), unless ``only_predicted``. A
    prediction frame with no ground truth is an error, or with ``ignore_unknown_frames`` a counted warning
    (the frame is skipped). With ``shape_fn`` and ``gt_shape_fn`` (pose-JSON ground truth only), the pairs
    matched at the pose IoU gate also get Chamfer distance and texture PSNR.
    """
    _check_modes(flavor, iou_mode)
    log = WarningLog()
    if not Path(pred).is_dir():
        raise ShapoError(
            f"{pred}: predictions must be a folder of pose JSONs (or use --pkl for result pickles)"
        )
    truth = read_ground_truth(gt, log, obj_models)
    preds = read_pose_folder(pred)
    if not preds:
        raise ShapoError(f"{pred}: no prediction pose files (*_poses.json or <frame>/poses.json) found")
    matcher = FrameMatcher(truth.frames)
    excluded = FrameMatcher(truth.excluded) if truth.excluded else None
    pred_by_gt: dict[str, tuple[str, Any]] = {}
    for pid, (path, fp) in preds.items():
        gid = matcher.match(pid)
        if gid is None and excluded is not None and excluded.match(pid) is not None:
            log.add(
                "prediction_of_excluded_frame",
                "prediction frames whose ground truth could not be derived (left out, as the frame is)",
                pid,
            )
            continue
        if gid is None:
            if not ignore_unknown_frames:
                raise ShapoError(
                    f"{path}: prediction frame {pid!r} has no ground truth in {gt} "
                    "(use --ignore-unknown-frames to skip such frames with a warning)"
                )
            log.add("prediction_without_gt", "prediction frames with no ground-truth frame (skipped)", pid)
            continue
        if gid in pred_by_gt:
            raise ShapoError(
                f"{path}: second prediction file for ground-truth frame {gid!r} (first: {pred_by_gt[gid][0]})"
            )
        pred_by_gt[gid] = (str(path), fp)
    frames: list[FrameResult] = []
    for gid, gframe in truth.frames.items():
        if gid in pred_by_gt:
            fp = pred_by_gt[gid][1]
            p = frame_result_from_poses(gid, None, fp)
            frames.append(
                FrameResult(
                    gid,
                    gframe.gt_class_ids,
                    gframe.gt_RTs,
                    gframe.gt_scales,
                    gframe.gt_handle_visibility,
                    p.pred_class_ids,
                    p.pred_RTs,
                    p.pred_scales,
                    p.pred_scores,
                )
            )
        elif not only_predicted:
            log.add(
                "gt_without_prediction",
                "ground-truth frames without a prediction file (evaluated as frames with no detections)",
                gid,
            )
            frames.append(gframe)
    if not frames:
        raise ShapoError("no frame to evaluate: no prediction matched a ground-truth frame")
    bench = evaluate_frames(frames, flavor=flavor, iou_mode=iou_mode)
    recon = None
    if shape_fn is not None and gt_shape_fn is not None:
        if truth.kind != "poses":
            raise ShapoError(
                "reconstruction metrics need pose-JSON ground truth (shapes are looked up per object)"
            )
        recon = _reconstruction(
            bench, frames, truth.poses, {g: v[1] for g, v in pred_by_gt.items()}, shape_fn, gt_shape_fn
        )
    sources = {
        "kind": f"pose_json_vs_{truth.kind}",
        "pred": str(pred),
        "gt": str(gt),
        "n_frames": len(frames),
        "n_pred_files": len(preds),
    }
    return _finish(bench, log, sources, recon)


def _reconstruction(
    bench: BenchmarkResult,
    frames: list[FrameResult],
    gt_poses: dict,
    pred_poses: dict,
    shape_fn: ShapeFn,
    gt_shape_fn: ShapeFn,
) -> ReconstructionResult:
    cds: dict[str, list[float]] = {c: [] for c in CATEGORIES}
    psnrs: dict[str, list[float]] = {c: [] for c in CATEGORIES}
    for pair in bench.gate_pairs:
        fid = frames[pair.frame_index].frame_id
        if fid not in pred_poses:
            continue
        pobj = pred_poses[fid].objects[pair.pred_index]
        gobj = gt_poses[fid].objects[pair.gt_index]
        ps, gs = shape_fn(fid, pobj), gt_shape_fn(fid, gobj)
        if ps is None or gs is None:
            continue
        name = CATEGORIES[pair.class_id - 1]
        cds[name].append(chamfer_distance(ps[0], gs[0]))
        if ps[1] is not None and gs[1] is not None:
            psnrs[name].append(colored_points_psnr(ps[0], ps[1], gs[0], gs[1]))

    def summary(values: dict[str, list[float]]) -> dict[str, float | None]:
        out: dict[str, float | None] = {c: (float(np.mean(v)) if v else None) for c, v in values.items()}
        present = [x for x in out.values() if x is not None]
        out["mean"] = float(np.mean(present)) if present else None
        return out

    return ReconstructionResult(
        chamfer=summary(cds),
        psnr=summary(psnrs),
        n_pairs={c: len(v) for c, v in cds.items()},
        n_points_note=f"Chamfer: raw values; the paper prints them x{REPORT_SCALE:g} ('CD (10^-2)')",
    )
