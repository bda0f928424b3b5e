"""Building blocks of the procedural object library: closed surface builders, boolean union, colour patterns.

Every builder returns a ``Part``: a closed, consistently wound (outward) triangle surface with one RGB colour
(float, [0, 1]) per vertex. Multi-part objects are merged with a real boolean union (manifold3d), whose vertex
properties carry the colours across, so the result is one watertight surface.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from shapo_cli.errors import ShapoError
from shapo_cli.mesh import ObjectMesh, normalize_to_canonical
from shapo_cli.synth.splits import instance_name


@dataclass
class Part:
    """vertices (V, 3) float64, faces (F, 3) int64 outward-wound, colors (V, 3) float64 in [0, 1]."""

    vertices: np.ndarray
    faces: np.ndarray
    colors: np.ndarray

    def transformed(self, R: np.ndarray | None = None, t: np.ndarray | None = None) -> Part:
        """A copy with vertices mapped by ``x -> R @ x + t`` (R a proper rotation, so winding is kept)."""
        v = self.vertices if R is None else self.vertices @ np.asarray(R, dtype=np.float64).T
        if t is not None:
            v = v + np.asarray(t, dtype=np.float64)
        return Part(v, self.faces.copy(), self.colors.copy())


def object_rng(category: str, seed: int) -> np.random.Generator:
    """The generator of one instance, seeded from sha256("category:seed") (stable across runs and platforms)."""
    digest = hashlib.sha256(f"shapo-shapes:{category}:{int(seed)}".encode()).digest()
    return np.random.default_rng(int.from_bytes(digest[:8], "little"))


# ----------------------------------------------------------------------------------------------- profiles


def fillet_polyline(points: np.ndarray, radii: np.ndarray | list[float], arc_steps: int = 6) -> np.ndarray:
    """Round the interior corners of a 2-D polyline (N, 2) with circular arcs tangent to both sides.

    ``radii`` (N,) gives each corner's radius (ends are ignored; 0 keeps a sharp corner); radii are clamped to
    what the adjacent segments allow.
    """
    pts = np.asarray(points, dtype=np.float64)
    radii = np.asarray(radii, dtype=np.float64)
    out = [pts[0]]
    for i in range(1, len(pts) - 1):
        p, a, b = pts[i], pts[i - 1], pts[i + 1]
        da, db = a - p, b - p
        la, lb = np.linalg.norm(da), np.linalg.norm(db)
        if radii[i] <= 0 or la < 1e-12 or lb < 1e-12:
            out.append(p)
            continue
        ua, ub = da / la, db / lb
        cos_t = float(np.clip(ua @ ub, -1.0, 1.0))
        half = np.arccos(cos_t) / 2.0  # half the interior angle
        if half > np.pi / 2 - 1e-6:  # straight, nothing to round
            out.append(p)
            continue
        tan_len = radii[i] / np.tan(half)
        tan_len = min(tan_len, 0.45 * la, 0.45 * lb)
        r = tan_len * np.tan(half)
        pa, pb = p + ua * tan_len, p + ub * tan_len
        bis = ua + ub
        bis /= np.linalg.norm(bis)
        centre = p + bis * (r / np.sin(half))
        a0 = np.arctan2(*(pa - centre)[::-1])
        a1 = np.arctan2(*(pb - centre)[::-1])
        d = (a1 - a0 + np.pi) % (2 * np.pi) - np.pi
        ang = a0 + d * np.linspace(0.0, 1.0, arc_steps + 1)
        out.extend(centre + r * np.stack([np.cos(ang), np.sin(ang)], 1))
    out.append(pts[-1])
    return np.asarray(out)


def densify(points: np.ndarray, max_len: float) -> np.ndarray:
    """Insert points so that no segment of the polyline (N, 2) is longer than ``max_len``."""
    return densify_labeled(points, np.zeros(len(points)), max_len)[0]


def densify_labeled(points: np.ndarray, labels: np.ndarray, max_len: float) -> tuple[np.ndarray, np.ndarray]:
    """``densify`` that also carries a label (N,) per point: inserted points take their segment's end label."""
    pts = np.asarray(points, dtype=np.float64)
    labels = np.asarray(labels)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    n = np.maximum(1, np.ceil(seg / max_len).astype(np.int64))
    seg_id = np.repeat(np.arange(len(seg)), n)
    frac = (np.arange(len(seg_id)) - np.repeat(np.cumsum(n) - n, n) + 1) / np.repeat(n, n)
    out = pts[seg_id] + (pts[seg_id + 1] - pts[seg_id]) * frac[:, None]
    out = np.concatenate([pts[:1], out])
    lab = np.concatenate([labels[:1], labels[seg_id + 1]])
    keep = np.ones(len(out), bool)
    keep[1:] = np.linalg.norm(np.diff(out, axis=0), axis=1) > 1e-9
    return out[keep], lab[keep]


