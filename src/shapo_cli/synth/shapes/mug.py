"""Procedural mugs: an open vessel of revolution (wall thickness, inner floor) united with a swept handle.

Canonical facing: body axis along +y (base at -y, opening at +y), handle on the +x side, in the xy plane
(z = 0 is its plane of mirror symmetry). The bbox (and so the canonical origin) includes the handle.
"""

from __future__ import annotations

import numpy as np

from shapo_cli.mesh import ObjectMesh
from shapo_cli.synth.shapes import common as c

FACING = "body axis +y (opening at +y), handle on +x in the xy plane (mirror-symmetric in z)"
SEGMENTS = 64

_CERAMIC = [(0.95, 0.95, 0.93), (0.9, 0.87, 0.8), (0.15, 0.15, 0.17), (0.2, 0.3, 0.6), (0.7, 0.15, 0.15)]


def _label_dense(prof: np.ndarray, lab: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    dense, lab = c.densify_labeled(prof, lab, spacing)
    return c.smooth_profile(dense, 1), lab


def _body(rng: np.random.Generator):
    """Vessel profile (N, 2) of (r, y), region labels (N,) (0 outside, 1 lip, 2 inside) and parameters."""
    R = 1.0
    H = 2 * R * rng.uniform(0.8, 1.3)
    t = R * rng.uniform(0.05, 0.1)
    r_bot = R * rng.uniform(0.75, 1.05)
    bulge = R * rng.uniform(-0.05, 0.1)
    fillet = R * rng.uniform(0.05, 0.2)
    floor_t = t * rng.uniform(1.0, 2.0)
    foot = rng.random() < 0.4

    def r_out(y):
        s = np.clip(y / H, 0, 1)
        return r_bot + (R - r_bot) * s + bulge * np.sin(np.pi * s)

    yb = np.linspace(fillet, H, 16)
    outer = np.stack([r_out(yb), yb], 1)
    bottom = [np.array([[0.0, 0.0]]), c.arc(r_out(0.0) - fillet, fillet, fillet, -np.pi / 2, 0.0, 6)[:-1]]
    if foot:  # a recessed underside inside a standing ring
        rec = min(floor_t * 0.5, 0.04 * R)
        ring = r_out(0.0) - fillet - 0.04 * R
        bottom[0] = np.array([[0.0, rec], [ring - 0.03 * R, rec], [ring, 0.0]])
    y_floor = floor_t
    fi = min(fillet, 0.3 * R)
    inner = outer[outer[:, 1] > y_floor + fi] - [t, 0.0]
    corner = c.arc(r_out(y_floor) - t - fi, y_floor + fi, fi, -np.pi / 2, 0.0, 6)
    lip = c.arc(r_out(H) - t / 2, H, t / 2, 0.0, np.pi, 8)[1:-1]
    inner_chain = np.concatenate([corner, inner])[::-1]
    pieces = [*bottom, outer, lip, inner_chain, np.array([[0.0, y_floor]])]
    n_bottom = sum(len(p) for p in bottom)
    labels = [0] * (n_bottom + len(outer)) + [1] * len(lip) + [2] * (len(inner_chain) + 1)
    spacing = (H + 2 * R) / 55
    prof, lab = _label_dense(np.concatenate(pieces), np.asarray(labels, dtype=np.float64), spacing)
    return prof, lab, {"height": H, "thickness": t, "r_out": r_out}


def _cavity_cutter(prof: np.ndarray, lab: np.ndarray, y_top: float, eps: float = 2e-3) -> np.ndarray:
    """Profile of the cavity shrunk by ``eps`` up to ``y_top``: subtracting it trims the handle's buried ends.

    Built from the body's own inner wall and floor (so it stays parallel to them, ``eps`` away, leaving the
    body untouched); it only needs to reach above the handle's upper end.
    """
    inner = prof[lab == 2][::-1]  # from the floor's pole outwards and up the inner wall
    inner = np.concatenate([[[0.0, inner[0, 1]]], inner[1:]]) if inner[0, 0] != 0.0 else inner
    cav = c.offset_curve(inner, eps)
    cav[0, 0] = 0.0
    cav = cav[cav[:, 1] < y_top]
    return np.concatenate([cav, [[cav[-1, 0], y_top], [0.0, y_top]]])


def _handle(rng: np.random.Generator, H: float, t: float, r_out) -> tuple[np.ndarray, np.ndarray, float]:
    """A handle tube on +x in the xy plane: a superellipse-like loop whose ends reach into the cavity."""
    thick = rng.uniform(0.12, 0.28)  # in-plane tube diameter
    width = min(thick * rng.uniform(1.2, 2.2), 0.5)  # out-of-plane (z) diameter
    y_top = H * rng.uniform(0.7, 0.9)
    y_top = min(y_top, H - 0.6 * thick - 0.06)
    y_bot = H * rng.uniform(0.1, 0.35)
    y_bot = max(y_bot, 0.6 * thick + 0.06)
    reach = rng.uniform(0.3, 0.7) * (y_top - y_bot) + 0.1
    n = rng.uniform(1.7, 5.0)  # 2 = round C, large = squared D
    skew = rng.uniform(-0.25, 0.25)  # ear-shaped handles lean up or down
    a = np.linspace(-np.pi / 2, np.pi / 2, 40)
    sa, ca = np.sin(a), np.cos(a)
    yc, half = (y_top + y_bot) / 2, (y_top - y_bot) / 2
    y = yc + half * np.sign(sa) * np.abs(sa) ** (2 / n) + skew * half * ca**2
    x = r_out(y) + reach * np.abs(ca) ** (2 / n)
    # straight stubs through the wall into the cavity at both ends
    depth = t + 0.05 + width**2 / 6
    stub = np.linspace(1.0, 0.0, 9)[:-1]  # dense rings so colours blend over a short stretch at the joins
    y0, y1 = y[0], y[-1]
    start = np.stack([r_out(y0) - depth * stub, np.full(len(stub), y0)], 1)
    end = np.stack([r_out(y1) - depth * stub[::-1], np.full(len(stub), y1)], 1)
    xy = np.concatenate([start, np.stack([x, y], 1)[1:-1], end])
    path = np.concatenate([xy, np.zeros((len(xy), 1))], 1)
    radii = np.array([thick / 2, width / 2])
    v, f, _ = c.sweep_tube(path, radii, np.array([0.0, 0.0, 1.0]), sides=16)
    return v, f, float(v[:, 1].max())


def generate(seed: int) -> ObjectMesh:
    """One mug instance (see module docstring for the frame)."""
    rng = c.object_rng("mug", seed)
    prof, lab, meta = _body(rng)
    rev = c.revolve(prof, SEGMENTS)
    v = rev.vertices
    region = lab[rev.profile_index]  # per-vertex label: the revolve records each vertex's profile point
    y = v[:, 1]
    H = meta["height"]
    u = rev.theta / (2 * np.pi)
    base = c.jitter_color(rng, _CERAMIC[rng.integers(len(_CERAMIC))], 0.05)
    if rng.random() < 0.45:
        base = c.random_saturated(rng, (0.3, 0.9), (0.25, 0.95))
    other = c.random_saturated(rng, (0.3, 0.9), (0.2, 0.95))
    col = np.repeat(base[None], len(v), 0)
    outside = region == 0
    pattern = rng.choice(["solid", "two_tone", "stripes", "print", "noise", "dip"])
    handle_col = base
    if pattern == "two_tone":
        col[region == 2] = c.jitter_color(rng, (0.95, 0.95, 0.93)) if rng.random() < 0.6 else other
    elif pattern == "stripes":
        n = int(rng.integers(2, 8))
        on = (np.floor(y / H * n * 2) % 2 == 1) & outside
        if rng.random() < 0.4:  # vertical stripes
            on = (np.floor(u * n * 4) % 2 == 1) & outside
        col[on] = other
    elif pattern == "print":
        lo, hi = H * rng.uniform(0.15, 0.35), H * rng.uniform(0.65, 0.85)
        band = outside & (y > lo) & (y < hi)
        paper = base
        other = c.contrasting(rng, base)
        aspect = 2 * np.pi / (hi - lo)
        vv = (y[band] - lo) / (hi - lo)
        col[band] = c.label_print(u[band], vv, rng, other, paper, background=col[band], aspect=aspect)
    elif pattern == "noise":
        nz = c.fbm_noise(v, 2.5, int(rng.integers(1 << 30)))
        col = col * (0.75 + 0.5 * nz)[:, None]
    elif pattern == "dip":  # glaze dipped: the lower part another colour
        cut = H * rng.uniform(0.2, 0.5)
        col[outside & (y < cut)] = other
        handle_col = base
    body = c.Part(v, rev.faces, np.clip(col, 0, 1))
    hv, hf, handle_top = _handle(rng, H, meta["thickness"], meta["r_out"])
    if pattern == "two_tone" and rng.random() < 0.5:
        handle_col = other
    inside_col = col[region == 2][0]
    hcol = np.repeat(np.clip(handle_col, 0, 1)[None], len(hv), 0)
    buried = np.hypot(hv[:, 0], hv[:, 2]) < meta["r_out"](hv[:, 1]) - meta["thickness"] * 0.5
    hcol[buried] = inside_col  # the stubs' cut ends show inside the cavity
    handle = c.Part(hv, hf, hcol)
    cav = c.revolve(_cavity_cutter(prof, lab, min(handle_top + 0.05, H * 0.98)), SEGMENTS)
    cutter = c.Part(cav.vertices, cav.faces, np.repeat(inside_col[None], len(cav.vertices), 0))
    # trim the handle's buried ends with the (slightly shrunk) cavity first: a small boolean, then the union
    part = c.union([body, c.union([handle], subtract=[cutter])])
    return c.finish("mug", seed, part, {"pattern": str(pattern)})
