"""NOCS benchmark metrics: hand-computed cases, sources, bad input, the CLI."""

from __future__ import annotations

import json
import os
import pickle

import numpy as np
import pytest
from typer.testing import CliRunner

from shapo_cli.errors import ShapoError
from shapo_cli.evaluate.benchmark import FrameResult, evaluate_frames
from shapo_cli.evaluate.matching import average_precision, match_by_iou, match_by_pose
from shapo_cli.evaluate.nocs_metrics import (
    oriented_box_iou,
    pairwise_iou,
    pairwise_rt_errors,
)
from shapo_cli.evaluate.run import evaluate_dataset, evaluate_pickles
from shapo_cli.geometry.rotations import random_rotation, rotation_about_y
from shapo_cli.io.poses import write_poses
from shapo_cli.io.safe_pickle import load_pickle, loads_pickle
from shapo_cli.types import CAMERA25_INTRINSICS, FramePoses, ObjectPose

BOTTLE, BOWL, CAMERA, CAN, LAPTOP, MUG = 1, 2, 3, 4, 5, 6


def srt(R=None, t=(0.0, 0.0, 1.0), s=1.0):
    m = np.eye(4)
    m[:3, :3] = (np.eye(3) if R is None else R) * s
    m[:3, 3] = t
    return m


def iou1(a, ea, b, eb, sym=False, mode="benchmark"):
    return float(
        pairwise_iou(a[None], np.asarray(ea)[None], b[None], np.asarray(eb)[None], np.array([sym]), mode)[
            0, 0
        ]
    )


# ------------------------------------------------------------------------------------------- IoU
@pytest.mark.parametrize("mode", ["benchmark", "geometric"])
def test_identical_boxes_iou_one(mode):
    R = random_rotation(np.random.default_rng(0))
    a = srt(R, (0.1, -0.05, 0.8), 0.25)
    ext = np.array([0.5, 0.6, 0.62])
    assert iou1(a, ext, a, ext, mode=mode) == pytest.approx(1.0, abs=1e-9)


def test_benchmark_iou_known_offset_is_the_published_per_corner_quirk():
    # Cube of side 0.2 centred at (0, 0, 1), and the same shifted by 0.1 along z. The published code reduces
    # the (3, 8) corner array over axis 0, i.e. takes per corner k the interval [min(x,y,z), max(x,y,z)]
    # = [min(x_k, y_k), z_k]. Corners have z in {0.9, 1.1} and min(x, y) in {0.1, -0.1, -0.1, -0.1}:
    # interval lengths A: 0.8, 1.0, 1.0, 1.0, 1.0, 1.2, 1.2, 1.2 ; B (z + 0.1): 0.9, 1.1 x3, 1.1, 1.3 x3.
    # A's intervals lie inside B's, so "IoU" = prod(A) / prod(B).
    expected = (0.8 * 1.0**3 * 1.0 * 1.2**3) / (0.9 * 1.1**3 * 1.1 * 1.3**3)
    a, b = srt(t=(0, 0, 1.0)), srt(t=(0, 0, 1.1))
    ext = [0.2, 0.2, 0.2]
    assert iou1(a, ext, b, ext) == pytest.approx(expected, abs=1e-9)
    # the volume IoU of the same pair: overlap 0.2 x 0.2 x 0.1 over union 2 * 0.008 - 0.004
    assert iou1(a, ext, b, ext, mode="geometric") == pytest.approx(1 / 3, abs=1e-9)


def test_geometric_iou_rotated_square_prism():
    # a box rotated 45 degrees about y against itself: the cross-section is a regular octagon of area
    # 2(sqrt2 - 1) for a unit square, so IoU = 2(sqrt2-1) / (2 - 2(sqrt2-1)) = sqrt(2)/2
    ext = np.array([1.0, 1.0, 1.0])
    a = srt(t=(0, 0, 3))
    b = srt(rotation_about_y(np.pi / 4), (0, 0, 3))
    assert oriented_box_iou(a, ext, b, ext) == pytest.approx(np.sqrt(2) / 2, abs=1e-9)
    assert oriented_box_iou(a, ext, srt(t=(5, 0, 3)), ext) == 0.0


