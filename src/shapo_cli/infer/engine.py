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
from shapo_cli.geometry.faces import FACES_KEY
from shapo_cli.geometry.upright import resnap_frame_upright, snap_frame_upright
from shapo_cli.io.masks import rle_decode
from shapo_cli.io.rgbd import check_camera_matrix, check_depth_units
from shapo_cli.runtime import make_runtime, torch_threads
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
#: How ``Shapo`` snaps the detections' up axes (objects standing on one support plane): "plane": to the normal of
#: the support plane fitted to the depth (the objects' consensus where no plane is found); "objects": to the
#: objects' consensus only; "off": each object keeps its own.
UPRIGHT_MODES = ("plane", "objects", "off")


def check_upright_mode(mode: str, name: str = "upright") -> None:
    """ShapoError naming ``name`` (an option or argument) unless ``mode`` is one of ``UPRIGHT_MODES``."""
    if mode not in UPRIGHT_MODES:
        raise ShapoError(f"{name} {mode}: expected one of {', '.join(UPRIGHT_MODES)}")


def upright_poses(poses: FramePoses, depth: np.ndarray, mode: str = "plane") -> FramePoses:
    """Single-shot estimates snapped to the scene's up axis (``geometry.upright.snap_frame_upright``) by ``mode``
    (``UPRIGHT_MODES``); ``depth`` (H, W) metres; the support plane is fitted outside the objects' masks."""
    check_upright_mode(mode)
    if mode == "off":
        return poses
    if mode == "objects":
        return snap_frame_upright(poses)
    exclude = np.zeros(depth.shape, bool)
    for o in poses.objects:
        if o.mask is not None and o.mask.rle:
            exclude |= rle_decode(o.mask.rle, f"object {o.instance_id} mask")
    return snap_frame_upright(poses, depth, exclude)


def _eroded_mask(o: ObjectPose, erode_px: int) -> np.ndarray:
    """An object's RLE mask (H, W) bool, eroded by ``erode_px`` pixels (against edge bleed) unless 0."""
    import cv2

    m = rle_decode(o.mask.rle, f"object {o.instance_id} mask")
    if not erode_px:
        return m.astype(bool)
    kernel = np.ones((2 * erode_px + 1, 2 * erode_px + 1), np.uint8)
    return cv2.erode(m.astype(np.uint8), kernel).astype(bool)


#: Pose-JSON ``extras`` key of a mug turned to the handle seen in its depth: {"turned_deg", "points"}.
HANDLE_KEY = "handle_heading"


def mug_heading_poses(poses: FramePoses, depth: np.ndarray, erode_px: int = 2) -> FramePoses:
    """Mugs standing on the scene's up axis (``extras.upright``) turned about it to face the handle seen in their
    masked depth (``geometry.handle.handle_azimuth``; masks eroded by ``erode_px`` against edge bleed); mugs whose
    handle is not seen, and every other object, are returned as they are."""
    from shapo_cli.geometry.camera import backproject
    from shapo_cli.geometry.handle import handle_azimuth
    from shapo_cli.geometry.rotations import rotation_about_y
    from shapo_cli.geometry.upright import UPRIGHT_KEY

    objects, changed = [], False
    for o in poses.objects:
        if o.category != "mug" or UPRIGHT_KEY not in o.extras or o.mask is None or not o.mask.rle:
            objects.append(o)
            continue
        P, _ = backproject(depth, poses.intrinsics.K, _eroded_mask(o, erode_px))
        R, t = o.rotation, o.translation
        cue = handle_azimuth((P - t) @ R / o.scale)
        if cue is None:
            objects.append(o)
            continue
        phi, n = cue
        T = np.array(o.camera_T_object, dtype=np.float64)
        T[:3, :3] = R @ rotation_about_y(-phi)  # canonical +x (the handle side) onto the seen handle
        extras = {**o.extras, HANDLE_KEY: {"turned_deg": round(float(np.degrees(phi)), 3), "points": n}}
        objects.append(replace(o, camera_T_object=T, extras=extras))
        changed = True
    return replace(poses, objects=tuple(objects)) if changed else poses


#: The categories built from boxes whose faces lie on their canonical axes (geometry.faces).
BOX_CATEGORIES = ("camera", "laptop")


