"""Refinement losses (ShAPO §3.5), batched over the B objects of a frame; each returns per-object (B,) terms.

Frames: observed points P live in the camera frame (metres); an object's canonical point x lands at
``X = R (s x) + t``, so ``x = R^T (P - t) / s``. Every distance below is in canonical units (metres / s), which
keeps the loss scale independent of the object's size.

- ``fast_losses``: ``surface`` = mean Huber(G(x_obs)) (the observed surface is the zero level set), ``free`` =
  mean over free rays of relu(-min G) (nothing inside the object where the camera saw through), ``color`` =
  mean squared error of t(x_obs) against the pixel colours; ``support`` = the free-space penalty on columns just
  beneath the supporting plane (``observe._support_columns``).
- ``paper_losses``: on surface points extracted by the octree (or the dense grid): keep those facing the camera
  (``n . (p - o) < 0`` with o the camera centre in the canonical frame), ``chamfer`` = mean squared distance
  observed -> nearest visible model point plus visible model point -> nearest observed point (the first stops
  the model from shrinking away from what is seen, the second from growing where nothing is seen), ``color`` =
  squared colour error of each visible model point against its nearest observed pixel. Mask pixels without depth
  (``observe._hole_points``) are extra targets of the model -> observed half only.
- ``code_losses``: the Gaussian prior of the category's codes, mean u^2 of the whitened codes.
"""

from __future__ import annotations

import numpy as np
import torch

from shapo_cli.extract.octree import CUBE_HALF, SurfacePoints