def test_symmetric_iou_is_maximised_over_y_rotations():
    ext = np.array([0.4, 0.8, 0.45])
    gt = srt(t=(0.05, 0.02, 0.9), s=0.2)
    pred = srt(rotation_about_y(2 * np.pi * 3 / 20), (0.05, 0.02, 0.9), 0.2)  # one of the 20 steps
    assert iou1(pred, ext, gt, ext, sym=True) == pytest.approx(1.0, abs=1e-9)
    assert iou1(pred, ext, gt, ext, sym=False) < 0.95


# ------------------------------------------------------------------------------------------- RT errors
def test_flip_about_y_bottle_zero_camera_180_mug_by_handle():
    gt = srt(random_rotation(np.random.default_rng(1)), (0, 0, 1), 0.2)
    pred = gt.copy()
    pred[:3, :3] = gt[:3, :3] @ rotation_about_y(np.pi)
    deg_sym, cm = pairwise_rt_errors(pred[None], gt[None], np.array([True]))
    deg_full, _ = pairwise_rt_errors(pred[None], gt[None], np.array([False]))
    assert deg_sym[0, 0] == pytest.approx(0.0, abs=1e-5)  # bottle / bowl / can / handle-hidden mug
    assert deg_full[0, 0] == pytest.approx(180.0, abs=1e-5)  # camera / laptop / handle-visible mug
    assert cm[0, 0] == 0.0
    # through the whole benchmark: bottle and hidden-handle mug pass 5 degrees, camera and visible mug do not
    for cls, hv, passes in [(BOTTLE, 1, True), (CAMERA, 1, False), (MUG, 0, True), (MUG, 1, False)]:
        fr = _frame([cls], [gt], [[0.3, 0.6, 0.4]], [cls], [pred], [[0.3, 0.6, 0.4]], [0.9], hv=[hv])
        res = evaluate_frames([fr])
        assert bool(res.point("5deg2cm")[1][cls - 1] == 1.0) is passes


def test_translation_error_cm_and_inclusive_thresholds():
    gt = srt(t=(0, 0, 1))
    pred = srt(t=(0.02, 0, 1))  # exactly 2 cm (in floating point: 2.0000000000000018)
    _, cm = pairwise_rt_errors(pred[None], gt[None], np.array([False]))
    assert cm[0, 0] == pytest.approx(2.0)
    # inclusive: an error equal to the threshold passes
    pm, _ = match_by_pose(np.array([[5.0]]), np.array([[2.0]]), np.array([4.0, 5.0]), np.array([2.0]))
    assert pm[:, 0, 0].tolist() == [-1, 0]


def test_nocs_flavour_does_not_clip_arccos():
    rng = np.random.default_rng(0)
    for _ in range(2000):  # find a pose whose y-axis cosine rounds just above 1
        R = random_rotation(rng)
        a = srt(R, s=0.37)
        b = srt(R, s=0.21)
        deg_nocs, _ = pairwise_rt_errors(a[None], b[None], np.array([True]), clip=False)
        if np.isnan(deg_nocs[0, 0]):
            break
    else:
        pytest.skip("no rounding case found")
    deg_spd, _ = pairwise_rt_errors(a[None], b[None], np.array([True]), clip=True)
    assert deg_spd[0, 0] == 0.0
    # a NaN error passes every threshold in the published matcher (NaN > t is False)
    pm, _ = match_by_pose(np.array([[np.nan]]), np.array([[0.0]]), np.array([0.0]), np.array([0.0]))
    assert pm[0, 0, 0] == 0


