"""Wide-library mugs and cups at the sizes of ``ranges.MUGS`` (espresso cups to latte mugs; straight, bell,
conical and barrel bodies) with the handle shapes of ``ranges.HANDLE_SHAPES`` attached at measured heights,
in glazed or matte ceramic, enamel or glass, plain, banded or printed with a photograph.

Canonical facing as the classic mugs: body axis +y (opening at +y), handle on +x in the xy plane
(mirror-symmetric in z). Units while building: the rim radius is 1.
"""

from __future__ import annotations

import numpy as np

from shapo_cli.mesh import ObjectMesh
from shapo_cli.synth.shapes import common as c
from shapo_cli.synth.shapes.mug import _cavity_cutter
from shapo_cli.synth.shapes.wide import common as w
from shapo_cli.synth.shapes.wide import ranges as r

SEGMENTS = 72
_CERAMIC = [(0.95, 0.95, 0.93), (0.9, 0.87, 0.8), (0.15, 0.15, 0.17), (0.2, 0.3, 0.6), (0.7, 0.15, 0.15),
            (0.85, 0.75, 0.55)]  # fmt: skip
#: Mug materials and their shares.
_MATERIALS = (("glazed", 0.6), ("stoneware", 0.17), ("enamel", 0.13), ("glass", 0.1))


def _body(rng: np.random.Generator, d: float, h: float, body: str, wall_mm: float):
    """Vessel profile (N, 2) of (r, y), region labels (0 outside, 1 lip, 2 inside), parameters."""
    mm = 2.0 / d
    H = h * mm
    t = wall_mm * mm
    r_bot = {"straight": (0.9, 1.0), "conical": (0.62, 0.8), "bell": (0.55, 0.72), "barrel": (0.85, 0.95)}[
        body
    ]
    r_bot = float(rng.uniform(*r_bot))
    bulge = float(rng.uniform(0.06, 0.12)) if body == "barrel" else 0.0
    fillet = float(rng.uniform(0.05, 0.15))
    floor_t = t * float(rng.uniform(1.2, 2.2))

    def r_out(y):
        s = np.clip(y / H, 0, 1)
        if body == "bell":  # narrow foot, flaring rim
            return r_bot + (1.0 - r_bot) * s**1.8
        return r_bot + (1.0 - r_bot) * s + bulge * np.sin(np.pi * s)

    yb = np.linspace(fillet, H, 18)
    outer = np.stack([r_out(yb), yb], 1)
    bottom = [np.array([[0.0, 0.0]]), c.arc(r_out(0.0) - fillet, fillet, fillet, -np.pi / 2, 0.0, 6)[:-1]]
    if rng.random() < 0.5:  # a recessed underside inside a standing ring
        rec = min(floor_t * 0.5, 0.04)
        ring = r_out(0.0) - fillet - 0.04
        bottom[0] = np.array([[0.0, rec], [ring - 0.03, rec], [ring, 0.0]])
    fi = min(fillet, 0.3)
    inner = outer[outer[:, 1] > floor_t + fi] - [t, 0.0]
    corner = c.arc(r_out(floor_t) - t - fi, floor_t + fi, fi, -np.pi / 2, 0.0, 6)
    lip = c.arc(r_out(H) - t / 2, H, t / 2, 0.0, np.pi, 8)[1:-1]
    inner_chain = np.concatenate([corner, inner])[::-1]
    pieces = [*bottom, outer, lip, inner_chain, np.array([[0.0, floor_t]])]
    n_bottom = sum(len(p) for p in bottom)
    labels = [0] * (n_bottom + len(outer)) + [1] * len(lip) + [2] * (len(inner_chain) + 1)
    prof, lab = c.densify_labeled(np.concatenate(pieces), np.asarray(labels, dtype=np.float64), (H + 2) / 50)
    return c.smooth_profile(prof, 1), lab, {"height": H, "thickness": t, "r_out": r_out, "mm": mm}


def _handle(rng: np.random.Generator, shape: str, H: float, t: float, r_out, mm: float):
    """A handle tube of ``shape`` on +x in the xy plane whose straight ends reach into the cavity."""
    thick = float(rng.uniform(*r.HANDLE_THICK_MM)) * mm * (0.7 if shape == "loop" else 1.0)
    width = thick * float(rng.uniform(1.0, 1.7))
    y_top = H * float(rng.uniform(*r.HANDLE_TOP_FRAC))
    y_top = min(y_top, H - 0.6 * thick - 0.04)
    y_bot = H * float(rng.uniform(*r.HANDLE_BOTTOM_FRAC[shape]))
    y_bot = max(min(y_bot, y_top - 2.2 * thick), 0.6 * thick + 0.04)
    reach = float(rng.uniform(*r.HANDLE_REACH_MM)) * mm * (0.7 if shape == "loop" else 1.0)
    a = np.linspace(-np.pi / 2, np.pi / 2, 36)
    sa, ca = np.sin(a), np.cos(a)
    yc, half = (y_top + y_bot) / 2, (y_top - y_bot) / 2
    if shape == "angular":  # out, down, back in: straight struts with rounded corners
        x0 = float(r_out(np.array(y_bot)))
        x1 = float(r_out(np.array(y_top)))
        corner = [[x0, y_bot], [x0 + reach, y_bot - 0.15 * half], [x1 + reach * 1.05, y_top], [x1, y_top]]
        xy = c.densify(c.fillet_polyline(np.array(corner), [0, reach * 0.3, reach * 0.3, 0], 5), half / 8)
        x, y = xy[:, 0], xy[:, 1]
    else:
        n = {"C": (1.8, 2.4), "D": (3.5, 5.5), "ear": (2.0, 3.0), "loop": (1.8, 2.2)}[shape]
        n = float(rng.uniform(*n))
        skew = float(rng.uniform(0.2, 0.45)) if shape == "ear" else float(rng.uniform(-0.1, 0.1))
        y = yc + half * np.sign(sa) * np.abs(sa) ** (2 / n) + skew * half * ca**2
        x = r_out(y) + reach * np.abs(ca) ** (2 / n)
    depth = t + 0.05 + width**2 / 6
    stub = np.linspace(1.0, 0.0, 9)[:-1]
    y0, y1 = y[0], y[-1]
    start = np.stack([r_out(y0) - depth * stub, np.full(len(stub), y0)], 1)
    end = np.stack([r_out(y1) - depth * stub[::-1], np.full(len(stub), y1)], 1)
    xy = np.concatenate([start, np.stack([x, y], 1)[1:-1], end])
    path = np.concatenate([xy, np.zeros((len(xy), 1))], 1)
    v, f, _ = c.sweep_tube(path, np.array([thick / 2, width / 2]), np.array([0.0, 0.0, 1.0]), sides=16)
    info = {
        "handle": shape,
        "handle_top": y_top / H,
        "handle_bottom": y_bot / H,
        "handle_reach_mm": reach / mm,
    }
    return v, f, float(v[:, 1].max()), info


