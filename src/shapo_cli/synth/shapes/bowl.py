"""Procedural bowls: wide, shallow open vessels of revolution with real wall thickness, a foot ring and a floor.

Canonical facing: rotationally symmetric about +y (foot at -y, opening at +y); the geometry is exactly a
surface of revolution (64 segments).
"""

from __future__ import annotations

import numpy as np

from shapo_cli.mesh import ObjectMesh
from shapo_cli.synth.shapes import common as c

FACING = "symmetric about +y: foot at -y, opening at +y (geometry exactly rotationally symmetric)"
SEGMENTS = 64

_CERAMIC = [(0.93, 0.92, 0.88), (0.85, 0.82, 0.75), (0.25, 0.35, 0.55), (0.6, 0.2, 0.15), (0.3, 0.45, 0.35)]


def _profile(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, dict]:
    """Profile (N, 2) of (r, y) and a region label per point (0 outside, 1 lip, 2 inside)."""
    R = 1.0
    H = 2 * R * rng.uniform(0.3, 0.55)
    t = R * rng.uniform(0.035, 0.08)  # ceramic walls: 3-6 mm on a 75 mm radius
    foot_r = R * rng.uniform(0.3, 0.55)
    foot_h = R * rng.uniform(0.015, 0.07)
    base_r = foot_r * rng.uniform(1.0, 1.25)
    k = rng.uniform(1.6, 4.0)  # wall curvature: large = flat floor and steep wall
    flare = rng.uniform(0.0, 0.08)  # outward flare of the rim
    floor_t = t * rng.uniform(1.0, 1.8)

    s = np.linspace(0.0, 1.0, 40)
    g = (1.0 - (1.0 - s) ** k) * (1 - flare) + flare * s**3
    outer = np.stack([base_r + (R - base_r) * g, foot_h + (H - foot_h) * s], 1)
    inner = c.offset_curve(outer, t)
    y_floor = foot_h + floor_t
    inner = c.clip_curve_below(inner, y_floor)
    inner = inner[inner[:, 1] <= H]
    inner = np.concatenate([inner, [[outer[-1, 0] - t, H]]])  # the rim is level: inner top at height H
    # foot ring: a small recess in the middle of the underside
    recess = foot_h * rng.uniform(0.3, 0.7)
    fw = min(foot_r * 0.25, R * rng.uniform(0.04, 0.1))
    bottom = np.array([[0.0, recess], [foot_r - fw, recess], [foot_r - fw * 0.6, 0.0], [foot_r, 0.0]])
    bottom = c.fillet_polyline(np.concatenate([bottom, outer[:1]]), [0, 0, recess * 0.5, fw * 0.3, 0], 3)[:-1]
    lip_c = (outer[-1, 0] + inner[-1, 0]) / 2
    lip_r = (outer[-1, 0] - inner[-1, 0]) / 2
    lip = c.arc(lip_c, H, lip_r, 0.0, np.pi, 8)[1:-1]
    floor = np.array([[0.0, y_floor]])
    pieces = [bottom, outer, lip, inner[::-1], floor]
    labels = [np.zeros(len(bottom)), np.zeros(len(outer)), np.ones(len(lip)), np.full(len(inner), 2.0), [2.0]]
    prof = np.concatenate(pieces)
    lab = np.concatenate(labels)
    dense, lab = c.densify_labeled(prof, lab, (H + R) / 55)
    dense = c.smooth_profile(dense, 1)
    return dense, lab, {"height": H, "rim": R, "foot": foot_h}


def generate(seed: int) -> ObjectMesh:
    """One bowl instance (see module docstring for the frame)."""
    rng = c.object_rng("bowl", seed)
    prof, lab, meta = _profile(rng)
    rev = c.revolve(prof, SEGMENTS)
    v = rev.vertices
    region = lab[rev.profile_index]  # per-vertex label: the revolve records each vertex's profile point
    y = v[:, 1]
    H = meta["height"]
    u = rev.theta / (2 * np.pi)
    base = c.jitter_color(rng, _CERAMIC[rng.integers(len(_CERAMIC))], 0.05)
    if rng.random() < 0.4:
        base = c.random_saturated(rng, (0.3, 0.8), (0.3, 0.9))
    col = np.repeat(base[None], len(v), 0)
    pattern = rng.choice(["solid", "two_tone", "rim_stripes", "radial", "noise", "dots"])
    other = c.random_saturated(rng, (0.3, 0.9), (0.2, 0.9))
    outside = region == 0
    if pattern == "two_tone":
        inside_col = c.jitter_color(rng, (0.94, 0.93, 0.9)) if rng.random() < 0.6 else other
        col[region == 2] = inside_col
    elif pattern == "rim_stripes":
        n = int(rng.integers(1, 4))
        w = rng.uniform(0.03, 0.08)
        yy = (H - y) / H
        on = np.zeros(len(v), bool)
        for i in range(n):
            on |= np.abs(yy - (0.06 + i * 2.2 * w)) < w / 2
        col[on] = other
    elif pattern == "radial":
        n = int(rng.integers(6, 20))
        on = (np.floor(u * n * 2) % 2 == 1) & outside & (y > meta["foot"] * 2)
        col[on] = col[on] * 0.4 + other * 0.6
    elif pattern == "dots":
        n = int(rng.integers(8, 16))
        rows = int(rng.integers(1, 3))
        for j in range(rows):
            yc = H * (0.45 + 0.25 * j)
            arc = ((u * n) % 1.0 - 0.5) / n * 2 * np.pi * np.hypot(v[:, 0], v[:, 2])
            dot = arc**2 + (y - yc) ** 2 < (H * rng.uniform(0.06, 0.12)) ** 2
            col[dot & outside] = other
    elif pattern == "noise":
        nz = c.fbm_noise(v, 4.0, int(rng.integers(1 << 30)))
        col = col * (0.8 + 0.4 * nz)[:, None]
        speck = c.value_noise(v, 30.0, int(rng.integers(1 << 30))) > 0.9  # glaze speckles
        col[speck] *= 0.75
    part = c.Part(v, rev.faces, np.clip(col, 0, 1))
    return c.finish("bowl", seed, part, {"pattern": str(pattern)})