def arc_length(points: np.ndarray) -> np.ndarray:
    """Cumulative arc length (N,) along a polyline (N, D), starting at 0."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])


def arc(cx: float, cy: float, r: float, a0: float, a1: float, n: int) -> np.ndarray:
    """Points (n+1, 2) on a circular arc of centre (cx, cy) and radius r from angle a0 to a1 (radians)."""
    a = np.linspace(a0, a1, n + 1)
    return np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], 1)


def smooth_profile(profile: np.ndarray, iterations: int = 2) -> np.ndarray:
    """Light [1/4, 1/2, 1/4] smoothing of an axis-to-axis (r, y) profile; poles stay on the axis.

    The profile is mirrored through the axis at both ends, so points next to a pole stay level with it.
    """
    p = np.asarray(profile, dtype=np.float64).copy()
    for _ in range(iterations):
        ext = np.concatenate([p[1:2] * [-1, 1], p, p[-2:-1] * [-1, 1]])
        p[1:-1] = 0.25 * ext[1:-3] + 0.5 * ext[2:-2] + 0.25 * ext[3:-1]
        p[1:-1, 0] = np.maximum(p[1:-1, 0], 1e-6)
    return p


def offset_curve(points: np.ndarray, distance: float) -> np.ndarray:
    """Offset a 2-D polyline (N, 2) of (r, y) going upward by ``distance`` towards smaller r (inward)."""
    tan = np.gradient(points, axis=0)
    tan /= np.linalg.norm(tan, axis=1, keepdims=True)
    outward = np.stack([tan[:, 1], -tan[:, 0]], 1)
    return points - distance * outward


def clip_curve_below(points: np.ndarray, y_min: float) -> np.ndarray:
    """Keep the part of an upward polyline (N, 2) above ``y_min``, starting exactly at y == y_min."""
    above = points[:, 1] > y_min
    k = int(np.argmax(above))
    if k == 0:
        return points
    a, b = points[k - 1], points[k]
    w = (y_min - a[1]) / (b[1] - a[1])
    return np.concatenate([[a + w * (b - a)], points[k:]])


@dataclass
class Revolved:
    """A surface of revolution about +y and, per vertex, its profile index and angle (radians, [0, 2 pi))."""

    vertices: np.ndarray
    faces: np.ndarray
    profile_index: np.ndarray
    theta: np.ndarray


def revolve(profile: np.ndarray, segments: int) -> Revolved:
    """Revolve a profile (N, 2) of (r, y) about the y axis into a closed surface.

    The profile's first and last points must lie on the axis (r == 0, they become the two poles) and every
    other point must have r > 0; the profile runs from the bottom pole over the outside to the top pole (or,
    for open vessels, over the rim and down the inside to the inner floor's pole). ``segments`` (a multiple of
    4, so the bbox stays centred on the axis) is the number of vertices per ring; vertex j of a ring sits at
    angle 2 pi j / segments from +x towards -z (x = r cos, z = -r sin).
    """
    profile = np.asarray(profile, dtype=np.float64)
    if segments % 4 or segments < 8:
        raise ShapoError(f"revolve: segments must be a multiple of 4 (>= 8), got {segments}")
    if abs(profile[0, 0]) > 1e-12 or abs(profile[-1, 0]) > 1e-12 or np.any(profile[1:-1, 0] <= 1e-9):
        raise ShapoError("revolve: profile must start and end on the axis with r > 0 in between")
    inner = profile[1:-1]
    n = len(inner)
    theta = 2.0 * np.pi * np.arange(segments) / segments
    c, s = np.cos(theta), np.sin(theta)
    # exact zeros/ones at the quarter turns keep the bbox exactly centred on the axis
    c[np.abs(c) < 1e-15] = 0.0
    s[np.abs(s) < 1e-15] = 0.0
    ring = np.empty((n, segments, 3))
    ring[..., 0] = inner[:, :1] * c
    ring[..., 1] = inner[:, 1:2]
    ring[..., 2] = -inner[:, :1] * s
    verts = np.concatenate([[[0.0, profile[0, 1], 0.0]], ring.reshape(-1, 3), [[0.0, profile[-1, 1], 0.0]]])
    top = len(verts) - 1
    idx = 1 + np.arange(n * segments).reshape(n, segments)
    nxt = np.roll(idx, -1, axis=1)
    # with x = r cos, z = -r sin and the profile going outward-then-up, (i, j) -> (i, j+1) -> (i+1, j+1) is
    # counter-clockwise seen from outside
    quads_a = np.stack([idx[:-1], nxt[:-1], nxt[1:]], -1).reshape(-1, 3)
    quads_b = np.stack([idx[:-1], nxt[1:], idx[1:]], -1).reshape(-1, 3)
    bottom_fan = np.stack([np.zeros(segments, np.int64), nxt[0], idx[0]], -1)
    top_fan = np.stack([np.full(segments, top), idx[-1], nxt[-1]], -1)
    faces = np.concatenate([bottom_fan, quads_a, quads_b, top_fan]).astype(np.int64)
    prof_idx = np.concatenate([[0], np.repeat(np.arange(1, n + 1), segments), [n + 1]])
    th = np.concatenate([[0.0], np.tile(theta, n), [0.0]])
    return Revolved(verts, faces, prof_idx, th)


# -------------------------------------------------------------------------------------------- box / tube


def _band_coords(half: float, radius: float, spacing: float, band_steps: int) -> np.ndarray:
    """Grid coordinates along one box axis: a flat middle at ``spacing`` and ``band_steps`` in each edge band."""
    radius = min(radius, half * 0.999)
    flat = half - radius
    n_mid = max(1, int(np.ceil(2 * flat / spacing)))
    mid = np.linspace(-flat, flat, n_mid + 1)
    if radius <= 0:
        return mid
    # tan spacing makes the projected points evenly spaced along each 45-degree half of the rounded edge
    band = flat + radius * np.tan(np.linspace(0.0, np.pi / 4, band_steps + 1)[1:])
    return np.concatenate([-band[::-1], mid, band])


def rounded_box(
    size: np.ndarray | tuple[float, float, float],
    radius: float = 0.0,
    spacing: float = 0.05,
    band_steps: int = 3,
) -> tuple[np.ndarray, np.ndarray]:
    """A box of extents ``size`` (3,) centred at 0 with edges/corners rounded by ``radius``.

    Returns vertices (V, 3), faces (F, 3) outward-wound; the flat parts are gridded at about ``spacing``.
    """
    half = np.asarray(size, dtype=np.float64) / 2.0
    radius = float(min(radius, half.min() * 0.999))
    coords = [_band_coords(h, radius, spacing, band_steps) for h in half]
    verts, faces, offset = [], [], 0
    for axis in range(3):
        u_ax, v_ax = (axis + 1) % 3, (axis + 2) % 3
        cu, cv = coords[u_ax], coords[v_ax]
        nu, nv = len(cu), len(cv)
        uu, vv = np.meshgrid(cu, cv, indexing="ij")
        for sign in (-1.0, 1.0):
            p = np.empty((nu * nv, 3))
            p[:, axis] = sign * half[axis]
            p[:, u_ax] = uu.ravel()
            p[:, v_ax] = vv.ravel()
            ids = offset + np.arange(nu * nv).reshape(nu, nv)
            # (u, v, axis) is right-handed, so (i,j)->(i+1,j)->(i+1,j+1) faces +axis
            a = np.stack([ids[:-1, :-1], ids[1:, :-1], ids[1:, 1:]], -1).reshape(-1, 3)
            b = np.stack([ids[:-1, :-1], ids[1:, 1:], ids[:-1, 1:]], -1).reshape(-1, 3)
            f = np.concatenate([a, b])
            if sign < 0:
                f = f[:, ::-1]
            verts.append(p)
            faces.append(f)
            offset += nu * nv
    v = np.concatenate(verts)
    f = np.concatenate(faces)
    v, f = merge_duplicate_vertices(v, f)
    if radius > 0:
        inner = np.clip(v, -(half - radius), half - radius)
        d = v - inner
        n = np.linalg.norm(d, axis=1, keepdims=True)
        v = inner + radius * d / np.maximum(n, 1e-15)
    return v, f


_BOX_FACES = np.array(
    [[0, 3, 2], [0, 1, 3], [4, 7, 5], [4, 6, 7], [0, 5, 1], [0, 4, 5], [2, 7, 6], [2, 3, 7], [0, 6, 4], [0, 2, 6],
     [1, 7, 3], [1, 5, 7]],
    dtype=np.int64,
)  # fmt: skip


def box(
    size: np.ndarray | tuple[float, float, float], centre=(0.0, 0.0, 0.0)
) -> tuple[np.ndarray, np.ndarray]:
    """The minimal 8-vertex, 12-triangle box of extents ``size`` (3,) around ``centre`` (3,), outward-wound."""
    corners = np.array([[i >> 2 & 1, i >> 1 & 1, i & 1] for i in range(8)], dtype=np.float64) - 0.5
    return corners * np.asarray(size, dtype=np.float64) + np.asarray(
        centre, dtype=np.float64
    ), _BOX_FACES.copy()


def merge_duplicate_vertices(vertices: np.ndarray, faces: np.ndarray, decimals: int = 10):
    """Weld vertices that coincide (to ``decimals``), keeping first-occurrence order; drop degenerate faces."""
    key = np.round(vertices, decimals)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.ravel()
    order = np.argsort(first)  # renumber in first-occurrence order for stable output
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    new_faces = rank[inverse][faces]
    ok = (
        (new_faces[:, 0] != new_faces[:, 1])
        & (new_faces[:, 1] != new_faces[:, 2])
        & (new_faces[:, 0] != new_faces[:, 2])
    )
    return vertices[first[order]], new_faces[ok]


def sweep_tube(path: np.ndarray, radii: np.ndarray, binormal: np.ndarray, sides: int = 16):
    """Sweep an elliptic cross-section along an open planar path (M, 3) and cap both ends.

    ``radii`` (M, 2): semi-axes along the in-plane normal and along ``binormal`` (3,) (the path plane's
    normal). Returns vertices (V, 3), faces (F, 3) outward-wound, and the path parameter (V,) in [0, 1].
    """
    path = np.asarray(path, dtype=np.float64)
    radii = np.broadcast_to(np.asarray(radii, dtype=np.float64), (len(path), 2))
    b = np.asarray(binormal, dtype=np.float64)
    b = b / np.linalg.norm(b)
    tan = np.gradient(path, axis=0)
    tan /= np.linalg.norm(tan, axis=1, keepdims=True)
    nrm = np.cross(tan, b)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    phi = 2.0 * np.pi * np.arange(sides) / sides
    ring = (
        path[:, None, :]
        + radii[:, None, 0:1] * np.cos(phi)[None, :, None] * nrm[:, None, :]
        + radii[:, None, 1:2] * np.sin(phi)[None, :, None] * b[None, None, :]
    )
    m = len(path)
    verts = np.concatenate([ring.reshape(-1, 3), path[:1], path[-1:]])
    idx = np.arange(m * sides).reshape(m, sides)
    nxt = np.roll(idx, -1, axis=1)
    a = np.stack([idx[:-1], idx[1:], nxt[1:]], -1).reshape(-1, 3)
    bb = np.stack([idx[:-1], nxt[1:], nxt[:-1]], -1).reshape(-1, 3)
    c0, c1 = m * sides, m * sides + 1
    cap0 = np.stack([np.full(sides, c0), idx[0], nxt[0]], -1)
    cap1 = np.stack([np.full(sides, c1), nxt[-1], idx[-1]], -1)
    faces = np.concatenate([cap0, a, bb, cap1]).astype(np.int64)
    if signed_volume(verts, faces) < 0:
        faces = faces[:, ::-1]
    s = arc_length(path)
    s = s / s[-1]
    param = np.concatenate([np.repeat(s, sides), [0.0, 1.0]])
    return verts, faces, param


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Enclosed volume (positive when faces are wound counter-clockwise seen from outside)."""
    t = vertices[faces]
    return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0)


