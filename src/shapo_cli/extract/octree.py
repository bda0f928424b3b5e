"""Octree-based differentiable surface extraction from a latent-conditioned SDF (ShAPO §3.4, Algorithm 1).

The occupancy search runs without gradients: start from a dense grid of ``2^start_lod`` cells per axis over the
canonical cube, evaluate ``G`` at the cell centres, keep the cells with ``|G| < occupancy * cell_size``, split each
kept cell into eight and repeat until ``end_lod``. All objects of a frame go through one network call per level
(cell lists are padded to the longest one). Then, with gradients, the surviving centres x are projected onto the
zero level set, ``p = x - n G(x, z_sdf)`` with ``n = dG/dx / |dG/dx|`` (the paper's Eq. 3), and coloured by the
texture field at p. ``p`` is differentiable with respect to ``z_sdf`` (and, through whatever the caller does
with it, with respect to pose and scale).

Fields are callables with the prior's signatures: ``sdf(points (B, N, 3), z_sdf (B, D)) -> (B, N)`` and
``texture(points (B, N, 3), z_sdf (B, D), z_tex (B, D)) -> (B, N, 3)``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import torch

from shapo_cli.errors import ShapoError

SDFFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
TextureFn = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]

#: Half-width of the canonical cube the search covers (shapes live in [-0.5, 0.5]^3).
CUBE_HALF = 0.5


@dataclass
class SurfacePoints:
    """Surface samples of B objects, padded to M points each (``valid`` marks the real ones).

    points (B, M, 3): projected surface points p, canonical frame, differentiable wrt z_sdf;
    normals (B, M, 3): unit outward normals at the pre-projection points; sdf (B, M): G at those points;
    colors (B, M, 3) in [0, 1] or None; valid (B, M) bool; counts: real points per object;
    evaluated: network evaluations per object in the search (the "input" point count of Table 4);
    per_level: cells evaluated per level, summed over objects.
    """

    points: torch.Tensor
    normals: torch.Tensor
    sdf: torch.Tensor
    valid: torch.Tensor
    counts: list[int]
    evaluated: list[int]
    colors: torch.Tensor | None = None
    per_level: list[int] = field(default_factory=list)

    def object_points(self, i: int) -> torch.Tensor:
        """The real points (counts[i], 3) of object i."""
        return self.points[i, : self.counts[i]]


def _check(z_sdf: torch.Tensor, start_lod: int, end_lod: int) -> None:
    if z_sdf.ndim != 2:
        raise ShapoError(f"z_sdf: expected shape (B, D), got {tuple(z_sdf.shape)}")
    if not 1 <= start_lod <= end_lod <= 10:
        raise ShapoError(f"octree: need 1 <= start_lod ({start_lod}) <= end_lod ({end_lod}) <= 10")


def _grid_centres(lod: int, device: torch.device, dtype: torch.dtype) -> torch.Tensor:
    """Centres (8^lod, 3) of the dense grid of 2^lod cells per axis over the canonical cube."""
    n = 2**lod
    h = 2 * CUBE_HALF / n
    ax = -CUBE_HALF + h * (torch.arange(n, device=device, dtype=dtype) + 0.5)
    return torch.stack(torch.meshgrid(ax, ax, ax, indexing="ij"), dim=-1).reshape(-1, 3)


def _pad(lists: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    """Ragged (n_i, 3) tensors -> padded (B, max n, 3) (pads repeat a point, or the origin) and valid mask."""
    m = max(1, max(len(x) for x in lists))
    ref = lists[0]
    out = torch.zeros(len(lists), m, 3, dtype=ref.dtype, device=ref.device)
    valid = torch.zeros(len(lists), m, dtype=torch.bool, device=ref.device)
    for i, x in enumerate(lists):
        out[i, : len(x)] = x
        valid[i, : len(x)] = True
    return out, valid


@torch.no_grad()
def octree_cells(
    sdf: SDFFn,
    z_sdf: torch.Tensor,
    start_lod: int = 3,
    end_lod: int = 6,
    occupancy: float = 1.0,
) -> tuple[list[torch.Tensor], list[int], list[int]]:
    """The occupancy search of Algorithm 1 (no gradients).

    Returns, per object, the centres (n_i, 3) of the occupied cells at ``end_lod``; the network evaluations per
    object; and the cells evaluated per level (all objects). A cell of size h is occupied when
    ``|G(centre)| < occupancy * h`` (the paper's test; the exact test for a true SDF is ``sqrt(3)/2 * h``).
    """
    _check(z_sdf, start_lod, end_lod)
    B = z_sdf.shape[0]
    dev, dt = z_sdf.device, z_sdf.dtype
    z = z_sdf.detach()
    base = _grid_centres(start_lod, dev, dt)
    cells = [base] * B
    evaluated = [0] * B
    per_level: list[int] = []
    offsets = torch.tensor(
        [[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=dt, device=dev
    )  # (8, 3) child-centre directions
    for lod in range(start_lod, end_lod + 1):
        h = 2 * CUBE_HALF / 2**lod
        x, valid = _pad(cells)
        s = sdf(x, z)
        per_level.append(int(valid.sum()))
        keep = valid & (s.abs() < occupancy * h)
        kept = [x[i][keep[i]] for i in range(B)]
        for i in range(B):
            evaluated[i] += len(cells[i])
        if lod == end_lod:
            return kept, evaluated, per_level
        # Each kept cell of size h splits into 8 children of size h/2 whose centres sit at +-h/4.
        cells = [(c[:, None, :] + offsets * (h / 4)).reshape(-1, 3) for c in kept]
    raise AssertionError("unreachable")


def project_to_surface(
    sdf: SDFFn,
    x: torch.Tensor,
    z_sdf: torch.Tensor,
    normal_grad: bool = False,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Differentiable zero-isosurface projection (ShAPO Eq. 3): x (B, M, 3) -> (p, n, s).

    p (B, M, 3) = x - n * s with n (B, M, 3) = dG/dx normalized and s (B, M) = G(x, z_sdf); p carries gradients
    to z_sdf through s. ``normal_grad=True`` also differentiates the normal with respect to z_sdf (a second-order
    graph, about twice the cost); for a ReLU SDF network dn/dz is zero almost everywhere, so it only matters for
    smooth activations (the refinement leaves it off; the gradient tests use it for their analytic SDFs). x is
    treated as a constant (the grid).
    """
    xg = x.detach().requires_grad_(True)
    with torch.enable_grad():
        s = sdf(xg, z_sdf)
        # retain_graph: s is used again in p, and its graph carries the gradient to z_sdf.
        (grad,) = torch.autograd.grad(s.sum(), xg, create_graph=normal_grad, retain_graph=True)
    n = torch.nn.functional.normalize(grad, dim=-1, eps=1e-8)
    p = x.detach() - n * s[..., None]
    return p, n, s


def _subsample(
    cells: list[torch.Tensor],
    max_points: int | None,
    generator: torch.Generator | Sequence[torch.Generator] | None,
):
    """At most ``max_points`` of each object's cells; ``generator``: one for all, or one per object."""
    if max_points is None:
        return cells
    gens = list(generator) if isinstance(generator, Sequence) else [generator] * len(cells)
    if len(gens) != len(cells):
        raise ValueError(f"{len(gens)} generators for {len(cells)} objects")
    out = []
    for c, gen in zip(cells, gens, strict=True):
        if len(c) > max_points:
            idx = torch.randperm(len(c), generator=gen)[:max_points].to(c.device)
            c = c[idx]
        out.append(c)
    return out


def octree_extract(
    sdf: SDFFn,
    z_sdf: torch.Tensor,
    start_lod: int = 3,
    end_lod: int = 6,
    texture: TextureFn | None = None,
    z_tex: torch.Tensor | None = None,
    occupancy: float = 1.0,
    max_points: int | None = None,
    generator: torch.Generator | Sequence[torch.Generator] | None = None,
) -> SurfacePoints:
    """Algorithm 1: surface points, normals and (with ``texture`` and ``z_tex``) colours of B objects.

    z_sdf (B, D), z_tex (B, D). ``max_points`` draws at most that many of the occupied cells per object (uniformly,
    with ``generator``: one for the batch, or B, one per object) before the projection, which is what a refinement
    step pays for.
    """
    cells, evaluated, per_level = octree_cells(sdf, z_sdf, start_lod, end_lod, occupancy)
    cells = _subsample(cells, max_points, generator)
    return _finish(sdf, z_sdf, cells, evaluated, per_level, texture, z_tex)


def _finish(sdf, z_sdf, cells, evaluated, per_level, texture, z_tex) -> SurfacePoints:
    counts = [len(c) for c in cells]
    x, valid = _pad(cells)
    p, n, s = project_to_surface(sdf, x, z_sdf)
    colors = None
    if texture is not None:
        if z_tex is None:
            raise ShapoError("octree_extract: a texture field needs z_tex")
        colors = texture(p, z_sdf, z_tex)
    return SurfacePoints(p, n, s, valid, counts, evaluated, colors, per_level)


__all__ = ["CUBE_HALF", "SurfacePoints", "octree_cells", "octree_extract", "project_to_surface"]
