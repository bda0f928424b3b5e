"""The single-shot detector network (ShAPO §3.1-3.2): RGB-D in, heatmap / masks / codes / pose maps out."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from shapo_cli.detect.backbone import ResNetFPN
from shapo_cli.detect.config import OUTPUT_STRIDE, ModelConfig
from shapo_cli.detect.heads import DetectionHeads

#: Colour normalisation (RGB in [0, 1]).
COLOR_MEAN = (0.45, 0.45, 0.45)
COLOR_STD = (0.25, 0.25, 0.25)


def reference_depth(depth: torch.Tensor, stride: int = OUTPUT_STRIDE) -> torch.Tensor:
    """Depth (B, 1, H, W) metres, 0 = none -> (B, 1, H/stride, W/stride): the nearest valid depth in each cell.

    Cells without depth take the nearest valid depth of their 3x3 neighbourhood, then the image's mean, then 1 m.
    The pose head regresses an object's centre depth as a residual from this map (at the object's centre cell,
    the visible front surface, so the residual is about half the object's depth), which replaces the absolute
    distance by a camera-agnostic quantity of a few centimetres.
    """
    big = torch.finfo(depth.dtype).max
    valid = depth > 0
    near = -F.max_pool2d(-torch.where(valid, depth, torch.full_like(depth, big)), stride)
    has = near < big
    near3 = -F.max_pool2d(-near, 3, 1, 1)
    has3 = near3 < big
    v = valid.to(depth.dtype)
    total = (depth * v).sum(dim=(1, 2, 3), keepdim=True) / v.sum(dim=(1, 2, 3), keepdim=True).clamp_min(1)
    total = torch.where(total > 0, total, torch.ones_like(total)).expand_as(near)
    return torch.where(has, near, torch.where(has3, near3, total))


def reference_depth_np(depth: np.ndarray, stride: int = OUTPUT_STRIDE) -> np.ndarray:
    """NumPy twin of ``reference_depth`` for one image: depth (H, W) metres -> (H/stride, W/stride)."""
    d = np.asarray(depth, dtype=np.float32)
    H, W = d.shape
    h, w = H // stride, W // stride
    big = np.float32(np.finfo(np.float32).max)
    cells = np.where(d > 0, d, big)[: h * stride, : w * stride].reshape(h, stride, w, stride)
    near = cells.min(axis=(1, 3))
    padded = np.pad(near, 1, constant_values=big)
    near3 = np.min([padded[dy : dy + h, dx : dx + w] for dy in range(3) for dx in range(3)], axis=0)
    valid = d > 0
    total = float(d[valid].mean()) if valid.any() else 1.0
    return np.where(near < big, near, np.where(near3 < big, near3, np.float32(total))).astype(np.float32)


class ShapoDetector(nn.Module):
    """RGB-D -> dense predictions. Inputs: colour (B, 3, H, W) float RGB in [0, 1], depth (B, 1, H, W) metres.

    H and W must be multiples of 8. Outputs (dict): ``heatmap`` (B, 1, H/8, W/8) in [0, 1] and its
    ``heatmap_logits``; ``z_sdf``, ``z_tex`` (B, D, H/8, W/8) in standardised units (see ``code_mean_*``);
    ``pose`` (B, 16, H/8, W/8) (layout in ``heads.POSE_CHANNELS``); ``mask_logits`` (B, C + 1, H, W);
    ``depth_ref`` (B, 1, H/8, W/8) metres.
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.backbone = ResNetFPN(cfg)
        self.heads = DetectionHeads(cfg)
        self.register_buffer("color_mean", torch.tensor(COLOR_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("color_std", torch.tensor(COLOR_STD).view(1, 3, 1, 1), persistent=False)
        d = cfg.latent_dim
        # Statistics of the training code table: the heads regress (z - mean) / std (saved with the weights).
        self.register_buffer("code_mean_sdf", torch.zeros(d))
        self.register_buffer("code_std_sdf", torch.ones(d))
        self.register_buffer("code_mean_tex", torch.zeros(d))
        self.register_buffer("code_std_tex", torch.ones(d))

    def set_code_stats(self, mean_sdf, std_sdf, mean_tex, std_tex) -> None:
        for name, v in (
            ("code_mean_sdf", mean_sdf),
            ("code_std_sdf", std_sdf),
            ("code_mean_tex", mean_tex),
            ("code_std_tex", std_tex),
        ):
            getattr(self, name).copy_(torch.as_tensor(v, dtype=torch.float32))

    def forward(self, color: torch.Tensor, depth: torch.Tensor) -> dict[str, torch.Tensor]:
        H, W = color.shape[-2:]
        if H % OUTPUT_STRIDE or W % OUTPUT_STRIDE:
            raise ValueError(f"input size {W}x{H}: width and height must be multiples of {OUTPUT_STRIDE}")
        x = (color - self.color_mean) / self.color_std
        d = depth.clamp(0.0, self.cfg.max_depth)
        dx = torch.cat([d / self.cfg.max_depth, (depth > 0).to(d.dtype)], dim=1)
        c2, feats = self.backbone(x, dx)
        out = self.heads(c2, feats, (H, W))
        out = {k: v.float() for k, v in out.items()}
        out["heatmap"] = torch.sigmoid(out["heatmap_logits"])
        out["depth_ref"] = reference_depth(depth.float())
        return out

    def denormalize_codes(
        self, z_sdf: torch.Tensor, z_tex: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Standardised codes (..., D) -> codes in the prior's units."""
        return z_sdf * self.code_std_sdf + self.code_mean_sdf, z_tex * self.code_std_tex + self.code_mean_tex


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