# ------------------------------------------------------------------------------------------- matching, AP
def test_iou_matching_strict_threshold_and_greedy():
    ious = np.array([[0.5, 0.8], [0.9, 0.2]], dtype=np.float32)  # already in score order
    pm, gm = match_by_iou(ious, np.array([0.5, 0.85]))
    # 0.5: pred 0 takes gt 1 (0.8), pred 1 takes gt 0 (0.9)
    assert pm[0].tolist() == [1, 0] and gm[0].tolist() == [1, 0]
    # 0.85: pred 0 has nothing above; pred 1 takes gt 0
    assert pm[1].tolist() == [-1, 0]
    pm, _ = match_by_iou(np.array([[0.5]], dtype=np.float32), np.array([0.5]))
    assert pm[0, 0] == -1  # equal is not a match


def test_ap_hand_computed_mixed_list():
    # TP, FP, TP, FP by descending score, 3 ground truths: precision 1, 1/2, 2/3, 1/2 at recall 1/3, 1/3, 2/3,
    # 2/3; VOC envelope 1, 2/3, 2/3, 1/2 -> AP = 1/3 * 1 + 1/3 * 2/3 + 1/3 * 0 = 5/9
    ap = average_precision(np.array([[True, False, True, False]]), np.array([0.9, 0.8, 0.7, 0.6]), 3)
    assert ap[0] == pytest.approx(5 / 9, abs=1e-6)
    # order comes from the scores, not the input order
    ap2 = average_precision(np.array([[False, True, True, False]]), np.array([0.8, 0.9, 0.7, 0.6]), 3)
    assert ap2[0] == pytest.approx(5 / 9, abs=1e-6)
    assert average_precision(np.zeros((1, 0), bool), np.zeros(0), 0)[0] == 0.0
    assert np.isnan(average_precision(np.zeros((1, 2), bool), np.array([0.3, 0.2]), 0)[0])


def _frame(gid, gRT, gsc, pid, pRT, psc, scores, hv=None, fid="f"):
    return FrameResult(
        fid,
        np.array(gid),
        np.array(gRT).reshape(-1, 4, 4),
        np.array(gsc, dtype=float).reshape(-1, 3),
        np.array(hv if hv is not None else [1] * len(gid)),
        np.array(pid),
        np.array(pRT).reshape(-1, 4, 4),
        np.array(psc, dtype=float).reshape(-1, 3),
        np.array(scores, dtype=np.float32),
    )


def _scene(n, rng):
    poses = [srt(random_rotation(rng), (0.4 * i - 0.6, 0.05, 1.2), 0.2) for i in range(n)]
    exts = [np.array([0.5, 0.6, 0.62]) for _ in range(n)]
    return poses, exts


def test_perfect_predictions_ap_one_and_all_wrong_zero():
    rng = np.random.default_rng(3)
    frames_ok, frames_bad = [], []
    for f in range(3):
        poses, exts = _scene(6, rng)
        cls = list(range(1, 7))
        hv = [1, 1, 1, 1, 1, f % 2]
        frames_ok.append(_frame(cls, poses, exts, cls, poses, exts, [0.9] * 6, hv, f"f{f}"))
        far = [srt(p[:3, :3] / 0.2, p[:3, 3] + [0, 0, 5], 0.2) for p in poses]
        frames_bad.append(_frame(cls, poses, exts, cls, far, exts, [0.9] * 6, hv, f"f{f}"))
    good = evaluate_frames(frames_ok)
    bad = evaluate_frames(frames_bad)
    for key in (
        "iou25",
        "iou50",
        "iou75",
        "5deg2cm",
        "5deg5cm",
        "5deg10cm",
        "10deg2cm",
        "10deg5cm",
        "10deg10cm",
    ):
        assert good.point(key)[0] == pytest.approx(1.0, abs=1e-6), key
        assert bad.point(key)[0] == 0.0, key


