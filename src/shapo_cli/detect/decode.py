"""Decoding (ShAPO §3.1-3.2): heatmap peaks -> per-object class, score, codes, pose, size and instance mask.

The output is a ``FramePoses`` in the project's pose-JSON schema (what ``optimize`` and ``evaluate`` read):
``camera_T_object`` rigid, ``scale`` = bbox diagonal, ``size`` = extents (metres), ``z_sdf`` / ``z_tex`` in the
prior's units, ``mask`` a COCO uncompressed RLE at the frame's own resolution.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from shapo_cli.categories import category_of
from shapo_cli.detect.config import OUTPUT_STRIDE, DecodeConfig
from shapo_cli.detect.heads import DEPTH, EXTENTS, OFFSET, ROT, SCALE
from shapo_cli.detect.targets import DEPTH_UNIT, cell_to_pixel, decode_rotation
from shapo_cli.geometry.rotations import svd_to_so3_torch
from shapo_cli.geometry.se3 import make_transform
from shapo_cli.io.masks import rle_encode
from shapo_cli.runtime import autocast
from shapo_cli.types import FramePoses, Intrinsics, MaskRef, ObjectPose


def find_peaks(
    heatmap: torch.Tensor, threshold: float, min_distance: int = 2, max_peaks: int = 100
) -> list[tuple[int, int, float]]:
    """Local maxima of a heatmap (h, w) above ``threshold``, at least ``min_distance`` cells apart (Chebyshev).

    Returns [(y, x, value)] sorted by value, highest first; of two peaks closer than ``min_distance`` (plateaus
    included) the higher one is kept.
    """
    if heatmap.ndim != 2:
        raise ValueError(f"Expected a heatmap of shape (h, w), got {tuple(heatmap.shape)}")
    hm = heatmap.detach().float()
    k = 2 * int(min_distance) + 1
    pooled = F.max_pool2d(hm[None, None], k, stride=1, padding=int(min_distance))[0, 0]
    cand = torch.nonzero((hm >= pooled) & (hm > threshold), as_tuple=False)
    values = hm[cand[:, 0], cand[:, 1]]
    order = torch.argsort(values, descending=True)
    kept: list[tuple[int, int, float]] = []
    for idx in order.tolist():
        y, x = int(cand[idx, 0]), int(cand[idx, 1])
        if all(max(abs(y - ky), abs(x - kx)) > min_distance for ky, kx, _ in kept):
            kept.append((y, x, float(values[idx])))
            if len(kept) >= max_peaks:
                break
    return kept


@dataclass(frozen=True)
class Detection:
    """One decoded peak before it becomes an ObjectPose."""

    class_id: int
    score: float
    rotation: np.ndarray
    translation: np.ndarray
    scale: float
    extents: np.ndarray  # canonical (unit diagonal)
    z_sdf: np.ndarray
    z_tex: np.ndarray
    pixel: tuple[float, float]  # projected centre (u, v), input pixels
    # (C,) class probabilities at the centre (the vote ``class_id`` is the argmax of), normalised over the classes
    class_probs: np.ndarray | None = None


def decode_peaks(
    outputs: dict[str, torch.Tensor],
    K: Intrinsics,
    cfg: DecodeConfig,
    denormalize=None,
    stride: int = OUTPUT_STRIDE,
    rotation_frame: str = "allocentric",
) -> list[Detection]:
    """Peaks of one image's outputs (no batch dimension) -> detections; ``K``: intrinsics of the network input;
    ``rotation_frame``: the frame the detector's rotation was trained in (``TargetConfig.rotation_frame``)."""
    heat = outputs["heatmap"][0]
    peaks = find_peaks(heat, cfg.peak_threshold, cfg.min_distance, cfg.max_detections)
    if not peaks:
        return []
    ys = torch.tensor([p[0] for p in peaks])
    xs = torch.tensor([p[1] for p in peaks])
    pose = outputs["pose"][:, ys, xs].T.float()  # (N, 16)
    R = svd_to_so3_torch(pose[:, ROT]).numpy()
    cx = xs.float() + pose[:, OFFSET.start]
    cy = ys.float() + pose[:, OFFSET.start + 1]
    u, v = cell_to_pixel(cx, cy, stride)
    z = (outputs["depth_ref"][0, ys, xs] + pose[:, DEPTH.start] * DEPTH_UNIT).clamp_min(0.05)
    t = torch.stack([(u - K.cx) * z / K.fx, (v - K.cy) * z / K.fy, z], dim=1).numpy()
    R = decode_rotation(R, t, rotation_frame)
    scale = torch.exp(pose[:, SCALE.start]).numpy()
    ext = pose[:, EXTENTS].abs().clamp_min(1e-3)
    ext = (ext / ext.norm(dim=1, keepdim=True)).numpy()
    z_sdf = outputs["z_sdf"][:, ys, xs].T.float()
    z_tex = outputs["z_tex"][:, ys, xs].T.float()
    if denormalize is not None:
        z_sdf, z_tex = denormalize(z_sdf, z_tex)
    probs = torch.softmax(outputs["mask_logits"].float(), dim=0)  # (C + 1, H, W)
    H, W = probs.shape[-2:]
    dets = []
    for i, (_, _, score) in enumerate(peaks):
        ui, vi = float(u[i]), float(v[i])
        x0, x1 = max(0, round(ui) - stride), min(W, round(ui) + stride + 1)
        y0, y1 = max(0, round(vi) - stride), min(H, round(vi) + stride + 1)
        if x0 >= x1 or y0 >= y1:
            x0, x1 = max(0, min(W - 1, xs[i].item() * stride)), max(1, min(W, (xs[i].item() + 1) * stride))
            y0, y1 = max(0, min(H - 1, ys[i].item() * stride)), max(1, min(H, (ys[i].item() + 1) * stride))
        fg = probs[1:, y0:y1, x0:x1].mean(dim=(1, 2))
        dets.append(
            Detection(
                int(torch.argmax(fg)) + 1,
                float(score),
                R[i],
                t[i],
                float(scale[i]),
                ext[i],
                z_sdf[i].numpy().copy(),
                z_tex[i].numpy().copy(),
                (ui, vi),
                (fg / fg.sum().clamp_min(1e-12)).numpy().astype(np.float64),
            )
        )
    return dets


