"""A mug's heading from its handle: the one part that sticks out of its body of revolution.

Mugs are where the detector's rotation is worst (median yaw error 21° on 80 validation frames with a visible
handle, after the upright prior) because only the handle tells one heading from another, and the refinement
keeps a wrong handle side it starts from. Once the up axis is known, the handle can be read off the depth: in the
plane perpendicular to the up axis the observed body points lie on a circle, and the points well outside it are
the handle. Their mean direction from the circle's centre is the heading (NOCS mugs: handle on canonical +x).

The detector's mask often stops short of the handle (on the wide library's test split 21 of 156 handle-visible
mugs had no handle in their mask's points, or too little of it to pass ``MARGIN``): the body circle is fitted to
the masked points, and the handle is looked for among the points ``around`` the mask (the caller's choice;
``infer.scene_priors.handle_turn`` passes its bounding box widened by ``HANDLE_SEARCH_PAD``, less the other
objects' masks). Only those in the handle's rows within ``MAX_OUT`` of the body circle count: the 3-D
neighbourhood of the body, which the table (below the rows) and other objects (farther out) stay outside.

Frames: ``points`` are in the object frame of the current estimate, in canonical units (bbox diagonal 1), with
+y its up axis; azimuths are ``atan2(z, x)`` about +y, radians.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: Defaults measured on the detector's estimates snapped upright, handle-visible mugs. With ``MIN_POINTS`` 15
#: (the earlier default), 80 validation frames: a heading for 37 of 50 mugs, median error 3.1° (the detector's own: 21°).
#: With 3, 120 validation frames: a heading for 70 of 76 detected mugs, 61 of them within 10°, 4 30° or more off;
#: single-shot mug 10°10cm AP 51 -> 74 (240 test frames: 52 -> 66). Stray points may turn a mug whose handle is
#: hidden, whose heading nothing tells anyway (the benchmark scores it as symmetric).
MARGIN = 0.05  # canonical units outside the body circle (about 1 cm on a 20 cm mug)
MIN_POINTS = 3
#: The handle's rows: this band of the observed height range. Percentiles of the points (20-80 %, the earlier
#: rule) fail on mugs seen from above, whose inner floor and far inner wall hold most points: the band slides down
#: below the handle. On the first 80 validation frames (51 detected handle-visible mugs, headings from the
#: detector's upright estimates): within 10° 78 % -> 90 %, 30° or more off 6 -> 3 (with ``WINDOW``).
BAND = (0.15, 0.85)
#: The handle is compact in azimuth: only the points outside the body within the ``WINDOW`` (radians) of azimuth
#: holding most of them count (a stray patch of another object or of the table elsewhere does not pull the mean),
#: and none farther than ``MAX_OUT`` outside the body circle.
WINDOW = np.radians(50.0)
MAX_OUT = 0.35
#: The camera sees the side of the handle that faces it, so the mean of the seen handle points lies half a handle's
#: thickness off the handle's mid-plane, across the radial direction, toward the camera. On the procedural mugs
#: that is 2.4° toward the camera on average (80 handle-visible mugs of the classic validation split, ground-truth
#: poses, signed by the camera's side; 1.8° on the wide one), and moving the mean back by this much (canonical
#: units; validation: 0.015 classic, 0.01 wide) takes them within 3° from 69 to 84 % and 69 to 74 % (classic test
#: split: 70 to 81 %). The scanned mugs of docs/real_meshes.md show no such bias (10 mugs) and lose with it, so
#: ``handle_azimuth`` leaves the mean where it is unless asked (docs/experiments.md, "Handle's seen face").
PROCEDURAL_HALF_THICKNESS = 0.0125
#: How a body circle is fitted (``body_circle``). The algebraic fit alone fails on short arcs seen through depth
#: noise (small or far mugs, a handle across the body's front): it shrinks to a circle that crosses the arc, and
#: the handle is read 110-140° off. The geometric fit leaves the arc less often but more loosely, so ``seen`` keeps
#: whichever of the two hides fewer of the seen points behind its near wall (docs/experiments.md, "Body circles
#: that the camera could see").
BODY_CIRCLES = ("algebraic", "seen")
#: How far inside a candidate body circle (canonical units, about 8 mm on a 20 cm mug) a point on its camera's
#: half counts as hidden: the depth noise and the inner wall seen over the rim stay within it.
HIDDEN_MARGIN = 0.04
#: ``shape_heading_turn``'s turns: every ``SCAN_STEP_DEG`` degrees within ``SCAN_SPAN_DEG`` of the read heading.
SCAN_SPAN_DEG = 12.0
SCAN_STEP_DEG = 0.5


def fit_circle(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares (algebraic, Kasa) circle through points (N, 2) -> (centre (2,), radius)."""
    xy = np.asarray(xy, dtype=np.float64)
    A = np.c_[2.0 * xy, np.ones(len(xy))]
    sol = np.linalg.lstsq(A, (xy**2).sum(1), rcond=None)[0]
    centre = sol[:2]
    return centre, float(np.sqrt(max(sol[2] + centre @ centre, 1e-12)))