def test_known_mixed_list_and_the_pose_iou_gate():
    # 3 bottles; predictions by score: perfect on gt0 (0.9), a far false positive (0.8), perfect on gt1 (0.7),
    # a duplicate of gt0 (0.6). IoU AP = 5/9 (see test_ap_hand_computed_mixed_list). Pose AP counts only the
    # pairs matched at IoU 0.1: two predictions against two ground truths, so 1.0 — gt2, never detected, does
    # not count against the pose AP (a known property of the published protocol).
    rng = np.random.default_rng(7)
    poses, exts = _scene(3, rng)
    far = srt(np.eye(3), (0, 0, 9), 0.2)
    fr = _frame(
        [BOTTLE] * 3,
        poses,
        exts,
        [BOTTLE] * 4,
        [poses[0], far, poses[1], poses[0]],
        [exts[0], exts[0], exts[1], exts[0]],
        [0.9, 0.8, 0.7, 0.6],
    )
    res = evaluate_frames([fr])
    assert res.point("iou50")[1][0] == pytest.approx(5 / 9, abs=1e-6)
    assert res.point("10deg10cm")[1][0] == pytest.approx(1.0, abs=1e-6)
    assert res.n_pose_gt[0] == 2
    # the mean is over six classes: five classes with nothing score 0
    assert res.point("iou50")[0] == pytest.approx(5 / 9 / 6, abs=1e-6)


# ------------------------------------------------------------------------------------------- files
def _obj(cls, T, size=(0.1, 0.15, 0.1), score=1.0, iid=1, hv=None):
    size = np.asarray(size, float)
    return ObjectPose(iid, cls, T, size, float(np.linalg.norm(size)), score=score, handle_visible=hv)


def _write_dataset(tmp_path, n_frames=2, pred_layout="infer"):
    rng = np.random.default_rng(11)
    gt_root, pred_root = tmp_path / "gt", tmp_path / "pred"
    for f in range(n_frames):
        fid = f"0000{f}/0000"
        T1 = srt(random_rotation(rng), (-0.1, 0.0, 0.8))
        T2 = srt(random_rotation(rng), (0.15, 0.05, 0.9))
        gt = FramePoses(CAMERA25_INTRINSICS, (_obj("bottle", T1), _obj("mug", T2, iid=2, hv=False)), fid)
        (gt_root / fid).parent.mkdir(parents=True, exist_ok=True)
        write_poses(gt_root / f"{fid}_poses.json", gt)
        (gt_root / f"{fid}_color.png").write_bytes(b"")
        pr = FramePoses(
            CAMERA25_INTRINSICS, (_obj("bottle", T1, score=0.9), _obj("mug", T2, iid=2, score=0.8)), fid
        )
        out = pred_root / fid / "poses.json" if pred_layout == "infer" else pred_root / f"{fid}_poses.json"
        write_poses(out, pr)
    return pred_root, gt_root


def test_evaluate_dataset_pose_json(tmp_path):
    pred, gt = _write_dataset(tmp_path)
    res = evaluate_dataset(pred, gt)
    assert res.point("iou50") == pytest.approx(2 / 6)  # bottle and mug perfect, 4 absent classes at 0
    rec = res.to_json()
    assert rec["metrics"]["iou50"]["mean_present"] == pytest.approx(1.0)
    assert rec["flavor"] == "spd" and rec["iou_mode"] == "benchmark"
    kinds = {w["kind"]: w["count"] for w in rec["warnings"]}
    assert kinds["class_absent"] == 4
    json.dumps(rec, allow_nan=False)


def test_prediction_frame_without_gt_is_error_or_counted(tmp_path):
    pred, gt = _write_dataset(tmp_path)
    extra = FramePoses(CAMERA25_INTRINSICS, (), "99999/0000")
    write_poses(pred / "99999" / "0000" / "poses.json", extra)
    with pytest.raises(ShapoError, match="no ground truth"):
        evaluate_dataset(pred, gt)
    res = evaluate_dataset(pred, gt, ignore_unknown_frames=True)
    assert {w["kind"]: w["count"] for w in res.warnings}["prediction_without_gt"] == 1