# ------------------------------------------------------------------------------------------------ union


def concat(parts: list[Part]) -> Part:
    """Several disjoint closed parts as one Part (cheaper to union than one by one; they must not overlap)."""
    offsets = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
    return Part(
        np.concatenate([p.vertices for p in parts]),
        np.concatenate([p.faces + o for p, o in zip(parts, offsets, strict=True)]),
        np.concatenate([p.colors for p in parts]),
    )


def _to_manifold(part: Part):
    import manifold3d

    props = np.ascontiguousarray(np.concatenate([part.vertices, part.colors], axis=1), dtype=np.float64)
    mesh = manifold3d.Mesh64(
        vert_properties=props, tri_verts=np.ascontiguousarray(part.faces, dtype=np.uint64)
    )
    solid = manifold3d.Manifold(mesh)
    if solid.status() != manifold3d.Error.NoError:
        raise ShapoError(f"boolean: a part is not a closed oriented manifold ({solid.status()})")
    return solid


def union(parts: list[Part], subtract: list[Part] | None = None) -> Part:
    """Boolean union of closed parts (minus the ``subtract`` parts) into one watertight surface.

    Uses manifold3d (exact, robust booleans); vertex colours ride along as vertex properties and are
    interpolated at the new vertices along intersection curves. Vertices of the cut surfaces that come from a
    subtracted part keep that part's colours.
    """
    import manifold3d

    if len(parts) == 1 and not subtract:
        return parts[0]
    solid = manifold3d.Manifold.batch_boolean([_to_manifold(p) for p in parts], manifold3d.OpType.Add)
    if subtract:
        cutters = [_to_manifold(p) for p in subtract]
        solid = manifold3d.Manifold.batch_boolean([solid, *cutters], manifold3d.OpType.Subtract)
    out = solid.to_mesh64()
    props = np.asarray(out.vert_properties, dtype=np.float64)
    tri = np.asarray(out.tri_verts, dtype=np.int64)
    # property vertices that share a position are listed in merge_from -> merge_to; weld them
    rep = np.arange(len(props))
    rep[np.asarray(out.merge_from_vert, np.int64)] = np.asarray(out.merge_to_vert, np.int64)
    tri = rep[tri]
    used = np.unique(tri)
    remap = np.full(len(props), -1, np.int64)
    remap[used] = np.arange(len(used))
    return Part(props[used, :3].copy(), remap[tri], np.clip(props[used, 3:6], 0.0, 1.0))


