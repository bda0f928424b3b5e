"""The runaway check of a refinement: did an object end far beyond where it started?

The optimizer rolls an object back to its best iterate when its loss diverges or its scale leaves
``scale_bounds`` during one run; this check looks at the whole refinement (main run and finishing stage) from the
outside, start against end. A refinement that fits a wrong surface can lower its loss all the way while the
object grows to twice its size or walks off its mask (a hidden synth frame, ``fast`` preset: a camera ended 98 %
too large and 8.5 cm off). Such an end is not kept: ``refine.run.refine_frame`` rolls the object back to its
start and flags it ``runaway``.
"""

from __future__ import annotations

import math

import numpy as np

FLAG_RUNAWAY = "runaway"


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


__all__ = ["FLAG_RUNAWAY", "runaway_reason"]
