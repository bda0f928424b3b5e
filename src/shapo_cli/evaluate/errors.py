"""Per-category error medians: a diagnostic beside the mAP tables (which say how often, not how far off).

For every ground-truth object, the nearest same-class prediction (by centre distance) within ``max_cm`` counts as
found; the medians are over the found ones. Rotation errors of symmetric ground truths (bottle, bowl, can, mug
with hidden handle) are the angle between y axes, as in ``nocs_metrics.pairwise_rt_errors``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from shapo_cli.categories import CATEGORIES, is_symmetric
from shapo_cli.evaluate.nocs_metrics import pairwise_rt_errors, symmetric_mask
from shapo_cli.geometry.rotations import rotation_angle_deg
from shapo_cli.types import FramePoses


def rotation_error_deg(
    R_pred: np.ndarray, R_gt: np.ndarray, category: str, handle_visible: bool | None = True
) -> float:
    """Rotation error (degrees) of one object, (3, 3) rotations: the angle between the up (y) axes for the
    categories symmetric about y (``categories.is_symmetric``: bottle, bowl, can; a mug with its handle hidden),
    else the geodesic angle."""
    if is_symmetric(category, handle_visible):
        return float(np.degrees(np.arccos(np.clip(R_pred[:, 1] @ R_gt[:, 1], -1.0, 1.0))))
    return rotation_angle_deg(R_pred, R_gt)


def per_class_errors(
    gts: Sequence[FramePoses], preds: Sequence[FramePoses], max_cm: float = 5.0
) -> dict[str, dict[str, float]]:
    """Paired frames -> {category: {"n", "found" (fraction), "median_deg", "median_cm"}} for categories with GT."""
    found: dict[str, list[float]] = {c: [] for c in CATEGORIES}
    deg_of: dict[str, list[float]] = {c: [] for c in CATEGORIES}
    cm_of: dict[str, list[float]] = {c: [] for c in CATEGORIES}
    for gt, pred in zip(gts, preds, strict=True):
        for g in gt.objects:
            same = [p for p in pred.objects if p.class_id == g.class_id]
            if not same:
                found[g.category].append(0.0)
                continue
            sym = symmetric_mask([g.class_id], [0 if g.handle_visible is False else 1])
            deg, cm = pairwise_rt_errors(np.stack([p.sRT() for p in same]), g.sRT()[None], sym)
            i = int(np.argmin(cm[:, 0]))
            ok = bool(cm[i, 0] <= max_cm)
            found[g.category].append(float(ok))
            if ok:
                deg_of[g.category].append(float(deg[i, 0]))
                cm_of[g.category].append(float(cm[i, 0]))

    def med(v: list[float]) -> float:
        return float(np.median(v)) if v else float("nan")

    return {
        c: {
            "n": len(found[c]),
            "found": float(np.mean(found[c])),
            "median_deg": med(deg_of[c]),
            "median_cm": med(cm_of[c]),
        }
        for c in CATEGORIES
        if found[c]
    }


def format_per_class(errors: dict[str, dict[str, float]], indent: str = "  ") -> str:
    """Lines of ``category  found %  median °  median cm``."""
    return "\n".join(
        f"{indent}{c:<7} {e['n']:4d} GT  {100 * e['found']:5.1f} % found  {e['median_deg']:6.1f}°  {e['median_cm']:5.2f} cm"
        for c, e in errors.items()
    )
