"""Overlay labels: the greedy placement keeps every label inside the image and off every other label."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from shapo_cli.infer.overlay import draw_overlay, place_labels
from shapo_cli.types import FramePoses, Intrinsics, ObjectPose


def _overlap(a, b) -> bool:
    return a[0] < b[0] + b[2] and b[0] < a[0] + a[2] and a[1] < b[1] + b[3] and b[1] < a[1] + a[3]


def test_a_free_label_sits_at_its_anchor():
    (rect,) = place_labels([(100.0, 50.0)], [(80, 16)], (640, 480))
    assert rect == (100, 34, 80, 16)  # bottom-left corner at the anchor


@pytest.mark.parametrize("n", [2, 5, 12])
def test_labels_at_one_anchor_do_not_cover_each_other(n):
    rects = place_labels([(300.0, 200.0)] * n, [(90, 16)] * n, (640, 480))
    for a, b in itertools.combinations(rects, 2):
        assert not _overlap(a, b), (a, b)
    for x, y, w, h in rects:
        assert 0 <= x and x + w <= 640 and 0 <= y and y + h <= 480
    # the first keeps its place; the others stay near it
    assert rects[0] == (300, 184, 90, 16)
    assert max(abs(y - 184) for _, y, _, _ in rects) <= 16 * n


def test_labels_near_the_border_stay_inside():
    rects = place_labels([(630.0, 3.0), (635.0, 5.0), (-20.0, 470.0)], [(120, 18)] * 3, (640, 480))
    for x, y, w, h in rects:
        assert 0 <= x and x + w <= 640 and 0 <= y and y + h <= 480
    assert not _overlap(rects[0], rects[1])


def test_overlay_of_two_objects_with_one_top_corner_draws_both_labels():
    """Two tiny boxes 8 mm apart, whose labels would land on the same pixels: both labels show in full."""
    K = Intrinsics(300.0, 300.0, 159.5, 119.5, 320, 240)
    objs = []
    for i, (cat, x) in enumerate([("bowl", -0.004), ("can", 0.004)], start=1):
        T = np.eye(4)
        T[:3, 3] = (x, 0.0, 0.6)
        objs.append(ObjectPose(i, cat, T, np.full(3, 0.002), 0.0035, score=0.9))
    poses = FramePoses(K, tuple(objs), "f")
    img = draw_overlay(np.zeros((240, 320, 3), np.uint8), poses)
    # label boxes are filled with the category colour (the boxes themselves are a few pixels): the first label
    # used to be covered by the second (60 of its 522 background pixels left)
    bowl = np.all(img == (60, 180, 75), axis=2).sum()
    can = np.all(img == (0, 130, 200), axis=2).sum()
    assert bowl > 0.9 * can > 400
