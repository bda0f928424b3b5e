"""The NOCS pose-and-size benchmark over a set of frames: per-class and mean AP on IoU and degree/cm grids.

Input is one ``FrameResult`` per image — the content of one result pickle of the NOCS / object-deformnet /
CenterSnap pipelines (``gt_class_ids, gt_RTs, gt_scales, gt_handle_visibility, pred_class_ids, pred_RTs,
pred_scales, pred_scores``). ``evaluate_frames`` reproduces ``compute_mAP`` of ``mentian/object-deformnet``
``lib/utils.py`` (flavour ``"spd"``, the default) and ``compute_degree_cm_mAP`` of ``hughw19/NOCS_CVPR2019``
``utils.py`` (flavour ``"nocs"``), both as their published evaluation scripts call them
(``use_matches_for_pose=True``, ``iou_pose_thres=0.1``):

- for each image and each class 1..6 separately, predictions are sorted by score and matched to ground truths
  by IoU at every IoU threshold (``matching.match_by_iou``);
- **pose AP is gated by IoU**: only the predictions and the ground truths matched to something at IoU > 0.1
  enter the pose matching, and the pose AP's recall is over those gated ground truths only — a ground truth
  that no prediction overlaps does not lower the pose AP (it lowers the IoU AP);
- AP per class accumulates the matches of every image (``matching.average_precision``); the **mean is the
  plain mean over the six classes** (``np.mean(aps[1:-1])``), so a class without ground truth or predictions
  counts as AP 0, and a class with predictions but no ground truth makes it NaN — both are reported as
  warnings by ``evaluate_dataset``;
- threshold grids: spd — IoU ``[i / 100 for i in range(101)]``, degrees ``range(0, 61)``, cm
  ``[i / 2 for i in range(21)]``; nocs — IoU ``np.linspace(0, 1, 101)``, degrees ``[5, 10, 15]``, cm
  ``[5, 10, 15]``; both append 360 degrees and 100 cm (the "any" row and column). Every threshold is matched
  independently, so we add the headline points that a grid lacks (2 cm for nocs) without changing any other
  number. The two flavours also differ in the arccos clip (see ``nocs_metrics``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from shapo_cli.categories import CATEGORIES
from shapo_cli.evaluate.matching import average_precision, match_by_iou, match_by_pose
from shapo_cli.evaluate.nocs_metrics import (
    IOU_MODES,
    MUG_CLASS_ID,
    pairwise_iou,
    pairwise_rt_errors,
    symmetric_mask,
)

FLAVORS = ("spd", "nocs")
#: IoU gate of the pose metrics (``iou_pose_thres``) in both published scripts.
POSE_IOU_GATE = 0.1
#: The reported points: stable JSON key -> ("iou", threshold) or ("pose", degrees, cm).
HEADLINE: dict[str, tuple] = {
    "iou25": ("iou", 0.25),
    "iou50": ("iou", 0.5),
    "iou75": ("iou", 0.75),
    "5deg2cm": ("pose", 5.0, 2.0),
    "5deg5cm": ("pose", 5.0, 5.0),
    "5deg10cm": ("pose", 5.0, 10.0),
    "10deg2cm": ("pose", 10.0, 2.0),
    "10deg5cm": ("pose", 10.0, 5.0),
    "10deg10cm": ("pose", 10.0, 10.0),
}


@dataclass(frozen=True)
class FrameResult:
    """One image's ground truth and predictions in the benchmark's terms (a result pickle's fields).

    gt_class_ids (G,) int 1..6; gt_RTs (G, 4, 4) sRT; gt_scales (G, 3) canonical extents;
    gt_handle_visibility (G,) int (0: mug handle hidden); pred_class_ids (P,); pred_RTs (P, 4, 4);
    pred_scales (P, 3); pred_scores (P,). ``frame_id`` names the image in warnings and pair lists.
    """

    frame_id: str
    gt_class_ids: np.ndarray
    gt_RTs: np.ndarray
    gt_scales: np.ndarray
    gt_handle_visibility: np.ndarray
    pred_class_ids: np.ndarray
    pred_RTs: np.ndarray
    pred_scales: np.ndarray
    pred_scores: np.ndarray


@dataclass(frozen=True)
class Grids:
    """Threshold grids evaluated (sentinels 360 degrees / 100 cm included, as the references append them)."""

    iou: np.ndarray
    degrees: np.ndarray
    cm: np.ndarray


def flavor_grids(flavor: str) -> Grids:
    """The published threshold grids of a flavour, plus the headline points they lack."""
    if flavor == "spd":
        iou = [i / 100 for i in range(101)]
        deg = list(range(0, 61, 1))
        cm = [i / 2 for i in range(21)]
    elif flavor == "nocs":
        iou = list(np.linspace(0, 1, 101))
        deg = [5, 10, 15]
        cm = [5, 10, 15]
    else:
        raise ValueError(f"flavor must be one of {FLAVORS}, got {flavor!r}")
    iou = sorted(
        set(float(x) for x in iou) | {v[1] for v in HEADLINE.values() if v[0] == "iou"} | {POSE_IOU_GATE}
    )
    deg = sorted(set(float(x) for x in deg) | {v[1] for v in HEADLINE.values() if v[0] == "pose"}) + [360.0]
    cm = sorted(set(float(x) for x in cm) | {v[2] for v in HEADLINE.values() if v[0] == "pose"}) + [100.0]
    return Grids(np.array(iou), np.array(deg), np.array(cm))


@dataclass(frozen=True)
class GatePair:
    """A prediction matched to a ground truth at the pose IoU gate (used for reconstruction metrics)."""

    frame_index: int
    pred_index: int
    gt_index: int
    class_id: int
    iou: float
    degrees: float
    cm: float


@dataclass
class BenchmarkResult:
    """AP of every class (rows 0..5 = class ids 1..6) and their mean on the evaluated grids."""

    flavor: str
    iou_mode: str
    grids: Grids
    iou_ap: np.ndarray  # (6, T)
    pose_ap: np.ndarray  # (6, D, S)
    n_gt: np.ndarray  # (6,) ground-truth instances per class
    n_pred: np.ndarray  # (6,) predictions per class
    n_pose_gt: np.ndarray  # (6,) ground truths that passed the IoU gate
    n_frames: int
    gate_pairs: list[GatePair] = field(default_factory=list)

    @property
    def mean_iou_ap(self) -> np.ndarray:
        """(T,) mean over the six classes, as ``np.mean(iou_aps[1:-1])`` (NaN propagates)."""
        return self.iou_ap.mean(axis=0)

    @property
    def mean_pose_ap(self) -> np.ndarray:
        return self.pose_ap.mean(axis=0)

    def _iou_index(self, thr: float) -> int:
        return int(np.flatnonzero(self.grids.iou == thr)[0])

    def _pose_index(self, deg: float, cm: float) -> tuple[int, int]:
        return int(np.flatnonzero(self.grids.degrees == deg)[0]), int(np.flatnonzero(self.grids.cm == cm)[0])

    def point(self, key: str) -> tuple[float, np.ndarray]:
        """A headline point by its stable key -> (mean AP, per-class AP (6,)), fractions."""
        spec = HEADLINE[key]
        if spec[0] == "iou":
            per = self.iou_ap[:, self._iou_index(spec[1])]
        else:
            d, s = self._pose_index(spec[1], spec[2])
            per = self.pose_ap[:, d, s]
        return float(np.mean(per)), per.copy()


def evaluate_frames(
    frames: Sequence[FrameResult], flavor: str = "spd", iou_mode: str = "benchmark"
) -> BenchmarkResult:
    """Run the benchmark over ``frames`` (in the given order, which decides score ties across images)."""
    if iou_mode not in IOU_MODES:
        raise ValueError(f"iou mode must be one of {IOU_MODES}, got {iou_mode!r}")
    grids = flavor_grids(flavor)
    clip = flavor == "spd"
    gate = int(np.flatnonzero(grids.iou == POSE_IOU_GATE)[0])
    n_cls = len(CATEGORIES)
    T, D, S = len(grids.iou), len(grids.degrees), len(grids.cm)
    iou_tp: list[list[np.ndarray]] = [[] for _ in range(n_cls)]
    iou_scores: list[list[np.ndarray]] = [[] for _ in range(n_cls)]
    pose_tp: list[list[np.ndarray]] = [[] for _ in range(n_cls)]
    pose_scores: list[list[np.ndarray]] = [[] for _ in range(n_cls)]
    n_gt = np.zeros(n_cls, dtype=np.int64)
    n_pred = np.zeros(n_cls, dtype=np.int64)
    n_pose_gt = np.zeros(n_cls, dtype=np.int64)
    pairs: list[GatePair] = []

    for f_idx, fr in enumerate(frames):
        gt_ids = np.asarray(fr.gt_class_ids).astype(np.int32)
        pred_ids = np.asarray(fr.pred_class_ids)
        if len(gt_ids) == 0 and len(pred_ids) == 0:
            continue
        for c in range(1, n_cls + 1):
            g_idx = np.flatnonzero(gt_ids == c)
            p_idx = np.flatnonzero(pred_ids == c)
            scores = np.asarray(fr.pred_scores)[p_idx]
            if len(p_idx):
                order = np.argsort(scores)[::-1]
                p_idx, scores = p_idx[order], scores[order]
            g_sRT = np.asarray(fr.gt_RTs)[g_idx].reshape(-1, 4, 4)
            g_ext = np.asarray(fr.gt_scales)[g_idx].reshape(-1, 3)
            hv = np.asarray(fr.gt_handle_visibility)[g_idx] if c == MUG_CLASS_ID else np.ones(len(g_idx))
            g_sym = symmetric_mask(np.full(len(g_idx), c), hv)
            p_sRT = np.asarray(fr.pred_RTs)[p_idx].reshape(-1, 4, 4)
            p_ext = np.asarray(fr.pred_scales)[p_idx].reshape(-1, 3)

            ious = pairwise_iou(p_sRT, p_ext, g_sRT, g_ext, g_sym, mode=iou_mode)
            pm, gm = match_by_iou(ious, grids.iou)
            iou_tp[c - 1].append(pm > -1)
            iou_scores[c - 1].append(scores.astype(np.float64))
            n_gt[c - 1] += len(g_idx)
            n_pred[c - 1] += len(p_idx)

            p_keep = np.flatnonzero(pm[gate] > -1)
            g_keep = np.flatnonzero(gm[gate] > -1)
            deg, cm = pairwise_rt_errors(p_sRT[p_keep], g_sRT[g_keep], g_sym[g_keep], clip=clip)
            ppm, _ = match_by_pose(deg, cm, grids.degrees, grids.cm)
            pose_tp[c - 1].append(ppm > -1)
            pose_scores[c - 1].append(scores[p_keep].astype(np.float64))
            n_pose_gt[c - 1] += len(g_keep)

            ious32 = np.asarray(ious, dtype=np.float32)
            deg_all, cm_all = pairwise_rt_errors(p_sRT, g_sRT, g_sym, clip=clip)
            for i in p_keep:
                j = int(pm[gate, i])
                pairs.append(
                    GatePair(
                        f_idx,
                        int(p_idx[i]),
                        int(g_idx[j]),
                        c,
                        float(ious32[i, j]),
                        float(deg_all[i, j]),
                        float(cm_all[i, j]),
                    )
                )

    iou_ap = np.zeros((n_cls, T))
    pose_ap = np.zeros((n_cls, D, S))
    for k in range(n_cls):
        tp = np.concatenate(iou_tp[k], axis=1) if iou_tp[k] else np.zeros((T, 0), dtype=bool)
        sc = np.concatenate(iou_scores[k]) if iou_scores[k] else np.zeros(0)
        iou_ap[k] = average_precision(tp, sc, int(n_gt[k]))
        ptp = np.concatenate(pose_tp[k], axis=2) if pose_tp[k] else np.zeros((D, S, 0), dtype=bool)
        psc = np.concatenate(pose_scores[k]) if pose_scores[k] else np.zeros(0)
        pose_ap[k] = average_precision(ptp.reshape(D * S, -1), psc, int(n_pose_gt[k])).reshape(D, S)
    return BenchmarkResult(
        flavor, iou_mode, grids, iou_ap, pose_ap, n_gt, n_pred, n_pose_gt, len(frames), pairs
    )
