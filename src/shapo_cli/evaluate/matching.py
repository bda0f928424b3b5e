"""Greedy prediction-to-ground-truth matching and VOC all-points average precision, as the NOCS benchmark does.

Each function is vectorised over its threshold grid; the greedy pass over predictions stays sequential because
each match removes a ground truth. The rules, read from ``hughw19/NOCS_CVPR2019`` ``utils.py``
(``compute_3d_matches``, ``compute_match_from_degree_cm``, ``compute_ap_from_matches_scores``) and
``mentian/object-deformnet`` ``lib/utils.py`` (``compute_IoU_matches``, ``compute_RT_matches``,
``compute_ap_and_acc``), which agree:

- predictions are visited in descending score order (``np.argsort(scores)[::-1]``, ties as NumPy's sort leaves
  them), within one image and one class;
- **IoU matching**: the IoUs are stored as float32; a prediction takes the first still-unmatched ground truth in
  descending-IoU order (``np.argsort(iou_row)[::-1]``; NaN first, and skipped) whose IoU is **strictly
  greater** than the threshold; reaching an unmatched one below the threshold ends the search. An IoU equal
  to the threshold is neither a match nor a stop. (Comparisons are made in float64 on the float32-rounded IoU,
  as NumPy 1.x — which produced the published numbers — does for a float32 scalar against a float.)
- **pose matching**: a prediction takes the first still-unmatched ground truth in ascending order of
  ``degrees + cm`` (NaN last) whose rotation error is ``<=`` the degree threshold and translation error
  ``<=`` the cm threshold (the code skips a candidate only when an error is ``>`` its threshold, so the
  comparisons are inclusive and a NaN error passes);
- **AP**: predictions of a class over all images are sorted by score (``np.argsort(scores)[::-1]`` of the
  float64 concatenation in image order); precision ``cumsum(tp) / rank``, recall ``cumsum(tp)`` as float32
  divided by the number of ground truths; padded with precision 0 / recall 0 in front and precision 0 /
  recall 1 at the end; precision made non-increasing from the right (VOC); AP = sum over recall changes of
  ``delta recall * precision``. No ground truth and no prediction gives AP 0; predictions but no ground truth
  give NaN (0/0), as in the references.
"""

from __future__ import annotations

import numpy as np


def match_by_iou(ious: np.ndarray, thresholds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Greedy IoU matching at every threshold.

    ious (P, G): predictions already in descending score order (cast to float32 here, as the references store
    them); thresholds (T,) -> (pred_match (T, P), gt_match (T, G)) int, the matched index or -1.
    """
    ious32 = np.asarray(ious, dtype=np.float32)
    P, G = ious32.shape
    thr = np.asarray(thresholds, dtype=np.float64)[:, None]
    pred_match = -np.ones((len(thr), P), dtype=np.int64)
    gt_match = -np.ones((len(thr), G), dtype=np.int64)
    if P == 0 or G == 0:
        return pred_match, gt_match
    rows_all = np.arange(len(thr))
    for i in range(P):
        order = np.argsort(ious32[i])[::-1]
        vals = ious32[i, order].astype(np.float64)
        ok = (gt_match[:, order] == -1) & (vals[None, :] > thr)  # (T, G)
        has = ok.any(axis=1)
        j = order[ok.argmax(axis=1)]
        rows = rows_all[has]
        gt_match[rows, j[has]] = i
        pred_match[rows, i] = j[has]
    return pred_match, gt_match


def match_by_pose(
    degrees: np.ndarray, cm: np.ndarray, degree_thresholds: np.ndarray, cm_thresholds: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Greedy pose matching at every (degree, cm) threshold pair.

    degrees, cm (P, G): errors, predictions in descending score order; thresholds (D,), (S,) ->
    (pred_match (D, S, P), gt_match (D, S, G)) int, the matched index or -1.
    """
    degrees = np.asarray(degrees, dtype=np.float64)
    cm = np.asarray(cm, dtype=np.float64)
    P, G = degrees.shape
    dthr = np.asarray(degree_thresholds, dtype=np.float64)
    sthr = np.asarray(cm_thresholds, dtype=np.float64)
    D, S = len(dthr), len(sthr)
    pred_match = -np.ones((D, S, P), dtype=np.int64)
    gt_match = -np.ones((D, S, G), dtype=np.int64)
    if P == 0 or G == 0:
        return pred_match, gt_match
    for i in range(P):
        order = np.argsort(degrees[i] + cm[i])
        ok_d = ~(degrees[i, order][None, :] > dthr[:, None])  # (D, G); NaN passes, as in the references
        ok_s = ~(cm[i, order][None, :] > sthr[:, None])  # (S, G)
        ok = (gt_match[:, :, order] == -1) & ok_d[:, None, :] & ok_s[None, :, :]  # (D, S, G)
        has = ok.any(axis=2)
        j = order[ok.argmax(axis=2)]  # (D, S)
        d_idx, s_idx = np.nonzero(has)
        gt_match[d_idx, s_idx, j[has]] = i
        pred_match[d_idx, s_idx, i] = j[has]
    return pred_match, gt_match


def average_precision(matched: np.ndarray, scores: np.ndarray, n_gt: int) -> np.ndarray:
    """VOC all-points AP for each row of ``matched``.

    matched (K, N) bool (prediction n is a true positive at threshold k), scores (N,) — the same predictions'
    scores — and the number of ground truths -> AP (K,) float64 (NaN when ``n_gt == 0`` and N > 0).
    """
    matched = np.asarray(matched, dtype=bool)
    scores = np.asarray(scores, dtype=np.float64)
    K, N = matched.shape
    order = np.argsort(scores)[::-1]
    tp = np.cumsum(matched[:, order], axis=1)
    precisions = tp / (np.arange(N) + 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        recalls = tp.astype(np.float32) / int(n_gt)  # float32, as the references compute it
    p = np.concatenate([np.zeros((K, 1)), precisions, np.zeros((K, 1))], axis=1)
    r = np.concatenate([np.zeros((K, 1)), recalls.astype(np.float64), np.ones((K, 1))], axis=1)
    p = np.maximum.accumulate(p[:, ::-1], axis=1)[:, ::-1]
    changed = r[:, :-1] != r[:, 1:]
    terms = np.where(changed, (r[:, 1:] - r[:, :-1]) * p[:, 1:], 0.0)
    return terms.sum(axis=1)
