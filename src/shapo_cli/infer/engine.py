"""The whole ShAPO pipeline in memory: RGB-D frame -> detections -> refined codes and poses -> textured meshes.

``Shapo`` holds the three trained pieces (detector, prior, refinement config) and is what both the Python API and
``shapo infer`` use::

    from shapo_cli import Shapo
    result = Shapo.load().infer(rgb, depth, K)        # rgb (H, W, 3) uint8, depth (H, W) metres, K (3, 3)
    for obj in result.objects:
        print(obj.category, obj.score, obj.camera_T_object, obj.size)
        v, f, c = obj.mesh_arrays("camera")            # vertices in the OpenCV camera frame, metres

Frames: a mesh is decoded in the canonical NOCS frame (bbox diagonal 1); ``"object"`` is that times the object's
scale (metres, same axes), ``"camera"`` is ``camera_T_object`` applied to the object frame. The detector may run
on another device (``device``); refinement and meshing run on the CPU.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import torch

from shapo_cli.errors import ShapoError
from shapo_cli.infer.scene_priors import (
    ObjectHint,
    ScenePriorConfig,
    ScenePriorResult,
    apply_scene_priors,
    hints_from_poses,
    resnap_refined,
    score_by_handle_agreement,
    settle_refined,
)
from shapo_cli.io.masks import rle_decode
from shapo_cli.io.rgbd import check_camera_matrix, check_depth_units
from shapo_cli.runtime import check_device, make_runtime, move_prior, torch_threads
from shapo_cli.types import FramePoses, Intrinsics, ObjectPose, RGBDFrame

MESH_FRAMES = ("object", "camera", "canonical")


@dataclass(frozen=True, eq=False)
class ObjectResult:
    """One object: its pose record (as written to poses.json), its (H, W) bool mask and its mesh (or None)."""

    pose: ObjectPose
    mask: np.ndarray
    mesh: Any | None = (
        None  # prior.decode.DecodedMesh in the canonical frame; None: not decoded / empty shape
    )

    @property
    def instance_id(self) -> int:
        return self.pose.instance_id

    @property
    def category(self) -> str:
        return self.pose.category

    @property
    def score(self) -> float:
        return float(self.pose.score)

    @property
    def camera_T_object(self) -> np.ndarray:
        return self.pose.camera_T_object

    @property
    def size(self) -> np.ndarray:
        return self.pose.size

    @property
    def scale(self) -> float:
        return float(self.pose.scale)

    def mesh_arrays(self, frame: str = "object") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(vertices (V, 3), faces (F, 3), colours (V, 3) uint8) in ``frame``: object | camera | canonical."""
        if self.mesh is None:
            raise ShapoError(f"object {self.instance_id} ({self.category}) has no mesh")
        return mesh_in_frame(self.mesh, self.pose, frame)


@dataclass(frozen=True, eq=False)
class InferResult:
    """Everything one frame gave: the refined pose file, per-object results, the single-shot estimate, timings."""

    frame: RGBDFrame
    poses: FramePoses
    objects: tuple[ObjectResult, ...]
    detections: FramePoses
    timings: dict[str, float] = field(default_factory=dict)
    refined: bool = True


