"""Wide-library cameras at the published body and lens dimensions of ``ranges.CAMERAS``: compacts, premium
compacts, fixed-lens and rangefinder bodies, mirrorless and DSLR bodies with their kit lenses, action cameras
and instant cameras.

Canonical facing as the classic cameras: lens along +z, y up, grip on the -x side. Units while building: the
body width is 1. The classic library's lens, palette and button builders are reused.
"""

from __future__ import annotations

import numpy as np

from shapo_cli.mesh import ObjectMesh
from shapo_cli.synth.shapes import common as c
from shapo_cli.synth.shapes.camera import _Y_TO_Z, _cylinder_y, _lens, _palette, _solid_part
from shapo_cli.synth.shapes.wide import common as w
from shapo_cli.synth.shapes.wide import ranges as r

#: Share of the published height that is the body box (the rest: the prism or viewfinder hump on top).
_HUMP_SHARE = {"dslr": (0.18, 0.24), "mirrorless": (0.0, 0.2)}


def generate(seed: int) -> ObjectMesh:
    """One wide-library camera (see the module docstring)."""
    rng = w.wide_rng("camera", seed)
    fmt, (style, Wmm, Hmm, Dmm, lens_d, lens_len) = w.pick(rng, r.CAMERAS)
    Wmm, Hmm, Dmm = w.jitter(rng, Wmm), w.jitter(rng, Hmm), w.jitter(rng, Dmm)
    mm = 1.0 / Wmm
    hump = float(rng.uniform(*_HUMP_SHARE[style])) if style in _HUMP_SHARE else 0.0
    Hb, D = Hmm * (1.0 - hump) * mm, Dmm * mm
    grip_d = 0.0
    if style in ("dslr", "mirrorless"):  # the published depth includes the grip's bulge
        grip_d = D * float(rng.uniform(0.25, 0.4))
        D -= grip_d
    lens_r = min(0.5 * lens_d * mm, Hb * 0.48)
    lens_l = max(lens_len * mm * float(rng.uniform(0.9, 1.1)), 0.02)
    pal = _palette(rng, "compact" if style in ("compact", "instant", "action") else style)
    if style == "instant":
        pal["body"] = pal["top"] = c.random_saturated(rng, (0.15, 0.5), (0.7, 0.95))
    rad = min(Hb, D) * float(rng.uniform(0.1, 0.3 if style in ("instant", "action") else 0.18))
    parts = []
    bv, bf = c.rounded_box((1.0, Hb, D), rad, spacing=0.035)
    bcol = np.repeat(pal["body"][None], len(bv), 0)
    top_mask = bv[:, 1] > Hb * float(rng.uniform(0.15, 0.32))
    bcol[top_mask] = pal["top"]
    if style in ("dslr", "mirrorless", "rangefinder") or rng.random() < 0.4:  # leatherette grain
        nz = c.fbm_noise(bv, 25.0, int(rng.integers(1 << 30)), octaves=2)
        bcol[~top_mask] *= (0.8 + 0.4 * nz[~top_mask])[:, None]
    parts.append(c.Part(bv, bf, np.clip(bcol, 0, 1)))
    # the lens: centred for most bodies, off to one side on compacts and action cameras
    if style == "action":
        lens_x, lens_y = float(rng.uniform(0.18, 0.28)), Hb * float(rng.uniform(0.05, 0.2))
    elif style == "compact":
        lens_x, lens_y = float(rng.uniform(0.05, 0.2)), Hb * float(rng.uniform(-0.08, 0.05))
    elif style == "instant":
        lens_x, lens_y = float(rng.uniform(-0.05, 0.05)), Hb * float(rng.uniform(-0.05, 0.08))
    else:
        lens_x, lens_y = float(rng.uniform(0.0, 0.1)), Hb * float(rng.uniform(-0.12, 0.0))
    lens_x = float(np.clip(lens_x, -0.5 + lens_r, 0.5 - lens_r))
    buried = D * 0.3
    lens = _lens(rng, lens_r, lens_l, buried, "dslr" if style in ("dslr", "mirrorless") else "compact", pal)
    parts.append(lens.transformed(_Y_TO_Z, np.array([lens_x, lens_y, D / 2])))
    shutter_x = -float(rng.uniform(0.25, 0.38))
    if grip_d > 0 or (style == "compact" and rng.random() < 0.4):
        gw = float(rng.uniform(0.18, 0.28)) if grip_d > 0 else float(rng.uniform(0.08, 0.14))
        gd = max(grip_d, 0.02)
        gd = min(gd, max(0.6 * lens_l, 0.02))
        gh = Hb * float(rng.uniform(0.75, 0.95))
        gv, gf = c.rounded_box((gw, gh, D * 0.6 + gd), min(gw, gd + D * 0.3) * 0.45, spacing=0.03)
        centre = np.array([-0.5 + gw / 2 + 0.005, -Hb / 2 + gh / 2 + 0.004, D / 2 - D * 0.3 + gd / 2 + 0.002])
        gcol = pal["grip"] * (0.8 + 0.4 * c.fbm_noise(gv, 30.0, int(rng.integers(1 << 30)), 2))[:, None]
        parts.append(c.Part(gv + centre, gf, np.clip(gcol, 0, 1)))
        shutter_x = -0.5 + gw / 2
    hump_top = Hb / 2
    if hump > 0:  # pentaprism (DSLR) or electronic viewfinder (mirrorless) hump over the lens
        vh = Hmm * hump * mm
        vw, vd = float(rng.uniform(0.26, 0.38)), D * float(rng.uniform(0.55, 0.85))
        vv, vf = c.rounded_box((vw, vh + 0.05, vd), 0.02, spacing=0.03)
        taper = float(rng.uniform(0.2, 0.5))
        s = (vv[:, 1] + (vh + 0.05) / 2) / (vh + 0.05)
        vv[:, 0] *= 1.0 - taper * np.clip(s, 0, 1)
        vv[:, 2] *= 1.0 - 0.5 * taper * np.clip(s, 0, 1)
        centre = np.array([lens_x, Hb / 2 + (vh + 0.05) / 2 - 0.05, -D / 2 + vd / 2 + D * 0.05])
        parts.append(_solid_part(vv + centre, vf, pal["top"]))
        hump_top = Hb / 2 + vh
    if style in ("rangefinder", "instant") or (style == "compact" and rng.random() < 0.5):
        ww, wh = float(rng.uniform(0.1, 0.18)), Hb * float(rng.uniform(0.1, 0.16))
        wv, wf = c.rounded_box((ww, wh, 0.03), 0.008, spacing=0.02)
        centre = np.array([-float(rng.uniform(0.2, 0.32)), Hb / 2 - wh / 2 - 0.04, D / 2])
        parts.append(_solid_part(wv + centre, wf, pal["glass"] * 1.5))
    if style in ("compact", "instant") and rng.random() < 0.7:  # flash window
        fw, fh = float(rng.uniform(0.12, 0.22)), Hb * float(rng.uniform(0.08, 0.14))
        fv, ff = c.rounded_box((fw, fh, 0.03), 0.008, spacing=0.02)
        centre = np.array([float(rng.uniform(0.15, 0.3)), Hb / 2 - fh / 2 - 0.03, D / 2])
        parts.append(_solid_part(fv + centre, ff, pal["flash"]))
    if style != "instant" and rng.random() < 0.9:  # rear screen
        lw, lh = float(rng.uniform(0.4, 0.6)), Hb * float(rng.uniform(0.45, 0.7))
        lv, lf = c.box((lw, lh, 0.008))
        parts.append(_solid_part(lv + [float(rng.uniform(0.0, 0.12)), -Hb * 0.05, -D / 2], lf,
                                 np.clip(pal["glass"] * 0.6, 0, 1)))  # fmt: skip
    top_y = Hb / 2 - 0.02
    sr = float(rng.uniform(0.03, 0.05))
    sv, sf = _cylinder_y(sr, 0.02 + float(rng.uniform(0.01, 0.025)), 0.008)
    parts.append(_solid_part(sv + [shutter_x, top_y, D * float(rng.uniform(-0.1, 0.15))], sf, pal["button"]))
    if style in ("dslr", "mirrorless", "rangefinder"):
        for k in range(int(rng.integers(1, 3))):
            dr = min(float(rng.uniform(0.05, 0.09)), D * 0.4)
            dv, df = _cylinder_y(dr, 0.02 + float(rng.uniform(0.015, 0.04)), 0.01)
            x = 0.5 - float(rng.uniform(0.12, 0.2)) - k * 0.2
            if hump > 0 and abs(x - lens_x) < 0.2:
                continue
            parts.append(_solid_part(dv + [x, top_y, 0.0], df, pal["button"] if k == 0 else pal["top"]))
    part = c.union(parts)
    kind = (
        "metallic"
        if np.mean(pal["top"]) > 0.5 and rng.random() < 0.6
        else ("satin" if rng.random() < 0.3 else "matte")
    )
    info = {
        "format": fmt,
        "style": style,
        "width_mm": Wmm,
        "height_mm": Hmm,
        "depth_mm": Dmm,
        "hump_top": hump_top,
    }
    return w.finish("camera", seed, part, info, Wmm / 1000.0, w.material(rng, kind))
