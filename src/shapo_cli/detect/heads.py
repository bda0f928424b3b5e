"""Panoptic-FPN-style heads (Kirillov et al. 2019; ShAPO §3.1-3.2, appendix C).

The pyramid (strides 8-32) is merged into one stride-8 feature (each level: 3x3 conv, bilinear up-sampling, sum);
the heatmap, z_sdf, z_tex and pose heads predict at stride R = 8 from it. The mask head predicts class logits at
stride 8, up-samples them 2x, refines them at stride 4 with the backbone's stride-4 features (a narrow conv), and
up-samples 4x bilinearly to the input size (the paper's final 1x1 conv + 4x up-sampling).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from shapo_cli.detect.backbone import conv_norm_act
from shapo_cli.detect.config import ModelConfig

#: Channels of the pose head: 9-D rotation, 2-D centre offset (cells), depth residual (dm), log scale,
#: 3 canonical extents. The paper's 13 numbers (9 + 3 + 1), with translation as offset + depth, plus the extents
#: that the NOCS box IoU needs before any mesh exists.
POSE_CHANNELS = 16
ROT, OFFSET, DEPTH, SCALE, EXTENTS = slice(0, 9), slice(9, 11), slice(11, 12), slice(12, 13), slice(13, 16)


class SemanticMerge(nn.Module):
    """[P3, P4, P5] -> (B, C, H/8, W/8): one conv per level at its own resolution, up-sampled and summed."""

    def __init__(self, channels: int, levels: int = 3) -> None:
        super().__init__()
        self.convs = nn.ModuleList([conv_norm_act(channels, channels, 3) for _ in range(levels)])

    def forward(self, feats: list[torch.Tensor]) -> torch.Tensor:
        size = feats[0].shape[-2:]
        out = self.convs[0](feats[0])
        for conv, f in zip(self.convs[1:], feats[1:], strict=True):
            out = out + F.interpolate(conv(f), size=size, mode="bilinear", align_corners=False)
        return out


def _head(cin: int, hidden: int, cout: int, depth: int = 2) -> nn.Sequential:
    layers: list[nn.Module] = []
    c = cin
    for _ in range(depth):
        layers += [nn.Conv2d(c, hidden, 3, padding=1), nn.ReLU(inplace=True)]
        c = hidden
    layers.append(nn.Conv2d(c, cout, 1))
    return nn.Sequential(*layers)


class MaskHead(nn.Module):
    """Semantic logits: coarse at stride 8, refined at stride 4 with the stride-4 backbone features."""

    def __init__(self, cin: int, c2: int, hidden: int, classes: int) -> None:
        super().__init__()
        fine = max(8, hidden // 4)
        self.coarse = nn.Sequential(
            nn.Conv2d(cin, hidden, 3, padding=1), nn.ReLU(inplace=True), nn.Conv2d(hidden, fine, 1)
        )
        self.skip = nn.Conv2d(c2, fine, 1)
        self.refine = nn.Sequential(
            nn.Conv2d(fine, fine, 3, padding=1), nn.ReLU(inplace=True), nn.Conv2d(fine, classes, 1)
        )

    def forward(self, f8: torch.Tensor, c2: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        x = F.interpolate(self.coarse(f8), size=c2.shape[-2:], mode="bilinear", align_corners=False)
        x = self.refine(F.relu(x + self.skip(c2)))
        return F.interpolate(x, size=size, mode="bilinear", align_corners=False)


class DetectionHeads(nn.Module):
    """Backbone outputs -> dict of raw head outputs (see ``model.ShapoDetector.forward``)."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        c, h = cfg.fpn_channels, cfg.head_channels
        self.merge = SemanticMerge(c)
        self.heatmap = _head(c, h, 1, depth=1)
        self.z_sdf = _head(c, h, cfg.latent_dim)
        self.z_tex = _head(c, h, cfg.latent_dim)
        self.pose = _head(c, cfg.pose_head_channels, POSE_CHANNELS)
        self.mask = MaskHead(c, cfg.width, h, cfg.num_classes + 1)
        # Start the heatmap near 0 everywhere (sigmoid(-4) ~ 0.02), as centre heatmaps are almost all background.
        nn.init.constant_(self.heatmap[-1].bias, -4.0)

    def forward(
        self, c2: torch.Tensor, feats: list[torch.Tensor], input_size: tuple[int, int]
    ) -> dict[str, torch.Tensor]:
        f8 = self.merge(feats)
        return {
            "heatmap_logits": self.heatmap(f8),
            "z_sdf": self.z_sdf(f8),
            "z_tex": self.z_tex(f8),
            "pose": self.pose(f8),
            "mask_logits": self.mask(f8, c2, input_size),
        }
