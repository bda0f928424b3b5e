"""Exactness check: the vectorised benchmark against a plain loop-by-loop restatement of the published rules.

The functions prefixed ``ref_`` below restate, one pair and one threshold at a time, what the NOCS authors'
``utils.py`` (``compute_3d_iou_new``, ``compute_3d_matches``, ``compute_RT_degree_cm_symmetry``,
``compute_match_from_degree_cm``, ``compute_ap_from_matches_scores``, ``compute_degree_cm_mAP``) and
object-deformnet's ``lib/utils.py`` (``compute_3d_IoU``, ``compute_IoU_matches``, ``compute_RT_errors``,
``compute_RT_matches``, ``compute_ap_and_acc``, ``compute_mAP``) do. They are written independently of
``shapo_cli.evaluate`` (no shared helpers) so that a mistake in the vectorisation shows up as a mismatch.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from shapo_cli.evaluate.benchmark import FrameResult, evaluate_frames, flavor_grids
from shapo_cli.geometry.rotations import random_rotation, rotation_about_y

NAMES = ["BG", "bottle", "bowl", "camera", "can", "laptop", "mug"]


# ----------------------------------------------------------------------------------------------- reference
def ref_cube(ext):
    """(3, 8) corners of the box with extents ``ext`` centred at the origin."""
    pts = []
    for sx in (1, -1):
        for sy in (1, -1):
            for sz in (1, -1):
                pts.append([sx * ext[0] / 2, sy * ext[1] / 2, sz * ext[2] / 2])
    return np.array(pts).T


def ref_apply(sRT, pts3xn):
    homog = np.vstack([pts3xn, np.ones((1, pts3xn.shape[1]))])
    out = sRT @ homog
    return out[:3] / out[3]


def ref_iou_once(sRT_a, ext_a, sRT_b, ext_b):
    a = ref_apply(sRT_a, ref_cube(ext_a))
    b = ref_apply(sRT_b, ref_cube(ext_b))
    # the published reduction: over axis 0 of a (3, 8) array, i.e. per corner
    a_hi, a_lo = a.max(axis=0), a.min(axis=0)
    b_hi, b_lo = b.max(axis=0), b.min(axis=0)
    lo = np.maximum(a_lo, b_lo)
    hi = np.minimum(a_hi, b_hi)
    inter = 0.0 if np.min(hi - lo) < 0 else float(np.prod(hi - lo))
    union = float(np.prod(a_hi - a_lo)) + float(np.prod(b_hi - b_lo)) - inter
    return inter / union


def ref_is_symmetric(cls, hv):
    return NAMES[cls] in ("bottle", "bowl", "can") or (NAMES[cls] == "mug" and hv == 0)


def ref_iou(pred_sRT, pred_ext, gt_sRT, gt_ext, cls, hv):
    if ref_is_symmetric(cls, hv):
        best = 0
        for i in range(20):
            t = 2 * math.pi * i / 20.0
            Ry = np.array(
                [
                    [math.cos(t), 0, math.sin(t), 0],
                    [0, 1, 0, 0],
                    [-math.sin(t), 0, math.cos(t), 0],
                    [0, 0, 0, 1],
                ]
            )
            best = max(best, ref_iou_once(pred_sRT @ Ry, pred_ext, gt_sRT, gt_ext))
        return best
    return ref_iou_once(pred_sRT, pred_ext, gt_sRT, gt_ext)


def ref_rt_error(pred_sRT, gt_sRT, cls, hv, clip):
    R1 = pred_sRT[:3, :3] / np.cbrt(np.linalg.det(pred_sRT[:3, :3]))
    R2 = gt_sRT[:3, :3] / np.cbrt(np.linalg.det(gt_sRT[:3, :3]))
    if ref_is_symmetric(cls, hv):
        y1, y2 = R1[:, 1], R2[:, 1]
        c = float(y1 @ y2) / (np.linalg.norm(y1) * np.linalg.norm(y2))
    else:
        c = (np.trace(R1 @ R2.T) - 1) / 2
    if clip:
        c = min(1.0, max(-1.0, c))
    with np.errstate(invalid="ignore"):
        theta = float(np.arccos(c)) * 180 / np.pi
    return theta, float(np.linalg.norm(pred_sRT[:3, 3] - gt_sRT[:3, 3])) * 100


def ref_ap(matched, scores, n_gt):
    order = np.argsort(np.asarray(scores, dtype=np.float64))[::-1]
    hits = [matched[k] for k in order]
    prec, rec, tp = [0.0], [0.0], 0
    for rank, h in enumerate(hits, start=1):
        tp += int(h)
        prec.append(tp / rank)
        with np.errstate(invalid="ignore", divide="ignore"):
            rec.append(float(np.float32(tp) / np.float32(n_gt)) if n_gt else float("nan"))
    prec.append(0.0)
    rec.append(1.0)
    for i in range(len(prec) - 2, -1, -1):
        prec[i] = max(prec[i], prec[i + 1])
    total = 0.0
    for i in range(1, len(rec)):
        if rec[i] != rec[i - 1]:  # NaN != NaN is True, as in the references
            total += (rec[i] - rec[i - 1]) * prec[i]
    return total


def ref_map(frames, flavor):
    g = flavor_grids(flavor)
    iou_thr, deg_thr, cm_thr = list(g.iou), list(g.degrees), list(g.cm)
    gate_k = iou_thr.index(0.1)
    clip = flavor == "spd"
    acc = {
        c: {
            "iou_m": [[] for _ in iou_thr],
            "iou_s": [],
            "n_gt": 0,
            "pose_m": {},
            "pose_s": [],
            "n_pose_gt": 0,
        }
        for c in range(1, 7)
    }
    for fr in frames:
        for c in range(1, 7):
            gts = [j for j in range(len(fr.gt_class_ids)) if fr.gt_class_ids[j] == c]
            preds = [i for i in range(len(fr.pred_class_ids)) if fr.pred_class_ids[i] == c]
            sc = np.array([fr.pred_scores[i] for i in preds], dtype=np.asarray(fr.pred_scores).dtype)
            if preds:
                preds = [preds[k] for k in np.argsort(sc)[::-1]]
            hv = [int(fr.gt_handle_visibility[j]) if c == 6 else 1 for j in gts]
            ov = np.zeros((len(preds), len(gts)), dtype=np.float32)
            for a, i in enumerate(preds):
                for b, j in enumerate(gts):
                    ov[a, b] = ref_iou(
                        fr.pred_RTs[i], fr.pred_scales[i], fr.gt_RTs[j], fr.gt_scales[j], c, hv[b]
                    )
            gate_pred, gate_gt = [], []
            for k, thr in enumerate(iou_thr):
                taken = [-1] * len(gts)
                for a in range(len(preds)):
                    got = -1
                    for b in np.argsort(ov[a])[::-1]:
                        if taken[b] > -1:
                            continue
                        v = float(ov[a, b])
                        if v < thr:
                            break
                        if v > thr:
                            got = b
                            taken[b] = a
                            break
                    acc[c]["iou_m"][k].append(got > -1)
                    if k == gate_k and got > -1:
                        gate_pred.append(a)
                if k == gate_k:
                    gate_gt = [b for b in range(len(gts)) if taken[b] > -1]
            acc[c]["iou_s"] += [float(fr.pred_scores[i]) for i in preds]
            acc[c]["n_gt"] += len(gts)
            # pose stage on the gated predictions and ground truths
            errs = {}
            for a in gate_pred:
                for b in gate_gt:
                    errs[a, b] = ref_rt_error(fr.pred_RTs[preds[a]], fr.gt_RTs[gts[b]], c, hv[b], clip)
            for d, dt in enumerate(deg_thr):
                for s, st in enumerate(cm_thr):
                    taken = dict.fromkeys(gate_gt, False)
                    for a in gate_pred:
                        sums = np.array([errs[a, b][0] + errs[a, b][1] for b in gate_gt])
                        got = False
                        for pos in np.argsort(sums):
                            b = gate_gt[pos]
                            if taken[b]:
                                continue
                            deg, cm = errs[a, b]
                            if deg > dt or cm > st:
                                continue
                            taken[b] = True
                            got = True
                            break
                        acc[c]["pose_m"].setdefault((d, s), []).append(got)
            acc[c]["pose_s"] += [float(fr.pred_scores[preds[a]]) for a in gate_pred]
            acc[c]["n_pose_gt"] += len(gate_gt)
    iou_ap = np.zeros((6, len(iou_thr)))
    pose_ap = np.zeros((6, len(deg_thr), len(cm_thr)))
    for c in range(1, 7):
        for k in range(len(iou_thr)):
            iou_ap[c - 1, k] = ref_ap(acc[c]["iou_m"][k], acc[c]["iou_s"], acc[c]["n_gt"])
        for d in range(len(deg_thr)):
            for s in range(len(cm_thr)):
                m = acc[c]["pose_m"].get((d, s), [])
                pose_ap[c - 1, d, s] = ref_ap(m, acc[c]["pose_s"], acc[c]["n_pose_gt"])
    return iou_ap, pose_ap


# ----------------------------------------------------------------------------------------------- data
def _srt(R, t, s):
    m = np.eye(4)
    m[:3, :3] = R * s
    m[:3, 3] = t
    return m


def random_frames(seed, n_frames=10, classes=range(1, 7), score_ties=True):
    rng = np.random.default_rng(seed)
    frames = []
    for f in range(n_frames):
        n_gt = int(rng.integers(0, 5))
        gid = rng.choice(list(classes), size=n_gt)
        gRT, gsc, ghv = [], [], []
        for c in gid:
            R = random_rotation(rng)
            t = rng.uniform([-0.3, -0.3, 0.5], [0.3, 0.3, 1.5])
            s = rng.uniform(0.1, 0.3)
            ext = rng.uniform(0.3, 0.8, size=3)
            ext = ext / np.linalg.norm(ext)
            gRT.append(_srt(R, t, s))
            gsc.append(ext)
            ghv.append(int(rng.random() < 0.5) if c == 6 else 1)
        pid, pRT, psc, pscore = [], [], [], []
        for j, c in enumerate(gid):
            n_copies = rng.choice([0, 1, 1, 1, 2])  # missing, normal, duplicate
            for _ in range(n_copies):
                s_gt = np.cbrt(np.linalg.det(gRT[j][:3, :3]))
                R_gt = gRT[j][:3, :3] / s_gt
                noise_deg = rng.choice([1.0, 4.0, 8.0, 20.0, 60.0])
                axis = rng.normal(size=3)
                axis /= np.linalg.norm(axis)
                ang = np.radians(rng.normal(0, noise_deg))
                K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
                dR = np.eye(3) + np.sin(ang) * K + (1 - np.cos(ang)) * K @ K
                R = dR @ R_gt
                if c in (1, 2, 4) and rng.random() < 0.5:
                    R = R @ rotation_about_y(rng.uniform(0, 2 * np.pi))
                t = gRT[j][:3, 3] + rng.normal(0, rng.choice([0.005, 0.02, 0.06]), size=3)
                s = s_gt * rng.uniform(0.8, 1.25)
                pid.append(int(c) if rng.random() > 0.1 else int(rng.integers(1, 7)))
                pRT.append(_srt(R, t, s))
                psc.append(np.clip(gsc[j] * rng.uniform(0.85, 1.15, size=3), 0.05, None))
                pscore.append(rng.random())
        for _ in range(int(rng.integers(0, 3))):  # false positives
            pid.append(int(rng.choice(list(classes))))
            pRT.append(
                _srt(
                    random_rotation(rng),
                    rng.uniform([-0.3, -0.3, 0.5], [0.3, 0.3, 1.5]),
                    rng.uniform(0.1, 0.3),
                )
            )
            psc.append(rng.uniform(0.3, 0.8, size=3))
            pscore.append(rng.random())
        scores = np.array(pscore, dtype=np.float32)
        if score_ties:
            scores = np.round(scores * 4) / 4  # plenty of equal scores
        frames.append(
            FrameResult(
                frame_id=f"f{f:03d}",
                gt_class_ids=np.array(gid, dtype=np.int64),
                gt_RTs=np.array(gRT).reshape(-1, 4, 4),
                gt_scales=np.array(gsc).reshape(-1, 3),
                gt_handle_visibility=np.array(ghv, dtype=np.int64),
                pred_class_ids=np.array(pid, dtype=np.int64),
                pred_RTs=np.array(pRT).reshape(-1, 4, 4),
                pred_scales=np.array(psc).reshape(-1, 3),
                pred_scores=scores.astype(np.float32),
            )
        )
    return frames


@pytest.mark.parametrize("flavor", ["spd", "nocs"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_vectorised_matches_loop_reference(flavor, seed):
    frames = random_frames(seed, n_frames=8)
    res = evaluate_frames(frames, flavor=flavor)
    iou_ref, pose_ref = ref_map(frames, flavor)
    np.testing.assert_allclose(res.iou_ap, iou_ref, atol=1e-6, rtol=0, equal_nan=True)
    np.testing.assert_allclose(res.pose_ap, pose_ref, atol=1e-6, rtol=0, equal_nan=True)
    np.testing.assert_allclose(res.mean_iou_ap, iou_ref.mean(0), atol=1e-6, equal_nan=True)
    # the sets exercise what they should: nontrivial APs, symmetric classes, hidden-handle mugs
    assert 0.05 < np.nanmean(res.iou_ap[:, 25]) < 0.99


def test_reference_with_missing_classes_gives_nan_and_zero():
    # only bottles and mugs in GT; a camera prediction with no camera GT -> NaN for camera (as published)
    frames = random_frames(5, n_frames=6, classes=[1, 6])
    fr = frames[0]
    frames[0] = FrameResult(
        fr.frame_id,
        fr.gt_class_ids,
        fr.gt_RTs,
        fr.gt_scales,
        fr.gt_handle_visibility,
        np.append(fr.pred_class_ids, 3),
        np.concatenate([fr.pred_RTs.reshape(-1, 4, 4), np.eye(4)[None]]),
        np.concatenate([fr.pred_scales.reshape(-1, 3), np.full((1, 3), 0.5)]),
        np.append(fr.pred_scores, np.float32(0.5)),
    )
    res = evaluate_frames(frames, flavor="spd")
    iou_ref, pose_ref = ref_map(frames, "spd")
    np.testing.assert_allclose(res.iou_ap, iou_ref, atol=1e-6, equal_nan=True)
    np.testing.assert_allclose(res.pose_ap, pose_ref, atol=1e-6, equal_nan=True)
    assert np.isnan(res.iou_ap[2]).all()  # camera: predictions, no GT
    assert (res.iou_ap[1] == 0).all()  # bowl: nothing at all -> 0 in the mean
