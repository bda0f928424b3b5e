"""Dense training targets (ShAPO §3.1-3.2): Gaussian centre heatmaps, per-pixel codes and pose, semantic masks.

Per object: a Gaussian splatted at its projected centre on the stride-R grid, σ relative to the projected size of
its 3-D box; where the target heatmap exceeds ``code_threshold`` the pixel regresses that object's codes and pose
(the object with the larger Gaussian wins where two overlap).

Pose encoding at a pixel p of the stride-R grid (all continuous, camera-agnostic):
- rotation: the 9 entries (row-major) of the allocentric rotation ``ray_rotation(t).T @ R`` (or, with
  ``rotation_frame: egocentric``, of R itself), symmetric classes mapped to one representative
  (``canonical_symmetric_rotation``) first; decoded with SVD onto SO(3) and turned back by the decoded ray;
- translation: the sub-cell offset (cells) from p to the projected centre, and the centre depth as a residual
  ``10 * (z - depth_ref(p))`` (decimetres) from the observed depth map; back-projected with the intrinsics;
- scale: ``log`` of the bbox diagonal (metres); canonical extents (unit diagonal, 3 numbers).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch

from shapo_cli.categories import category_of, is_symmetric
from shapo_cli.detect.config import OUTPUT_STRIDE, TargetConfig
from shapo_cli.detect.heads import DEPTH, EXTENTS, OFFSET, POSE_CHANNELS, ROT, SCALE
from shapo_cli.geometry.boxes import box_corners
from shapo_cli.geometry.rotations import ray_rotation
from shapo_cli.types import Intrinsics, ObjectPose

#: Depth residuals are regressed in decimetres, so that their magnitude is about 1.
DEPTH_UNIT = 0.1


def canonical_symmetric_rotation(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """One representative (3, 3) of the rotations ``R @ Ry(θ)`` of an object symmetric about its y axis.

    The object's y axis is kept; its z axis is the direction towards the camera (``-t``) made orthogonal to y,
    so the representative depends only on what the camera sees (a pixel's appearance decides it). Where the
    camera looks along the symmetry axis, the camera's x axis stands in for the viewing ray. Idempotent, and
    ``R.T @ result`` is a rotation about y.
    """
    R = np.asarray(R, dtype=np.float64)
    y = R[:, 1] / np.linalg.norm(R[:, 1])
    to_camera = -np.asarray(t, dtype=np.float64)
    n = np.linalg.norm(to_camera)
    ref = to_camera / n if n > 1e-9 else np.array([0.0, 0.0, -1.0])
    z = ref - (ref @ y) * y
    if np.linalg.norm(z) < 1e-6:
        ref = np.array([1.0, 0.0, 0.0])
        z = ref - (ref @ y) * y
        if np.linalg.norm(z) < 1e-6:
            ref = np.array([0.0, 1.0, 0.0])
            z = ref - (ref @ y) * y
    z /= np.linalg.norm(z)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=1)


def target_rotation(obj: ObjectPose) -> np.ndarray:
    """The rotation the network is trained to predict: symmetric classes canonicalized (mug: handle hidden)."""
    if is_symmetric(obj.category, obj.handle_visible):
        return canonical_symmetric_rotation(obj.rotation, obj.translation)
    return np.asarray(obj.rotation, dtype=np.float64)


def encode_rotation(R: np.ndarray, t: np.ndarray, frame: str) -> np.ndarray:
    """Camera-frame rotation (3, 3) of an object at ``t`` (3,) -> the rotation the pose head regresses."""
    R = np.asarray(R, dtype=np.float64)
    return ray_rotation(t).T @ R if frame == "allocentric" else R


def decode_rotation(R: np.ndarray, t: np.ndarray, frame: str) -> np.ndarray:
    """Inverse of ``encode_rotation``: regressed rotations (N, 3, 3) at translations (N, 3) -> camera frame."""
    R = np.asarray(R, dtype=np.float64)
    return ray_rotation(t) @ R if frame == "allocentric" else R


@dataclass(frozen=True, eq=False)
class ObjectTarget:
    """What the heads regress for one ground-truth object (codes standardised by the code table)."""

    class_id: int
    rotation: np.ndarray  # (3, 3), canonicalized for symmetric classes
    translation: np.ndarray  # (3,) metres, camera frame
    scale: float  # bbox diagonal, metres
    extents: np.ndarray  # (3,) canonical (unit diagonal)
    z_sdf: np.ndarray  # (D,) standardised
    z_tex: np.ndarray  # (D,)
    # rotation is the y-symmetric representative (bottle, bowl, can, hidden-handle mug)
    symmetric: bool = False
    mirrored: bool = False  # from a left-right flipped image (``mirror_target``)


def object_target(obj: ObjectPose, z_sdf: np.ndarray, z_tex: np.ndarray) -> ObjectTarget:
    return ObjectTarget(
        obj.class_id,
        target_rotation(obj),
        np.asarray(obj.translation, dtype=np.float64).copy(),
        float(obj.scale),
        np.asarray(obj.canonical_size, dtype=np.float64),
        np.asarray(z_sdf, dtype=np.float32),
        np.asarray(z_tex, dtype=np.float32),
        symmetric=is_symmetric(obj.category, obj.handle_visible),
    )


#: The camera-frame reflection of a left-right image flip (x -> -x).
FLIP_X = np.diag([-1.0, 1.0, 1.0])
#: The canonical mirror of a y-symmetric shape (any plane through y maps it onto itself; this one is x -> -x).
Y_SYMMETRIC_MIRROR = np.diag([-1.0, 1.0, 1.0])
#: Per category, a reflection S of the canonical frame that maps the category's canonical shape onto itself
#: (synth.shapes FACING): bottle, bowl and can in any plane through y, the laptop in x (its hinge runs along x),
#: the mug with its handle on +x in z. Cameras (grip on -x) have none: their mirror image is no camera.
CANONICAL_MIRROR: dict[str, np.ndarray] = {
    "bottle": Y_SYMMETRIC_MIRROR,
    "bowl": Y_SYMMETRIC_MIRROR,
    "can": Y_SYMMETRIC_MIRROR,
    "laptop": np.diag([-1.0, 1.0, 1.0]),
    "mug": np.diag([1.0, 1.0, -1.0]),
}


def canonical_mirror(obj: ObjectTarget) -> np.ndarray | None:
    """The canonical reflection (3, 3) that maps ``obj``'s shape onto itself, or None (a camera): the y-symmetric
    one for a symmetric representative (a hidden-handle mug too), else its category's ``CANONICAL_MIRROR``."""
    return Y_SYMMETRIC_MIRROR if obj.symmetric else CANONICAL_MIRROR.get(category_of(obj.class_id))


def mirror_target(obj: ObjectTarget) -> ObjectTarget:
    """The target of ``obj`` seen in the left-right mirrored image (camera frame reflected by ``FLIP_X``).

    A camera point p = R (s x) + t of the object becomes ``FLIP_X p``. With a canonical reflection S that maps the
    shape onto itself, ``FLIP_X p = (FLIP_X R S)(s S x) + FLIP_X t`` and ``FLIP_X R S`` is a rotation again, so
    the mirrored object is an object of the same class, shape code, scale and extents at t' = FLIP_X t. For the
    y-symmetric representatives S = diag(-1, 1, 1) (a hidden-handle mug too), which keeps the result the
    representative of its mirrored view (``canonical_symmetric_rotation`` commutes with the flip). A camera keeps
    its rotation unchanged here, and ``build_targets`` leaves a mirrored camera's rotation and shape unsupervised;
    no mirrored object supervises the appearance code (its texture is mirrored).
    """
    S = canonical_mirror(obj)
    R = obj.rotation if S is None else FLIP_X @ np.asarray(obj.rotation, dtype=np.float64) @ S
    return replace(
        obj, rotation=R, translation=FLIP_X @ np.asarray(obj.translation, dtype=np.float64), mirrored=True
    )


def mirror_supervises(obj: ObjectTarget) -> tuple[bool, bool, bool]:
    """(rotation, shape code, appearance code): what a target supervises; all three unless mirrored."""
    if not obj.mirrored:
        return True, True, True
    exact = canonical_mirror(obj) is not None
    return exact, exact, False


def projected_centre(t: np.ndarray, K: Intrinsics) -> tuple[float, float]:
    """Camera-frame point (3,) with z > 0 -> pixel (u, v)."""
    return K.fx * t[0] / t[2] + K.cx, K.fy * t[1] / t[2] + K.cy


def pixel_to_cell(u: float, v: float, stride: int = OUTPUT_STRIDE) -> tuple[float, float]:
    """Input pixel (integer centres) -> continuous stride-R cell coordinates (cell centres at integers)."""
    return (u + 0.5) / stride - 0.5, (v + 0.5) / stride - 0.5


def cell_to_pixel(x: float | np.ndarray, y: float | np.ndarray, stride: int = OUTPUT_STRIDE):
    """Inverse of ``pixel_to_cell``."""
    return (x + 0.5) * stride - 0.5, (y + 0.5) * stride - 0.5


def object_sigma(obj: ObjectTarget, K: Intrinsics, cfg: TargetConfig, stride: int = OUTPUT_STRIDE) -> float:
    """σ (cells) from the projected 2-D extent of the object's 3-D box."""
    corners = box_corners(obj.extents * obj.scale) @ obj.rotation.T + obj.translation
    z = np.maximum(corners[:, 2], 1e-3)
    u = K.fx * corners[:, 0] / z + K.cx
    v = K.fy * corners[:, 1] / z + K.cy
    w, h = np.ptp(u), np.ptp(v)
    return max(cfg.min_sigma, cfg.sigma_scale * float(np.sqrt(max(w * h, 0.0))) / stride)


def build_targets(
    objects: list[ObjectTarget] | tuple[ObjectTarget, ...],
    K: Intrinsics,
    depth_ref: torch.Tensor | np.ndarray,
    cfg: TargetConfig,
    latent_dim: int,
    stride: int = OUTPUT_STRIDE,
) -> dict[str, torch.Tensor]:
    """Targets of one image on its (h, w) stride-R grid.

    ``depth_ref``: (1, h, w) or (h, w) metres (``model.reference_depth`` of the input depth); ``K``: intrinsics of
    the network input. Returns ``heatmap`` (1, h, w) in [0, 1], ``z_sdf`` / ``z_tex`` (D, h, w), ``pose``
    (16, h, w), ``weight`` (1, h, w) = 1 where codes and pose are supervised (heatmap > threshold), else 0;
    ``weight_rot`` / ``weight_sdf`` / ``weight_tex`` (1, h, w): ``weight`` where that part of a target is
    supervised (``mirror_supervises``: a mirrored object's appearance, a mirrored camera's rotation and shape
    are not).
    Built in NumPy: per-sample maps are small, and small torch ops pay the thread pool's dispatch cost.
    """
    ref = np.asarray(depth_ref, dtype=np.float32).reshape(depth_ref.shape[-2:])
    h, w = ref.shape
    heat = np.zeros((h, w), np.float32)
    owner = np.full((h, w), -1, np.int64)
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    centres = []
    for i, obj in enumerate(objects):
        if obj.translation[2] <= 1e-3:
            centres.append(None)
            continue
        u, v = projected_centre(obj.translation, K)
        cx, cy = pixel_to_cell(u, v, stride)
        ix, iy = round(cx), round(cy)
        if not (0 <= ix < w and 0 <= iy < h):
            centres.append(None)
            continue
        centres.append((cx, cy))
        sigma = object_sigma(obj, K, cfg, stride)
        g = np.exp(-((xs - ix) ** 2 + (ys - iy) ** 2) / (2.0 * sigma * sigma)).astype(np.float32)
        better = g > heat
        heat[better] = g[better]
        owner[better] = i

    supervised = heat > cfg.code_threshold
    z_sdf = np.zeros((latent_dim, h, w), np.float32)
    z_tex = np.zeros((latent_dim, h, w), np.float32)
    pose = np.zeros((POSE_CHANNELS, h, w), np.float32)
    w_rot, w_sdf, w_tex = (supervised.astype(np.float32) for _ in range(3))
    for i, obj in enumerate(objects):
        if centres[i] is None:
            continue
        sel = (owner == i) & supervised
        if not sel.any():
            continue
        cx, cy = centres[i]
        rot_ok, sdf_ok, tex_ok = mirror_supervises(obj)
        w_rot[sel], w_sdf[sel], w_tex[sel] = float(rot_ok), float(sdf_ok), float(tex_ok)
        z_sdf[:, sel] = np.asarray(obj.z_sdf, np.float32)[:, None]
        z_tex[:, sel] = np.asarray(obj.z_tex, np.float32)[:, None]
        pose[ROT][:, sel] = encode_rotation(obj.rotation, obj.translation, cfg.rotation_frame).reshape(9, 1)
        pose[OFFSET.start][sel] = cx - xs[sel]
        pose[OFFSET.start + 1][sel] = cy - ys[sel]
        pose[DEPTH.start][sel] = (float(obj.translation[2]) - ref[sel]) / DEPTH_UNIT
        pose[SCALE.start][sel] = np.log(obj.scale)
        pose[EXTENTS][:, sel] = np.asarray(obj.extents).reshape(3, 1)
    return {
        "heatmap": torch.from_numpy(heat[None]),
        "z_sdf": torch.from_numpy(z_sdf),
        "z_tex": torch.from_numpy(z_tex),
        "pose": torch.from_numpy(pose),
        "weight": torch.from_numpy(supervised[None].astype(np.float32)),
        "weight_rot": torch.from_numpy(w_rot[None]),
        "weight_sdf": torch.from_numpy(w_sdf[None]),
        "weight_tex": torch.from_numpy(w_tex[None]),
    }
