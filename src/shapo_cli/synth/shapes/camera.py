"""Procedural cameras: a rounded body united with a lens barrel, a grip, a viewfinder hump or window and buttons.

Canonical facing: lens axis along +z (the lens points to +z, the photographer stands at -z), y up, the grip on
the -x side (the photographer's right hand), shutter button on top of the grip.
Styles: DSLR (tall body, long lens, prism hump, big grip), compact (thin body, short lens, flash) and
rangefinder (flat body, window at the top left, two-tone leather).
"""

from __future__ import annotations

import numpy as np

from shapo_cli.geometry.rotations import axis_angle_to_matrix
from shapo_cli.mesh import ObjectMesh
from shapo_cli.synth.shapes import common as c

FACING = "lens pointing along +z, y up, grip on the -x side (photographer behind the camera at -z)"
LENS_SEGMENTS = 48
_Y_TO_Z = axis_angle_to_matrix(np.array([np.pi / 2, 0.0, 0.0]))  # maps +y to +z


def _solid_part(v: np.ndarray, f: np.ndarray, color: np.ndarray) -> c.Part:
    return c.Part(v, f, np.repeat(np.clip(color, 0, 1)[None], len(v), 0))


def _cylinder_y(
    radius: float, height: float, bevel: float, segments: int = 32
) -> tuple[np.ndarray, np.ndarray]:
    """A closed cylinder (V, 3), (F, 3) along +y from y=0 to y=height with bevelled top edge."""
    bevel = min(bevel, radius * 0.4, height * 0.4)
    prof = np.array(
        [[0.0, 0.0], [radius, 0.0], [radius, height - bevel], [radius - bevel, height], [0.0, height]]
    )
    rev = c.revolve(prof, segments)
    return rev.vertices, rev.faces


def _lens(rng: np.random.Generator, radius: float, length: float, buried: float, style: str, palette: dict):
    """The lens barrel as a revolved profile along +y (later turned to +z), coloured by axial position."""
    r_mount = radius * rng.uniform(1.0, 1.12)
    rings = []  # (r, h) corners along the barrel
    mount_h = length * rng.uniform(0.05, 0.12)
    rings += [[r_mount, -buried], [r_mount, mount_h]]
    n_sections = int(rng.integers(1, 4)) if style == "dslr" else int(rng.integers(1, 3))
    section_r = [radius * rng.uniform(0.86, 1.0) for _ in range(n_sections)]
    if style == "dslr" and rng.random() < 0.5:
        section_r[-1] = radius * rng.uniform(1.0, 1.15)  # flared front
    bounds = np.sort(rng.uniform(mount_h, length * 0.92, n_sections - 1)) if n_sections > 1 else np.array([])
    edges = np.concatenate([[mount_h], bounds, [length]])
    for k in range(n_sections):
        rings += [[section_r[k], edges[k]], [section_r[k], edges[k + 1]]]
    h = length
    front_r = section_r[-1]
    glass_r = front_r * rng.uniform(0.7, 0.88)
    recess = min(length * 0.3, front_r * rng.uniform(0.05, 0.25))
    bulge = glass_r * rng.uniform(0.0, 0.15)
    rings += [[glass_r, h - recess * 0.3], [glass_r * 0.98, h - recess]]
    glass = np.stack(
        [np.linspace(glass_r * 0.98, 0.0, 8), h - recess + bulge * (1 - np.linspace(1.0, 0.0, 8) ** 2)], 1
    )
    prof = np.concatenate([[[0.0, -buried]], np.asarray(rings), glass[1:]])
    rad = np.zeros(len(prof))
    rad[2:-8] = radius * 0.03
    prof = c.fillet_polyline(prof, rad, 3)
    prof = c.densify(prof, max(length + radius, 0.2) / 28)
    rev = c.revolve(prof, LENS_SEGMENTS)
    v = rev.vertices
    hh = v[:, 1]
    r = np.hypot(v[:, 0], v[:, 2])
    col = np.repeat(palette["lens"][None], len(v), 0)
    col[hh < mount_h] = palette["mount"]
    # focus ring: fine ridges around the barrel
    if n_sections >= 2:
        lo, hi = edges[1], edges[2]
        ring = (hh > lo) & (hh < hi) & (r > radius * 0.8)
        # a rubber grip ring, a shade lighter than the barrel, ridged every other pair of segments
        col[ring] = np.clip(palette["lens"] * 1.6 + 0.04, 0, 1)
        ridge = (np.floor(rev.theta[ring] / (2 * np.pi) * LENS_SEGMENTS / 2) % 2) == 1
        col[np.flatnonzero(ring)[ridge]] *= 0.45
    # a coloured accent ring near the front and the dark glass
    band_h = length * rng.uniform(0.02, 0.05)
    accent = (
        (hh > length - recess * 0.3 - band_h * 2.5)
        & (hh < length - recess * 0.3 - band_h * 1.5)
        & (r > glass_r)
    )
    col[accent] = palette["accent"]
    inner = (r < glass_r * 0.99) & (hh > length - recess - 1e-6)
    col[(r <= glass_r * 1.001) & (hh > length - recess * 0.5)] = palette["lens"] * 0.7
    gl = palette["glass"]
    # a soft specular-like highlight painted on the glass
    hl = np.exp(-(((v[:, 0] / glass_r + 0.35) ** 2 + (v[:, 2] / glass_r - 0.35) ** 2) / 0.05))
    col[inner] = np.clip(gl + 0.35 * hl[inner, None], 0, 1)
    return c.Part(v, rev.faces, np.clip(col, 0, 1))


