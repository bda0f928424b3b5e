"""Wide-library bowls at the sizes of ``ranges.BOWLS``, from ramekins (straight, often fluted walls) to
salad bowls, with round or flared walls, in glazed or matte ceramic, glass, steel, wood or melamine.

Canonical facing as the classic bowls: symmetric about +y (fluted ramekins to within their flutes), foot at
-y, opening at +y. Units while building: the rim radius is 1.
"""

from __future__ import annotations

import numpy as np

from shapo_cli.mesh import ObjectMesh
from shapo_cli.synth.shapes import common as c
from shapo_cli.synth.shapes.wide import common as w
from shapo_cli.synth.shapes.wide import ranges as r

SEGMENTS = 80
_CERAMIC = [(0.94, 0.93, 0.9), (0.85, 0.82, 0.75), (0.25, 0.35, 0.55), (0.6, 0.2, 0.15), (0.3, 0.45, 0.35),
            (0.12, 0.12, 0.13)]  # fmt: skip
#: Bowl materials and their shares: glazed ceramic, matte stoneware, glass, stainless steel, wood, melamine.
_MATERIALS = (("glazed", 0.45), ("stoneware", 0.2), ("glass", 0.1), ("steel", 0.1), ("wood", 0.07),
              ("melamine", 0.08))  # fmt: skip


def _profile(rng: np.random.Generator, d: float, h: float, walls: str, wall_mm: float):
    """Profile (N, 2) of (r, y) in rim radii, region labels (0 outside, 1 lip, 2 inside) and parameters."""
    mm = 2.0 / d
    H = h * mm
    t = wall_mm * mm
    if walls == "straight":
        base_r, k, foot_r = float(rng.uniform(0.86, 0.95)), float(rng.uniform(5.0, 9.0)), 0.0
    elif walls == "round":
        base_r, k, foot_r = (
            float(rng.uniform(0.4, 0.55)),
            float(rng.uniform(1.7, 2.6)),
            float(rng.uniform(0.3, 0.45)),
        )
    else:
        base_r, k, foot_r = (
            float(rng.uniform(0.3, 0.5)),
            float(rng.uniform(1.0, 1.5)),
            float(rng.uniform(0.25, 0.4)),
        )
    foot_h = float(rng.uniform(3.0, 8.0)) * mm if foot_r > 0 else float(rng.uniform(0.5, 1.5)) * mm
    flare = float(rng.uniform(0.0, 0.06))
    floor_t = t * float(rng.uniform(1.0, 1.6))
    s = np.linspace(0.0, 1.0, 36)
    g = (1.0 - (1.0 - s) ** k) * (1 - flare) + flare * s**3
    outer = np.stack([base_r + (1.0 - base_r) * g, foot_h + (H - foot_h) * s], 1)
    inner = c.offset_curve(outer, t)
    y_floor = foot_h + floor_t
    inner = c.clip_curve_below(inner, y_floor)
    inner = inner[inner[:, 1] <= H]
    inner = np.concatenate([inner, [[outer[-1, 0] - t, H]]])
    if foot_r > 0:  # a foot ring with a recess inside it
        recess = foot_h * float(rng.uniform(0.3, 0.7))
        fw = min(foot_r * 0.25, float(rng.uniform(0.04, 0.08)))
        bottom = np.array([[0.0, recess], [foot_r - fw, recess], [foot_r - fw * 0.6, 0.0], [foot_r, 0.0]])
        bottom = c.fillet_polyline(np.concatenate([bottom, outer[:1]]), [0, 0, recess * 0.5, fw * 0.3, 0], 3)[
            :-1
        ]
    else:  # a flat base with a rounded heel
        bottom = np.array([[0.0, 0.0], [base_r - 0.04, 0.0]])
    lip_c = (outer[-1, 0] + inner[-1, 0]) / 2
    lip_r = (outer[-1, 0] - inner[-1, 0]) / 2
    lip = c.arc(lip_c, H, lip_r, 0.0, np.pi, 8)[1:-1]
    pieces = [bottom, outer, lip, inner[::-1], np.array([[0.0, y_floor]])]
    labels = [np.zeros(len(bottom)), np.zeros(len(outer)), np.ones(len(lip)), np.full(len(inner), 2.0), [2.0]]
    dense, lab = c.densify_labeled(np.concatenate(pieces), np.concatenate(labels), (H + 1) / 40)
    return c.smooth_profile(dense, 1), lab, {"height": H, "mm": mm, "foot": foot_h}


