"""RGB-D stem + ResNet stages + feature pyramid (ShAPO appendix C: ResNet outputs, lateral connections, top-down).

Colour and depth each get their own first convolution (their statistics differ), then fuse into one stream.
GroupNorm instead of BatchNorm: the CPU batches are small, and data-parallel ranks then need no synchronised
statistics for their weights to stay identical.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from shapo_cli.detect.config import ModelConfig


def _groups(channels: int) -> int:
    for g in (8, 4, 2):
        if channels % g == 0 and channels // g >= 2:
            return g
    return 1


def conv_norm_act(cin: int, cout: int, kernel: int = 3, stride: int = 1, act: bool = True) -> nn.Sequential:
    """Conv (no bias) -> GroupNorm -> ReLU (optional)."""
    layers: list[nn.Module] = [
        nn.Conv2d(cin, cout, kernel, stride, kernel // 2, bias=False),
        nn.GroupNorm(_groups(cout), cout),
    ]
    if act:
        layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


class BasicBlock(nn.Module):
    """ResNet basic block (two 3x3 convs, identity or 1x1-projection shortcut)."""

    def __init__(self, cin: int, cout: int, stride: int = 1) -> None:
        super().__init__()
        self.body = nn.Sequential(
            conv_norm_act(cin, cout, 3, stride), conv_norm_act(cout, cout, 3, 1, act=False)
        )
        self.shortcut = (
            nn.Identity() if stride == 1 and cin == cout else conv_norm_act(cin, cout, 1, stride, act=False)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.body(x) + self.shortcut(x), inplace=True)


class RGBDStem(nn.Module):
    """colour (B, 3, H, W) normalised, depth (B, 2, H, W) [metres / max_depth, valid] -> (B, width, H/4, W/4).

    Each stream folds 4x4 pixel blocks into channels (space-to-depth, as YOLOv5's "Focus" layer) and convolves
    them at stride 4 to ``stream`` channels (``ModelConfig.stem_channels``): no full-resolution activations, which
    on a CPU cost more memory traffic than all the stride-8 layers together.
    """

    def __init__(self, width: int, stream: int) -> None:
        super().__init__()
        self.color = nn.Sequential(nn.PixelUnshuffle(4), conv_norm_act(3 * 16, stream, 3))
        self.depth = nn.Sequential(nn.PixelUnshuffle(4), conv_norm_act(2 * 16, stream, 3))
        self.fuse = conv_norm_act(2 * stream, width, 3)

    def forward(self, color: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        return self.fuse(torch.cat([self.color(color), self.depth(depth)], dim=1))


class ResNetFPN(nn.Module):
    """Stem, four ResNet stages (strides 4, 8, 16, 32; widths w, 2w, 4w, 8w) and an FPN on strides 8-32.

    Returns ``(c2, [P3, P4, P5])``: the stride-4 stage output (for the mask head's refinement) and the pyramid,
    each P with ``cfg.fpn_channels`` channels. The pyramid starts at stride 8, the heads' output stride: on a CPU
    a stride-4 pyramid level would cost as much as all the others together.
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        w = cfg.width
        self.stem = RGBDStem(w, cfg.stem_channels)
        widths = [w, 2 * w, 4 * w, 8 * w]
        stages = []
        cin = w
        for k, (cout, n) in enumerate(zip(widths, cfg.blocks, strict=True)):
            blocks = [BasicBlock(cin, cout, 1 if k == 0 else 2)]
            blocks += [BasicBlock(cout, cout) for _ in range(n - 1)]
            stages.append(nn.Sequential(*blocks))
            cin = cout
        self.stages = nn.ModuleList(stages)
        self.out_channels_c2 = w
        c = cfg.fpn_channels
        self.lateral = nn.ModuleList([nn.Conv2d(wk, c, 1) for wk in widths[1:]])
        self.output = nn.ModuleList([conv_norm_act(c, c, 3) for _ in widths[1:]])

    def forward(self, color: torch.Tensor, depth: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        x = self.stem(color, depth)
        feats = []
        for stage in self.stages:
            x = stage(x)
            feats.append(x)
        laterals = [lat(f) for lat, f in zip(self.lateral, feats[1:], strict=True)]
        top = laterals[-1]
        merged = [top]
        for lat in reversed(laterals[:-1]):  # top-down pathway
            top = lat + F.interpolate(top, size=lat.shape[-2:], mode="nearest")
            merged.append(top)
        merged.reverse()
        return feats[0], [out(m) for out, m in zip(self.output, merged, strict=True)]
