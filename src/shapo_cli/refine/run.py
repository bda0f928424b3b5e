"""The refinement stage on files: an RGB-D frame plus initial estimates in, refined poses (and meshes) out.

``refine_frame`` works in memory (RGBDFrame + FramePoses -> FramePoses); ``optimize_files`` is what
``shapo optimize`` calls. It writes through ``infer.outputs.write_refined_outputs``: ``poses.json`` (the pose
JSON schema, each object's ``extras.refine`` holding its loss trajectory, iterations, flags and final loss
terms), ``refine_config.yaml`` (the config used) and, on request, ``meshes/<instance>_<category>.ply``.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from shapo_cli.errors import ShapoError
from shapo_cli.extract.octree import octree_extract
from shapo_cli.geometry.rotations import interpolate_rotation, rotation_angle_deg
from shapo_cli.io.masks import resolve_mask
from shapo_cli.io.poses import read_poses
from shapo_cli.refine.config import RefineConfig
from shapo_cli.refine.guard import FLAG_RUNAWAY, FLAG_START_FIT, runaway_reason, start_fit_reason
from shapo_cli.refine.headings import choose_heading, heading_scores, turned_about_up
from shapo_cli.refine.losses import bounded_sdf
from shapo_cli.refine.observe import observe_object
from shapo_cli.refine.optimizer import (
    FLAG_INSUFFICIENT,
    ObjectInit,
    RefineResult,
    default_device,
    draw_keys,
    prior_with_texture,
    refine_objects,
)
from shapo_cli.runtime import Runtime, check_device, make_runtime, move_prior, torch_threads
from shapo_cli.types import FramePoses, ObjectPose, RGBDFrame

if TYPE_CHECKING:
    from shapo_cli.infer.scene_priors import ObjectHint

#: Marching-cubes cells per axis of the meshes ``shapo optimize --meshes`` writes.
MESH_RESOLUTION = 128


def _confidence(obj: ObjectPose) -> float:
    """Mask confidence of a detection: ``extras.mask_confidence`` when the detector gives one, else its score."""
    value = obj.extras.get("mask_confidence", obj.score)
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ShapoError(
            f"object {obj.instance_id}: extras.mask_confidence {value!r} is not a number"
        ) from None


def _init_of(
    obj: ObjectPose, prior, where: str, cfg: RefineConfig, hint: ObjectHint | None = None
) -> ObjectInit:
    zs = zt = None
    try:
        if obj.z_sdf is not None:
            zs = prior.check_code("z_sdf", obj.z_sdf).numpy()
        if obj.z_tex is not None:
            zt = prior.check_code("z_tex", obj.z_tex).numpy()
        prior.category_codes(obj.category)
    except ShapoError as exc:
        raise ShapoError(f"{where}: {exc}") from None
    # objects whose heading the scene priors read off their depth (seen faces, seen handle) refine it at
    # lr_rotation_seen_heading times the rate
    yaw = cfg.lr.rotation_seen_heading if hint is not None and hint.heading_trusted else 1.0
    return ObjectInit(
        obj.category, np.asarray(obj.camera_T_object), float(obj.scale), zs, zt, _confidence(obj), yaw
    )


@torch.no_grad()
def canonical_extents(prior, z_sdf: np.ndarray, lod: int = 5) -> np.ndarray | None:
    """Tight canonical extents (3,) of a code's surface (octree points), or None for an empty shape."""
    z = torch.as_tensor(np.asarray(z_sdf, np.float32), device=default_device(prior))[None]
    with torch.enable_grad():
        surf = octree_extract(prior.sdf, z, 3, lod)
    p = surf.object_points(0).detach()
    if len(p) < 10:
        return None
    return (p.max(0).values - p.min(0).values).double().cpu().numpy()