def densest_window(azimuths: np.ndarray, window: float) -> np.ndarray:
    """Mask (N,) of the azimuths (radians) within ``window / 2`` of the one that has the most such neighbours."""
    a = np.asarray(azimuths, dtype=np.float64)
    near = np.abs(np.angle(np.exp(1j * (a[:, None] - a[None, :])))) < window / 2  # (N, N), N is tens
    return near[int(np.argmax(near.sum(1)))]


def geometric_circle(
    xy: np.ndarray, centre: np.ndarray, radius: float, iters: int = 15
) -> tuple[np.ndarray, float]:
    """Least-squares (geometric: the points' distances to the circle) circle through points (N, 2) by Gauss-Newton
    from ``centre`` (2,) and ``radius`` -> (centre (2,), radius). Unlike ``fit_circle`` it does not shrink a
    short arc seen through noise; like any fit of a short arc it may leave it for a wrong circle."""
    xy = np.asarray(xy, dtype=np.float64)
    c, r = np.asarray(centre, dtype=np.float64).copy(), float(radius)
    for _ in range(iters):
        d = xy - c
        n = np.linalg.norm(d, axis=1) + 1e-12
        J = np.c_[-d / n[:, None], -np.ones(len(xy))]
        step = np.linalg.lstsq(J, r - n, rcond=None)[0]
        c, r = c + step[:2], r + float(step[2])
        if np.abs(step).max() < 1e-6:
            break
    return c, r


def _trimmed_circle(xz: np.ndarray, fit, start=None) -> tuple[np.ndarray, float] | None:
    """``fit(points (M, 2), start) -> (centre, radius)`` of points (N, 2) with the points off it trimmed (3 robust
    standard deviations, four rounds; ``start`` is the previous round's circle, ``start`` itself in the first);
    None where a round keeps fewer than 10."""
    keep = np.ones(len(xz), bool)
    circle = start
    for _ in range(4):
        circle = fit(xz[keep], circle)
        res = np.abs(np.linalg.norm(xz - circle[0], axis=1) - circle[1])
        keep = res < 3.0 * 1.4826 * (np.median(res[keep]) + 1e-9)
        if keep.sum() < 10:
            return None
    return fit(xz[keep], circle)


def hidden_points(xz: np.ndarray, centre: np.ndarray, radius: float, camera: np.ndarray) -> int:
    """How many of the points (N, 2) lie more than ``HIDDEN_MARGIN`` inside the circle on its half facing
    ``camera`` (2,): points the body's near wall would hide, were it that circle."""
    d = np.linalg.norm(xz - centre, axis=1)
    return int(np.sum((d < radius - HIDDEN_MARGIN) & ((xz - centre) @ (camera - centre) > 0.0)))