def _palette(rng: np.random.Generator, style: str) -> dict:
    dark = c.jitter_color(rng, (0.1, 0.1, 0.11), 0.05, tint=0.006)
    silver = c.jitter_color(rng, (0.72, 0.72, 0.74), 0.04, tint=0.01)
    body = dark
    top = dark
    u = rng.random()
    if style == "compact" and u < 0.45:
        body = top = c.random_saturated(rng, (0.3, 0.9), (0.3, 0.9)) if rng.random() < 0.6 else silver
    elif style == "rangefinder" and u < 0.7:
        top = silver
    elif u < 0.15:
        body = top = silver
    accent = [np.array([0.8, 0.1, 0.1]), np.array([0.85, 0.7, 0.3]), silver, np.array([0.9, 0.9, 0.9])]
    return {
        "body": body,
        "top": top,
        "grip": c.jitter_color(rng, (0.06, 0.06, 0.06), 0.02, tint=0.004),
        "lens": c.jitter_color(rng, (0.08, 0.08, 0.08), 0.02, tint=0.004) if rng.random() < 0.85 else silver,
        "mount": silver,
        "accent": accent[rng.integers(len(accent))],
        "glass": c.jitter_color(rng, (0.08, 0.1, 0.2), 0.04),
        "button": silver if rng.random() < 0.5 else dark * 1.5,
        "flash": c.jitter_color(rng, (0.85, 0.85, 0.8), 0.03),
    }