def to_canonical(P: torch.Tensor, R: torch.Tensor, t: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    """Camera points P (B, N, 3) -> canonical x = R^T (P - t) / s; R (B, 3, 3), t (B, 3), s (B,)."""
    return torch.einsum("bnj,bjk->bnk", P - t[:, None, :], R) / s[:, None, None]


def to_camera(x: torch.Tensor, R: torch.Tensor, t: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    """Canonical points x (B, N, 3) -> camera X = R (s x) + t."""
    return torch.einsum("bkj,bnj->bnk", R, x) * s[:, None, None] + t[:, None, :]


def bounded_sdf(sdf, x: torch.Tensor, z_sdf: torch.Tensor) -> torch.Tensor:
    """G at x, continued outside the canonical cube by the distance to it (the network is not trained there)."""
    xc = x.clamp(-CUBE_HALF, CUBE_HALF)
    return sdf(xc, z_sdf) + (x - xc).norm(dim=-1)


def _masked_mean(v: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Mean over the last axis of v (B, N) where valid (B, N); 0 for an object without valid entries."""
    w = valid.to(v.dtype)
    return (v * w).sum(-1) / w.sum(-1).clamp(min=1.0)


def _huber(g: torch.Tensor, delta: float) -> torch.Tensor:
    """Huber penalty scaled to equal g^2 near 0 (so weights do not depend on delta); g^2 when delta is 0."""
    if delta <= 0:
        return g * g
    a = g.abs()
    return torch.where(a < delta, g * g, 2 * delta * a - delta * delta)


def fast_losses(
    sdf,
    texture,
    z_sdf: torch.Tensor,
    z_tex: torch.Tensor,
    R: torch.Tensor,
    t: torch.Tensor,
    s: torch.Tensor,
    obs_points: torch.Tensor,
    obs_colors: torch.Tensor,
    obs_valid: torch.Tensor,
    free_points: torch.Tensor,
    free_valid: torch.Tensor,
    with_color: bool = True,
    huber_delta: float = 0.0,
    support_points: torch.Tensor | None = None,
    support_valid: torch.Tensor | None = None,
    color_points: int = 0,
) -> dict[str, torch.Tensor]:
    """Per-object (B,) ``surface``, ``free`` and ``color`` terms; one SDF pass over observed + free points.

    ``color_points`` > 0: the colour term on the first that many observed points only (a cheaper texture pass).

    ``surface`` is the Huber penalty of G with ``huber_delta`` (canonical units; 0: plain squared G). A squared
    penalty matters: with |G| the observed faces pin the model so hard that the weak free-space term cannot
    pull it out of the "same visible faces, larger object" valley.

    obs_points (B, N, 3), obs_colors (B, N, 3), obs_valid (B, N); free_points (B, F, S, 3): S points on each
    of F free rays, free_valid (B, F). ``free`` is the mean over rays of relu(-min_s G): a ray is violated
    when the model reaches it anywhere. ``support`` (when support_points (B, P, S2, 3), support_valid (B, P) are
    given) is the same on columns beneath the supporting plane.
    """
    B, n = obs_points.shape[:2]
    F, S = free_points.shape[1:3]
    parts = [obs_points, free_points.reshape(B, F * S, 3)]
    P = S2 = 0
    if support_points is not None:
        P, S2 = support_points.shape[1:3]
        parts.append(support_points.reshape(B, P * S2, 3))
    x = to_canonical(torch.cat(parts, dim=1), R, t, s)
    g = bounded_sdf(sdf, x, z_sdf)
    ray_min = g[:, n : n + F * S].reshape(B, F, S).min(dim=-1).values if F * S else g[:, :0]
    out = {
        "surface": _masked_mean(_huber(g[:, :n], huber_delta), obs_valid),
        "free": _masked_mean(torch.relu(-ray_min), free_valid[:, : ray_min.shape[1]]),
    }
    if support_points is not None and support_valid is not None:
        col_min = (
            g[:, n + F * S : n + F * S + P * S2].reshape(B, P, S2).min(dim=-1).values if P * S2 else g[:, :0]
        )
        out["support"] = _masked_mean(torch.relu(-col_min), support_valid[:, : col_min.shape[1]])
    if with_color:
        # Colour moves only the appearance: a wrong initial z_tex must not drag pose or shape to explain it
        # (the paper's separate shape and colour objectives, §3.5).
        m = n if color_points <= 0 else min(n, color_points)
        xo = x[:, :m].detach().clamp(-CUBE_HALF, CUBE_HALF)
        rgb = texture(xo, z_sdf.detach(), z_tex)
        out["color"] = _masked_mean(((rgb - obs_colors[:, :m]) ** 2).mean(-1), obs_valid[:, :m])
    return out


def visible_mask(surface: SurfacePoints, R: torch.Tensor, t: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    """(B, M) bool: real surface points whose outward normal faces the camera."""
    origin = -torch.einsum("bji,bj->bi", R, t) / s[:, None]  # camera centre in the canonical frame
    view = surface.points.detach() - origin[:, None, :]
    cos = (surface.normals.detach() * view).sum(-1)
    return surface.valid & (cos < 0)


def paper_losses(
    surface: SurfacePoints,
    R: torch.Tensor,
    t: torch.Tensor,
    s: torch.Tensor,
    obs_points: torch.Tensor,
    obs_colors: torch.Tensor,
    obs_valid: torch.Tensor,
    with_color: bool = True,
    visible_only: bool = True,
    hole_points: torch.Tensor | None = None,
    hole_valid: torch.Tensor | None = None,
) -> dict[str, torch.Tensor]:
    """Per-object (B,) visibility-aware ``chamfer`` and ``color`` terms on extracted surface points.

    ``visible_only=False`` matches every model point (observations of the whole object, e.g. Table 4's fits).
    hole_points (B, H, 3), hole_valid (B, H): stand-ins for the mask's pixels without depth, extra targets of the
    model -> observed half only (a model point there is seen, its depth is not).
    """
    x_obs = to_canonical(obs_points, R, t, s)  # (B, N, 3)
    x_hole = to_canonical(hole_points, R, t, s) if hole_points is not None else None
    vis = visible_mask(surface, R, t, s) if visible_only else surface.valid  # (B, M)
    chamfer, color = [], []
    zero = x_obs.sum() * 0.0
    for b in range(x_obs.shape[0]):
        model = surface.points[b][vis[b]]
        obs = x_obs[b][obs_valid[b]]
        if len(model) == 0 or len(obs) == 0:
            chamfer.append(zero)
            color.append(zero)
            continue
        # Nearest neighbours by k-d tree without gradients (the assignment is piecewise constant), distances
        # with gradients on the matched pairs only: O(N + M) memory instead of an N x M distance matrix.
        targets = obs
        if x_hole is not None and hole_valid is not None and hole_valid[b].any():
            targets = torch.cat([obs, x_hole[b][hole_valid[b]]])
        nn_model, nn_obs = _nearest(obs.detach(), model.detach())
        nn_target = nn_obs if targets is obs else _nearest(targets.detach(), model.detach())[1]
        obs_to_model = ((obs - model[nn_model]) ** 2).sum(-1).mean()
        d2 = ((model - targets[nn_target]) ** 2).sum(-1)
        chamfer.append(obs_to_model + d2.mean())
        if with_color and surface.colors is not None:
            target = obs_colors[b][obs_valid[b]][nn_obs]
            color.append(((surface.colors[b][vis[b]] - target) ** 2).mean())
    out = {"chamfer": torch.stack(chamfer)}
    if with_color and surface.colors is not None:
        out["color"] = torch.stack(color)
    return out


def _nearest(obs: torch.Tensor, model: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Indices of each observed point's nearest model point (N,) and each model point's nearest observation (M,)."""
    from scipy.spatial import cKDTree

    o = obs.double().numpy()
    m = model.double().numpy()
    _, nn_model = cKDTree(m).query(o, k=1)
    _, nn_obs = cKDTree(o).query(m, k=1)
    return torch.from_numpy(nn_model.astype(np.int64)), torch.from_numpy(nn_obs.astype(np.int64))


def code_losses(z_sdf: torch.Tensor, z_tex: torch.Tensor) -> dict[str, torch.Tensor]:
    """Per-object (B,) mean squared (whitened) code entries: ``code_sdf`` and ``code_tex``."""
    return {"code_sdf": (z_sdf**2).mean(-1), "code_tex": (z_tex**2).mean(-1)}


__all__ = [
    "bounded_sdf",
    "code_losses",
    "fast_losses",
    "paper_losses",
    "to_camera",
    "to_canonical",
    "visible_mask",
]