def test_gt_frame_without_prediction_counts_as_missed(tmp_path):
    pred, gt = _write_dataset(tmp_path, n_frames=2, pred_layout="flat")
    os.remove(pred / "00001" / "0000_poses.json")
    res = evaluate_dataset(pred, gt)
    assert {w["kind"]: w["count"] for w in res.warnings}["gt_without_prediction"] == 1
    assert res.benchmark.point("iou50")[1][0] == pytest.approx(0.5)  # 1 of 2 bottles found
    assert evaluate_dataset(pred, gt, only_predicted=True).benchmark.point("iou50")[1][0] == 1.0


def test_bad_pose_json_is_an_error(tmp_path):
    pred, gt = _write_dataset(tmp_path, n_frames=1)
    path = pred / "00000" / "0000" / "poses.json"
    data = json.loads(path.read_text())
    data["objects"][0]["category"] = "teapot"
    path.write_text(json.dumps(data))
    with pytest.raises(ShapoError, match="category"):
        evaluate_dataset(pred, gt)
    data["objects"][0]["category"] = "bottle"
    data["objects"][0]["camera_T_object"][0][0] = 2.0
    path.write_text(json.dumps(data))
    with pytest.raises(ShapoError, match="orthonormal"):
        evaluate_dataset(pred, gt)
    data["objects"][0]["camera_T_object"][0][0] = float("nan")
    path.write_text(json.dumps(data))
    with pytest.raises(ShapoError):
        evaluate_dataset(pred, gt)


def test_nocs_image_folder_without_poses_says_what_is_needed(tmp_path):
    nocs = tmp_path / "Real" / "test" / "scene_1"
    nocs.mkdir(parents=True)
    (nocs / "0000_color.png").write_bytes(b"")
    (nocs / "0000_meta.txt").write_text("1 1 bottle\n")
    pred, _ = _write_dataset(tmp_path / "x", n_frames=1)
    with pytest.raises(ShapoError, match="results_"):
        evaluate_dataset(pred, tmp_path / "Real")


# ------------------------------------------------------------------------------------------- pickles
def _result_dict(rng, n=3, noise=0.0):
    gRT = np.array([srt(random_rotation(rng), (0.1 * i, 0, 1), 0.2) for i in range(n)])
    pRT = gRT.copy()
    pRT[:, :3, 3] += noise
    return {
        "gt_class_ids": np.array([1, 3, 6][:n], dtype=np.int32),
        "gt_RTs": gRT,
        "gt_scales": np.full((n, 3), 0.55),
        "gt_handle_visibility": np.array([1, 1, 0][:n]),
        "pred_class_ids": np.array([1, 3, 6][:n], dtype=np.int32),
        "pred_RTs": pRT.astype(np.float32),
        "pred_scales": np.full((n, 3), 0.55, dtype=np.float32),
        "pred_scores": np.array([0.9, 0.8, 0.7][:n], dtype=np.float32),
        "image_path": "data/real/test/scene_1/0000",
    }


def test_result_pickles_roundtrip(tmp_path):
    rng = np.random.default_rng(0)
    for k in range(3):
        with open(tmp_path / f"results_test_scene_1_{k:04d}.pkl", "wb") as f:
            pickle.dump(_result_dict(rng), f)
    res = evaluate_pickles([tmp_path])
    assert res.benchmark.n_frames == 3
    assert res.point("iou50") == pytest.approx(3 / 6, abs=1e-6)


def test_pickle_with_code_is_refused(tmp_path):
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    path = tmp_path / "results_evil.pkl"
    path.write_bytes(pickle.dumps({"gt_class_ids": Evil()}))
    with pytest.raises(ShapoError, match="refusing"):
        load_pickle(path)
    with pytest.raises(ShapoError, match="refusing"):
        evaluate_pickles([path])
    assert not marker.exists()
    # plain data and numpy arrays (all protocols) load
    obj = {"a": np.arange(3, dtype=np.float32), "b": [1, "x"], "c": np.float64(2.5)}
    for proto in range(2, pickle.HIGHEST_PROTOCOL + 1):
        back = loads_pickle(pickle.dumps(obj, protocol=proto))
        assert np.array_equal(back["a"], obj["a"]) and back["c"] == 2.5