def code_sdf(prior, z_sdf: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """The prior's SDF at one shape code z_sdf (D,), as a NumPy function: points (..., M, 3) of the canonical
    frame -> G (..., M), continued outside the canonical cube by the distance to it (``losses.bounded_sdf``)."""
    device = default_device(prior)
    z = torch.as_tensor(np.asarray(z_sdf, np.float32), device=device)

    @torch.no_grad()
    def sdf_at(points: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(np.asarray(points, np.float32), device=device)
        flat = x.reshape(-1, x.shape[-2], 3)
        g = bounded_sdf(prior.sdf, flat, z[None].expand(len(flat), -1))
        return g.reshape(x.shape[:-1]).float().cpu().numpy()

    return sdf_at


def _try_headings(prior, it: ObjectInit, ob, cfg: RefineConfig) -> tuple[ObjectInit, dict[str, Any] | None]:
    """The quarter-turn heading test of one object (refine/headings.py): its start (turned, or ``it`` unchanged)
    and its record {"turned_deg", "scores"} (scores relative to its own heading), None where it does not apply."""
    h = cfg.headings
    if not h.enabled or it.category not in h.categories or len(ob.points) < cfg.observe.min_valid_pixels:
        return it, None
    z = it.z_sdf if it.z_sdf is not None else prior.category_codes(it.category)[0].numpy()
    scores = heading_scores(
        prior.sdf,
        z,
        it.camera_T_object,
        it.scale,
        ob.points,
        ob.free,
        h.turns,
        cfg.weights.free,
        cfg.weights.huber_delta,
        device=default_device(prior),
    )
    choice = choose_heading(scores, h.margin)
    record = {
        "turned_deg": choice.degrees,
        "scores": [float(f"{v / max(scores[0], 1e-12):.4g}") for v in scores],
    }
    if choice.turn:
        it = replace(it, camera_T_object=turned_about_up(it.camera_T_object, choice.degrees))
    return it, record


#: Record keys (in ``extras.refine.heading``) of the kinds of rival end.
HALF_TURN_RIVAL = "rival"
DETECTOR_RIVAL = "detector"
SEEN_RIVAL = "seen_rival"


def _half_turned(record: dict[str, Any] | None) -> bool:
    """Whether the heading test turned the start by a half turn (its half-turn rival is the detector's heading)."""
    return record is not None and abs(record["turned_deg"] - 180.0) < 1e-6


def _quarter_turned(record: dict[str, Any] | None) -> bool:
    """Whether the heading test turned the start by a quarter (not by none or a half) turn."""
    return record is not None and record["turned_deg"] != 0.0 and not _half_turned(record)


def _rival_starts(
    tried: Sequence[tuple[ObjectInit, dict[str, Any] | None]],
    hints: Sequence[ObjectHint] | None,
    cfg: RefineConfig,
    detector_starts: Sequence[ObjectInit] | None = None,
) -> list[tuple[int, ObjectInit, str]]:
    """(object index, rival start, kind) of every rival to refine beside its object: the half turn of the start of
    every object the heading test scored (with ``rival`` on); with ``detector_rival``, the detector's own start
    (``detector_starts``, before the test) and its half turn, two in a row, of every object the test turned by a
    quarter turn; then the start with its heading freed to ``seen_rival_rate`` of every object of ``seen_rival``
    whose heading the scene priors read off the depth. A rival draws its random samples as its object does
    (``draw_key``): the ends differ by their start alone."""
    h = cfg.headings
    keys = draw_keys([it for it, _ in tried])
    out = []
    if h.rival:
        out += [
            (
                i,
                replace(it, camera_T_object=turned_about_up(it.camera_T_object, 180.0), draw_key=keys[i]),
                HALF_TURN_RIVAL,
            )
            for i, (it, record) in enumerate(tried)
            if record is not None
        ]
    if h.rival and h.detector_rival and detector_starts is not None:
        for i, (_, record) in enumerate(tried):
            if _quarter_turned(record):
                d = detector_starts[i]
                out += [
                    (i, replace(d, camera_T_object=T, draw_key=keys[i]), DETECTOR_RIVAL)
                    for T in (d.camera_T_object, turned_about_up(d.camera_T_object, 180.0))
                ]
    if h.seen_rival and hints is not None:
        out += [
            (i, replace(it, yaw_factor=h.seen_rival_rate, draw_key=keys[i]), SEEN_RIVAL)
            for i, ((it, _), hint) in enumerate(zip(tried, hints, strict=True))
            if it.category in h.seen_rival and hint.heading_trusted and it.yaw_factor != h.seen_rival_rate
        ]
    return out


def _judge_detector_ends(prior, category: str, own, own_fit: float | None, pair, ob, cfg: RefineConfig):
    """The detector's heading and its half turn (``pair``: [(start, end)] * 2), refined beside an object the
    heading test turned by a quarter, against that object's end so far (``own``: the turned start's or its
    half-turn rival's end). The detector's end stands against its half turn as an untested object's does
    (``rival_margin``); it replaces ``own`` when its final surface + free terms (or fit checks, with
    ``rival_judge: fit``) are ``detector_rival_margin`` below own's. Returns (start, end, record); start and end
    None where own stays. The record holds every end's scores (own, detector, half turn), the index ``kept``, the
    two detector ends' poses and scales, and every end's fit check (own's: ``own_fit`` where its object's has
    one already)."""
    h = cfg.headings
    rows = [own] + [end for _, end in pair]
    scores = [_data_score(r) for r in rows]
    data: dict[str, Any] = {
        "scores": [float(f"{v:.6g}") if v is not None else None for v in scores],
        "judge": h.rival_judge,
        "kept": 0,
        "terms": [_terms_record(r) for r in rows],
        "ends": [np.asarray(end.camera_T_object).tolist() for _, end in pair],
        "scales": [float(end.scale) for _, end in pair],
    }
    if any(v is None for v in scores):
        return None, None, data
    judged = scores
    if len(ob.points):
        fits = [
            own_fit
            if k == 0 and own_fit is not None
            else fit_check(prior, category, r.camera_T_object, r.scale, r.z_sdf, ob, cfg)
            for k, r in enumerate(rows)
        ]
        data["fits"] = [float(f"{v:.6g}") for v in fits]
        if h.rival_judge == "fit":
            judged = fits
    best = 2 if judged[2] < (1.0 - h.rival_margin) * judged[1] else 1
    if not judged[best] < (1.0 - h.detector_rival_margin) * judged[0]:
        return None, None, data
    data["kept"] = best
    start, end = pair[best - 1]
    return start, end, data


#: Seen-heading ends farther apart than this (degrees) are not blended but chosen between
#: (``headings.seen_rival_margin``): they are not two estimates of one heading.
MAX_BLEND_DEG = 45.0


def blended_end(held, freed, w: float):
    """The end a fraction ``w`` of the way from the ``held`` refined object to the ``freed`` one
    (``RefinedObject``s): rotation along the geodesic, centre, log scale and codes linearly; the loss record and
    flags are the held end's."""
    T = np.eye(4)
    T[:3, :3] = interpolate_rotation(held.camera_T_object[:3, :3], freed.camera_T_object[:3, :3], w)
    T[:3, 3] = (1.0 - w) * np.asarray(held.camera_T_object[:3, 3]) + w * np.asarray(
        freed.camera_T_object[:3, 3]
    )
    return replace(
        held,
        camera_T_object=T,
        scale=float(np.exp((1.0 - w) * np.log(held.scale) + w * np.log(freed.scale))),
        z_sdf=(1.0 - w) * np.asarray(held.z_sdf) + w * np.asarray(freed.z_sdf),
        z_tex=(1.0 - w) * np.asarray(held.z_tex) + w * np.asarray(freed.z_tex),
    )


def _rolled_back(reason: str, r) -> dict[str, Any]:
    """The record of a refined end (``RefinedObject`` ``r``) that was not kept, and why: ``rolled_back``."""
    return {
        "reason": reason,
        "camera_T_object": np.asarray(r.camera_T_object).tolist(),
        "scale": float(r.scale),
    }


def _terms_record(r) -> dict[str, float]:
    """A refined object's final terms as the pose JSON records them (6 significant digits)."""
    return {k: float(f"{v:.6g}") for k, v in r.final_terms.items()}


def _data_score(r) -> float | None:
    """The refined object's final surface + free-space terms (what the rival is judged by), None without them."""
    if FLAG_INSUFFICIENT in r.flags or "surface" not in r.final_terms:
        return None
    return float(r.final_terms["surface"] + r.final_terms.get("free", 0.0))


def _observe(
    frame: RGBDFrame, poses: FramePoses, cfg: RefineConfig, base_dir: str | os.PathLike, source: str
) -> list:
    """Each object's ``Observation`` (its mask from its MaskRef, at its own pose and scale), its random draws
    from one generator seeded by ``cfg.seed``, in the objects' order."""
    rng = np.random.default_rng(cfg.seed)
    cache: dict[str, np.ndarray] = {}
    K = poses.intrinsics.K
    out = []
    for i, obj in enumerate(poses.objects):
        mask = resolve_mask(
            obj.mask,
            obj.instance_id,
            base_dir,
            frame.mask,
            (frame.height, frame.width),
            f"{source}: field objects/{i}/mask",
            cache,
        )
        out.append(
            observe_object(frame.depth, frame.color, K, mask, obj.camera_T_object, obj.scale, cfg, rng)
        )
    return out


def fit_check(
    prior,
    category: str,
    camera_T_object: np.ndarray,
    scale: float,
    z_sdf: np.ndarray | None,
    ob,
    cfg: RefineConfig,
) -> float:
    """How well a pose (4, 4; camera from object), scale and shape code (None: the category mean) explain an
    object's data ``ob`` (``refine.observe.Observation``): the surface term (Huber of G) at every observed point
    plus ``weights.free`` times the free-space term over an even subset of ``score.free_rays`` of its pool of
    free-space rays (the heading test's score at one heading; canonical units, lower: better). The run's final
    terms are the same terms on its subset of observed points and one draw of free-space rays."""
    z = z_sdf if z_sdf is not None else prior.category_codes(category)[0].numpy()
    # every k-th ray: the pool holds the ring's rays, then the mask's, each in random order
    stride = max(1, -(-len(ob.free) // cfg.score.free_rays))
    score = heading_scores(
        prior.sdf,
        z,
        camera_T_object,
        scale,
        ob.points,
        ob.free[::stride],
        1,
        cfg.weights.free,
        cfg.weights.huber_delta,
        device=default_device(prior),
    )
    return float(score[0])


def fit_factor(data_score: float | None, fit_scale: float) -> float | None:
    """``exp(-data_score / fit_scale)``, the factor of a refined object's score (``RefineConfig.score``); None
    (the detection score kept) without a data score or with ``fit_scale`` 0."""
    if data_score is None or fit_scale <= 0:
        return None
    return float(np.exp(-max(float(data_score), 0.0) / fit_scale))


def fit_scored(obj: ObjectPose, data: float, fit_scale: float) -> tuple[float, dict[str, float]]:
    """An estimate's score from its fit check ``data`` (``fit_check``) and its record: its detection score
    (``detection_score``) times ``fit_factor(data, fit_scale)`` (``fit_scale`` > 0), and {detection, fit,
    data}, as ``extras.refine.score`` and ``extras[FIT_SCORE_KEY]`` hold it."""
    detected, fit = detection_score(obj), fit_factor(data, fit_scale)
    return detected * fit, {"detection": detected, "fit": float(f"{fit:.6g}"), "data": float(f"{data:.6g}")}


#: Pose-JSON ``extras`` key of a single-shot estimate scored by its fit (``score_by_fit``):
#: {"detection", "fit", "data"}, as ``extras.refine.score`` of a refined one.
FIT_SCORE_KEY = "fit_score"


def detection_score(obj: ObjectPose) -> float:
    """The detection's own score: ``extras.refine.score.detection`` of an estimate refined before, or
    ``extras.fit_score.detection`` of one scored by its fit (a fit-scored score is not compounded), else
    ``obj.score``."""
    earlier = obj.extras.get("refine")
    for record in (
        earlier.get("score") if isinstance(earlier, dict) else None,
        obj.extras.get(FIT_SCORE_KEY),
    ):
        value = record.get("detection") if isinstance(record, dict) else None
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
    return float(obj.score)


def score_by_fit(
    frame: RGBDFrame,
    poses: FramePoses,
    prior,
    cfg: RefineConfig | None = None,
    base_dir: str | os.PathLike = ".",
    source: str = "poses",
) -> FramePoses:
    """``poses`` with each object's score times its fit at its own pose, scale and code (``fit_check``,
    ``RefineConfig.score``), without refining anything: what ranking by the fit alone is worth on single-shot
    estimates (``benchmarks/bench_infer.py`` reports it beside the refined ranking; ``shapo infer --no-refine
    --fit-scores``). Each scored object's ``extras[FIT_SCORE_KEY]`` records {detection, fit, data}. Objects with
    fewer than ``observe.min_valid_pixels`` depth points, or with ``fit_scale`` 0, keep their score."""
    cfg = cfg or RefineConfig()
    if cfg.score.fit_scale <= 0:
        return poses
    out = []
    for obj, ob in zip(poses.objects, _observe(frame, poses, cfg, base_dir, source), strict=True):
        if len(ob.points) < cfg.observe.min_valid_pixels:
            out.append(obj)
            continue
        data = fit_check(prior, obj.category, obj.camera_T_object, obj.scale, obj.z_sdf, ob, cfg)
        score, record = fit_scored(obj, data, cfg.score.fit_scale)
        out.append(replace(obj, score=score, extras={**obj.extras, FIT_SCORE_KEY: record}))
    return replace(poses, objects=tuple(out))


def refine_frame(
    frame: RGBDFrame,
    init: FramePoses,
    prior,
    cfg: RefineConfig | None = None,
    base_dir: str | os.PathLike = ".",
    progress: Callable[[int, float], None] | None = None,
    source: str = "init",
    precision: str = "auto",
    *,
    hints: Sequence[ObjectHint] | None = None,
) -> tuple[FramePoses, RefineResult]:
    """Refine every object of ``init`` against ``frame``; objects' masks come from their MaskRefs.

    ``precision``: of the SDF network (``shapo_cli.runtime.PRECISIONS``); it runs on the caller's torch threads.
    ``hints``: the scene priors' per-object hints (``infer.scene_priors.ObjectHint``, one per object of ``init``, in
    order); None: none (every heading refined at the full rate)."""
    cfg = cfg or RefineConfig()
    if hints is not None and [h.instance_id for h in hints] != [o.instance_id for o in init.objects]:
        raise ShapoError(f"{source}: the scene-prior hints are not those of its objects")
    if (init.intrinsics.width, init.intrinsics.height) != (frame.width, frame.height):
        raise ShapoError(
            f"{source}: intrinsics are for {init.intrinsics.width}x{init.intrinsics.height} "
            f"but the frame is {frame.width}x{frame.height}"
        )
    inits = [
        _init_of(obj, prior, f"{source}: field objects/{i}", cfg, None if hints is None else hints[i])
        for i, obj in enumerate(init.objects)
    ]
    observations = _observe(frame, init, cfg, base_dir, source)
    tried = [_try_headings(prior, it, ob, cfg) for it, ob in zip(inits, observations, strict=True)]
    detector_starts, inits = inits, [it for it, _ in tried]
    # the rivals (a half turn from the start; the detector's heading where the test turned a quarter; the seen
    # heading freed) are refined in the same batch, after the objects; each is judged against its object's end
    # so far
    rivals = _rival_starts(tried, hints, cfg, detector_starts)
    result = refine_objects(
        prior,
        inits + [it for _, it, _ in rivals],
        observations + [observations[i] for i, _, _ in rivals],
        cfg,
        progress,
        precision,
    )
    refined = list(result.objects[: len(inits)])
    margins = {HALF_TURN_RIVAL: cfg.headings.rival_margin, SEEN_RIVAL: cfg.headings.seen_rival_margin}
    checked: dict[int, float] = {}  # fit checks of the ends kept, by object index
    ends = list(zip(rivals, result.objects[len(inits) :], strict=True))
    paired: set[int] = set()  # objects whose two detector ends were judged
    for n, ((i, rival_start, kind), rival) in enumerate(ends):
        if kind == DETECTOR_RIVAL:
            if i in paired:
                continue  # the second of the pair, judged with the first
            paired.add(i)
            pair = [(rival_start, rival), (ends[n + 1][0][1], ends[n + 1][1])]
            start, end, data = _judge_detector_ends(
                prior, inits[i].category, refined[i], checked.get(i), pair, observations[i], cfg
            )
            record = tried[i][1]
            record[DETECTOR_RIVAL] = data
            if end is not None:
                refined[i] = end
                tried[i] = (start, record)
                if "fits" in data:
                    checked[i] = data["fits"][data["kept"]]
                else:
                    checked.pop(i, None)
            continue
        own_score, rival_score = _data_score(refined[i]), _data_score(rival)
        scored = own_score is not None and rival_score is not None
        fits = None
        if scored and len(observations[i].points):
            fits = [
                fit_check(prior, inits[i].category, r.camera_T_object, r.scale, r.z_sdf, observations[i], cfg)
                for r in (refined[i], rival)
            ]
        judged = fits if cfg.headings.rival_judge == "fit" and fits is not None else [own_score, rival_score]
        # neither end alone but the pose between them (the record's other end: the freed one), where the two are
        # estimates of one heading, not two basins (an end a half-turn rival set)
        blend = (
            scored
            and kind == SEEN_RIVAL
            and inits[i].category in cfg.headings.seen_blend
            and rotation_angle_deg(refined[i].camera_T_object[:3, :3], rival.camera_T_object[:3, :3])
            <= MAX_BLEND_DEG
        )
        record = tried[i][1] if tried[i][1] is not None else {}
        margin = margins[kind]
        if kind == HALF_TURN_RIVAL and _half_turned(tried[i][1]):
            margin = cfg.headings.turned_rival_margin  # the rival is the detector's heading
        kept = scored and not blend and judged[1] < (1.0 - margin) * judged[0]
        record[kind] = {
            "scores": [float(f"{v:.6g}") if v is not None else None for v in (own_score, rival_score)],
            "judge": cfg.headings.rival_judge,
            "kept": kept,
            # every final term of both ends (own, rival), so that another rule can be checked afterwards
            "terms": [_terms_record(r) for r in (refined[i], rival)],
            # the end that was not kept, so that a choice can be checked afterwards
            "other_camera_T_object": np.asarray((refined[i] if kept else rival).camera_T_object).tolist(),
            "other_scale": float((refined[i] if kept else rival).scale),
        }
        if fits is not None:
            # both ends' fit checks (own, rival)
            record[kind]["fits"] = [float(f"{v:.6g}") for v in fits]
        if kind == SEEN_RIVAL:
            record[kind]["rate"] = rival_start.yaw_factor
        if blend:
            record[kind]["blend"] = cfg.headings.seen_blend_weight
        tried[i] = (rival_start if kept else tried[i][0], record)
        if kept:
            refined[i] = rival
        elif blend:
            refined[i] = blended_end(refined[i], rival, cfg.headings.seen_blend_weight)
        if fits is not None and not blend:
            checked[i] = fits[1] if kept else fits[0]
        else:
            checked.pop(i, None)
    result = replace(result, objects=refined)
    out = []
    for i, (obj, ob, r, (start, turn)) in enumerate(
        zip(init.objects, observations, result.objects, tried, strict=True)
    ):
        # a rolled-back object goes back to where its run started: turned, if the heading test turned it
        rolled = replace(obj, camera_T_object=np.asarray(start.camera_T_object))
        info: dict[str, Any] = {
            "mode": cfg.mode,
            "iterations": r.iterations,
            "best_iteration": r.best_iteration,
            "flags": list(r.flags),
            "loss": [float(f"{v:.6g}") for v in r.losses],
            "terms": _terms_record(r),
            "observed_points": len(ob.points),
            "initial_camera_T_object": np.asarray(obj.camera_T_object).tolist(),
            "initial_scale": float(obj.scale),
        }
        if turn is not None:
            info["heading"] = turn
        extras = {**obj.extras, "refine": info}
        if FLAG_INSUFFICIENT in r.flags:
            out.append(replace(rolled, extras=extras))
            continue
        reason = runaway_reason(
            obj.camera_T_object,
            obj.scale,
            r.camera_T_object,
            r.scale,
            cfg.guard.runaway_scale,
            cfg.guard.runaway_shift,
        )
        if reason is not None:  # rolled back to its start, and said so
            info["flags"].append(FLAG_RUNAWAY)
            info["rolled_back"] = _rolled_back(reason, r)
            out.append(replace(rolled, extras=extras))
            continue
        score = obj.score
        guarded = obj.category in cfg.guard.start_fit
        if (cfg.score.fit_scale > 0 or guarded) and len(ob.points):
            data = checked.get(i)
            if data is None:
                data = fit_check(prior, obj.category, r.camera_T_object, r.scale, r.z_sdf, ob, cfg)
            if guarded:  # the single-shot estimate against the end, by the same fit check
                start_data = fit_check(
                    prior, obj.category, obj.camera_T_object, obj.scale, obj.z_sdf, ob, cfg
                )
                info["start_fit"] = {"start": float(f"{start_data:.6g}"), "end": float(f"{data:.6g}")}
                reason = start_fit_reason(start_data, data, cfg.guard.start_fit_margin)
                if reason is not None:  # back to the single-shot estimate, scored by its fit, and said so
                    info["flags"].append(FLAG_START_FIT)
                    info["rolled_back"] = _rolled_back(reason, r)
                    if cfg.score.fit_scale > 0:
                        score, info["score"] = fit_scored(obj, start_data, cfg.score.fit_scale)
                    out.append(replace(obj, score=float(score), extras=extras))
                    continue
            if cfg.score.fit_scale > 0:
                score, info["score"] = fit_scored(obj, data, cfg.score.fit_scale)
        # the kept end's size (not computed for an end the guard rejected)
        ext = None if cfg.size_from == "detector" else canonical_extents(prior, r.z_sdf)
        size = obj.size / obj.scale * r.scale if ext is None else ext * r.scale
        out.append(
            replace(
                obj,
                camera_T_object=r.camera_T_object,
                scale=r.scale,
                size=np.asarray(size, dtype=np.float64),
                z_sdf=r.z_sdf,
                z_tex=r.z_tex,
                score=float(score),
                extras=extras,
            )
        )
    frame_extras = {**init.extras, "refine_seconds": round(result.seconds, 4)}
    return FramePoses(init.intrinsics, tuple(out), init.frame_id or frame.frame_id, frame_extras), result


def _read_frame(frame: str | os.PathLike, init: FramePoses, depth, intrinsics, depth_scale) -> RGBDFrame:
    from shapo_cli.io.nocs import COLOR_SUFFIX, read_nocs_frame
    from shapo_cli.io.rgbd import read_capture

    path = Path(frame)
    if depth is not None:
        return read_capture(
            path, depth, intrinsics if intrinsics is not None else init.intrinsics, depth_scale
        )
    name = path.name
    prefix = path.parent / name[: -len(COLOR_SUFFIX)] if name.endswith(COLOR_SUFFIX) else path
    if not Path(str(prefix) + COLOR_SUFFIX).is_file():
        raise ShapoError(
            f"{frame}: not a frame (no {prefix.name}{COLOR_SUFFIX}); give a NOCS-layout frame prefix "
            "(…/0000 or …/0000_color.png), or a colour image with --depth"
        )
    K = init.intrinsics
    if intrinsics is not None:
        from shapo_cli.io.rgbd import read_intrinsics

        K = read_intrinsics(intrinsics)
    rgbd = read_nocs_frame(prefix, intrinsics=K)
    return replace(rgbd, intrinsics=K)


def optimize_files(
    frame: str | os.PathLike,
    init_path: str | os.PathLike,
    out_dir: str | os.PathLike,
    cfg: RefineConfig | None = None,
    prior_path: str | os.PathLike | None = None,
    prior=None,
    depth: str | os.PathLike | None = None,
    intrinsics: str | os.PathLike | None = None,
    depth_scale: float | None = None,
    meshes: bool = False,
    mesh_frame: str = "camera",
    progress: Callable[[int, float], None] | None = None,
    runtime: Runtime | None = None,
) -> tuple[FramePoses, RefineResult]:
    """``shapo optimize``: read, refine, write ``out_dir/poses.json`` (+ config, + meshes in ``mesh_frame``:
    camera | canonical), through ``infer.outputs.write_refined_outputs``.

    ``runtime``: threads and precision (default: ``make_runtime()``, all cores, ``auto``); recorded in the
    frame's ``extras.runtime``."""
    from shapo_cli.infer.engine import decode_meshes
    from shapo_cli.infer.outputs import check_refined_mesh_frame, write_refined_outputs
    from shapo_cli.infer.scene_priors import hints_from_poses

    cfg = cfg or RefineConfig()
    runtime = runtime or make_runtime(warn=None)
    if meshes:
        check_refined_mesh_frame(mesh_frame)
    init_path = Path(init_path)
    init = read_poses(init_path)
    rgbd = _read_frame(frame, init, depth, intrinsics, depth_scale)
    if prior is None:
        from shapo_cli.prior.database import load_prior

        prior = load_prior(prior_path)
    move_prior(prior, check_device(runtime.device))
    with torch_threads(runtime.threads):
        poses, result = refine_frame(
            rgbd,
            init,
            prior,
            cfg,
            init_path.parent,
            progress,
            str(init_path),
            runtime.precision,
            hints=hints_from_poses(init, str(init_path)),
        )
        poses = replace(poses, extras={**poses.extras, "runtime": runtime.record()})
        mesh_list = (
            decode_meshes(prior, poses, result.texture_state, MESH_RESOLUTION, runtime.precision)
            if meshes
            else None
        )
        write_refined_outputs(out_dir, poses, cfg.to_dict(), mesh_list, mesh_frame)
    return poses, result


__all__ = [
    "MESH_RESOLUTION",
    "canonical_extents",
    "code_sdf",
    "detection_score",
    "fit_check",
    "fit_factor",
    "fit_scored",
    "optimize_files",
    "prior_with_texture",
    "refine_frame",
    "score_by_fit",
]
