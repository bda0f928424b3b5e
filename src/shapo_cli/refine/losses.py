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

from dataclasses import dataclass, fields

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


@dataclass(eq=False)
class ObservationBatch:
    """What the refinement sees of B objects in one iteration: fixed-size padded tensors, camera frame, metres.

    points (B, N, 3), colors (B, N, 3) in [0, 1], valid (B, N): observed depth points; free (B, F, S, 3), free_valid
    (B, F): S points on each of F free-space rays; support (B, P, S, 3), support_valid (B, P): columns beneath the
    supporting plane (None: no support term); holes (B, H, 3), holes_valid (B, H): mask pixels without depth, Chamfer
    targets only (None: none). Built by ``refine.optimizer.ObservationSampler``.
    """

    points: torch.Tensor
    colors: torch.Tensor
    valid: torch.Tensor
    free: torch.Tensor
    free_valid: torch.Tensor
    support: torch.Tensor | None = None
    support_valid: torch.Tensor | None = None
    holes: torch.Tensor | None = None
    holes_valid: torch.Tensor | None = None

    def rows(self, idx: list[int]) -> ObservationBatch:
        """The batch of the objects ``idx`` (indices into this batch)."""

        def pick(t: torch.Tensor | None) -> torch.Tensor | None:
            return None if t is None else t[idx]

        return ObservationBatch(
            *(pick(getattr(self, f.name)) for f in fields(self))  # type: ignore[arg-type]
        )


@dataclass(eq=False)
class PoseBatch:
    """Camera-from-object similarity of B objects: X = R (s x) + t; R (B, 3, 3), t (B, 3), s (B,)."""

    R: torch.Tensor
    t: torch.Tensor
    s: torch.Tensor

    def to_canonical(self, P: torch.Tensor) -> torch.Tensor:
        return to_canonical(P, self.R, self.t, self.s)


def surface_term(g: torch.Tensor, valid: torch.Tensor, huber_delta: float) -> torch.Tensor:
    """(B,) mean Huber(G) at the observed points: g (B, N) there, valid (B, N)."""
    return _masked_mean(_huber(g, huber_delta), valid)


