"""Wide-library bottles at the sizes of ``ranges.BOTTLES``: wine (with punt, lip and capsule), beer (crown),
PET water (grip rings, screw cap), sauces (squat bodies, wide caps) and oil, in glass or plastic, with
photographic front or wrap-around labels.

Canonical facing as the classic bottles: symmetric about +y, base at -y, neck and cap at +y. Units while
building: the body radius is 1.
"""

from __future__ import annotations

import numpy as np

from shapo_cli.mesh import ObjectMesh
from shapo_cli.synth.shapes import common as c
from shapo_cli.synth.shapes.wide import common as w
from shapo_cli.synth.shapes.wide import ranges as r

SEGMENTS = 80

#: Per style: body (cylindrical part) and shoulder as shares of the height, shoulder roundness (1 round,
#: 0 S-shaped), cap height (mm) and the share of glass bottles.
_STYLE = {
    "wine": ((0.45, 0.62), (0.1, 0.3), (0.2, 0.9), (0.0, 0.0), 1.0),
    "beer": ((0.45, 0.6), (0.1, 0.22), (0.4, 1.0), (6.0, 7.0), 1.0),
    "water": ((0.55, 0.72), (0.12, 0.25), (0.6, 1.0), (11.0, 14.0), 0.0),
    "sauce": ((0.5, 0.72), (0.08, 0.2), (0.5, 1.0), (14.0, 26.0), 0.5),
    "oil": ((0.5, 0.65), (0.1, 0.2), (0.2, 0.8), (18.0, 26.0), 1.0),
}
_GLASS = {"green": (0.16, 0.4, 0.2), "amber": (0.42, 0.24, 0.08), "flint": (0.82, 0.86, 0.86),
          "blue": (0.2, 0.32, 0.6), "dark": (0.1, 0.14, 0.1)}  # fmt: skip


def _profile(rng: np.random.Generator, style: str, d: float, h: float, neck_d: float):
    mm = 2.0 / d
    H = h * mm
    body_rng, shoulder_rng, round_rng, cap_rng, _ = _STYLE[style]
    cap_h = float(rng.uniform(*cap_rng)) * mm
    neck_r = 0.5 * neck_d * mm
    hb = H * float(rng.uniform(*body_rng))
    hs = H * float(rng.uniform(*shoulder_rng))
    neck_top = H - cap_h
    if neck_top - hb - hs < 0.06 * H:
        hs = max(neck_top - hb - 0.06 * H, 0.04 * H)
    round_k = float(rng.uniform(*round_rng))
    fillet = float(rng.uniform(0.06, 0.16))
    waist = float(rng.uniform(0.0, 0.1)) if style in ("water", "sauce") else 0.0
    ribs = int(rng.integers(3, 8)) if style == "water" and rng.random() < 0.6 else 0
    rib_amp = float(rng.uniform(0.015, 0.035))
    punt = float(rng.uniform(8.0, 25.0)) * mm if style == "wine" else float(rng.uniform(0.5, 3.0)) * mm

    def body_r(y):
        s = np.clip(y / hb, 0, 1)
        rr = 1.0 - waist * np.sin(np.pi * s) ** 2
        if ribs:
            band = (s > 0.15) & (s < 0.9)
            rr = rr * (1 - rib_amp * band * np.sin(np.pi * (s - 0.15) / 0.75 * ribs) ** 8)
        return rr

    # base: the punt (a dome pushed up into the bottle), the resting ring, the heel fillet
    ring = 1.0 - fillet - 0.1
    rr = ring * np.linspace(0.0, 1.0, 7)[:-1]
    pts = [np.stack([rr, punt * (1 - (rr / ring) ** 2)], 1)]
    pts.append(c.arc(1.0 - fillet, fillet, fillet, -np.pi / 2, 0.0, 6))
    y = np.linspace(fillet, hb, 20 + 8 * ribs)[1:]
    pts.append(np.stack([body_r(y), y], 1))
    s = np.linspace(0, 1, 20)[1:]
    ell = np.sqrt(np.clip(1 - s**2, 0, 1))
    cos_ease = 0.5 * (1 + np.cos(np.pi * s))
    f = round_k * ell + (1 - round_k) * cos_ease
    pts.append(np.stack([neck_r + (body_r(np.array([hb]))[0] - neck_r) * f, hb + hs * s], 1))
    y = np.linspace(hb + hs, neck_top, 10)[1:]
    pts.append(np.stack([np.full_like(y, neck_r), y], 1))
    if style == "wine":  # the lip (bead) around the mouth under the capsule, closed by the cork
        lip_h = float(rng.uniform(4.0, 6.0)) * mm
        pts[-1] = pts[-1][pts[-1][:, 1] < H - lip_h]
        pts.append(np.array([[neck_r * 1.12, H - lip_h], [neck_r * 1.12, H], [0.0, H]]))
        cap_bottom = H - float(rng.uniform(45.0, 60.0)) * mm if rng.random() < 0.7 else H - lip_h
    else:
        cap_r = neck_r * (float(rng.uniform(1.05, 1.2)) if style != "sauce" else float(rng.uniform(1.1, 1.5)))
        cf = min(cap_h, cap_r) * 0.2
        pts.append(np.array([[cap_r, neck_top]]))
        pts.append(c.arc(cap_r - cf, H - cf, cf, 0.0, np.pi / 2, 3))
        pts.append(np.array([[0.0, H]]))
        cap_bottom = neck_top
    prof = c.smooth_profile(c.densify(np.concatenate(pts), (H + 2) / 64), 2)
    return prof, {"height": H, "body_top": hb, "neck_base": hb + hs, "cap_bottom": cap_bottom, "mm": mm}