def generate(seed: int) -> ObjectMesh:
    """One camera instance (see module docstring for the frame)."""
    rng = c.object_rng("camera", seed)
    style = str(rng.choice(["dslr", "dslr", "compact", "rangefinder"]))
    pal = _palette(rng, style)
    W = 1.0
    if style == "dslr":
        Hb, D, rad = W * rng.uniform(0.6, 0.78), W * rng.uniform(0.3, 0.45), rng.uniform(0.03, 0.08)
        lens_r, lens_l = W * rng.uniform(0.2, 0.3), W * rng.uniform(0.25, 0.75)
        lens_x, lens_y = W * rng.uniform(0.0, 0.1), Hb * rng.uniform(-0.12, 0.0)
    elif style == "compact":
        Hb, D, rad = W * rng.uniform(0.52, 0.66), W * rng.uniform(0.16, 0.3), rng.uniform(0.05, 0.1)
        lens_r, lens_l = W * rng.uniform(0.14, 0.24), W * rng.uniform(0.06, 0.28)
        lens_x, lens_y = W * rng.uniform(-0.05, 0.2), Hb * rng.uniform(-0.1, 0.05)
    else:
        Hb, D, rad = W * rng.uniform(0.5, 0.62), W * rng.uniform(0.22, 0.34), rng.uniform(0.02, 0.05)
        lens_r, lens_l = W * rng.uniform(0.15, 0.24), W * rng.uniform(0.15, 0.4)
        lens_x, lens_y = W * rng.uniform(-0.05, 0.1), Hb * rng.uniform(-0.1, 0.0)
    lens_r = min(lens_r, Hb * 0.45)
    parts = []

    # body, with a two-tone top plate and a leather-like noise texture on the lower part
    bv, bf = c.rounded_box((W, Hb, D), rad, spacing=0.035)
    bcol = np.repeat(pal["body"][None], len(bv), 0)
    split = Hb * rng.uniform(0.15, 0.32)
    top_mask = bv[:, 1] > split
    bcol[top_mask] = pal["top"]
    if np.any(pal["top"] != pal["body"]) or rng.random() < 0.5:
        nz = c.fbm_noise(bv, 25.0, int(rng.integers(1 << 30)), octaves=2)
        bcol[~top_mask] *= (0.8 + 0.4 * nz[~top_mask])[:, None]
    parts.append(c.Part(bv, bf, np.clip(bcol, 0, 1)))

    # lens barrel, buried into the body and pointing along +z
    buried = D * 0.3
    lens = _lens(rng, lens_r, lens_l, buried, style, pal)
    parts.append(lens.transformed(_Y_TO_Z, np.array([lens_x, lens_y, D / 2])))

    # grip on -x: protrudes forward, taller than wide, well rounded
    if style != "rangefinder" or rng.random() < 0.3:
        gw = W * (rng.uniform(0.18, 0.28) if style == "dslr" else rng.uniform(0.08, 0.15))
        gd = W * (rng.uniform(0.12, 0.28) if style == "dslr" else rng.uniform(0.03, 0.08))
        gd = min(gd, max(0.6 * lens_l, 0.02))  # the lens always reaches furthest forward
        gh = Hb * rng.uniform(0.75, 0.95)
        gv, gf = c.rounded_box((gw, gh, D * 0.6 + gd), min(gw, gd + D * 0.3) * 0.45, spacing=0.03)
        centre = np.array(
            [-W / 2 + gw / 2 + 0.005, -Hb / 2 + gh / 2 + 0.004, D / 2 - D * 0.3 + gd / 2 + 0.002]
        )
        gcol = pal["grip"] * (0.8 + 0.4 * c.fbm_noise(gv, 30.0, int(rng.integers(1 << 30)), 2))[:, None]
        parts.append(c.Part(gv + centre, gf, np.clip(gcol, 0, 1)))
        shutter_x = -W / 2 + gw / 2
    else:
        shutter_x = -W * rng.uniform(0.25, 0.38)

    # viewfinder: a tapered prism hump over the lens (DSLR) or a small window block
    if style == "dslr":
        vw, vh, vd = W * rng.uniform(0.28, 0.4), Hb * rng.uniform(0.14, 0.26), D * rng.uniform(0.55, 0.85)
        vv, vf = c.rounded_box((vw, vh + 0.05, vd), 0.02, spacing=0.03)
        taper = rng.uniform(0.2, 0.5)
        s = (vv[:, 1] + (vh + 0.05) / 2) / (vh + 0.05)
        vv[:, 0] *= 1.0 - taper * np.clip(s, 0, 1)
        vv[:, 2] *= 1.0 - 0.5 * taper * np.clip(s, 0, 1)
        centre = np.array(
            [lens_x, Hb / 2 + (vh + 0.05) / 2 - 0.05, -D / 2 + vd / 2 + D * rng.uniform(0.02, 0.1)]
        )
        parts.append(_solid_part(vv + centre, vf, pal["top"]))
        hump_z = float(centre[2])
    elif style == "rangefinder" or rng.random() < 0.4:
        ww, wh = W * rng.uniform(0.12, 0.2), Hb * rng.uniform(0.1, 0.18)
        wv, wf = c.rounded_box((ww, wh, 0.03), 0.008, spacing=0.02)
        centre = np.array([W * rng.uniform(0.2, 0.32), Hb / 2 - wh / 2 - 0.04, D / 2])
        parts.append(_solid_part(wv + centre, wf, pal["glass"] * 1.5))
    if style == "compact" and rng.random() < 0.7:  # flash strip
        fw, fh = W * rng.uniform(0.12, 0.22), Hb * rng.uniform(0.08, 0.14)
        fv, ff = c.rounded_box((fw, fh, 0.03), 0.008, spacing=0.02)
        centre = np.array([-W * rng.uniform(0.05, 0.2), Hb / 2 - fh / 2 - 0.03, D / 2])
        parts.append(_solid_part(fv + centre, ff, pal["flash"]))

    # rear LCD (a thin dark plate on the back, towards +x, clear of the grip) and, on a DSLR, a hot shoe
    if rng.random() < 0.85:
        lw, lh = W * rng.uniform(0.4, 0.55), Hb * rng.uniform(0.45, 0.65)
        lv, lf = c.box((lw, lh, 0.008))
        centre = [W * rng.uniform(0.0, 0.12), -Hb * rng.uniform(0.0, 0.1), -D / 2]
        parts.append(_solid_part(lv + centre, lf, np.clip(pal["glass"] * 0.6, 0, 1)))
    if style == "dslr":
        sw, sd = W * rng.uniform(0.08, 0.12), D * rng.uniform(0.25, 0.4)
        hv, hf = c.box((sw, 0.012, sd))
        parts.append(_solid_part(hv + [lens_x, Hb / 2 + vh + 0.002, hump_z], hf, pal["mount"]))

    # buttons on top: shutter on the grip, a mode dial, maybe more
    top_y = Hb / 2 - 0.02
    sr = W * rng.uniform(0.03, 0.05)
    sv, sf = _cylinder_y(sr, 0.02 + W * rng.uniform(0.015, 0.03), 0.008)
    parts.append(_solid_part(sv + [shutter_x, top_y, D * rng.uniform(0.0, 0.2)], sf, pal["button"]))
    n_dials = int(rng.integers(1, 3))
    for k in range(n_dials):
        dr = min(W * rng.uniform(0.05, 0.09), D * 0.4)
        dv, df = _cylinder_y(dr, 0.02 + W * rng.uniform(0.02, 0.05), 0.01)
        x = W * (0.5 - rng.uniform(0.12, 0.2)) - k * W * 0.2
        z = float(np.clip(-D * rng.uniform(-0.05, 0.15), -D / 2 + dr + 0.01, D / 2 - dr - 0.01))
        dcol = pal["button"] if k == 0 else pal["top"]
        parts.append(_solid_part(dv + [x, top_y, z], df, dcol))
    part = c.union(parts)
    return c.finish("camera", seed, part, {"style": style})
