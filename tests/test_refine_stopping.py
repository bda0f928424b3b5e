"""Early stop and divergence (refine/stopping.py) on hand-made loss histories."""

from __future__ import annotations

import math

import pytest

from shapo_cli.refine.config import GuardConfig, ScheduleConfig
from shapo_cli.refine.stopping import CONVERGED, DIVERGED, StopState, step, track

SCHEDULE = ScheduleConfig(min_iterations=30, patience=12, rel_tol=2e-3, abs_tol=1e-6, ema=0.8)
GUARD = GuardConfig(diverge_factor=4.0, diverge_floor=1e-3)


def test_a_falling_loss_goes_on_and_its_last_iterate_is_best():
    losses = [1.0 / (1 + k) for k in range(60)]
    state = track(losses, SCHEDULE, GUARD)
    assert state.verdict is None and state.iteration == 59
    assert state.best_iteration == 59 and state.improved and state.last_improvement == 59
    assert state.first == 1.0 and state.best == pytest.approx(state.ema)


def test_a_plateau_converges_after_patience_but_not_before_min_iterations():
    state = track([1.0] * 100, SCHEDULE, GUARD)
    assert state.verdict == CONVERGED and state.iteration == 29  # min_iterations rules: 30 losses seen
    short = track([1.0] * 100, ScheduleConfig(min_iterations=5, patience=12), GUARD)
    assert short.verdict == CONVERGED and short.iteration == 12  # patience rules
    assert short.best_iteration == 0


def test_improvements_below_the_tolerance_do_not_keep_it_going():
    losses = [1.0 * (1 - 1e-4) ** k for k in range(100)]  # 0.01 % per iteration: under rel_tol 0.2 %
    state = track(losses, SCHEDULE, GUARD)
    assert state.verdict == CONVERGED and state.iteration == 29
    assert state.best_iteration == 29 and state.last_improvement == 0  # a new best, but no real improvement


def test_a_loss_that_rises_far_above_best_and_start_diverges():
    state = track([1.0] * 5 + [100.0] * 5, SCHEDULE, GUARD)
    assert state.verdict == DIVERGED and state.iteration == 5  # smoothed: 0.8 * 1 + 0.2 * 100 = 20.8 > 4
    assert state.best_iteration == 0 and state.best == 1.0
    # the same spike in the first five iterations is Adam's start, not a divergence
    early = track([1.0, 30.0] + [1.0] * 40, SCHEDULE, GUARD)  # smoothed 6.8 at it 1, 3.4 at it 5
    assert early.verdict != DIVERGED
    # near a perfect fit a tenfold rise stays under the floor
    tiny = track([1e-6] * 5 + [1e-4] * 20, SCHEDULE, GUARD)
    assert tiny.verdict is None


def test_a_non_finite_loss_diverges_at_once():
    for bad in (math.nan, math.inf):
        state = track([1.0, 0.5, bad, 0.1], SCHEDULE, GUARD)
        assert state.verdict == DIVERGED and state.iteration == 2 and state.best_iteration == 1


def test_step_is_the_fold_of_track_and_leaves_its_input_alone():
    losses = [3.0, 2.0, 2.5, 1.0, 1.2, 0.9]
    state = StopState()
    for k, loss in enumerate(losses):
        before = state
        state = step(state, loss, SCHEDULE, GUARD)
        assert before.iteration == k - 1  # frozen: a new state each time
        assert state == track(losses[: k + 1], SCHEDULE, GUARD)
    assert state.ema == pytest.approx(
        0.8 * (0.8 * (0.8 * (0.8 * (0.8 * 3.0 + 0.2 * 2.0) + 0.2 * 2.5) + 0.2 * 1.0) + 0.2 * 1.2) + 0.2 * 0.9
    )
