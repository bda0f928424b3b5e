"""Training losses (ShAPO §3.1-3.2): L = λ_inst L_inst + λ_sdf L_sdf + λ_tex L_tex + λ_M L_M + λ_P L_P.

Every term is normalised per image and then averaged over the batch, so that a data-parallel run (gradients
averaged over ranks) optimises exactly the same objective as one process on the whole global batch.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from shapo_cli.detect.config import LossConfig
from shapo_cli.detect.heads import DEPTH, EXTENTS, OFFSET, ROT, SCALE

#: Semantic-mask target value of pixels that no loss sees (objects left out of the ground truth, crop borders).
IGNORE_INDEX = 255
#: The terms ``detection_losses`` returns, in the order training logs them (``metrics.csv``, ``curves.png``).
LOSS_TERMS = ("total", "inst", "sdf", "tex", "pose", "mask")


def masked_l1(pred: torch.Tensor, target: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """Mean |pred - target| over the channels and the pixels where weight > 0, per image -> (B,); 0 without any."""
    err = (pred - target).abs().mean(dim=1, keepdim=True) * weight
    n = weight.sum(dim=(1, 2, 3))
    return err.sum(dim=(1, 2, 3)) / n.clamp_min(1.0)


def balanced_cross_entropy(logits: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Pixel-wise cross-entropy, (B, C, H, W) logits vs (B, H, W) labels -> (B,): the mean over object pixels and
    the mean over background pixels, averaged (background alone where an image has no object).

    Objects cover ~5-10 % of a frame; with the plain mean the mask head first learns "background everywhere"
    and only slowly finds the objects (measured: no foreground pixel right after 150 steps).
    """
    ce = F.cross_entropy(logits, labels, ignore_index=IGNORE_INDEX, reduction="none")
    fg = ((labels != IGNORE_INDEX) & (labels > 0)).float()
    bg = (labels == 0).float()
    n_fg, n_bg = fg.sum(dim=(1, 2)), bg.sum(dim=(1, 2))
    ce_fg = (ce * fg).sum(dim=(1, 2)) / n_fg.clamp_min(1.0)
    ce_bg = (ce * bg).sum(dim=(1, 2)) / n_bg.clamp_min(1.0)
    return torch.where(n_fg > 0, 0.5 * (ce_fg + ce_bg), ce_bg)


def detection_losses(
    outputs: dict[str, torch.Tensor], targets: dict[str, torch.Tensor], cfg: LossConfig
) -> dict[str, torch.Tensor]:
    """Named loss terms (each already weighted) and their sum ``total``; scalars.

    outputs: the model's dict; targets: batched ``build_targets`` maps plus ``semantic`` (B, H, W) int64.
    L_inst is the per-pixel MSE of the heatmap (the paper's sum, divided by the number of pixels); codes and pose
    use the masked L1 where the target heatmap > threshold (rotation, shape and appearance codes where their own
    ``weight_*`` maps say so, when the targets carry them: mirrored frames); the mask term is the pixel-wise
    cross-entropy with object and background pixels weighted equally (``balanced_cross_entropy``).
    """
    w = targets["weight"]
    inst = ((outputs["heatmap"] - targets["heatmap"]) ** 2).mean(dim=(1, 2, 3))
    sdf = masked_l1(outputs["z_sdf"], targets["z_sdf"], targets.get("weight_sdf", w))
    tex = masked_l1(outputs["z_tex"], targets["z_tex"], targets.get("weight_tex", w))
    p, t = outputs["pose"], targets["pose"]
    pose = (
        cfg.rot * masked_l1(p[:, ROT], t[:, ROT], targets.get("weight_rot", w))
        + cfg.offset * masked_l1(p[:, OFFSET], t[:, OFFSET], w)
        + cfg.depth * masked_l1(p[:, DEPTH], t[:, DEPTH], w)
        + cfg.scale * masked_l1(p[:, SCALE], t[:, SCALE], w)
        + cfg.extents * masked_l1(p[:, EXTENTS], t[:, EXTENTS], w)
    )
    mask = balanced_cross_entropy(outputs["mask_logits"], targets["semantic"])
    terms = {
        "inst": cfg.inst * inst.mean(),
        "sdf": cfg.sdf * sdf.mean(),
        "tex": cfg.tex * tex.mean(),
        "pose": cfg.pose * pose.mean(),
        "mask": cfg.mask * mask.mean(),
    }
    terms["total"] = sum(terms.values())
    return terms
