"""The start-fit check (refine/guard.py, ``GuardConfig.start_fit``): a refined end that explains its depth worse than
the single-shot estimate it started from is not kept."""

from __future__ import annotations

import numpy as np
import pytest
from analytic import box_prior
from test_refine_headings import _box_scene, _start

import shapo_cli.refine.run as run_mod
from shapo_cli.errors import ShapoError
from shapo_cli.refine.config import PRESETS, RefineConfig
from shapo_cli.refine.guard import FLAG_START_FIT, start_fit_reason
from shapo_cli.refine.optimizer import RefinedObject, RefineResult

SHIFT = np.array([0.03, 0.0, -0.02])  # where the fake run moves every object's centre (metres)


def _moved(prior, inits, observations, cfg, progress=None, precision="auto"):
    """A ``refine_objects`` whose every end is its start moved by ``SHIFT``."""
    ends = []
    for i in inits:
        T = np.array(i.camera_T_object, dtype=np.float64)
        T[:3, 3] += SHIFT
        ends.append(RefinedObject(T, i.scale, i.z_sdf, i.z_tex, 1, [1.0], {"surface": 0.01, "free": 0.0}, []))
    return RefineResult(ends, 0.0)


def _checks(monkeypatch, start_T, start_fit: float, end_fit: float) -> list:
    """``fit_check`` replaced: ``start_fit`` at the start pose, ``end_fit`` anywhere else; returns the calls."""
    calls = []

    def check(prior, category, camera_T_object, scale, z_sdf, ob, cfg):
        at_start = np.allclose(camera_T_object, start_T)
        calls.append("start" if at_start else "end")
        return start_fit if at_start else end_fit

    monkeypatch.setattr(run_mod, "fit_check", check)
    return calls


def test_the_reason_says_by_how_much_the_start_fits_better():
    assert (
        start_fit_reason(0.001, 0.004, 0.2) == "the start fits its data 4x better than the end (margin 0.2)"
    )
    assert start_fit_reason(0.0035, 0.004, 0.2) is None  # better, but within the margin
    assert start_fit_reason(0.0035, 0.004, 0.0) is not None
    assert start_fit_reason(0.004, 0.004, 0.0) is None  # a tie keeps the end


@pytest.mark.parametrize(
    ("category", "start_fit", "end_fit", "back"),
    [
        ("laptop", 0.001, 0.004, True),
        ("laptop", 0.0035, 0.004, False),  # within the margin (0.2)
        ("laptop", 0.005, 0.004, False),
        ("camera", 0.001, 0.004, False),  # not a start-fit category: no check
    ],
)
def test_an_end_that_fits_worse_than_its_start_goes_back_to_it(
    monkeypatch, category, start_fit, end_fit, back
):
    zs, T, frame = _box_scene()
    start = _start(T, zs, zs, category)
    monkeypatch.setattr(run_mod, "refine_objects", _moved)
    calls = _checks(monkeypatch, start.objects[0].camera_T_object, start_fit, end_fit)
    cfg = RefineConfig().override(start_fit=("laptop",))
    poses, _ = run_mod.refine_frame(frame, start, box_prior(), cfg)
    o, info = poses.objects[0], poses.objects[0].extras["refine"]
    end_T = np.array(start.objects[0].camera_T_object)
    end_T[:3, 3] += SHIFT
    checked = category == "laptop"
    # a laptop's end is checked once (for its score too), then its start; a camera's start never (its two ends
    # are checked for its half-turn rival)
    assert calls == ["end", "start"] if checked else "start" not in calls
    assert ("start_fit" in info) is checked
    if checked:
        assert info["start_fit"] == pytest.approx({"start": start_fit, "end": end_fit})
    assert (FLAG_START_FIT in info["flags"]) is back and ("rolled_back" in info) is back
    np.testing.assert_allclose(o.camera_T_object, start.objects[0].camera_T_object if back else end_T)
    fit = start_fit if back else end_fit
    assert o.score == pytest.approx(start.objects[0].score * np.exp(-fit / cfg.score.fit_scale))
    assert info["score"]["data"] == pytest.approx(fit)
    if back:
        np.testing.assert_allclose(info["rolled_back"]["camera_T_object"], end_T)
        assert "4x better" in info["rolled_back"]["reason"]
        np.testing.assert_array_equal(o.z_sdf, start.objects[0].z_sdf)


def test_the_check_runs_without_fit_scores_too(monkeypatch):
    zs, T, frame = _box_scene()
    start = _start(T, zs, zs, "laptop")
    monkeypatch.setattr(run_mod, "refine_objects", _moved)
    _checks(monkeypatch, start.objects[0].camera_T_object, 0.001, 0.004)
    cfg = RefineConfig().override(start_fit=("laptop",), score_fit_scale=0.0)
    o = run_mod.refine_frame(frame, start, box_prior(), cfg)[0].objects[0]
    assert FLAG_START_FIT in o.extras["refine"]["flags"] and "score" not in o.extras["refine"]
    assert o.score == start.objects[0].score  # no fit score: the detection's stands
    np.testing.assert_allclose(o.camera_T_object, start.objects[0].camera_T_object)


def test_start_fit_options_are_checked_and_on_for_laptops_in_infer():
    assert PRESETS["infer"].guard.start_fit == ("laptop",) and PRESETS["infer"].guard.start_fit_margin == 0.2
    assert RefineConfig().guard.start_fit == ()  # off elsewhere
    with pytest.raises(ShapoError, match="refine start_fit: unknown teapot"):
        RefineConfig().override(start_fit=("teapot",))
    with pytest.raises(ShapoError, match=r"start_fit_margin \(1.0\) must be in \[0, 1\)"):
        RefineConfig().override(start_fit_margin=1.0)
