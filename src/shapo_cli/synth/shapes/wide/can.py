"""Wide-library cans: beverage cans (domed base, neck, rolled rim, countersunk lid, pull-tab) and food cans
(double seams, beaded body, recessed lid, ring pull or plain end), at the sizes of ``ranges.DRINK_CANS`` and
``ranges.FOOD_CANS``.

Canonical facing as the classic cans: symmetric about +y, base at -y, lid at +y (the tab breaks the symmetry
by a millimetre or two). Units while building: the body radius is 1.
"""

from __future__ import annotations

import numpy as np

from shapo_cli.mesh import ObjectMesh
from shapo_cli.synth.shapes import common as c
from shapo_cli.synth.shapes.wide import common as w
from shapo_cli.synth.shapes.wide import ranges as r

SEGMENTS = 80


def _drink_profile(rng: np.random.Generator, d: float, h: float, end: float) -> tuple[np.ndarray, dict]:
    """Closed (r, y) profile of a beverage can in body radii (mm sizes ``d``, ``h``, ``end``)."""
    mm = 2.0 / d  # body radii per millimetre
    H = h * mm
    lid_r = 0.5 * end * mm * 0.94  # the end's panel sits inside its seam
    rim = 1.3 * mm
    neck_h = float(rng.uniform(*r.DRINK_NECK_MM)) * mm * (1.0 if lid_r < 0.9 else 0.5)
    sink = float(rng.uniform(*r.DRINK_COUNTERSINK_MM)) * mm
    dome = float(rng.uniform(*r.DRINK_DOME_MM)) * mm
    ring_r = float(rng.uniform(*r.DRINK_STANDING_RING))
    base_h = (1.0 - ring_r) * float(rng.uniform(1.1, 1.6))
    top_body = H - neck_h - 2 * rim
    rr = ring_r * np.linspace(0.0, 1.0, 7)[:-1]
    pts = [np.stack([rr, dome - (dome - 0.03) * (rr / ring_r) ** 2], 1)]
    pts.append(c.arc(ring_r - 0.03, 0.03, 0.03, np.pi, 2 * np.pi, 5)[1:])
    s = np.linspace(0, 1, 7)[1:]
    pts.append(np.stack([ring_r + (1 - ring_r) * np.sin(s * np.pi / 2), base_h * s], 1))
    y = np.linspace(base_h, top_body, 30)[1:]
    pts.append(np.stack([np.ones_like(y), y], 1))
    s = np.linspace(0, 1, 9)[1:]
    pts.append(
        np.stack([lid_r + rim + (1 - lid_r - rim) * 0.5 * (1 + np.cos(np.pi * s)), top_body + neck_h * s], 1)
    )
    pts.append(c.arc(lid_r + rim * 0.2, H - rim, rim, -0.3, np.pi, 8))
    pts.append(
        np.array([[lid_r - rim * 0.8, H - sink * 0.7], [lid_r - rim * 1.6, H - sink], [0.0, H - sink]])
    )
    prof = c.smooth_profile(c.densify(np.concatenate(pts), (H + 2) / 72), 1)
    return prof, {"height": H, "label": (base_h, top_body), "lid_r": lid_r, "lid_y": H - sink, "mm": mm}


def _food_profile(rng: np.random.Generator, d: float, h: float) -> tuple[np.ndarray, dict]:
    """Closed (r, y) profile of a three-piece food can in body radii: seams, beads, recessed ends."""
    mm = 2.0 / d
    H = h * mm
    seam_h = float(rng.uniform(*r.SEAM_HEIGHT_MM)) * mm
    proud = float(rng.uniform(*r.SEAM_PROUD_MM)) * mm
    recess = float(rng.uniform(*r.FOOD_LID_RECESS_MM)) * mm
    n_beads = int(rng.integers(r.FOOD_BEADS[0], r.FOOD_BEADS[1] + 1)) if rng.random() < 0.7 else 0
    bead = float(rng.uniform(*r.FOOD_BEAD_DEPTH_MM)) * mm
    R_seam = 1.0 + proud
    panel_r = 1.0 - 2.0 * mm
    # bottom end: recessed panel with expansion rings, up into the bottom seam
    rr = np.linspace(0.0, panel_r, 12)
    ripple = 0.25 * recess * (np.sin(rr / panel_r * np.pi * 3) ** 2) * (rr > 0.3)
    pts = [np.stack([rr, recess - ripple], 1)]
    pts.append(
        np.array(
            [[R_seam - 0.4 * proud, 0.0], [R_seam, seam_h * 0.3], [R_seam, seam_h], [1.0, seam_h + 0.3 * mm]]
        )
    )
    y = np.linspace(seam_h + 0.3 * mm, H - seam_h - 0.3 * mm, 60 + 3 * n_beads)[1:-1]
    rad = np.ones_like(y)
    if n_beads:
        s = (y - y[0]) / (y[-1] - y[0])
        band = (s > 0.12) & (s < 0.88)
        rad = 1.0 - bead * band * np.sin(np.pi * (s - 0.12) / 0.76 * n_beads) ** 2
    pts.append(np.stack([rad, y], 1))
    pts.append(np.array([[1.0, H - seam_h - 0.3 * mm], [R_seam, H - seam_h], [R_seam, H - seam_h * 0.3],
                         [R_seam - 0.4 * proud, H], [panel_r, H - recess * 0.8]]))  # fmt: skip
    rr = np.linspace(panel_r, 0.0, 12)[1:]
    ripple = 0.25 * recess * (np.sin(rr / panel_r * np.pi * 3) ** 2) * (rr > 0.3)
    pts.append(np.stack([rr, H - recess + ripple], 1))
    prof = c.smooth_profile(c.densify(np.concatenate(pts), (H + 2) / 72), 1)
    label = (seam_h + 1.5 * mm, H - seam_h - 1.5 * mm)
    return prof, {
        "height": H,
        "label": label,
        "lid_r": panel_r,
        "lid_y": H - recess,
        "mm": mm,
        "beads": n_beads,
    }


