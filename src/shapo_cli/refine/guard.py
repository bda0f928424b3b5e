"""The runaway check of a refinement: did an object end far beyond where it started?

The optimizer rolls an object back to its best iterate when its loss diverges or its scale leaves
``scale_bounds`` during one run; this check looks at the whole refinement (main run and finishing stage) from the
outside, start against end. A refinement that fits a wrong surface can lower its loss all the way while the
object grows to twice its size or walks off its mask (a hidden synth frame, ``fast`` preset: a camera ended 98 %
too large and 8.5 cm off). Such an end is not kept: ``refine.run.refine_frame`` rolls the object back to its
start and flags it ``runaway``.

The start-fit check asks the data: where an object's single-shot estimate (its start, before any heading test)
explains its observed depth better than its refined end does, by ``GuardConfig.start_fit_margin``, the end is not
kept either (``start_fit_reason``; flag ``start_fit``). The fit check (``refine.run.fit_check``: the surface term
at every observed point plus the free-space term) is not the loss the run lowers: colour, Chamfer and code terms
weigh in there too, and a laptop's run can move its centre 4-5 cm off a start that fitted its depth three to
eight times better (docs/experiments.md, "Refined ends that fit worse than their start").
"""

from __future__ import annotations

import math

import numpy as np

FLAG_RUNAWAY = "runaway"
FLAG_START_FIT = "start_fit"


def runaway_reason(
    start_T: np.ndarray,
    start_scale: float,
    end_T: np.ndarray,
    end_scale: float,
    max_scale_ratio: float,
    max_shift: float,
) -> str | None:
    """Why the end (``end_T``, ``end_scale``) ran away from the start, or None when it did not.

    Runaway: a non-finite end, a scale ratio end / start outside ``[1 / max_scale_ratio, max_scale_ratio]``, or a
    centre moved by more than ``max_shift`` times the start scale (the bounding-box diagonal). A limit of
    ``inf`` switches that test off.
    """
    end_T = np.asarray(end_T, dtype=np.float64)
    start_T = np.asarray(start_T, dtype=np.float64)
    if not (np.isfinite(end_T).all() and math.isfinite(end_scale) and end_scale > 0):
        return "non-finite or non-positive end pose or scale"
    ratio = float(end_scale) / float(start_scale)
    if not 1.0 / max_scale_ratio <= ratio <= max_scale_ratio:
        return f"scale x{ratio:.3g} of its start (limit x{max_scale_ratio:g})"
    shift = float(np.linalg.norm(end_T[:3, 3] - start_T[:3, 3]))
    if shift > max_shift * float(start_scale):
        return (
            f"centre moved {100 * shift:.3g} cm, {shift / start_scale:.3g} of its scale (limit {max_shift:g})"
        )
    return None


def start_fit_reason(start_fit: float, end_fit: float, margin: float) -> str | None:
    """Why the start is kept over the refined end, or None when the end stands: the start's fit check
    ``start_fit`` is below ``(1 - margin)`` times the end's ``end_fit`` (both ``refine.run.fit_check`` scores,
    lower: better)."""
    if start_fit < (1.0 - margin) * end_fit:
        return f"the start fits its data {end_fit / max(start_fit, 1e-12):.3g}x better than the end (margin {margin:g})"
    return None


__all__ = ["FLAG_RUNAWAY", "FLAG_START_FIT", "runaway_reason", "start_fit_reason"]
