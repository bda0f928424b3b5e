"""Procedural cans: drink cans (domed base, necked top, rolled rim, recessed lid) and squat ribbed food cans.

Canonical facing: rotationally symmetric about +y (base at -y, lid at +y); the geometry is exactly a surface of
revolution (64 segments), only the printed label breaks the symmetry.
"""

from __future__ import annotations

import numpy as np

from shapo_cli.mesh import ObjectMesh
from shapo_cli.synth.shapes import common as c

FACING = "symmetric about +y: base at -y, lid at +y (geometry exactly rotationally symmetric)"
SEGMENTS = 64


def _profile(rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    """Closed (r, y) profile (N, 2) from the domed base's pole to the recessed lid's pole, and parameters."""
    R = 1.0
    food = rng.random() < 0.35
    H = 2 * R * (rng.uniform(0.75, 1.4) if food else rng.uniform(1.3, 2.4))
    rim = R * rng.uniform(0.025, 0.045)
    lid_r = R * (rng.uniform(0.94, 0.98) if food else rng.uniform(0.78, 0.9))
    neck_h = H * (rng.uniform(0.0, 0.03) if food else rng.uniform(0.05, 0.12))
    base_r = R * (rng.uniform(0.94, 0.98) if food else rng.uniform(0.7, 0.85))
    base_h = H * (0.015 if food else rng.uniform(0.04, 0.09))
    lid_depth = R * rng.uniform(0.04, 0.09)
    dome = R * (rng.uniform(0.02, 0.05) if food else rng.uniform(0.08, 0.2))
    ribs = int(rng.integers(3, 9)) if food and rng.random() < 0.8 else 0
    rib_amp = R * rng.uniform(0.008, 0.02)
    top_body = H - neck_h - 2 * rim

    # base: the domed underside (pole inside), the standing ring, the bottom taper
    ring_in = base_r - 0.06 * R
    rr = ring_in * np.linspace(0.0, 1.0, 9)[:-1]
    pts = [np.stack([rr, dome - (dome - 0.03 * R) * (rr / ring_in) ** 2], 1)]
    pts.append(c.arc(base_r - 0.03 * R, 0.03 * R, 0.03 * R, np.pi, 2 * np.pi, 6)[1:])
    pts.append(np.array([[R, base_h]]))
    # straight (or ribbed) body
    y = np.linspace(base_h, top_body, 60)[1:]
    r = np.full_like(y, R)
    if ribs:
        s = (y - base_h) / (top_body - base_h)
        r = R - rib_amp * np.clip(np.sin(np.pi * s * (2 * ribs + 1)), 0, None) ** 2 * (s > 0.08) * (s < 0.92)
    pts.append(np.stack([r, y], 1))
    # neck taper into the rolled rim, then down into the recessed lid
    if neck_h > 0:
        s = np.linspace(0, 1, 10)[1:]
        pts.append(
            np.stack(
                [lid_r + rim + (R - lid_r - rim) * 0.5 * (1 + np.cos(np.pi * s)), top_body + neck_h * s], 1
            )
        )
    rim_c = (lid_r + rim * 0.2, H - rim)
    pts.append(c.arc(rim_c[0], rim_c[1], rim, -0.3, np.pi, 8))
    pts.append(np.array([[lid_r - rim * 0.8, H - lid_depth], [0.0, H - lid_depth]]))
    prof = np.concatenate(pts)
    prof = c.densify(prof, (H + 2 * R) / 100)
    prof = c.smooth_profile(prof, 1)
    meta = {
        "food": bool(food),
        "height": H,
        "label": (base_h, top_body),
        "lid_r": lid_r,
        "lid_depth": lid_depth,
    }
    return prof, meta


def generate(seed: int) -> ObjectMesh:
    """One can instance (see module docstring for the frame)."""
    rng = c.object_rng("can", seed)
    prof, meta = _profile(rng)
    rev = c.revolve(prof, SEGMENTS)
    v = rev.vertices
    y = v[:, 1]
    r = np.hypot(v[:, 0], v[:, 2])
    u = rev.theta / (2 * np.pi)
    metal = c.jitter_color(
        rng, [(0.78, 0.78, 0.8), (0.7, 0.68, 0.62), (0.6, 0.62, 0.66)][rng.integers(3)], 0.03
    )
    col = np.repeat(metal[None], len(v), 0)
    lo, hi = meta["label"]
    body = (y > lo) & (y < hi) & (r > 0.97)
    base_col = c.random_saturated(rng, (0.5, 1.0), (0.3, 0.95))
    if rng.random() < 0.15:
        base_col = c.jitter_color(rng, (0.95, 0.95, 0.95))
    pattern = rng.choice(["label", "label", "two_tone", "stripes", "solid", "noise"])
    vv = (y[body] - lo) / (hi - lo)
    if pattern == "label":
        ink = c.contrasting(rng, base_col)
        aspect = 2 * np.pi / (hi - lo)
        col[body] = c.label_print(u[body], vv, rng, ink, base_col, aspect=aspect)
    elif pattern == "two_tone":
        split = rng.uniform(0.3, 0.7)
        other = c.random_saturated(rng)
        col[body] = np.where((vv > split)[:, None], other, base_col)
    elif pattern == "stripes":
        n = int(rng.integers(2, 7))
        other = c.random_saturated(rng)
        slant = rng.uniform(-0.5, 0.5)
        on = (np.floor((vv + slant * u[body]) * n * 2) % 2) == 1
        col[body] = np.where(on[:, None], other, base_col)
    elif pattern == "noise":
        nz = c.fbm_noise(v[body], 3.0, int(rng.integers(1 << 30)))
        col[body] = base_col * (0.7 + 0.6 * nz)[:, None]
    else:
        col[body] = base_col
    lid = (y > meta["height"] - meta["lid_depth"] - 1e-6) & (r < meta["lid_r"] * 0.9)
    x, z = v[lid, 0] / meta["lid_r"], v[lid, 2] / meta["lid_r"]
    lid_col = col[lid]
    if meta["food"]:  # concentric stiffening rings
        rr = np.hypot(x, z)
        lid_col[(np.floor(rr * 7) % 2 == 1) & (rr > 0.3)] *= 0.85
    else:  # the opening's score line, the tab and its rivet, painted on the flat lid
        ang = rng.uniform(0, 2 * np.pi)
        xa, za = x * np.cos(ang) + z * np.sin(ang), -x * np.sin(ang) + z * np.cos(ang)
        opening = ((xa - 0.45) / 0.32) ** 2 + (za / 0.26) ** 2 < 1.0
        tab = ((xa - 0.12) / 0.42) ** 2 + (za / 0.2) ** 2 < 1.0
        hole = ((xa - 0.3) / 0.12) ** 2 + (za / 0.09) ** 2 < 1.0
        lid_col[opening] *= 0.8
        lid_col[tab & ~hole] = np.clip(metal * 1.1, 0, 1) if rng.random() < 0.7 else c.random_saturated(rng)
        lid_col[xa**2 + za**2 < 0.06**2] *= 0.6
    col[lid] = lid_col
    part = c.Part(v, rev.faces, np.clip(col, 0, 1))
    return c.finish("can", seed, part, {"food": meta["food"], "pattern": str(pattern)})