# ------------------------------------------------------------------------------------------------ colour


def value_noise(points: np.ndarray, frequency: float, seed: int) -> np.ndarray:
    """Smooth 3-D value noise (N,) in [0, 1] at points (N, 3): a seeded lattice, trilinear with smoothstep."""
    rng = np.random.default_rng(seed)
    lattice = rng.random((16, 16, 16))
    p = points * frequency
    i0 = np.floor(p).astype(np.int64)
    f = p - i0
    f = f * f * (3.0 - 2.0 * f)
    out = np.zeros(len(points))
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                w = (
                    (f[:, 0] if dx else 1 - f[:, 0])
                    * (f[:, 1] if dy else 1 - f[:, 1])
                    * (f[:, 2] if dz else 1 - f[:, 2])
                )
                out += w * lattice[(i0[:, 0] + dx) % 16, (i0[:, 1] + dy) % 16, (i0[:, 2] + dz) % 16]
    return out


def fbm_noise(points: np.ndarray, frequency: float, seed: int, octaves: int = 3) -> np.ndarray:
    """A few octaves of ``value_noise`` (N,), roughly in [0, 1]."""
    total, amp, norm = np.zeros(len(points)), 1.0, 0.0
    for k in range(octaves):
        total += amp * value_noise(points, frequency * 2**k, seed + 101 * k)
        norm += amp
        amp *= 0.5
    return total / norm