def instance_masks(
    detections: list[Detection], mask_logits: torch.Tensor, depth: torch.Tensor, K: Intrinsics, radius: float
) -> np.ndarray:
    """Per-pixel instance index (H, W) int32: -1 = none, i = detection i.

    Each pixel of predicted class c joins the nearest detection of class c, distance measured in bounding-box
    diagonals: in 3-D from the back-projected pixel where there is depth, else in the image from the projected
    centre; pixels farther than ``radius`` diagonals from every detection of their class join none.
    """
    labels = torch.argmax(mask_logits, dim=0).numpy()
    H, W = labels.shape
    out = np.full((H, W), -1, dtype=np.int32)
    if not detections:
        return out
    d = depth.reshape(H, W).numpy().astype(np.float64)
    vv, uu = np.nonzero(labels > 0)
    if vv.size == 0:
        return out
    z = d[vv, uu]
    pts = np.stack([(uu - K.cx) * z / K.fx, (vv - K.cy) * z / K.fy, z], axis=1)
    has_depth = z > 0
    cls = labels[vv, uu]
    best = np.full(vv.size, np.inf)
    best_i = np.full(vv.size, -1, dtype=np.int32)
    for i, det in enumerate(detections):
        d3 = np.linalg.norm(pts - det.translation, axis=1) / det.scale
        r_px = K.fx * det.scale / max(det.translation[2], 1e-3)
        d2 = np.hypot(uu - det.pixel[0], vv - det.pixel[1]) / max(r_px, 1e-6)
        dist = np.where(has_depth, d3, d2)
        dist[cls != det.class_id] = np.inf
        better = dist < best
        best[better] = dist[better]
        best_i[better] = i
    keep = best < radius
    out[vv[keep], uu[keep]] = best_i[keep]
    return out


def mask_confidences(
    detections: list[Detection], instances: np.ndarray, mask_logits: torch.Tensor
) -> list[float]:
    """Mean probability of its own class over each detection's mask pixels (0 for an empty mask)."""
    if not detections:
        return []
    probs = torch.softmax(mask_logits.float(), dim=0).numpy()
    out = []
    for i, det in enumerate(detections):
        m = instances == i
        out.append(float(probs[det.class_id][m].mean()) if m.any() else 0.0)
    return out


def detections_to_frame(
    detections: list[Detection],
    instances: np.ndarray,
    out_intrinsics: Intrinsics,
    frame_id: str | None = None,
    mask_confidence: list[float] | None = None,
) -> FramePoses:
    """Detections + instance map (at the frame's size, -1 = none) -> FramePoses of the frame.

    ``mask_confidence`` (one per detection) goes to ``extras.mask_confidence``, which ``optimize`` reads to set
    each object's learning rate (§4: masks capture the confidence of the detection); a detection's class
    probabilities (normalised over the classes) go to ``extras.class_scores`` ({category: probability}).
    """
    if instances.shape != (out_intrinsics.height, out_intrinsics.width):
        raise ValueError(f"instance map {instances.shape} does not match the frame's intrinsics")
    objects = []
    for i, det in enumerate(detections):
        m = instances == i
        extras: dict = {"source": "shapo-detector"}
        if mask_confidence is not None:
            extras["mask_confidence"] = round(float(mask_confidence[i]), 4)
        if det.class_probs is not None:
            extras["class_scores"] = {
                category_of(c + 1): round(float(p), 4) for c, p in enumerate(det.class_probs)
            }
        n = int(m.sum())
        bbox = None
        if n:
            vv, uu = np.nonzero(m)
            bbox = (int(uu.min()), int(vv.min()), int(uu.max()) + 1, int(vv.max()) + 1)
        objects.append(
            ObjectPose(
                instance_id=i + 1,
                category=category_of(det.class_id),
                camera_T_object=make_transform(det.rotation, det.translation),
                size=det.extents * det.scale,
                scale=det.scale,
                score=det.score,
                z_sdf=det.z_sdf,
                z_tex=det.z_tex,
                mask=MaskRef(rle=rle_encode(m)),
                visible_pixels=n,
                bbox_2d=bbox,
                extras=extras,
            )
        )
    return FramePoses(out_intrinsics, tuple(objects), frame_id, extras={"stage": "detect"})