def ray_term(g: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """(B,) mean over rays of relu(-min G along the ray): g (B, R, S), valid (B, R). A ray is violated when the
    model reaches it anywhere (free-space rays, support columns)."""
    ray_min = g.min(dim=-1).values if g.shape[1] * g.shape[2] else g.new_zeros(g.shape[0], 0)
    return _masked_mean(torch.relu(-ray_min), valid[:, : ray_min.shape[1]])


def color_term(
    texture,
    x_obs: torch.Tensor,
    z_sdf: torch.Tensor,
    z_tex: torch.Tensor,
    colors: torch.Tensor,
    valid: torch.Tensor,
) -> torch.Tensor:
    """(B,) colour MSE of t(x_obs) against the pixel colours; x_obs (B, M, 3) canonical, colors (B, M, 3).

    Colour moves only the appearance: a wrong initial z_tex must not drag pose or shape to explain it (the paper's
    separate shape and colour objectives, §3.5), so x and z_sdf enter detached.
    """
    rgb = texture(x_obs.detach().clamp(-CUBE_HALF, CUBE_HALF), z_sdf.detach(), z_tex)
    return _masked_mean(((rgb - colors) ** 2).mean(-1), valid)


def fast_losses(
    sdf,
    texture,
    z_sdf: torch.Tensor,
    z_tex: torch.Tensor,
    pose: PoseBatch,
    obs: ObservationBatch,
    *,
    observed: bool = True,
    with_color: bool = True,
    huber_delta: float = 0.0,
    color_points: int = 0,
) -> dict[str, torch.Tensor]:
    """Per-object (B,) ``surface``, ``free``, ``support`` and ``color`` terms; one SDF pass over all their points.

    ``surface`` (``surface_term``) is the Huber penalty of G with ``huber_delta`` (canonical units; 0: plain squared
    G). A squared penalty matters: with |G| the observed faces pin the model so hard that the weak free-space term
    cannot pull it out of the "same visible faces, larger object" valley. ``free`` and ``support`` (when
    ``obs.support`` is given) are ``ray_term`` on the free-space rays and the support columns; ``color``
    (``color_term``, ``with_color``) on the first ``color_points`` observed points (0: all; a cheaper texture
    pass). ``observed=False`` leaves the observed points out (the paper mode: no surface or colour term here).
    """
    n = obs.points.shape[1] if observed else 0
    B = obs.points.shape[0]
    F, S = obs.free.shape[1:3]
    parts = [obs.points[:, :n], obs.free.reshape(B, F * S, 3)]
    P = S2 = 0
    if obs.support is not None:
        P, S2 = obs.support.shape[1:3]
        parts.append(obs.support.reshape(B, P * S2, 3))
    x = pose.to_canonical(torch.cat(parts, dim=1))
    g = bounded_sdf(sdf, x, z_sdf)
    out = {}
    if observed:
        out["surface"] = surface_term(g[:, :n], obs.valid[:, :n], huber_delta)
    out["free"] = ray_term(g[:, n : n + F * S].reshape(B, F, S), obs.free_valid)
    if obs.support is not None and obs.support_valid is not None:
        out["support"] = ray_term(g[:, n + F * S : n + F * S + P * S2].reshape(B, P, S2), obs.support_valid)
    if observed and with_color:
        m = n if color_points <= 0 else min(n, color_points)
        out["color"] = color_term(texture, x[:, :m], z_sdf, z_tex, obs.colors[:, :m], obs.valid[:, :m])
    return out


def visible_mask(surface: SurfacePoints, R: torch.Tensor, t: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    """(B, M) bool: real surface points whose outward normal faces the camera."""
    origin = -torch.einsum("bji,bj->bi", R, t) / s[:, None]  # camera centre in the canonical frame
    view = surface.points.detach() - origin[:, None, :]
    cos = (surface.normals.detach() * view).sum(-1)
    return surface.valid & (cos < 0)


def paper_losses(
    surface: SurfacePoints,
    pose: PoseBatch,
    obs: ObservationBatch,
    *,
    with_color: bool = True,
    visible_only: bool = True,
) -> dict[str, torch.Tensor]:
    """Per-object (B,) visibility-aware ``chamfer`` and ``color`` terms on extracted surface points.

    ``visible_only=False`` matches every model point (observations of the whole object, e.g. Table 4's fits).
    ``obs.holes``: stand-ins for the mask's pixels without depth, extra targets of the model -> observed half only
    (a model point there is seen, its depth is not).
    """
    R, t, s = pose.R, pose.t, pose.s
    obs_valid, obs_colors, hole_valid = obs.valid, obs.colors, obs.holes_valid
    x_obs = to_canonical(obs.points, R, t, s)  # (B, N, 3)
    x_hole = to_canonical(obs.holes, R, t, s) if obs.holes is not None else None
    vis = visible_mask(surface, R, t, s) if visible_only else surface.valid  # (B, M)
    chamfer, color = [], []
    zero = x_obs.sum() * 0.0
    for b in range(x_obs.shape[0]):
        model = surface.points[b][vis[b]]
        seen = x_obs[b][obs_valid[b]]
        if len(model) == 0 or len(seen) == 0:
            chamfer.append(zero)
            color.append(zero)
            continue
        # Nearest neighbours by k-d tree without gradients (the assignment is piecewise constant), distances
        # with gradients on the matched pairs only: O(N + M) memory instead of an N x M distance matrix.
        targets = seen
        if x_hole is not None and hole_valid is not None and hole_valid[b].any():
            targets = torch.cat([seen, x_hole[b][hole_valid[b]]])
        nn_model, nn_obs = _nearest(seen.detach(), model.detach())
        nn_target = nn_obs if targets is seen else _nearest(targets.detach(), model.detach())[1]
        obs_to_model = ((seen - model[nn_model]) ** 2).sum(-1).mean()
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

    o = obs.double().cpu().numpy()
    m = model.double().cpu().numpy()
    _, nn_model = cKDTree(m).query(o, k=1)
    _, nn_obs = cKDTree(o).query(m, k=1)
    return (
        torch.from_numpy(nn_model.astype(np.int64)).to(obs.device),
        torch.from_numpy(nn_obs.astype(np.int64)).to(obs.device),
    )


def code_losses(z_sdf: torch.Tensor, z_tex: torch.Tensor) -> dict[str, torch.Tensor]:
    """Per-object (B,) mean squared (whitened) code entries: ``code_sdf`` and ``code_tex``."""
    return {"code_sdf": (z_sdf**2).mean(-1), "code_tex": (z_tex**2).mean(-1)}


__all__ = [
    "ObservationBatch",
    "PoseBatch",
    "bounded_sdf",
    "color_term",
    "ray_term",
    "surface_term",
    "code_losses",
    "fast_losses",
    "paper_losses",
    "to_camera",
    "to_canonical",
    "visible_mask",
]