def body_circle(
    points: np.ndarray, camera: np.ndarray | None = None, fit: str = "seen"
) -> tuple[np.ndarray, float, tuple[float, float]] | None:
    """The body of revolution of an upright object seen in its points (N, 3): the circle (centre (2,) in the xz
    plane, radius) fitted to the points in the ``BAND`` of the observed height range with the points off it
    trimmed (3 robust standard deviations, four rounds), and that band's (low, high) heights; None for fewer than
    30 points in all or in the band, or a circle that keeps fewer than 10.

    ``fit`` (``BODY_CIRCLES``): ``algebraic``, the trimmed ``fit_circle``; ``seen``, that or the trimmed
    ``geometric_circle`` started from it, whichever has fewer ``hidden_points`` from ``camera`` (3,), the camera
    centre in the points' frame (the algebraic circle on a tie, or where ``camera`` is None)."""
    if fit not in BODY_CIRCLES:
        raise ValueError(f"body circle fit {fit!r}: expected one of {', '.join(BODY_CIRCLES)}")
    X = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(X) < 30:
        return None
    y0, y1 = np.percentile(X[:, 1], [2, 98])
    lo, hi = y0 + BAND[0] * (y1 - y0), y0 + BAND[1] * (y1 - y0)
    xz = X[(X[:, 1] > lo) & (X[:, 1] < hi)][:, [0, 2]]
    if len(xz) < 30:
        return None
    circle = _trimmed_circle(xz, lambda pts, _start: fit_circle(pts))
    if circle is None:
        return None
    if fit == "seen" and camera is not None:
        cam = np.asarray(camera, dtype=np.float64).reshape(3)[[0, 2]]
        hidden = hidden_points(xz, *circle, cam)
        # a circle that hides nothing cannot be beaten: no geometric fit then
        geometric = (
            _trimmed_circle(xz, lambda pts, prev: geometric_circle(pts, *prev), circle) if hidden else None
        )
        if geometric is not None and hidden_points(xz, *geometric, cam) < hidden:
            circle = geometric
    return circle[0], circle[1], (float(lo), float(hi))


@dataclass(frozen=True, eq=False)
class SeenHandle:
    """A mug's handle as its depth shows it (``seen_handle``), in the frame of the points it was read from."""

    centre: np.ndarray  # (2,) the body circle's centre in the xz plane
    radius: float  # the body circle's radius
    # (M, 3) the handle's points: its rows, outside the body, in the densest azimuth window
    points: np.ndarray


def seen_handle(
    points: np.ndarray,
    margin: float = MARGIN,
    min_points: int = MIN_POINTS,
    around: np.ndarray | None = None,
    camera: np.ndarray | None = None,
    circle: str = "seen",
) -> SeenHandle | None:
    """The handle seen in a mug's observed points (N, 3), or None (arguments as ``handle_azimuth``'s).

    The body circle is fitted to the points in the ``BAND`` of the observed height range (the handle's rows, not
    the rim or the table; ``body_circle``), and the points of those rows more than ``margin`` (and at most
    ``MAX_OUT``) outside it, in the densest ``WINDOW`` of azimuth, are the handle. ``around`` (M, 3), same frame:
    where the handle is looked for instead of ``points``; the body circle and the rows come from ``points`` alone.
    Fewer than ``min_points`` such points: None."""
    body = body_circle(points, camera, circle)
    if body is None:
        return None
    centre, r, (lo, hi) = body
    A = np.asarray(points if around is None else around, dtype=np.float64).reshape(-1, 3)
    A = A[(A[:, 1] > lo) & (A[:, 1] < hi)]
    d = np.linalg.norm(A[:, [0, 2]] - centre, axis=1)
    A = A[(d > r + margin) & (d < r + MAX_OUT)]
    if len(A) < min_points:
        return None
    v = A[:, [0, 2]] - centre
    A = A[densest_window(np.arctan2(v[:, 1], v[:, 0]), WINDOW)]
    if len(A) < min_points:
        return None
    return SeenHandle(centre, r, A)