def flip_average_outputs(
    out: dict[str, torch.Tensor], mirrored: dict[str, torch.Tensor]
) -> dict[str, torch.Tensor]:
    """Average the network's maps on an input batch with its maps on the left-right mirrored batch.

    Both dicts as the model returns them ((B, C, h, w) maps on the stride-R grid, ``mask_logits`` (B, C + 1, H, W));
    the input width a multiple of the stride, so that cell i of the mirror is cell w - 1 - i of the input. The
    mirrored maps are flipped back; the horizontal centre offset changes sign; heatmap, class logits, vertical
    offset, centre depth, scale and extents are averaged. Rotation and codes stay the plain input's: a mirrored
    object's rotation and appearance are not the object's own (``targets.mirror_target``).
    """
    merged = dict(out)
    for key in ("heatmap", "mask_logits"):
        merged[key] = 0.5 * (out[key] + mirrored[key].flip(-1))
    back = mirrored["pose"].flip(-1).clone()
    back[:, OFFSET.start] = -back[:, OFFSET.start]
    pose = out["pose"].clone()
    for sl in (slice(OFFSET.start, OFFSET.stop), DEPTH, SCALE, EXTENTS):
        pose[:, sl] = 0.5 * (pose[:, sl] + back[:, sl])
    merged["pose"] = pose
    return merged


@torch.no_grad()
def detect_batch(
    model,
    color: torch.Tensor,
    depth: torch.Tensor,
    geometry: list,
    cfg: DecodeConfig,
    frame_ids: list[str | None] | None = None,
    precision: str = "fp32",
    *,
    rotation_frame: str,
) -> list[FramePoses]:
    """Run the network on a batch at its input size and decode every image.

    color (B, 3, H, W) in [0, 1], depth (B, 1, H, W) metres; ``geometry``: one ``data.InputGeometry`` per image
    (the input's intrinsics, and how its masks map back to the frame the caller has); ``rotation_frame``: the
    detector's ``targets.rotation_frame``; ``precision``: fp32 or bf16 (autocast), see ``shapo_cli.runtime``.
    With ``cfg.flip_average`` the network also sees the mirrored batch (``flip_average_outputs``), where the input
    width is a multiple of the stride (``fitted_input_size`` makes it one); otherwise it runs once.
    """
    was_training = model.training
    model.eval()
    dev = next(model.parameters()).device
    flip = cfg.flip_average and color.shape[-1] % OUTPUT_STRIDE == 0
    inputs = (
        (torch.cat([color, color.flip(-1)]), torch.cat([depth, depth.flip(-1)])) if flip else (color, depth)
    )
    with autocast(precision, dev):
        out = model(inputs[0].to(dev), inputs[1].to(dev))
    out = {k: v.float().cpu() for k, v in out.items()}
    if flip:
        n = color.shape[0]
        out = flip_average_outputs({k: v[:n] for k, v in out.items()}, {k: v[n:] for k, v in out.items()})
    if was_training:
        model.train()
    frames = []
    for b in range(color.shape[0]):
        one = {k: v[b] for k, v in out.items()}
        K = geometry[b].input
        dets = decode_peaks(one, K, cfg, model.denormalize_codes, rotation_frame=rotation_frame)
        inst = instance_masks(dets, one["mask_logits"], depth[b, 0], K, cfg.mask_radius)
        conf = mask_confidences(dets, inst, one["mask_logits"])
        fid = None if frame_ids is None else frame_ids[b]
        frames.append(detections_to_frame(dets, geometry[b].to_frame(inst), geometry[b].frame, fid, conf))
    return frames


def detect_rgbd(
    model,
    frame,
    input_size: tuple[int, int],
    cfg: DecodeConfig,
    precision: str = "fp32",
    focal: float | None = None,
    *,
    rotation_frame: str,
) -> FramePoses:
    """One ``RGBDFrame`` (any camera, any size) -> FramePoses at its own size and intrinsics.

    The frame is resized so that its focal length is ``focal`` (the detector's ``train.focal``) and cropped or
    padded to ``input_size`` (W, H); masks come back at the frame's size.
    """
    from shapo_cli.detect.data import prepare_rgbd, to_tensors

    color, depth, geo = prepare_rgbd(frame.color, frame.depth, frame.intrinsics, *input_size, focal)
    c, d = to_tensors(color, depth)
    return detect_batch(
        model, c[None], d[None], [geo], cfg, [frame.frame_id], precision, rotation_frame=rotation_frame
    )[0]