def _tab(rng: np.random.Generator, meta: dict, length_mm: float, color: np.ndarray) -> c.Part:
    """A pull-tab (or ring pull) lying on the lid: a thin rounded plate from near the centre outwards."""
    mm = meta["mm"]
    length = length_mm * mm
    width = length * float(rng.uniform(0.45, 0.6))
    thick = 0.9 * mm
    v, f = c.rounded_box((length, thick, width), thick * 0.45, spacing=length / 6, band_steps=2)
    ang = float(rng.uniform(0, 2 * np.pi))
    R = np.array([[np.cos(ang), 0.0, np.sin(ang)], [0.0, 1.0, 0.0], [-np.sin(ang), 0.0, np.cos(ang)]])
    centre = np.array([0.12 * length, meta["lid_y"] + thick * 0.45, 0.0])
    v = (v + centre) @ R.T
    return c.Part(v, f, np.repeat(np.clip(color, 0, 1)[None], len(v), 0))


def generate(seed: int) -> ObjectMesh:
    """One wide-library can (see the module docstring)."""
    rng = w.wide_rng("can", seed)
    drink = rng.random() < r.DRINK_CAN_SHARE
    if drink:
        fmt, (d, h, end) = w.pick(rng, r.DRINK_CANS)
        d, h = w.jitter(rng, d, 0.01), w.jitter(rng, h, 0.02)
        prof, meta = _drink_profile(rng, d, h, end)
    else:
        fmt, (d, h) = w.pick(rng, r.FOOD_CANS)
        d, h = w.jitter(rng, d, 0.01), w.jitter(rng, h, 0.02)
        prof, meta = _food_profile(rng, d, h)
    rev = c.revolve(prof, SEGMENTS)
    v = rev.vertices
    y = v[:, 1]
    rad = np.hypot(v[:, 0], v[:, 2])
    u = rev.theta / (2 * np.pi)
    metal = c.jitter_color(
        rng, [(0.8, 0.8, 0.82), (0.72, 0.7, 0.64), (0.62, 0.64, 0.68)][rng.integers(3)], 0.03
    )
    if not drink and rng.random() < 0.25:  # gold-lacquered tinplate
        metal = c.jitter_color(rng, (0.78, 0.64, 0.36), 0.03)
    col = np.repeat(metal[None], len(v), 0)
    lo, hi = meta["label"]
    body = (y > lo) & (y < hi) & (rad > 0.95)
    printed = drink or rng.random() < r.FOOD_PAPER_LABEL_SHARE
    if printed:
        vv = (y[body] - lo) / (hi - lo)
        col[body] = w.label_colors(rng, u[body], vv, aspect=2 * np.pi / (hi - lo))
    lid = (y >= meta["lid_y"] - 1e-6) & (rad < meta["lid_r"] * 0.98)
    lid_col = col[lid]
    rr = rad[lid] / meta["lid_r"]
    lid_col[(np.floor(rr * 7) % 2 == 1) & (rr > 0.3)] *= 0.88
    col[lid] = lid_col
    part = c.Part(v, rev.faces, np.clip(col, 0, 1))
    tab = drink or rng.random() < r.FOOD_RING_PULL_SHARE
    if tab:
        tab_col = np.clip(metal * 1.08, 0, 1) if rng.random() < 0.7 else c.random_saturated(rng)
        length = float(rng.uniform(*r.PULL_TAB_MM)) * (1.0 if drink else 1.25)
        part = c.union([part, _tab(rng, meta, length, tab_col)])
    if drink:
        mat = w.material(rng, "metallic" if rng.random() < 0.5 else "glossy")
    else:
        mat = w.material(rng, "matte" if printed else "metallic")
    info = {"format": fmt, "drink": bool(drink), "diameter_mm": d, "height_mm": h, "h_over_d": h / d,
            "tab": bool(tab), "printed": bool(printed)}  # fmt: skip
    return w.finish("can", seed, part, info, meta["mm"] ** -1 / 1000.0, mat)
