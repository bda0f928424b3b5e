"""Procedural bottles: a closed profile of revolution (body, shoulder, neck, lip or cap) with a printed label.

Canonical facing: rotationally symmetric about +y (bottom at -y, opening/cap at +y); the geometry is exactly a
surface of revolution (64 segments), only the colours (labels) break the symmetry.
"""

from __future__ import annotations

import numpy as np

from shapo_cli.mesh import ObjectMesh
from shapo_cli.synth.shapes import common as c

FACING = "symmetric about +y: base at -y, neck and cap at +y (geometry exactly rotationally symmetric)"
SEGMENTS = 64

_GLASS = [(0.12, 0.35, 0.15), (0.35, 0.2, 0.08), (0.55, 0.7, 0.72), (0.1, 0.12, 0.1), (0.2, 0.3, 0.5)]


def _profile(rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    """Closed (r, y) profile (N, 2) from the base's pole to the cap's pole, and the parameters colours need."""
    R = 1.0
    H = 2 * R * rng.uniform(1.6, 4.2)
    style = rng.choice(["wine", "water", "beer", "sauce"])
    cap_h = H * rng.uniform(0.04, 0.09) if style != "wine" else H * rng.uniform(0.0, 0.03)
    neck_r = R * (rng.uniform(0.22, 0.36) if style in ("wine", "beer") else rng.uniform(0.3, 0.55))
    body_frac = rng.uniform(0.42, 0.7)
    shoulder_frac = rng.uniform(0.08, 0.22) if style != "water" else rng.uniform(0.12, 0.3)
    hb = H * body_frac
    hs = H * shoulder_frac
    neck_top = H - cap_h
    neck_len = neck_top - hb - hs
    if neck_len < 0.08 * H:  # keep a visible neck
        hs -= 0.08 * H - neck_len
        neck_len = 0.08 * H
    taper = rng.uniform(-0.1, 0.05)  # bottom radius relative change
    waist = rng.uniform(0.0, 0.12) if style in ("sauce", "water") else 0.0
    round_k = rng.uniform(0.3, 1.0)  # 1 = elliptic (round) shoulder, 0 = S-shaped cosine shoulder
    shoulder_q = rng.uniform(0.7, 1.6)
    neck_taper = rng.uniform(-0.05, 0.12)
    fillet = R * rng.uniform(0.05, 0.18)
    # moulded grip rings on plastic water/sauce bottles
    ribs = int(rng.integers(3, 8)) if style in ("water", "sauce") and rng.random() < 0.45 else 0
    rib_amp = rng.uniform(0.015, 0.04)

    def body_r(y: np.ndarray) -> np.ndarray:
        s = np.clip(y / hb, 0, 1)
        r = R * (1 + taper * (1 - s)) * (1 - waist * np.sin(np.pi * s) ** 2)
        if ribs:
            band = (s > 0.15) & (s < 0.9)
            r = r * (1 - rib_amp * band * np.sin(np.pi * (s - 0.15) / 0.75 * ribs) ** 8)
        return r

    pts = [c.arc(R * (1 + taper) - fillet, fillet, fillet, -np.pi / 2, 0.0, 6)]
    pts[0] = np.concatenate([[[0.0, 0.0]], pts[0]])
    y = np.linspace(fillet, hb, 24 + 8 * ribs)[1:]
    pts.append(np.stack([body_r(y), y], 1))
    s = np.linspace(0, 1, 26)[1:]
    r_top = body_r(np.array([hb]))[0]
    ell = np.sqrt(np.clip(1 - s**2, 0, 1))
    cos_ease = 0.5 * (1 + np.cos(np.pi * s**shoulder_q))
    f = round_k * ell + (1 - round_k) * cos_ease
    pts.append(np.stack([neck_r + (r_top - neck_r) * f, hb + hs * s], 1))
    y = np.linspace(hb + hs, neck_top, 12)[1:]
    t = (y - hb - hs) / max(neck_len, 1e-9)
    neck = neck_r * (1 + neck_taper * (1 - t))
    pts.append(np.stack([neck, y], 1))
    top_r = neck[-1]
    meta = {"style": str(style), "height": H, "neck_radius": neck_r, "body_top": hb, "neck_base": hb + hs}
    if style == "wine" or cap_h < 0.02 * H:
        # a lip ring around the mouth, closed on top (the stopper)
        lip_h = H * rng.uniform(0.015, 0.03)
        lip_r = top_r * rng.uniform(1.08, 1.2)
        yb = neck_top - lip_h
        pts[-1] = pts[-1][pts[-1][:, 1] < yb]
        pts.append(np.array([[lip_r, yb], [lip_r, neck_top + cap_h], [0.0, neck_top + cap_h]]))
        meta["cap_bottom"] = yb
    else:
        cap_r = top_r * rng.uniform(1.0, 1.2)
        cf = min(cap_h, cap_r) * 0.25
        pts.append(np.array([[cap_r, neck_top]]))
        pts.append(c.arc(cap_r - cf, H - cf, cf, 0.0, np.pi / 2, 4))
        pts.append(np.array([[0.0, H]]))
        meta["cap_bottom"] = neck_top
    prof = np.concatenate(pts)
    prof = c.densify(prof, (H + 2 * R) / 100)
    prof = c.smooth_profile(prof, 2)
    return prof, meta


def generate(seed: int) -> ObjectMesh:
    """One bottle instance (see module docstring for the frame)."""
    rng = c.object_rng("bottle", seed)
    prof, meta = _profile(rng)
    rev = c.revolve(prof, SEGMENTS)
    v = rev.vertices
    y = v[:, 1]
    H = meta["height"]
    u = rev.theta / (2 * np.pi)
    plastic = rng.random() < 0.45
    if plastic:
        body = c.random_saturated(rng, (0.2, 0.8), (0.35, 0.95))
    else:
        body = c.jitter_color(rng, _GLASS[rng.integers(len(_GLASS))], 0.04)
    col = np.repeat(body[None], len(v), 0)
    # glass darkens slightly towards the thick base and neck
    if not plastic:
        col *= (0.85 + 0.15 * np.clip(y / (0.3 * H), 0, 1))[:, None]
    pattern = rng.choice(["label", "label", "label", "stripes", "solid", "noise"])
    if pattern == "label":
        lo = meta["body_top"] * rng.uniform(0.1, 0.35)
        hi = meta["body_top"] * rng.uniform(0.75, 1.0)
        band = (y > lo) & (y < hi)
        paper = c.jitter_color(
            rng, [(0.95, 0.93, 0.85), (0.9, 0.9, 0.9), (0.15, 0.15, 0.18)][rng.integers(3)]
        )
        if rng.random() < 0.35:
            paper = c.random_saturated(rng, (0.3, 0.8), (0.4, 0.95))
        ink = c.contrasting(rng, paper)
        vv = (y[band] - lo) / (hi - lo)
        aspect = 2 * np.pi * np.hypot(v[band, 0], v[band, 2]).max() / (hi - lo)
        col[band] = c.label_print(u[band], vv, rng, ink, paper, background=col[band], aspect=aspect)
    elif pattern == "stripes":
        n = rng.integers(3, 9)
        other = c.random_saturated(rng)
        on = (np.floor(y / H * n * 2) % 2) == 1
        col[on & (y < meta["body_top"])] = other
    elif pattern == "noise":
        nz = c.fbm_noise(v, 2.0 / H * 3, int(rng.integers(1 << 30)))
        col *= (0.75 + 0.5 * nz)[:, None]
    cap_col = c.random_saturated(rng, (0.0, 0.9), (0.1, 0.95))
    if meta["style"] == "wine" and rng.random() < 0.6:
        cap_col = c.jitter_color(rng, (0.75, 0.6, 0.25))  # foil
    cap = y >= meta["cap_bottom"] - 1e-9
    col[cap] = cap_col
    if meta["style"] != "wine" and rng.random() < 0.6:  # knurled screw cap
        grooves = (
            (np.floor(u * SEGMENTS / 2) % 2 == 1)
            & cap
            & (np.hypot(v[:, 0], v[:, 2]) > 0.9 * meta["neck_radius"])
        )
        col[grooves] = cap_col * 0.7
    elif meta["style"] == "wine" and pattern == "label" and rng.random() < 0.6:  # neck label
        n0 = meta["cap_bottom"] - (meta["cap_bottom"] - meta["neck_base"]) * rng.uniform(0.4, 0.7)
        col[(y > n0) & (y < meta["cap_bottom"] - 0.02 * H)] = paper
    part = c.Part(v, rev.faces, np.clip(col, 0, 1))
    return c.finish("bottle", seed, part, {"style": meta["style"], "pattern": str(pattern)})
