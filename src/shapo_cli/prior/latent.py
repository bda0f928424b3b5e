"""Latent fitting of a novel object with both fields frozen (ShAPO §4.3, Table 4 protocol).

Start from the category-mean codes and minimise, with Adam (lr 1e-3, 200 iterations),
``w_shape * mean G(p, z_sdf)^2 + w_tex * mean |t(p, z_sdf, z_tex) - c|^2`` over observed surface points p with
colours c (a random subset each iteration). The same routine serves later stages, which pass points recovered
from depth instead of mesh samples.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from shapo_cli.adam import GroupAdam
from shapo_cli.errors import ShapoError
from shapo_cli.prior.config import LatentFitConfig
from shapo_cli.prior.database import Prior
from shapo_cli.runtime import torch_threads


@dataclass
class LatentFit:
    """Fitted codes z_sdf (D,), z_tex (D,); the loss terms before and after; wall and CPU time in seconds.

    CPU time (the process's, all threads) is what the fit costs on an idle machine; wall time also counts
    waiting for cores that other jobs hold.
    """

    z_sdf: torch.Tensor
    z_tex: torch.Tensor
    initial: dict[str, float]
    final: dict[str, float]
    seconds: float
    cpu_seconds: float = float("nan")


def _as_points(name: str, a: np.ndarray | torch.Tensor) -> torch.Tensor:
    t = torch.as_tensor(np.asarray(a), dtype=torch.float32)
    if t.ndim != 2 or t.shape[1] != 3 or len(t) == 0:
        raise ShapoError(f"{name}: expected a non-empty (N, 3) array, got shape {tuple(t.shape)}")
    return t


def fit_latent(
    prior: Prior,
    points: np.ndarray | torch.Tensor,
    colors: np.ndarray | torch.Tensor | None,
    category: str,
    cfg: LatentFitConfig | None = None,
    z_sdf_init: torch.Tensor | None = None,
    z_tex_init: torch.Tensor | None = None,
    seed: int = 0,
    threads: int = 1,
) -> LatentFit:
    """Fit (z_sdf, z_tex) to surface points (N, 3) in the canonical frame and their colours (N, 3) in [0, 1].

    ``colors=None`` fits the shape only (z_tex stays at its start). Codes start from the category mean unless
    ``z_*_init`` are given. ``threads``: torch CPU threads (small matmuls: one is as fast, and does not stall when
    other jobs share the CPU).
    """
    cfg = cfg or prior.config.latent
    pts = _as_points("points", points)
    cols = None
    if colors is not None:
        cols = _as_points("colors", colors)
        if len(cols) != len(pts):
            raise ShapoError(f"colors: one per point expected, got {len(cols)} for {len(pts)} points")
    mean_sdf, mean_tex = prior.category_codes(category)
    z_sdf = (mean_sdf if z_sdf_init is None else prior.check_code("z_sdf", z_sdf_init)).clone()[None]
    z_tex = (mean_tex if z_tex_init is None else prior.check_code("z_tex", z_tex_init)).clone()[None]
    z_sdf.requires_grad_(True)
    z_tex.requires_grad_(True)
    groups = [{"params": [z_sdf], "lr": cfg.lr}]
    if cols is not None:
        groups.append({"params": [z_tex], "lr": cfg.lr if cfg.lr_texture is None else cfg.lr_texture})
    base_lrs = [g["lr"] for g in groups]
    opt = GroupAdam(groups)
    gen = torch.Generator().manual_seed(seed)
    k = min(cfg.points_per_iteration, len(pts))

    def losses(idx: torch.Tensor) -> dict[str, torch.Tensor]:
        p = pts[idx][None]
        out = {"shape": cfg.shape_weight * (prior.sdf(p, z_sdf) ** 2).mean()}
        if cols is not None:
            zs = z_sdf if cfg.texture_updates_shape else z_sdf.detach()
            out["texture"] = cfg.texture_weight * ((prior.texture(p, zs, z_tex)[0] - cols[idx]) ** 2).mean()
        if cfg.code_reg > 0:
            out["code_reg"] = cfg.code_reg * ((z_sdf**2).sum() + (z_tex**2).sum())
        return out

    with torch_threads(threads):
        t0, c0 = time.perf_counter(), time.process_time()
        eval_idx = torch.randperm(len(pts), generator=gen)[: max(k, min(len(pts), 2048))]
        with torch.no_grad():
            initial = {name: float(v) for name, v in losses(eval_idx).items()}
        n = max(1, cfg.iterations - 1)
        for it in range(cfg.iterations):
            if cfg.lr_final_factor != 1.0:  # geometric decay from lr to lr * lr_final_factor
                for g, lr0 in zip(opt.param_groups, base_lrs, strict=True):
                    g["lr"] = lr0 * cfg.lr_final_factor ** (it / n)
            idx = torch.randint(len(pts), (k,), generator=gen)
            loss = sum(losses(idx).values())
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        with torch.no_grad():
            final = {name: float(v) for name, v in losses(eval_idx).items()}
        seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    return LatentFit(z_sdf.detach()[0], z_tex.detach()[0], initial, final, seconds, cpu)


__all__ = ["LatentFit", "fit_latent"]