def handle_azimuth(
    points: np.ndarray,
    margin: float = MARGIN,
    min_points: int = MIN_POINTS,
    around: np.ndarray | None = None,
    camera: np.ndarray | None = None,
    half_thickness: float = 0.0,
    circle: str = "seen",
) -> tuple[float, int] | None:
    """The handle's azimuth (radians) and its point count, from a mug's observed points (N, 3), or None.

    The handle is ``seen_handle``'s (``around``: where it is looked for instead of ``points``, all of what the
    camera saw around the mug, ``points`` included); its points' mean direction from the body circle's centre is
    the azimuth. ``camera`` (3,), same frame: the camera centre, which judges the body ``circle`` fits
    (``BODY_CIRCLES``); the handle points' mean is then moved ``half_thickness`` (canonical units; 0: not moved)
    across the radial direction away from the camera's side (``PROCEDURAL_HALF_THICKNESS``). Fewer than
    ``min_points`` handle points (the handle hidden behind the body, or too few points overall): None.
    """
    handle = seen_handle(points, margin, min_points, around, camera, circle)
    if handle is None:
        return None
    centre = handle.centre
    m = (handle.points[:, [0, 2]] - centre).mean(0)
    if camera is not None and half_thickness > 0.0:
        radial = m / max(float(np.linalg.norm(m)), 1e-12)
        view = np.asarray(camera, dtype=np.float64).reshape(3)[[0, 2]] - centre
        across = view - (view @ radial) * radial  # the camera's side, perpendicular to the handle's direction
        norm = float(np.linalg.norm(across))
        if norm > 1e-12:
            m = m - half_thickness * across / norm
    return float(np.arctan2(m[1], m[0])), int(len(handle.points))


def turned_about_body(points: np.ndarray, centre: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Points (M, 3) turned about the vertical (+y) axis through the body circle's ``centre`` (2,, in the xz
    plane) by each of ``angles`` (A,) radians -> (A, M, 3): each point's azimuth ``atan2(z, x)`` about that axis
    grows by the angle, its height and distance from the axis kept."""
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    c3 = np.array([centre[0], 0.0, centre[1]], dtype=np.float64)
    a = -np.asarray(angles, dtype=np.float64).reshape(-1)
    cos, sin = np.cos(a), np.sin(a)
    R = np.zeros((len(a), 3, 3))
    R[:, 0, 0], R[:, 0, 2], R[:, 1, 1], R[:, 2, 0], R[:, 2, 2] = cos, sin, 1.0, -sin, cos
    return np.einsum("aij,mj->ami", R, P - c3) + c3


def shape_heading_turn(
    sdf_at: Callable[[np.ndarray], np.ndarray],
    handle: SeenHandle,
    span_deg: float = SCAN_SPAN_DEG,
    step_deg: float = SCAN_STEP_DEG,
) -> float:
    """How far (degrees of azimuth, within ``span_deg``) a mug's seen handle points must be turned about its body
    axis (``turned_about_body``) for its shape's SDF to be lowest at them: where its shape would put the handle,
    against where its heading does. ``sdf_at`` maps points (A, M, 3) of the mug's canonical frame to their SDF
    (A, M); the turns are every ``step_deg`` from ``-span_deg`` to ``span_deg``, judged by the mean |SDF| over
    the handle's points (the first of equal minima wins). 0: the shape agrees with the heading. The prior's handle
    is too blunt to set the heading this way (docs/experiments.md, "Body circles that the camera could see"), but
    where the two disagree by several degrees the heading is less often right ("Mugs whose shape disagrees with
    their handle read")."""
    n = int(round(span_deg / step_deg))
    turns = np.radians(step_deg * np.arange(-n, n + 1))
    g = np.abs(np.asarray(sdf_at(turned_about_body(handle.points, handle.centre, turns)), dtype=np.float64))
    return float(np.degrees(turns[int(np.argmin(g.mean(1)))]))