def jitter_color(
    rng: np.random.Generator,
    base: tuple[float, float, float] | np.ndarray,
    amount: float = 0.06,
    tint: float | None = None,
) -> np.ndarray:
    """A base colour (3,) in [0, 1] with a random brightness change and a per-channel tint (default ``amount``)."""
    c = np.asarray(base, dtype=np.float64) * rng.uniform(1 - amount * 2, 1 + amount * 2)
    c = c + rng.normal(0.0, amount if tint is None else tint, 3)
    return np.clip(c, 0.0, 1.0)


def random_saturated(rng: np.random.Generator, sat: tuple[float, float] = (0.4, 0.9), val=(0.3, 0.95)):
    """A random colour (3,) from HSV with the given saturation and value ranges."""
    h = rng.random()
    s = rng.uniform(*sat)
    v = rng.uniform(*val)
    return hsv_to_rgb(h, s, v)


def contrasting(rng: np.random.Generator, color: np.ndarray) -> np.ndarray:
    """A random colour (3,) that reads well on ``color``: dark on light colours, light on dark ones."""
    light = float(np.dot(color, [0.3, 0.59, 0.11])) > 0.5
    val = (0.05, 0.35) if light else (0.75, 1.0)
    return random_saturated(rng, (0.0, 0.9), val)