def box_heading_poses(
    poses: FramePoses,
    depth: np.ndarray,
    erode_px: int = 3,
    categories: tuple[str, ...] = BOX_CATEGORIES,
) -> FramePoses:
    """Cameras and laptops standing on the scene's up axis (``extras.upright``) turned about it, by at most 45°, so
    that the flat faces seen in their masked depth lie on their canonical axes (``geometry.faces.face_heading``;
    masks eroded by ``erode_px`` so that the normals do not straddle the silhouette); objects whose faces do not
    cluster, and every other object, are returned as they are."""
    from shapo_cli.geometry.faces import STENCIL_PX, depth_normals, face_heading
    from shapo_cli.geometry.rotations import rotation_about_y
    from shapo_cli.geometry.upright import UPRIGHT_KEY

    objects, changed = [], False
    for o in poses.objects:
        if o.category not in categories or UPRIGHT_KEY not in o.extras or o.mask is None or not o.mask.rle:
            objects.append(o)
            continue
        seen = _eroded_mask(o, erode_px)
        rows, cols = np.nonzero(seen)
        if len(rows) == 0:
            objects.append(o)
            continue
        # normals of the mask's bounding box only (with the stencil's margin): a frame's full map costs ~10x more
        v0, u0 = max(rows.min() - STENCIL_PX, 0), max(cols.min() - STENCIL_PX, 0)
        v1, u1 = rows.max() + STENCIL_PX + 1, cols.max() + STENCIL_PX + 1
        K = np.array(poses.intrinsics.K, dtype=np.float64)
        K[0, 2] -= u0
        K[1, 2] -= v0
        normals = depth_normals(depth[v0:v1, u0:u1], K)[seen[v0:v1, u0:u1]]
        cue = face_heading(normals @ o.rotation)
        if cue is None:
            objects.append(o)
            continue
        delta, concentration, n = cue
        T = np.array(o.camera_T_object, dtype=np.float64)
        T[:3, :3] = o.rotation @ rotation_about_y(-delta)
        extras = {
            **o.extras,
            FACES_KEY: {
                "turned_deg": round(float(np.degrees(-delta)), 3),
                "concentration": round(concentration, 4),
                "normals": n,
            },
        }
        objects.append(replace(o, camera_T_object=T, extras=extras))
        changed = True
    return replace(poses, objects=tuple(objects)) if changed else poses


def scene_prior_poses(
    poses: FramePoses,
    depth: np.ndarray,
    upright: str = "plane",
    mug_handle: bool = True,
    box_faces: bool = True,
) -> FramePoses:
    """What ``Shapo.detect`` does to the detector's estimates: up axes snapped to the scene's (``upright_poses``),
    then upright cameras and laptops turned onto their seen faces (``box_heading_poses``, when ``box_faces``) and
    upright mugs to their seen handle (``mug_heading_poses``, when ``mug_handle``)."""
    poses = upright_poses(poses, depth, upright)
    if box_faces:
        poses = box_heading_poses(poses, depth)
    return mug_heading_poses(poses, depth) if mug_handle else poses