def generate(seed: int) -> ObjectMesh:
    """One wide-library bowl (see the module docstring)."""
    rng = w.wide_rng("bowl", seed)
    fmt, (d, h, walls) = w.pick(rng, r.BOWLS)
    d, h = w.jitter(rng, d), w.jitter(rng, h, 0.08)
    prof, lab, meta = _profile(rng, d, h, walls, float(rng.uniform(*r.BOWL_WALL_MM)))
    rev = c.revolve(prof, SEGMENTS)
    v = rev.vertices
    region = lab[rev.profile_index]
    outside = region == 0
    y = v[:, 1]
    H = meta["height"]
    u = rev.theta / (2 * np.pi)
    if walls == "straight" and rng.random() < 0.6:  # fluted ramekin: ribs around the outside wall
        flutes = int(rng.integers(18, 33))
        depth = float(rng.uniform(0.8, 1.6)) * meta["mm"]
        ramp = np.clip((y - meta["foot"]) / (0.1 * H), 0, 1) * np.clip((H - y) / (0.08 * H), 0, 1)
        rad = np.hypot(v[:, 0], v[:, 2])
        scale = 1.0 - outside * ramp * depth * (0.5 + 0.5 * np.cos(2 * np.pi * u * flutes)) / np.maximum(
            rad, 1e-9
        )
        v = v * np.stack([scale, np.ones_like(scale), scale], 1)
    names, shares = zip(*_MATERIALS)
    kind = names[int(rng.choice(len(names), p=np.array(shares) / sum(shares)))]
    if kind in ("glazed", "stoneware"):
        base = c.jitter_color(rng, _CERAMIC[int(rng.integers(len(_CERAMIC)))], 0.05)
        if rng.random() < 0.35:
            base = c.random_saturated(rng, (0.3, 0.8), (0.3, 0.9))
        mat = w.material(rng, "glossy" if kind == "glazed" else "matte")
    elif kind == "glass":
        base = c.jitter_color(rng, (0.82, 0.86, 0.85), 0.03)
        mat = w.material(rng, "transparent")
    elif kind == "steel":
        base = c.jitter_color(rng, (0.75, 0.76, 0.78), 0.03)
        mat = w.material(rng, "metallic")
    elif kind == "wood":
        base = c.jitter_color(rng, (0.55, 0.36, 0.2), 0.06)
        mat = w.material(rng, "satin")
    else:
        base = c.random_saturated(rng, (0.4, 0.9), (0.5, 0.95))
        mat = w.material(rng, "satin")
    col = np.repeat(base[None], len(v), 0)
    if kind == "wood":  # grain rings along the turning axis
        grain = 0.5 + 0.5 * np.sin(
            y / H * float(rng.uniform(20, 45)) + 3 * c.fbm_noise(v, 3.0, int(rng.integers(1 << 30)))
        )
        col *= (0.8 + 0.25 * grain)[:, None]
    elif kind in ("glazed", "stoneware", "melamine"):
        pattern = rng.choice(["plain", "two_tone", "rim_band", "print", "speckle"])
        if pattern == "two_tone":
            col[region == 2] = (
                c.jitter_color(rng, (0.95, 0.94, 0.9)) if rng.random() < 0.6 else c.random_saturated(rng)
            )
        elif pattern == "rim_band":
            width = float(rng.uniform(0.04, 0.12))
            col[np.abs((H - y) / H - width) < width / 2] = c.random_saturated(rng, (0.4, 0.9), (0.2, 0.8))
        elif pattern == "print":  # a decal band around the outside (melamine and souvenir bowls)
            lo, hi = H * float(rng.uniform(0.3, 0.45)), H * float(rng.uniform(0.75, 0.92))
            band = outside & (y > lo) & (y < hi)
            col[band] = w.label_colors(rng, u[band], (y[band] - lo) / (hi - lo), 2 * np.pi / (hi - lo))
        elif pattern == "speckle":
            speck = c.value_noise(v, 30.0, int(rng.integers(1 << 30))) > 0.88
            col[speck] *= 0.7
    part = c.Part(v, rev.faces, np.clip(col, 0, 1))
    info = {"format": fmt, "walls": walls, "surface": kind, "diameter_mm": d, "height_mm": h,
            "h_over_d": h / d}  # fmt: skip
    return w.finish("bowl", seed, part, info, meta["mm"] ** -1 / 1000.0, mat)