def mesh_in_frame(mesh, pose: ObjectPose, frame: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A canonical-frame DecodedMesh's arrays moved to ``frame`` (object: x scale; camera: then camera_T_object)."""
    if frame not in MESH_FRAMES:
        raise ShapoError(f"mesh frame {frame!r}: expected one of {', '.join(MESH_FRAMES)}")
    v = np.asarray(mesh.vertices, dtype=np.float64)
    if frame != "canonical":
        v = float(pose.scale) * v
    if frame == "camera":
        T = np.asarray(pose.camera_T_object, dtype=np.float64)
        v = v @ T[:3, :3].T + T[:3, 3]
    return v, np.asarray(mesh.faces), np.asarray(mesh.colors, dtype=np.uint8)


def decode_meshes(
    prior, poses: FramePoses, texture_state=None, resolution: int = 64, precision: str = "auto"
) -> list:
    """Canonical-frame DecodedMesh per object of ``poses`` from its codes through ``prior`` (with the refinement's
    fine-tuned texture network, ``texture_state``, if any); None where a code is missing or the shape is empty."""
    from shapo_cli.prior.decode import decode_mesh
    from shapo_cli.refine.run import prior_with_texture

    prior = prior_with_texture(prior, texture_state)
    out = []
    for obj in poses.objects:
        mesh = None
        if obj.z_sdf is not None and obj.z_tex is not None:
            try:
                mesh = decode_mesh(
                    prior, torch.as_tensor(obj.z_sdf), torch.as_tensor(obj.z_tex), resolution, precision
                )
            except ShapoError:
                mesh = None  # an empty shape: the pose record stays, without a mesh
        out.append(mesh)
    return out


# --------------------------------------------------------------------------------------------- inputs
def as_intrinsics(K: Any, width: int, height: int) -> Intrinsics:
    """An Intrinsics, or a (3, 3) matrix for an image of ``width`` x ``height``, checked."""
    if isinstance(K, Intrinsics):
        if (K.width, K.height) != (width, height):
            raise ShapoError(f"intrinsics are for {K.width}x{K.height} but the image is {width}x{height}")
        return K
    M = np.asarray(K, dtype=np.float64)
    if M.shape != (3, 3):
        raise ShapoError(f"intrinsics: expected a 3x3 matrix, got shape {M.shape}")
    check_camera_matrix(M, "intrinsics")
    return Intrinsics.from_K(M, width, height)


def make_frame(
    rgb: np.ndarray,
    depth: np.ndarray,
    K: Any,
    frame_id: str | None = None,
    depth_scale: float | None = None,
    source: str = "capture",
) -> RGBDFrame:
    """Arrays -> a checked RGBDFrame. ``depth`` float metres, or integers times ``depth_scale`` (default 0.001)."""
    rgb = np.asarray(rgb)
    if rgb.ndim == 3 and rgb.shape[2] == 4:
        rgb = rgb[:, :, :3]
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ShapoError(f"{source}: colour must be (H, W, 3) RGB, got shape {rgb.shape}")
    if rgb.dtype != np.uint8:
        if np.issubdtype(rgb.dtype, np.floating) and np.nanmax(rgb, initial=0) <= 1.0:
            rgb = (np.clip(np.nan_to_num(rgb), 0, 1) * 255).round().astype(np.uint8)
        else:
            raise ShapoError(f"{source}: colour must be uint8 (or floats in [0, 1]), got {rgb.dtype}")
    d = np.asarray(depth)
    if d.ndim == 3 and d.shape[2] == 1:
        d = d[:, :, 0]
    if d.ndim != 2:
        raise ShapoError(f"{source}: depth must be (H, W), got shape {d.shape}")
    if d.shape != rgb.shape[:2]:
        raise ShapoError(
            f"{source}: depth is {d.shape[1]}x{d.shape[0]} but the colour image is {rgb.shape[1]}x{rgb.shape[0]}"
        )
    scale = depth_scale if depth_scale is not None else (0.001 if np.issubdtype(d.dtype, np.integer) else 1.0)
    d = d.astype(np.float32) * np.float32(scale)
    d[~np.isfinite(d) | (d < 0)] = 0.0
    K = as_intrinsics(K, d.shape[1], d.shape[0])
    return RGBDFrame(color=np.ascontiguousarray(rgb), depth=d, intrinsics=K, frame_id=frame_id, source=source)


def check_frame(frame: RGBDFrame) -> None:
    """Depth with no valid pixel, or whose median suggests the wrong unit, is an error naming the source."""
    check_depth_units(frame.depth, frame.source or frame.frame_id or "capture")
    if frame.color.shape[:2] != frame.depth.shape:
        raise ShapoError(f"{frame.source}: colour and depth sizes differ")
    if (frame.intrinsics.width, frame.intrinsics.height) != (frame.width, frame.height):
        raise ShapoError(
            f"{frame.source}: intrinsics are for {frame.intrinsics.width}x{frame.intrinsics.height} "
            f"but the image is {frame.width}x{frame.height}"
        )


# --------------------------------------------------------------------------------------------- engine
class Shapo:
    """Detector + prior + refinement settings: one RGB-D frame in, textured meshes with 6D pose and size out."""

    def __init__(
        self,
        detector,
        detect_cfg,
        prior,
        refine_cfg=None,
        *,
        device: str | torch.device = "cpu",
        mesh_resolution: int = 64,
        min_score: float = 0.0,
        sources: dict[str, str] | None = None,
        threads: int | None = None,
        scene_priors: ScenePriorConfig | None = None,
        precision: str = "auto",
    ) -> None:
        from shapo_cli.refine.config import PRESETS

        self.detector = detector
        self.detect_cfg = detect_cfg
        self.prior = prior
        self.refine_cfg = refine_cfg or PRESETS["infer"]  # what `shapo infer` and `Shapo.load` default to
        # Threads (None: all cores) and the precision (auto: bf16 only on CPUs with native bfloat16) of detection,
        # refinement and meshing; recorded in every frame's extras.runtime.
        self.runtime = make_runtime(str(device), threads, precision)
        self.device = torch.device(device)
        self.mesh_resolution = int(mesh_resolution)
        self.min_score = float(min_score)
        self.sources = dict(sources or {})
        self.threads = self.runtime.threads
        # The scene priors between detection and refinement (infer.scene_priors): upright plane, box faces, handles.
        if scene_priors is not None and not isinstance(scene_priors, ScenePriorConfig):
            raise ShapoError(f"scene_priors: expected a ScenePriorConfig, got {type(scene_priors).__name__}")
        self.scene_priors = scene_priors or ScenePriorConfig()
        self.detector.to(self.device).eval()
        # the refinement and the mesh decoding run where the prior's fields are (refine.optimizer.default_device)
        move_prior(self.prior, self.device)

    @classmethod
    def load(
        cls,
        detector: str | os.PathLike | None = None,
        prior: str | os.PathLike | None = None,
        refine: Any = None,
        *,
        device: str = "cpu",
        threads: int | None = None,
        mesh_resolution: int = 64,
        min_score: float = 0.0,
        scene_priors: ScenePriorConfig | None = None,
        precision: str = "auto",
        flip_average: bool | None = None,
    ) -> Shapo:
        """The shipped detector and prior (or the files given); ``refine``: a RefineConfig, a preset name or None;
        ``scene_priors``: which scene priors correct the detections (None: all, ``ScenePriorConfig()``);
        ``threads`` (None: all cores) and ``precision`` (``shapo_cli.runtime.PRECISIONS``); ``flip_average``: run
        the detector on the mirrored frame too and average (``detect.decode.flip_average_outputs``; None: the
        detector file's own ``decode.flip_average``)."""
        from shapo_cli.detect.weights import default_detector_path, load_detector
        from shapo_cli.prior.database import default_prior_path, load_prior
        from shapo_cli.refine.config import RefineConfig, load_refine_config

        check_device(device)
        model, cfg = load_detector(detector)
        if flip_average is not None:
            cfg = replace(cfg, decode=replace(cfg.decode, flip_average=bool(flip_average)))
        db = load_prior(prior)
        if refine is None or isinstance(refine, str):
            refine = load_refine_config(None, refine or "infer")
        elif not isinstance(refine, RefineConfig):
            raise ShapoError(f"refine: expected a RefineConfig or a preset name, got {type(refine).__name__}")
        sources = {
            "detector": str(detector or default_detector_path()),
            "prior": str(prior or default_prior_path()),
        }
        return cls(
            model,
            cfg,
            db,
            refine,
            device=device,
            mesh_resolution=mesh_resolution,
            min_score=min_score,
            sources=sources,
            threads=threads,
            scene_priors=scene_priors,
            precision=precision,
        )

    # -- stages -------------------------------------------------------------------------------------
    def detect(self, frame: RGBDFrame) -> FramePoses:
        """The network's single-shot estimates (§3.1-3.2) at the frame's own size and intrinsics, those scoring
        below ``min_score`` dropped; before the scene priors (``single_shot``)."""
        from shapo_cli.detect.data import fitted_input_size
        from shapo_cli.detect.decode import detect_rgbd

        tr = self.detect_cfg.train
        poses = detect_rgbd(
            self.detector,
            frame,
            fitted_input_size(frame.intrinsics, tr.input_width, tr.input_height, tr.focal),
            self.detect_cfg.decode,
            precision=self.runtime.precision,
            focal=tr.focal,
            rotation_frame=self.detect_cfg.targets.rotation_frame,
        )
        if self.min_score > 0:
            poses = replace(poses, objects=tuple(o for o in poses.objects if o.score >= self.min_score))
        return poses

    def single_shot(self, frame: RGBDFrame) -> ScenePriorResult:
        """``detect``, then the scene priors of ``scene_priors`` (classes checked against the boxes' proportions, up
        axes snapped to the scene's, upright cameras and laptops turned onto their seen faces, upright mugs with a
        closed top made cans, the others turned to their seen handle): what ``shapo infer --no-refine`` writes, and
        the per-object hints for the refinement."""
        return apply_scene_priors(self.detect(frame), frame.depth, self.scene_priors, self.category_codes)

    def category_codes(self, category: str) -> tuple[np.ndarray, np.ndarray]:
        """The prior's category-mean codes (z_sdf (D,), z_tex (D,)) as arrays."""
        return tuple(z.detach().cpu().numpy() for z in self.prior.category_codes(category))

    def refine(
        self,
        frame: RGBDFrame,
        init: FramePoses,
        cfg=None,
        progress=None,
        *,
        hints: tuple[ObjectHint, ...] | None = None,
    ):
        """Test-time optimization (§3.5) of every detection -> (FramePoses, RefineResult). ``hints``: the scene
        priors' (``single_shot``); None: read from ``init``'s records (``hints_from_poses``)."""
        from shapo_cli.refine.run import refine_frame

        source = frame.source or "frame"
        return refine_frame(
            frame,
            init,
            self.prior,
            cfg or self.refine_cfg,
            ".",
            progress,
            source,
            self.runtime.precision,
            hints=hints if hints is not None else hints_from_poses(init, source),
        )

    def score_handles(self, poses: FramePoses, depth: np.ndarray) -> FramePoses:
        """Refined mugs scored lower where their shape disagrees with their handle read
        (``scene_priors.score_by_handle_agreement``, the scene priors' ``handle_agreement_*``)."""
        from shapo_cli.refine.run import code_sdf

        return score_by_handle_agreement(poses, depth, lambda z: code_sdf(self.prior, z), self.scene_priors)

    def decode_meshes(self, poses: FramePoses, texture_state=None, resolution: int | None = None) -> list:
        """Canonical-frame DecodedMesh per object (None where the code is missing or the shape is empty)."""
        res = int(resolution or self.mesh_resolution)
        return decode_meshes(self.prior, poses, texture_state, res, self.runtime.precision)

    # -- the whole job ------------------------------------------------------------------------------
    def infer_frame(
        self,
        frame: RGBDFrame,
        refine: bool = True,
        iterations: int | None = None,
        meshes: bool = True,
        mesh_resolution: int | None = None,
        progress=None,
        *,
        fit_scores: bool = False,
    ) -> InferResult:
        """Detect, refine (unless ``refine`` is False) and decode meshes for one checked RGBDFrame.
        ``fit_scores``: without refinement, each estimate's score times its fit to the depth at the start
        (``refine.run.score_by_fit``, the refinement config's ``score``; refined estimates always are)."""
        with torch_threads(self.threads):
            return self._infer_frame(frame, refine, iterations, meshes, mesh_resolution, progress, fit_scores)

    def _infer_frame(
        self, frame, refine, iterations, meshes, mesh_resolution, progress, fit_scores=False
    ) -> InferResult:
        check_frame(frame)
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        with torch.inference_mode():
            single = self.single_shot(frame)
        det = single.poses
        timings["detect_s"] = time.perf_counter() - t0
        poses, texture_state = det, None
        t1 = time.perf_counter()
        if refine and det.objects:
            cfg = (
                self.refine_cfg
                if iterations is None
                else self.refine_cfg.override(iterations=int(iterations))
            )
            poses, result = self.refine(frame, det, cfg, progress, hints=single.hints)
            texture_state = result.texture_state
            poses = settle_refined(resnap_refined(poses, self.scene_priors), frame.depth, self.scene_priors)
            poses = self.score_handles(poses, frame.depth)
        elif fit_scores and det.objects:
            from shapo_cli.refine.run import score_by_fit

            poses = score_by_fit(frame, det, self.prior, self.refine_cfg, ".", frame.source or "frame")
            timings["fit_score_s"] = time.perf_counter() - t1
        timings["refine_s"] = time.perf_counter() - t1 if refine else 0.0
        t2 = time.perf_counter()
        mesh_list = (
            self.decode_meshes(poses, texture_state, mesh_resolution)
            if meshes
            else [None] * len(poses.objects)
        )
        timings["mesh_s"] = time.perf_counter() - t2
        objects = []
        for obj, mesh in zip(poses.objects, mesh_list, strict=True):
            m = (
                rle_decode(obj.mask.rle, f"object {obj.instance_id} mask")
                if obj.mask and obj.mask.rle
                else (np.zeros(frame.depth.shape, bool))
            )
            objects.append(ObjectResult(obj, m, mesh))
        stage = "refined" if refine else "single-shot"
        extras = {**poses.extras, "stage": stage, "runtime": self.runtime.record()}
        poses = replace(poses, frame_id=frame.frame_id or poses.frame_id, extras=extras)
        return InferResult(frame, poses, tuple(objects), det, timings, refined=refine)

    def infer(
        self,
        rgb: np.ndarray | str | os.PathLike,
        depth: np.ndarray | str | os.PathLike,
        K: Any,
        refine: bool = True,
        iterations: int | None = None,
        meshes: bool = True,
        mesh_resolution: int | None = None,
        depth_scale: float | None = None,
        frame_id: str | None = None,
        *,
        fit_scores: bool = False,
    ) -> InferResult:
        """One capture: arrays (rgb (H, W, 3) uint8, depth (H, W) metres or uint16 mm, K (3, 3) / Intrinsics)
        or file paths (colour image, depth image, intrinsics file or matrix); ``fit_scores``: as
        ``infer_frame``'s."""
        if isinstance(rgb, (str, os.PathLike)) or isinstance(depth, (str, os.PathLike)):
            from shapo_cli.io.rgbd import read_capture

            if not isinstance(K, (str, os.PathLike, Intrinsics)):
                from shapo_cli.io.images import read_color

                h, w = read_color(rgb).shape[:2]
                K = as_intrinsics(K, w, h)
            frame = read_capture(rgb, depth, K, depth_scale)
            if frame_id is not None:
                frame = replace(frame, frame_id=frame_id)
        else:
            frame = make_frame(rgb, depth, K, frame_id, depth_scale)
        return self.infer_frame(frame, refine, iterations, meshes, mesh_resolution, fit_scores=fit_scores)


__all__ = [
    "MESH_FRAMES",
    "InferResult",
    "ObjectResult",
    "Shapo",
    "as_intrinsics",
    "check_frame",
    "decode_meshes",
    "make_frame",
    "mesh_in_frame",
]