def hsv_to_rgb(h: float, s: float, v: float) -> np.ndarray:
    """HSV (each in [0, 1]) -> RGB (3,) in [0, 1]."""
    i = int(h * 6.0) % 6
    f = h * 6.0 - int(h * 6.0)
    p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    return np.array([(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)][i])


def label_print(
    u: np.ndarray,
    v: np.ndarray,
    rng: np.random.Generator,
    ink: np.ndarray,
    paper: np.ndarray,
    background: np.ndarray | None = None,
    aspect: float = 3.0,
) -> np.ndarray:
    """A printed-label look (N, 3) on label coordinates u (around, [0, 1)) and v (up the band, [0, 1]).

    The label wraps all the way round or covers a front patch; on the paper colour it carries a title block,
    a round logo, thin rules and lines of 'text' dashes. ``aspect`` is the band's circumference over its
    height (keeps the logo round); ``background`` (N, 3) shows where a front patch leaves the surface bare.
    """
    col = np.repeat(paper[None], len(u), axis=0)
    accent = np.clip(ink * 0.4 + random_saturated(rng, (0.5, 1.0), (0.4, 1.0)) * 0.6, 0, 1)
    uc = rng.random()
    du = (u - uc + 0.5) % 1.0 - 0.5  # signed distance around from the label's centre
    wrap = rng.random() < 0.5 or background is None
    half = 0.5 if wrap else rng.uniform(0.15, 0.3)
    on_label = np.abs(du) <= half
    x = du * aspect  # label coordinates in band-height units, so shapes keep their proportions
    # title block
    t0 = rng.uniform(0.5, 0.72)
    t1 = t0 + rng.uniform(0.1, 0.2)
    tw = min(half * aspect * 0.8, rng.uniform(0.4, 1.0))
    title = (v > t0) & (v < t1) & (np.abs(x) < tw)
    col[title] = ink if rng.random() < 0.6 else accent
    # logo disk, under or beside the title
    lr = rng.uniform(0.08, 0.16)
    lx = rng.choice([0.0, -tw - lr * 1.5, tw + lr * 1.5]) if not wrap or rng.random() < 0.5 else 0.0
    ly = t0 - lr - 0.05 if lx == 0.0 else (t0 + t1) / 2
    logo = (x - lx) ** 2 + (v - ly) ** 2 < lr**2
    col[logo] = accent
    col[logo & ((x - lx) ** 2 + (v - ly) ** 2 < (lr * 0.55) ** 2)] = paper
    # rules at the label's top and bottom, and dashes of text below
    rule = rng.uniform(0.03, 0.06)
    col[(v < rule) | (v > 1 - rule)] = accent
    n_lines = int(rng.integers(1, 4))
    for k in range(n_lines):
        vc = ly - lr - 0.06 - k * 0.08 if lx == 0.0 else t0 - 0.08 - k * 0.08
        if vc < rule + 0.04:
            break
        cells = np.floor((x + 5.0) * rng.uniform(8, 14)).astype(np.int64)
        on = rng.random(4096) < 0.7
        line = (np.abs(v - vc) < 0.022) & (np.abs(x) < tw * rng.uniform(0.6, 1.0)) & on[cells % 4096]
        col[line] = ink
    if background is not None:
        col[~on_label] = background[~on_label]
    return col


def finish(category: str, seed: int, part: Part, meta: dict | None = None) -> ObjectMesh:
    """Check, canonicalize (bbox centred, diagonal 1) and package a generated part as an ObjectMesh."""
    if signed_volume(part.vertices, part.faces) <= 0:
        raise ShapoError(f"{category} {seed}: generated surface has non-positive volume")
    verts, _, _ = normalize_to_canonical(part.vertices)
    colors = np.clip(np.round(part.colors * 255.0), 0, 255).astype(np.uint8)
    return ObjectMesh(
        vertices=verts,
        faces=part.faces,
        category=category,
        name=instance_name(category, seed),
        vertex_colors=colors,
        meta=dict(meta or {}),
    )
