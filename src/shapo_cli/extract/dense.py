"""Dense ordinary-grid surface extraction, the baseline of ShAPO's Table 4 (sdflabel's sampling).

Evaluate G at every node of a ``resolution^3`` grid over the canonical cube (no gradients, in chunks), keep the
nodes in the narrow band ``|G| < band`` (the paper's 0.03), then project them onto the zero level set exactly as
the octree does. Same interface and output as ``octree_extract``.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from shapo_cli.errors import ShapoError
from shapo_cli.extract.octree import CUBE_HALF, SDFFn, SurfacePoints, TextureFn, _finish, _subsample


def grid_nodes(
    resolution: int, device: torch.device | None = None, dtype: torch.dtype = torch.float32
) -> torch.Tensor:
    """Nodes (resolution^3, 3) of the regular grid spanning the canonical cube, end points included."""
    ax = torch.linspace(-CUBE_HALF, CUBE_HALF, resolution, device=device, dtype=dtype)
    return torch.stack(torch.meshgrid(ax, ax, ax, indexing="ij"), dim=-1).reshape(-1, 3)


@torch.no_grad()
def dense_cells(
    sdf: SDFFn, z_sdf: torch.Tensor, resolution: int = 60, band: float = 0.03, chunk: int = 65536
) -> tuple[list[torch.Tensor], list[int]]:
    """Grid nodes with ``|G| < band``, per object, and the evaluations per object (resolution^3)."""
    if z_sdf.ndim != 2:
        raise ShapoError(f"z_sdf: expected shape (B, D), got {tuple(z_sdf.shape)}")
    if not 4 <= resolution <= 512:
        raise ShapoError(f"dense grid: resolution {resolution} outside 4..512")
    if band <= 0:
        raise ShapoError(f"dense grid: band must be positive, got {band}")
    nodes = grid_nodes(resolution, z_sdf.device, z_sdf.dtype)
    B = z_sdf.shape[0]
    z = z_sdf.detach()
    kept: list[list[torch.Tensor]] = [[] for _ in range(B)]
    for i in range(0, len(nodes), chunk):
        x = nodes[i : i + chunk]
        s = sdf(x[None].expand(B, -1, -1), z)
        for b in range(B):
            kept[b].append(x[s[b].abs() < band])
    return [torch.cat(k) for k in kept], [len(nodes)] * B


def dense_extract(
    sdf: SDFFn,
    z_sdf: torch.Tensor,
    resolution: int = 60,
    band: float = 0.03,
    texture: TextureFn | None = None,
    z_tex: torch.Tensor | None = None,
    max_points: int | None = None,
    generator: torch.Generator | Sequence[torch.Generator] | None = None,
    chunk: int = 65536,
) -> SurfacePoints:
    """Narrow-band grid points projected onto the surface, with normals and colours; see ``octree_extract``."""
    cells, evaluated = dense_cells(sdf, z_sdf, resolution, band, chunk)
    cells = _subsample(cells, max_points, generator)
    return _finish(sdf, z_sdf, cells, evaluated, [sum(evaluated)], texture, z_tex)


__all__ = ["dense_cells", "dense_extract", "grid_nodes"]
