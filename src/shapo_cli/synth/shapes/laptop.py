"""Procedural laptops: a thin keyboard base and a screen lid united along a hinge, opened 70-135 degrees.

Canonical facing: y up; the hinge runs along the x axis at the back (-z) edge of the base; the base lies in
the xz plane (keyboard on its top face, touchpad towards +z) and the screen rises from the -z side, its display
facing the user, who sits at +z. Width (x) is the largest extent.
"""

from __future__ import annotations

import numpy as np

from shapo_cli.mesh import ObjectMesh
from shapo_cli.synth.shapes import common as c

FACING = "hinge along x at the back (-z) of the base; base in the xz plane, screen rising at -z, user at +z"

_BODY = [(0.75, 0.76, 0.78), (0.55, 0.56, 0.58), (0.18, 0.18, 0.2), (0.08, 0.08, 0.09), (0.35, 0.36, 0.4)]


def _keyboard_colors(
    v: np.ndarray, W: float, D: float, tb: float, body: np.ndarray, rng: np.random.Generator
):
    """Colours of the base: body colour, a dark keyboard well with a key grid and a touchpad on the top."""
    col = np.repeat(body[None], len(v), 0)
    top = v[:, 1] > tb / 2 - 1e-6
    key_col = c.jitter_color(rng, (0.1, 0.1, 0.11), 0.03) if rng.random() < 0.75 else body * 0.85
    well_col = np.clip(key_col * 0.6 + body * 0.4, 0, 1) * 0.8
    kx, kz0, kz1 = W * rng.uniform(0.4, 0.46), -D * rng.uniform(0.42, 0.46), D * rng.uniform(-0.02, 0.08)
    cols, rows = int(rng.integers(13, 16)), int(rng.integers(5, 7))
    x, z = v[:, 0], v[:, 2]
    kb = top & (np.abs(x) < kx) & (z > kz0) & (z < kz1)
    col[kb] = well_col
    fx = (x + kx) / (2 * kx) * cols
    fz = (z - kz0) / (kz1 - kz0) * rows
    gap = 0.16
    key = kb & ((fx % 1.0) > gap) & ((fz % 1.0) > gap)
    col[key] = key_col
    # touchpad
    pw, p0, p1 = W * rng.uniform(0.12, 0.2), D * rng.uniform(0.13, 0.18), D * rng.uniform(0.38, 0.44)
    pad = top & (np.abs(x) < pw) & (z > p0) & (z < p1)
    col[pad] = np.clip(body * rng.uniform(0.85, 1.1), 0, 1)
    edge = pad & ((np.abs(x) > pw * 0.96) | (z < p0 + 0.006) | (z > p1 - 0.006))
    col[edge] = body * 0.6
    return np.clip(col, 0, 1)


def _screen_colors(
    v: np.ndarray, Ws: float, Hs: float, ts: float, body: np.ndarray, rng: np.random.Generator
):
    """Colours of the lid in its local frame (display face at +z): bezel, display (wallpaper or dark), logo."""
    col = np.repeat(body[None], len(v), 0)
    front = v[:, 2] > ts / 2 - 1e-6
    bezel_col = c.jitter_color(rng, (0.05, 0.05, 0.06), 0.02) if rng.random() < 0.8 else body
    col[front] = bezel_col
    m = rng.uniform(0.02, 0.05)
    disp = front & (np.abs(v[:, 0]) < Ws / 2 - m) & (v[:, 1] > -Hs / 2 + m * 1.6) & (v[:, 1] < Hs / 2 - m)
    kind = rng.choice(["off", "wallpaper", "gradient"])
    base = c.jitter_color(rng, (0.04, 0.05, 0.07), 0.02)
    if kind == "wallpaper":
        hue = c.random_saturated(rng, (0.4, 0.9), (0.3, 0.7))
        nz = c.fbm_noise(v[disp], 3.0, int(rng.integers(1 << 30)))
        col[disp] = np.clip(base + hue * nz[:, None] * 0.8, 0, 1)
    elif kind == "gradient":
        hue = c.random_saturated(rng, (0.3, 0.8), (0.2, 0.6))
        s = (v[disp, 1] + Hs / 2) / Hs
        col[disp] = np.clip(base + hue * s[:, None], 0, 1)
    else:
        col[disp] = base
    back = v[:, 2] < -ts / 2 + 1e-6
    if rng.random() < 0.6:  # a logo in the middle of the lid's back
        lr = Hs * rng.uniform(0.05, 0.09)
        logo = back & (v[:, 0] ** 2 + (v[:, 1] - Hs * 0.05) ** 2 < lr**2)
        col[logo] = np.clip(body * 1.3 + 0.1, 0, 1) if body.mean() < 0.5 else body * 0.7
    return np.clip(col, 0, 1)