def test_pickle_bad_values_are_errors(tmp_path):
    rng = np.random.default_rng(1)
    d = _result_dict(rng)
    d["pred_RTs"][0, 0, 0] = np.nan
    (tmp_path / "results_a.pkl").write_bytes(pickle.dumps(d))
    with pytest.raises(ShapoError, match="NaN"):
        evaluate_pickles([tmp_path / "results_a.pkl"])
    d = _result_dict(rng)
    d["gt_RTs"][1, :3, :3] = np.diag([1.0, 2.0, 1.0])
    (tmp_path / "results_b.pkl").write_bytes(pickle.dumps(d))
    with pytest.raises(ShapoError, match="orthonormal"):
        evaluate_pickles([tmp_path / "results_b.pkl"])
    d = _result_dict(rng)
    d["pred_class_ids"][0] = 9
    (tmp_path / "results_c.pkl").write_bytes(pickle.dumps(d))
    res = evaluate_pickles([tmp_path / "results_c.pkl"])
    assert any(w["kind"].startswith("class_id_outside") for w in res.warnings)


def test_gt_pickles_folder_as_ground_truth(tmp_path):
    rng = np.random.default_rng(2)
    gts = tmp_path / "gts" / "real_test"
    gts.mkdir(parents=True)
    d = _result_dict(rng)
    with open(gts / "results_test_scene_1_0000.pkl", "wb") as f:
        pickle.dump({k: v for k, v in d.items() if k.startswith("gt_") or k == "image_path"}, f)
    names = {1: "bottle", 3: "camera", 6: "mug"}
    objs = []
    for i, (cid, sRT) in enumerate(zip(d["gt_class_ids"], d["gt_RTs"])):
        s = np.cbrt(np.linalg.det(sRT[:3, :3]))
        T = sRT.copy()
        T[:3, :3] /= s
        objs.append(ObjectPose(i + 1, names[int(cid)], T, d["gt_scales"][i] * s, float(s), score=0.9))
    write_poses(
        tmp_path / "pred" / "scene_1" / "0000" / "poses.json",
        FramePoses(CAMERA25_INTRINSICS, tuple(objs), None),
    )
    res = evaluate_dataset(tmp_path / "pred", gts)
    assert res.point("iou50") == pytest.approx(3 / 6, abs=1e-6)


