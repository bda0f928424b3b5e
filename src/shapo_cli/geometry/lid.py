"""A closed top: what tells a can from a mug whose handle the camera does not see.

A mug is open at the top; a can is closed by its lid. Seen from above, the depth points near a mug's axis lie
on its inner floor, far below the rim, while a can's lie on its lid, at the top of the body. The detector
confuses the two where the handle is hidden or where a can is squat and printed (real-mesh set: 4 of 39 soda
cans called mugs, with mug probability 0.71-0.81); the lid settles it.

Once the up axis is known, the body circle is fitted to the observed points (``geometry.handle.body_circle``)
and the points within ``AXIS_RADIUS`` of the circle's radius from its axis are looked at: the share of them in
the top ``TOP_BAND`` of the observed height range is the lid share. Seen from the side nothing lies near the
axis (the body's front face projects onto the circle), and nothing is said.

Frames: ``points`` are in the object frame of the current estimate, in canonical units, with +y its up axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shapo_cli.geometry.handle import body_circle

#: Near the axis: closer to it than this share of the body radius (a mug's inner wall lies at 0.8-0.95 of it).
AXIS_RADIUS = 0.6
#: The top: this share of the observed height range below the highest points (2nd-98th percentile range).
TOP_BAND = 0.12
#: Measured on the shipped detector's single-shot estimates snapped upright, mugs and cans with enough points near
#: their axis (below): real-mesh set (40 frames) cans 28 of 28 at 0.8 or more (lowest 0.92), mugs 2, at 0; classic
#: test split (80 frames) cans 65 of 70, mugs 16, at most 0.18; wide test split (80 frames) cans 52 of 57, mugs 8,
#: at most 0.64. Only mugs are relabelled, so a can below the bar costs nothing.
MIN_LID_SHARE = 0.8
#: ... and at least this many points near the axis, and this share of all its points (a few stray ones say
#: nothing).
MIN_AXIS_POINTS = 20
MIN_AXIS_SHARE = 0.02


@dataclass(frozen=True)
class LidCue:
    """What the points near a body's axis say: ``lid_share`` of them at its top, ``axis_points`` of
    ``points`` in all; the body circle's ``centre`` (2,) (xz, canonical units) and ``radius``."""

    lid_share: float
    axis_points: int
    points: int
    centre: np.ndarray
    radius: float

    @property
    def closed(self) -> bool:
        """The top is closed: enough points near the axis, nearly all of them at the top."""
        return (
            self.axis_points >= MIN_AXIS_POINTS
            and self.axis_points >= MIN_AXIS_SHARE * self.points
            and self.lid_share >= MIN_LID_SHARE
        )


def lid_cue(points: np.ndarray) -> LidCue | None:
    """The lid cue of an upright body of revolution from its observed points (N, 3), or None where no body circle
    fits (``body_circle``)."""
    X = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    body = body_circle(X)
    if body is None:
        return None
    centre, r, _ = body
    y0, y1 = np.percentile(X[:, 1], [2, 98])
    near = np.linalg.norm(X[:, [0, 2]] - centre, axis=1) < AXIS_RADIUS * r
    top = X[:, 1] > y1 - TOP_BAND * (y1 - y0)
    n = int(near.sum())
    share = float((near & top).sum() / n) if n else 0.0
    return LidCue(share, n, len(X), centre, float(r))


__all__ = ["AXIS_RADIUS", "MIN_LID_SHARE", "LidCue", "lid_cue"]