def generate(seed: int) -> ObjectMesh:
    """One laptop instance (see module docstring for the frame)."""
    rng = c.object_rng("laptop", seed)
    W = 1.0
    D = W * rng.uniform(0.62, 0.76)
    tb = W * rng.uniform(0.018, 0.045)
    ts = W * rng.uniform(0.008, 0.02)
    Hs = D * rng.uniform(0.88, 1.0)
    Ws = W * rng.uniform(0.97, 1.0)
    alpha = np.deg2rad(rng.uniform(70.0, 135.0))
    body = c.jitter_color(rng, _BODY[rng.integers(len(_BODY))], 0.03)
    if rng.random() < 0.15:  # a coloured shell now and then
        body = c.random_saturated(rng, (0.2, 0.6), (0.3, 0.7))

    # base: a slightly wedge-shaped rounded slab lying on y = 0
    bv, bf = c.rounded_box((W, tb, D), min(tb * 0.45, 0.02), spacing=0.018, band_steps=2)
    bcol = _keyboard_colors(bv, W, D, tb, body, rng)
    wedge = rng.uniform(0.0, 0.35)
    s = (bv[:, 2] + D / 2) / D  # 0 at the back, 1 at the front
    bv = bv.copy()
    bv[:, 1] = (bv[:, 1] + tb / 2) * (1.0 - wedge * s)
    base = c.Part(bv, bf, bcol)

    # lid: local y runs up the screen, local +z is the display face; rotate about x by the hinge angle
    sv, sf = c.rounded_box((Ws, Hs, ts), min(ts * 0.45, 0.01), spacing=0.025, band_steps=2)
    scol = _screen_colors(sv, Ws, Hs, ts, body, rng)
    d = np.array([0.0, np.sin(alpha), np.cos(alpha)])  # up the screen
    n = np.array([0.0, -np.cos(alpha), np.sin(alpha)])  # display normal, towards the user at +z
    R = np.stack([np.array([1.0, 0.0, 0.0]), d, n], 1)
    hinge = np.array([0.0, tb * 0.75, -D / 2 + ts * 0.6])
    overlap = tb * 0.6
    t = hinge + (Hs / 2 - overlap) * d - (ts / 2) * n
    lid = c.Part(sv, sf, scol).transformed(R, t)

    # hinge barrel along x
    hr = tb * rng.uniform(0.45, 0.6)
    hl = W * rng.uniform(0.5, 0.85)
    prof = np.array([[0.0, -hl / 2], [hr, -hl / 2], [hr, hl / 2], [0.0, hl / 2]])
    prof = c.densify(c.fillet_polyline(prof, [0, hr * 0.4, hr * 0.4, 0], 3), hl / 12)
    rev = c.revolve(prof, 24)
    Ry_to_x = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # +y -> +x
    barrel = c.Part(rev.vertices, rev.faces, np.repeat((body * 0.7)[None], len(rev.vertices), 0))
    barrel = barrel.transformed(Ry_to_x, hinge - [0.0, tb * 0.2, 0.0])

    part = c.union([base, lid, barrel])
    return c.finish("laptop", seed, part, {"hinge_angle_deg": float(np.rad2deg(alpha))})