def generate(seed: int) -> ObjectMesh:
    """One wide-library bottle (see the module docstring)."""
    rng = w.wide_rng("bottle", seed)
    fmt, (style, _ml, d, h, neck_d) = w.pick(rng, r.BOTTLES)
    d, h = w.jitter(rng, d), w.jitter(rng, h)
    prof, meta = _profile(rng, style, d, h, neck_d)
    rev = c.revolve(prof, SEGMENTS)
    v = rev.vertices
    y = v[:, 1]
    u = rev.theta / (2 * np.pi)
    rad = np.hypot(v[:, 0], v[:, 2])
    glass = rng.random() < _STYLE[style][4]
    if glass:
        tone = list(_GLASS)[int(rng.integers(len(_GLASS)))]
        body = c.jitter_color(rng, _GLASS[tone], 0.03)
        mat = w.material(rng, "transparent" if tone != "dark" and rng.random() < 0.8 else "glossy")
    elif style == "water":
        body = c.jitter_color(rng, (0.78, 0.86, 0.9), 0.03)
        mat = w.material(rng, "transparent")
    else:  # squeeze and HDPE bottles: opaque plastic
        body = c.random_saturated(rng, (0.2, 0.9), (0.3, 0.95))
        mat = w.material(rng, "satin" if rng.random() < 0.5 else "glossy")
    col = np.repeat(body[None], len(v), 0)
    mask = np.ones(len(v))  # where the bottle's material shows (0: paper label, cap)
    hb = meta["body_top"]
    if rng.random() < 0.9:
        wrap = style in ("water", "sauce") and rng.random() < 0.6
        lo, hi = hb * float(rng.uniform(0.12, 0.3)), hb * float(rng.uniform(0.75, 0.98))
        half = 0.5 if wrap else float(rng.uniform(0.14, 0.3))
        uc = float(rng.random())
        du = (u - uc + 0.5) % 1.0 - 0.5
        band = (y > lo) & (y < hi) & (np.abs(du) <= half) & (rad > 0.9)
        aspect = 2 * np.pi * 2 * half / (hi - lo)
        col[band] = w.label_colors(rng, (du[band] + half) / (2 * half), (y[band] - lo) / (hi - lo), aspect)
        mask[band] = 0.0
        if style in ("wine", "beer") and rng.random() < 0.5:  # neck label
            n0 = meta["neck_base"] + (meta["cap_bottom"] - meta["neck_base"]) * float(rng.uniform(0.1, 0.4))
            n1 = n0 + (meta["cap_bottom"] - meta["neck_base"]) * float(rng.uniform(0.15, 0.3))
            neck = (y > n0) & (y < min(n1, meta["cap_bottom"]))
            col[neck] = c.random_saturated(rng, (0.2, 0.9), (0.3, 1.0))
            mask[neck] = 0.0
    cap = y >= meta["cap_bottom"] - 1e-9
    cap_col = c.random_saturated(rng, (0.0, 0.9), (0.1, 0.95))
    if style == "wine" and rng.random() < 0.5:
        cap_col = c.jitter_color(rng, (0.75, 0.6, 0.25))  # foil capsule
    col[cap] = cap_col
    mask[cap] = 0.0
    part = c.Part(v, rev.faces, np.clip(col, 0, 1))
    info = {"format": fmt, "style": style, "glass": bool(glass), "diameter_mm": d, "height_mm": h,
            "h_over_d": h / d}  # fmt: skip
    mesh = w.finish("bottle", seed, part, info, meta["mm"] ** -1 / 1000.0, mat)
    mesh.meta["material_mask"] = mask.astype(np.float32)
    return mesh