def generate(seed: int) -> ObjectMesh:
    """One wide-library mug (see the module docstring)."""
    rng = w.wide_rng("mug", seed)
    fmt, (d, h, body) = w.pick(rng, r.MUGS)
    d, h = w.jitter(rng, d), w.jitter(rng, h)
    names, shares = zip(*_MATERIALS)
    kind = names[int(rng.choice(len(names), p=np.array(shares) / sum(shares)))]
    wall = float(rng.uniform(1.2, 2.0)) if kind == "enamel" else float(rng.uniform(3.5, 6.5))
    prof, lab, meta = _body(rng, d, h, body, wall)
    rev = c.revolve(prof, SEGMENTS)
    v = rev.vertices
    region = lab[rev.profile_index]
    outside = region == 0
    y = v[:, 1]
    H = meta["height"]
    u = rev.theta / (2 * np.pi)
    if kind == "glass":
        base = c.jitter_color(rng, (0.84, 0.87, 0.86), 0.03)
        mat = w.material(rng, "transparent")
    else:
        base = c.jitter_color(rng, _CERAMIC[int(rng.integers(len(_CERAMIC)))], 0.05)
        if rng.random() < 0.4:
            base = c.random_saturated(rng, (0.3, 0.9), (0.25, 0.95))
        mat = w.material(rng, {"glazed": "glossy", "stoneware": "matte", "enamel": "glossy"}[kind])
    col = np.repeat(base[None], len(v), 0)
    pattern = "plain"
    if kind == "enamel":  # the dark rolled rim of an enamel camp mug
        col[(y > H * 0.96) | (region == 1)] = c.jitter_color(rng, (0.12, 0.18, 0.35), 0.05)
        pattern = "rim"
    elif kind != "glass":
        pattern = str(rng.choice(["plain", "print", "print", "two_tone", "stripes", "dip"]))
    if pattern == "print":  # a sublimation print: a photo panel opposite the handle, or all round
        lo, hi = H * float(rng.uniform(0.1, 0.25)), H * float(rng.uniform(0.75, 0.9))
        half = 0.5 if rng.random() < 0.3 else float(rng.uniform(0.15, 0.3))
        du = (u - 0.5 + 0.5) % 1.0 - 0.5  # centred opposite the handle (theta = pi)
        band = outside & (y > lo) & (y < hi) & (np.abs(du) <= half)
        aspect = 2 * np.pi * 2 * half / (hi - lo)
        col[band] = w.label_colors(rng, (du[band] + half) / (2 * half), (y[band] - lo) / (hi - lo), aspect)
    elif pattern == "two_tone":
        col[region == 2] = (
            c.jitter_color(rng, (0.95, 0.95, 0.93)) if rng.random() < 0.6 else c.random_saturated(rng)
        )
    elif pattern == "stripes":
        n = int(rng.integers(2, 7))
        col[(np.floor(y / H * n * 2) % 2 == 1) & outside] = c.random_saturated(rng)
    elif pattern == "dip":
        col[outside & (y < H * float(rng.uniform(0.2, 0.5)))] = c.random_saturated(rng)
    body_part = c.Part(v, rev.faces, np.clip(col, 0, 1))
    shape = r.HANDLE_SHAPES[int(rng.integers(len(r.HANDLE_SHAPES)))]
    if fmt.startswith("espresso") and rng.random() < 0.6:
        shape = "loop"
    hv, hf, handle_top, handle_info = _handle(rng, shape, H, meta["thickness"], meta["r_out"], meta["mm"])
    inside_col = col[region == 2][0]
    hcol = np.repeat(np.clip(base, 0, 1)[None], len(hv), 0)
    buried = np.hypot(hv[:, 0], hv[:, 2]) < meta["r_out"](hv[:, 1]) - meta["thickness"] * 0.5
    hcol[buried] = inside_col
    cav = c.revolve(_cavity_cutter(prof, lab, min(handle_top + 0.05, H * 0.98)), SEGMENTS)
    cutter = c.Part(cav.vertices, cav.faces, np.repeat(inside_col[None], len(cav.vertices), 0))
    part = c.union([body_part, c.union([c.Part(hv, hf, hcol)], subtract=[cutter])])
    info = {"format": fmt, "body": body, "surface": kind, "pattern": pattern, "diameter_mm": d,
            "height_mm": h, "h_over_d": h / d, **handle_info}  # fmt: skip
    return w.finish("mug", seed, part, info, meta["mm"] ** -1 / 1000.0, mat)