# ------------------------------------------------------------------------------------------- CLI
def test_cli_evaluate_json_png_compare_and_pkl(tmp_path):
    from shapo_cli.cli import app

    pred, gt = _write_dataset(tmp_path)
    runner = CliRunner()
    out = tmp_path / "run_a.json"
    r = runner.invoke(app, ["evaluate", str(pred), str(gt), "--json", str(out), "--label", "refined"])
    assert r.exit_code == 0, r.output
    assert "IOU" in r.output and "mean" in r.output and "33.3" in r.output
    rec = json.loads(out.read_text())
    assert set(rec["mean"]) == {
        "iou25",
        "iou50",
        "iou75",
        "5deg2cm",
        "5deg5cm",
        "5deg10cm",
        "10deg2cm",
        "10deg5cm",
        "10deg10cm",
    }
    assert (tmp_path / "run_a_ap.png").read_bytes()[:4] == b"\x89PNG"
    out_b = tmp_path / "run_b.json"
    r = runner.invoke(
        app, ["evaluate", str(pred), str(gt), "--json", str(out_b), "--iou", "geometric", "--flavor", "nocs"]
    )
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["evaluate", "--compare", str(out), str(out_b)])
    assert r.exit_code == 0 and "refined" in r.output and "run_b" in r.output
    pk = tmp_path / "pk"
    pk.mkdir()
    (pk / "results_x.pkl").write_bytes(pickle.dumps(_result_dict(np.random.default_rng(0))))
    r = runner.invoke(app, ["evaluate", "--pkl", str(pk)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["evaluate", str(pred)])
    assert r.exit_code != 0


def test_geometric_iou_against_monte_carlo():
    from shapo_cli.evaluate.nocs_metrics import _box_frame

    rng = np.random.default_rng(4)
    for _ in range(3):
        a, ea = srt(random_rotation(rng), rng.normal(0, 0.05, 3), 0.3), rng.uniform(0.3, 0.8, 3)
        b, eb = srt(random_rotation(rng), rng.normal(0, 0.05, 3), 0.3), rng.uniform(0.3, 0.8, 3)
        R1, c1, h1 = _box_frame(a, ea)
        R2, c2, h2 = _box_frame(b, eb)
        pts = c1 + ((rng.random((100_000, 3)) * 2 - 1) * h1) @ R1.T
        frac = np.all(np.abs((pts - c2) @ R2) <= h2, axis=1).mean()
        v1, v2 = np.prod(2 * h1), np.prod(2 * h2)
        assert oriented_box_iou(a, ea, b, eb) == pytest.approx(frac * v1 / (v1 + v2 - frac * v1), abs=0.01)


def test_reconstruction_metrics_on_gated_pairs(tmp_path):
    from shapo_cli.shape_metrics import sample_surface_points

    pred, gt = _write_dataset(tmp_path)
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float) - 0.25
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    pts = sample_surface_points((v, f), 512, seed=0)

    def gt_shape(fid, obj):
        return pts, np.full((len(pts), 3), 0.5)

    def pred_shape(fid, obj):
        return pts + [0.0, 0.0, 0.01], np.full((len(pts), 3), 0.6)

    res = evaluate_dataset(pred, gt, shape_fn=pred_shape, gt_shape_fn=gt_shape)
    rec = res.to_json()["reconstruction"]
    assert rec["n_pairs"]["bottle"] == 2 and rec["n_pairs"]["mug"] == 2
    assert 0 < rec["chamfer"]["bottle"] <= 2 * 0.01**2 + 1e-12
    assert rec["psnr"]["mean"] == pytest.approx(20.0)
    assert rec["chamfer"]["camera"] is None


def test_per_class_errors_medians_and_found():
    from shapo_cli.evaluate.errors import format_per_class, per_class_errors
    from shapo_cli.geometry.rotations import rotation_about_y
    from shapo_cli.types import REAL275_INTRINSICS, FramePoses, ObjectPose

    def obj(i, cat, R, t, hv=None):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, t
        return ObjectPose(i, cat, T, np.array([0.1, 0.1, 0.1]), 0.17, handle_visible=hv)

    turned = rotation_about_y(np.radians(30))
    gt = FramePoses(
        REAL275_INTRINSICS,
        (
            obj(1, "mug", np.eye(3), [0, 0, 1.0], True),
            obj(2, "can", np.eye(3), [0.2, 0, 1.0]),
            obj(3, "laptop", np.eye(3), [-0.2, 0, 1.0]),
        ),
    )
    pred = FramePoses(
        REAL275_INTRINSICS,
        (
            obj(1, "mug", turned, [0.01, 0, 1.0]),  # 30° about y, 1 cm off
            obj(2, "can", turned, [0.2, 0.02, 1.0]),  # symmetric: 0°, 2 cm off
            obj(3, "laptop", np.eye(3), [-0.2, 0, 1.1]),  # 10 cm off: not found
        ),
    )
    e = per_class_errors([gt], [pred])
    assert set(e) == {"mug", "can", "laptop"}
    assert e["mug"]["median_deg"] == pytest.approx(30, abs=1e-6) and e["mug"]["median_cm"] == pytest.approx(1)
    assert e["can"]["median_deg"] == pytest.approx(0, abs=1e-6) and e["can"]["median_cm"] == pytest.approx(2)
    assert e["laptop"]["found"] == 0 and np.isnan(e["laptop"]["median_deg"])
    assert "mug" in format_per_class(e)
