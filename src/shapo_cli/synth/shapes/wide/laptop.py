"""Wide-library laptops at the spec-sheet sizes of ``ranges.LAPTOPS`` (11.6 in to 17.3 in), lids opened at
the angles of ``ranges.LID_ANGLE_MODES`` (half-open to flat), bezels from thin to thick, and a display that is
off, a gradient or a photograph.

Canonical facing as the classic laptops: y up, hinge along x at the back (-z) of the base, screen rising at
-z, user at +z. Units while building: the width is 1. The classic keyboard builder is reused.
"""

from __future__ import annotations

import numpy as np

from shapo_cli.mesh import ObjectMesh, sample_texture
from shapo_cli.synth import textures
from shapo_cli.synth.shapes import common as c
from shapo_cli.synth.shapes.laptop import _BODY, _keyboard
from shapo_cli.synth.shapes.wide import common as w
from shapo_cli.synth.shapes.wide import ranges as r


def _lid_angle(rng: np.random.Generator) -> float:
    """Degrees between base and screen, drawn from ``ranges.LID_ANGLE_MODES``."""
    p = np.array([m[0] for m in r.LID_ANGLE_MODES])
    _, lo, hi = r.LID_ANGLE_MODES[int(rng.choice(len(p), p=p / p.sum()))]
    return float(rng.uniform(lo, hi))


def _lid(rng: np.random.Generator, Ws: float, Hs: float, ts: float, bezel: float, body: np.ndarray):
    """The lid in its local frame (display face at +z): shell, bezel colour and a display plate."""
    front = c.jitter_color(rng, (0.05, 0.05, 0.06), 0.02, tint=0.004) if rng.random() < 0.8 else body
    sv, sf = c.rounded_box((Ws, Hs, ts), min(ts * 0.45, 0.01), spacing=0.05, band_steps=2)
    col = np.repeat(body[None], len(sv), 0)
    col[sv[:, 2] > ts / 2 - 1e-6] = front
    parts = [c.Part(sv, sf, np.clip(col, 0, 1))]
    dw, dh = Ws - 2 * bezel, Hs - bezel * 2.4
    dv, df = c.rounded_box((dw, dh, 0.003), 0.0, spacing=0.02, band_steps=1)
    dv = dv + [0.0, -Hs / 2 + bezel * 1.5 + dh / 2, ts / 2]
    kind = str(rng.choice(["off", "photo", "photo", "gradient"]))
    base = c.jitter_color(rng, (0.04, 0.05, 0.07), 0.02, tint=0.01)
    uv = np.stack([(dv[:, 0] + dw / 2) / dw, (dv[:, 1] + Hs / 2 - bezel * 1.5) / dh], 1)
    if kind == "photo":  # a wallpaper: a photograph filling the screen
        img = textures.photo_crop(rng, dw / dh, 160)
        dcol = sample_texture(img, np.clip(uv, 0.0, 0.999)).astype(np.float64) * float(rng.uniform(0.7, 1.0))
    elif kind == "gradient":
        hue = c.random_saturated(rng, (0.3, 0.8), (0.2, 0.6))
        dcol = base + hue * np.clip(uv[:, 1:2], 0, 1)
    else:
        dcol = np.repeat(base[None], len(dv), 0)
    parts.append(c.Part(dv, df, np.clip(dcol, 0, 1)))
    return parts, kind


def generate(seed: int) -> ObjectMesh:
    """One wide-library laptop (see the module docstring)."""
    rng = w.wide_rng("laptop", seed)
    fmt, (Wmm, Dmm, Tmm) = w.pick(rng, r.LAPTOPS)
    Wmm, Dmm, Tmm = w.jitter(rng, Wmm, 0.02), w.jitter(rng, Dmm, 0.02), w.jitter(rng, Tmm, 0.08)
    mm = 1.0 / Wmm
    D = Dmm * mm
    lid_share = float(rng.uniform(*r.LID_SHARE))
    ts = Tmm * lid_share * mm
    tb = Tmm * (1.0 - lid_share) * mm
    Hs = D * float(rng.uniform(0.94, 1.0))
    Ws = float(rng.uniform(0.98, 1.0))
    angle = _lid_angle(rng)
    alpha = np.deg2rad(angle)
    body = c.jitter_color(rng, _BODY[int(rng.integers(len(_BODY)))], 0.04, tint=0.006)
    if rng.random() < 0.15:
        body = c.random_saturated(rng, (0.15, 0.45), (0.3, 0.75))
    metal = bool(np.mean(body) > 0.45 and rng.random() < 0.7)  # aluminium unibodies are the light ones
    bv, bf = c.rounded_box((1.0, tb, D), min(tb * 0.45, 0.02), spacing=0.05, band_steps=2)
    base_parts = [c.Part(bv + [0.0, tb / 2, 0.0], bf, np.repeat(body[None], len(bv), 0))]
    base_parts += _keyboard(rng, 1.0, D, tb, body)
    wedge = float(rng.uniform(0.0, 0.35))
    for p in base_parts:
        s = (p.vertices[:, 2] + D / 2) / D
        p.vertices = p.vertices * np.stack([np.ones_like(s), 1.0 - wedge * s, np.ones_like(s)], 1)
    d = np.array([0.0, np.sin(alpha), np.cos(alpha)])
    n = np.array([0.0, -np.cos(alpha), np.sin(alpha)])
    R = np.stack([np.array([1.0, 0.0, 0.0]), d, n], 1)
    hinge = np.array([0.0, tb * 0.75, -D / 2 + ts * 0.6])
    t = hinge + (Hs / 2 - tb * 0.6) * d - (ts / 2) * n
    lid_parts, screen = _lid(rng, Ws, Hs, ts, float(rng.uniform(*r.BEZEL_MM)) * mm, body)
    lid_parts = [p.transformed(R, t) for p in lid_parts]
    hr = tb * float(rng.uniform(0.45, 0.6))
    hl = float(rng.uniform(0.5, 0.85))
    prof = np.array([[0.0, -hl / 2], [hr, -hl / 2], [hr, hl / 2], [0.0, hl / 2]])
    prof = c.densify(c.fillet_polyline(prof, [0, hr * 0.4, hr * 0.4, 0], 3), hl / 12)
    rev = c.revolve(prof, 24)
    Ry_to_x = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    barrel = c.Part(rev.vertices, rev.faces, np.repeat((body * 0.7)[None], len(rev.vertices), 0))
    barrel = barrel.transformed(Ry_to_x, hinge - [0.0, tb * 0.2, 0.0])
    part = c.union([*base_parts, *lid_parts, barrel])
    info = {"format": fmt, "hinge_angle_deg": angle, "width_mm": Wmm, "depth_mm": Dmm, "thickness_mm": Tmm,
            "screen": screen}  # fmt: skip
    mat = w.material(rng, "metallic" if metal else ("satin" if rng.random() < 0.5 else "matte"))
    return w.finish("laptop", seed, part, info, Wmm / 1000.0, mat)