class Shapo:
    """Detector + prior + refinement settings: one RGB-D frame in, textured meshes with 6D pose and size out."""

    def __init__(
        self,
        detector,
        detect_cfg,
        prior,
        refine_cfg=None,
        device: str | torch.device = "cpu",
        mesh_resolution: int = 64,
        min_score: float = 0.0,
        sources: dict[str, str] | None = None,
        threads: int | None = None,
        upright: str = "plane",
        mug_handle: bool = True,
        box_faces: bool = True,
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
        # Objects share one support plane: snap their up axes to it (geometry.upright; see UPRIGHT_MODES).
        check_upright_mode(upright)
        self.upright = upright
        # Upright mugs turn to the handle seen in their depth (mug_heading_poses).
        self.mug_handle = bool(mug_handle)
        # Upright cameras and laptops turn onto the flat faces seen in their depth (box_heading_poses).
        self.box_faces = bool(box_faces)
        self.detector.to(self.device).eval()

    @classmethod
    def load(
        cls,
        detector: str | os.PathLike | None = None,
        prior: str | os.PathLike | None = None,
        refine: Any = None,
        device: str = "cpu",
        threads: int | None = None,
        mesh_resolution: int = 64,
        min_score: float = 0.0,
        upright: str = "plane",
        mug_handle: bool = True,
        box_faces: bool = True,
        precision: str = "auto",
    ) -> Shapo:
        """The shipped detector and prior (or the files given); ``refine``: a RefineConfig, a preset name or None;
        ``upright``: how the detections' up axes are snapped to the scene's (``UPRIGHT_MODES``); ``mug_handle``: turn
        upright mugs to the handle seen in the depth; ``box_faces``: turn upright cameras and laptops onto the faces
        seen in the depth; ``threads`` (None: all cores) and ``precision`` (``shapo_cli.runtime.PRECISIONS``)."""
        from shapo_cli.detect.train import default_detector_path, load_detector
        from shapo_cli.prior.database import default_prior_path, load_prior
        from shapo_cli.refine.config import RefineConfig, load_refine_config

        if device != "cpu" and not device.startswith("cuda"):
            raise ShapoError(f"--device {device!r}: expected cpu or cuda[:N]")
        if device.startswith("cuda") and not torch.cuda.is_available():
            raise ShapoError(f"--device {device}: this torch build has no CUDA device")
        model, cfg = load_detector(detector)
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
            device,
            mesh_resolution,
            min_score,
            sources,
            threads,
            upright,
            mug_handle,
            box_faces,
            precision,
        )

    # -- stages -------------------------------------------------------------------------------------
    def detect(self, frame: RGBDFrame) -> FramePoses:
        """Single-shot estimates (§3.1-3.2) at the frame's own size and intrinsics, up axes snapped to the scene's
        (``upright``), upright cameras and laptops turned onto their seen faces (``box_faces``), upright mugs facing
        their seen handle (``mug_handle``)."""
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
        return scene_prior_poses(poses, frame.depth, self.upright, self.mug_handle, self.box_faces)

    def refine(self, frame: RGBDFrame, init: FramePoses, cfg=None, progress=None):
        """Test-time optimization (§3.5) of every detection -> (FramePoses, RefineResult)."""
        from shapo_cli.refine.run import refine_frame

        return refine_frame(
            frame,
            init,
            self.prior,
            cfg or self.refine_cfg,
            ".",
            progress,
            frame.source or "frame",
            self.runtime.precision,
        )

    def decode_meshes(self, poses: FramePoses, texture_state=None, resolution: int | None = None) -> list:
        """Canonical-frame DecodedMesh per object (None where the code is missing or the shape is empty)."""
        from shapo_cli.prior.decode import decode_mesh
        from shapo_cli.refine.run import prior_with_texture

        prior = prior_with_texture(self.prior, texture_state)
        res = int(resolution or self.mesh_resolution)
        out = []
        for obj in poses.objects:
            mesh = None
            if obj.z_sdf is not None and obj.z_tex is not None:
                try:
                    mesh = decode_mesh(
                        prior,
                        torch.as_tensor(obj.z_sdf),
                        torch.as_tensor(obj.z_tex),
                        res,
                        self.runtime.precision,
                    )
                except ShapoError:
                    mesh = None  # an empty shape: the pose record stays, without a mesh
            out.append(mesh)
        return out

    # -- the whole job ------------------------------------------------------------------------------
    def infer_frame(
        self,
        frame: RGBDFrame,
        refine: bool = True,
        iterations: int | None = None,
        meshes: bool = True,
        mesh_resolution: int | None = None,
        progress=None,
    ) -> InferResult:
        """Detect, refine (unless ``refine`` is False) and decode meshes for one checked RGBDFrame."""
        with torch_threads(self.threads):
            return self._infer_frame(frame, refine, iterations, meshes, mesh_resolution, progress)

    def _infer_frame(self, frame, refine, iterations, meshes, mesh_resolution, progress) -> InferResult:
        check_frame(frame)
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        with torch.inference_mode():
            det = self.detect(frame)
        timings["detect_s"] = time.perf_counter() - t0
        poses, texture_state = det, None
        t1 = time.perf_counter()
        if refine and det.objects:
            cfg = (
                self.refine_cfg
                if iterations is None
                else self.refine_cfg.override(iterations=int(iterations))
            )
            poses, result = self.refine(frame, det, cfg, progress)
            texture_state = result.texture_state
            if self.upright != "off":
                poses = resnap_frame_upright(poses)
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
    ) -> InferResult:
        """One capture: arrays (rgb (H, W, 3) uint8, depth (H, W) metres or uint16 mm, K (3, 3) / Intrinsics)
        or file paths (colour image, depth image, intrinsics file or matrix)."""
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
        return self.infer_frame(frame, refine, iterations, meshes, mesh_resolution)


__all__ = [
    "MESH_FRAMES",
    "InferResult",
    "ObjectResult",
    "Shapo",
    "as_intrinsics",
    "check_frame",
    "make_frame",
    "mesh_in_frame",
]
