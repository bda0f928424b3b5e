"""Early stop and divergence of one object's refinement, as a pure function of its loss history.

The loss of one iteration is noisy (the free-space rays are redrawn every iteration), so every decision is taken on
its exponential moving average ``v``: the best iterate is the lowest ``v``; the object has *converged* when ``v`` has
not improved by ``rel_tol`` (relative) plus ``abs_tol`` for ``patience`` iterations after ``min_iterations``; it has
*diverged* when ``v`` is not finite, or (from the sixth iteration on) exceeds ``diverge_factor`` times the larger of
its best and its first value and the floor ``diverge_floor`` (near a perfect fit, Adam's first steps alone raise
the loss tenfold). ``step`` folds one loss into a ``StopState``; ``track`` folds a whole history.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, replace

from shapo_cli.refine.config import GuardConfig, ScheduleConfig

#: Verdicts of ``StopState.verdict``.
DIVERGED = "diverged"
CONVERGED = "converged"


@dataclass(frozen=True)
class StopState:
    """The tracker after ``iteration + 1`` losses: their moving average ``ema``, the first and best smoothed values,
    the iteration of the best and of the last real improvement; ``improved``: this iteration is the new best;
    ``verdict``: None (go on), ``DIVERGED`` or ``CONVERGED``."""

    iteration: int = -1
    ema: float = math.nan
    first: float = math.inf
    best: float = math.inf
    best_iteration: int = 0
    last_improvement: int = 0
    improved: bool = False
    verdict: str | None = None


def step(state: StopState, loss: float, schedule: ScheduleConfig, guard: GuardConfig) -> StopState:
    """The state after one more iteration whose (unsmoothed) loss is ``loss``."""
    it = state.iteration + 1
    ema = (
        loss
        if it == 0 or not math.isfinite(state.ema)
        else schedule.ema * state.ema + (1 - schedule.ema) * loss
    )
    v = ema if math.isfinite(loss) else loss
    first = v if it == 0 else state.first
    out = replace(state, iteration=it, ema=ema, first=first, improved=False)
    rising = it >= 5 and v > max(guard.diverge_factor * max(state.best, first), guard.diverge_floor)
    if not math.isfinite(v) or rising:
        return replace(out, verdict=DIVERGED)
    if v < state.best:
        if v < state.best * (1 - schedule.rel_tol) - schedule.abs_tol:
            out = replace(out, last_improvement=it)
        out = replace(out, best=v, best_iteration=it, improved=True)
    if it + 1 >= schedule.min_iterations and it - out.last_improvement >= schedule.patience:
        out = replace(out, verdict=CONVERGED)
    return out


def track(losses: Iterable[float], schedule: ScheduleConfig, guard: GuardConfig) -> StopState:
    """The state after the whole history ``losses`` (it stops at the first verdict: the refinement stops there)."""
    state = StopState()
    for loss in losses:
        state = step(state, loss, schedule, guard)
        if state.verdict is not None:
            break
    return state


__all__ = ["CONVERGED", "DIVERGED", "StopState", "step", "track"]
