"""Procedural laptops: a thin base with key caps and a touchpad, and a screen lid on a hinge, opened 70-135 deg.

Canonical facing: y up; the hinge runs along the x axis at the back (-z) edge of the base; the base lies in
the xz plane (keyboard on its top face, touchpad towards +z) and the screen rises from the -z side, its display
facing the user, who sits at +z. Opened wide, the lid leaning back can make the z extent exceed the width.
Keys, touchpad and display are thin plates united with the shells, so their outlines are crisp in the vertex
colours without a dense grid everywhere.
"""

from __future__ import annotations

import numpy as np

from shapo_cli.mesh import ObjectMesh
from shapo_cli.synth.shapes import common as c

FACING = "hinge along x at the back (-z) of the base; base in the xz plane, screen rising at -z, user at +z"

_BODY = [(0.75, 0.76, 0.78), (0.55, 0.56, 0.58), (0.18, 0.18, 0.2), (0.08, 0.08, 0.09), (0.35, 0.36, 0.4)]


def _plate(size, centre, color) -> c.Part:
    """A minimal box part of one colour."""
    v, f = c.box(size, centre)
    return c.Part(v, f, np.repeat(np.clip(color, 0, 1)[None], len(v), 0))


def _keyboard(rng: np.random.Generator, W: float, D: float, tb: float, body: np.ndarray) -> list[c.Part]:
    """Key caps on a dark well, and a touchpad plate, all sitting on the base top (y = tb)."""
    key_col = c.jitter_color(rng, (0.1, 0.1, 0.11), 0.03, tint=0.005) if rng.random() < 0.75 else body * 0.9
    well_col = np.clip(key_col * 0.5 + body * 0.5, 0, 1) * 0.7
    kx = W * rng.uniform(0.4, 0.46)
    kz0, kz1 = -D * rng.uniform(0.4, 0.44), D * rng.uniform(-0.02, 0.06)
    cols, rows = int(rng.integers(13, 16)), int(rng.integers(5, 7))
    well = _plate((2 * kx + 0.012, 0.004, kz1 - kz0 + 0.012), (0.0, tb - 0.0015, (kz0 + kz1) / 2), well_col)
    keys = []
    px, pz = 2 * kx / cols, (kz1 - kz0) / rows
    gap = min(px, pz) * rng.uniform(0.12, 0.22)
    key_h = rng.uniform(0.001, 0.003)
    for r in range(rows):
        z = kz0 + (r + 0.5) * pz
        if r == rows - 1:  # the space-bar row: modifiers, one long space bar, arrows
            widths = [1.2, 1.0, 1.0, 5.5, 1.0, 1.0, 1.0, 1.0]
        else:
            widths = [1.0] * cols
        scale = 2 * kx / sum(widths)
        x = -kx
        for w in widths:
            kw = w * scale
            size = (kw - gap, 0.0035 + key_h, pz - gap)
            keys.append(_plate(size, (x + kw / 2, tb - 0.00125 + key_h / 2, z), key_col))
            x += kw
    pw = W * rng.uniform(0.12, 0.2)
    p0, p1 = D * rng.uniform(0.13, 0.18), D * rng.uniform(0.38, 0.44)
    pad_col = np.clip(body * rng.uniform(0.8, 0.95), 0, 1)
    pad = _plate((2 * pw, 0.0035, p1 - p0), (0.0, tb - 0.0015, (p0 + p1) / 2), pad_col)
    return [well, c.concat(keys), pad]


def _display(rng: np.random.Generator, Ws: float, Hs: float, ts: float, body: np.ndarray) -> list[c.Part]:
    """The lid in its local frame (display face at +z): the shell with bezel colour and a display plate."""
    front_col = c.jitter_color(rng, (0.05, 0.05, 0.06), 0.02, tint=0.004) if rng.random() < 0.8 else body
    sv, sf = c.rounded_box((Ws, Hs, ts), min(ts * 0.45, 0.01), spacing=0.05, band_steps=2)
    col = np.repeat(body[None], len(sv), 0)
    col[sv[:, 2] > ts / 2 - 1e-6] = front_col
    parts = [c.Part(sv, sf, np.clip(col, 0, 1))]
    m = rng.uniform(0.015, 0.045)
    dw, dh = Ws - 2 * m, Hs - m * 2.6
    dv, df = c.rounded_box((dw, dh, 0.003), 0.0, spacing=0.04, band_steps=1)
    dv = dv + [0.0, -Hs / 2 + m * 1.6 + dh / 2, ts / 2]
    kind = rng.choice(["off", "wallpaper", "gradient"])
    base = c.jitter_color(rng, (0.04, 0.05, 0.07), 0.02, tint=0.01)
    if kind == "wallpaper":
        hue = c.random_saturated(rng, (0.4, 0.9), (0.3, 0.7))
        nz = c.fbm_noise(dv, 3.0, int(rng.integers(1 << 30)))
        dcol = base + hue * nz[:, None] * 0.8
    elif kind == "gradient":
        hue = c.random_saturated(rng, (0.3, 0.8), (0.2, 0.6))
        s = (dv[:, 1] + Hs / 2) / Hs
        dcol = base + hue * s[:, None]
    else:
        dcol = np.repeat(base[None], len(dv), 0)
    parts.append(c.Part(dv, df, np.clip(dcol, 0, 1)))
    if rng.random() < 0.6:  # a logo plate on the back of the lid
        lr = Hs * rng.uniform(0.05, 0.09)
        logo_col = np.clip(body * 1.3 + 0.1, 0, 1) if body.mean() < 0.5 else body * 0.7
        prof = np.array([[0.0, 0.0], [lr, 0.0], [lr, 0.002], [0.0, 0.002]])
        rev = c.revolve(prof, 24)
        lv = rev.vertices @ np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]]).T  # +y -> -z
        lv = lv + [0.0, Hs * 0.05, -ts / 2 + 0.001]
        parts.append(c.Part(lv, rev.faces, np.repeat(logo_col[None], len(lv), 0)))
    return parts


def generate(seed: int) -> ObjectMesh:
    """One laptop instance (see module docstring for the frame)."""
    rng = c.object_rng("laptop", seed)
    W = 1.0
    D = W * rng.uniform(0.62, 0.76)
    tb = W * rng.uniform(0.03, 0.06)  # real bases are 13-23 mm on a 330 mm wide machine
    ts = W * rng.uniform(0.012, 0.022)
    Hs = D * rng.uniform(0.88, 1.0)
    Ws = W * rng.uniform(0.97, 1.0)
    alpha = np.deg2rad(rng.uniform(70.0, 135.0))
    body = c.jitter_color(rng, _BODY[rng.integers(len(_BODY))], 0.04, tint=0.006)
    if rng.random() < 0.15:  # a coloured shell now and then
        body = c.random_saturated(rng, (0.15, 0.45), (0.3, 0.75))

    # base: a rounded slab lying on y = 0 with keys and touchpad on top, then an optional wedge taper
    bv, bf = c.rounded_box((W, tb, D), min(tb * 0.45, 0.02), spacing=0.05, band_steps=2)
    base_parts = [c.Part(bv + [0.0, tb / 2, 0.0], bf, np.repeat(body[None], len(bv), 0))]
    base_parts += _keyboard(rng, W, D, tb, body)
    wedge = rng.uniform(0.0, 0.3)
    for p in base_parts:
        s = (p.vertices[:, 2] + D / 2) / D  # 0 at the back, 1 at the front
        p.vertices = p.vertices * np.stack([np.ones_like(s), 1.0 - wedge * s, np.ones_like(s)], 1)

    # lid: local y runs up the screen, local +z is the display face; rotate about x by the hinge angle
    d = np.array([0.0, np.sin(alpha), np.cos(alpha)])  # up the screen
    n = np.array([0.0, -np.cos(alpha), np.sin(alpha)])  # display normal, towards the user at +z
    R = np.stack([np.array([1.0, 0.0, 0.0]), d, n], 1)
    hinge = np.array([0.0, tb * 0.75, -D / 2 + ts * 0.6])
    overlap = tb * 0.6
    t = hinge + (Hs / 2 - overlap) * d - (ts / 2) * n
    lid_parts = [p.transformed(R, t) for p in _display(rng, Ws, Hs, ts, body)]

    # hinge barrel along x
    hr = tb * rng.uniform(0.45, 0.6)
    hl = W * rng.uniform(0.5, 0.85)
    prof = np.array([[0.0, -hl / 2], [hr, -hl / 2], [hr, hl / 2], [0.0, hl / 2]])
    prof = c.densify(c.fillet_polyline(prof, [0, hr * 0.4, hr * 0.4, 0], 3), hl / 12)
    rev = c.revolve(prof, 24)
    Ry_to_x = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # +y -> +x
    barrel = c.Part(rev.vertices, rev.faces, np.repeat((body * 0.7)[None], len(rev.vertices), 0))
    barrel = barrel.transformed(Ry_to_x, hinge - [0.0, tb * 0.2, 0.0])

    part = c.union([*base_parts, *lid_parts, barrel])
    return c.finish("laptop", seed, part, {"hinge_angle_deg": float(np.rad2deg(alpha))})
