"""The two implicit fields of ShAPO's prior (§3.3): the SDF G(x, z_sdf) and the texture field t(x, z_sdf, z_tex).

Both are batched over objects and differentiable with respect to points and codes:
``SDFField(points (B, N, 3), z_sdf (B, D)) -> (B, N)`` and
``TextureField(points (B, N, 3), z_sdf (B, D), z_tex (B, D)) -> (B, N, 3)`` in [0, 1].
Points are in the NOCS canonical frame (bbox diagonal 1, shapes inside [-0.5, 0.5]^3).

The first layer is split, ``W [gamma(x); z] = W_x gamma(x) + W_z z``, so the code term is computed once per
object rather than once per point: the same function, a fraction of the cost when N is large.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from shapo_cli.errors import ShapoError
from shapo_cli.prior.config import SDFNetConfig, TextureNetConfig


def field_device(field) -> torch.device:
    """The device of a field's parameters (CPU for a field without any, e.g. an analytic one)."""
    first = next(field.parameters(), None) if isinstance(field, nn.Module) else None
    return first.device if first is not None else torch.device("cpu")


def fourier_features(x: torch.Tensor, octaves: int) -> torch.Tensor:
    """gamma(x) (..., 3) -> (..., 3 + 6 * octaves): [x, sin(2^k pi x), cos(2^k pi x)] for k < octaves."""
    if octaves <= 0:
        return x
    freqs = (2.0 ** torch.arange(octaves, dtype=x.dtype, device=x.device)) * math.pi
    xb = x[..., None, :] * freqs[:, None]  # (..., L, 3)
    enc = torch.cat([torch.sin(xb), torch.cos(xb)], dim=-1).flatten(-2)
    return torch.cat([x, enc], dim=-1)


def _check_inputs(points: torch.Tensor, codes: list[tuple[str, torch.Tensor]], dim: int) -> None:
    if points.ndim != 3 or points.shape[-1] != 3:
        raise ShapoError(f"points: expected shape (B, N, 3), got {tuple(points.shape)}")
    for name, z in codes:
        if z.ndim != 2 or z.shape[0] != points.shape[0] or z.shape[1] != dim:
            raise ShapoError(f"{name}: expected shape ({points.shape[0]}, {dim}), got {tuple(z.shape)}")


class SDFField(nn.Module):
    """G(x, z_sdf) -> signed distance (canonical units; negative inside), DeepSDF-style auto-decoder MLP."""

    def __init__(self, cfg: SDFNetConfig) -> None:
        super().__init__()
        if cfg.activation not in ("relu", "softplus"):
            raise ShapoError(f"SDF activation {cfg.activation!r}: expected relu or softplus")
        if any(not 0 < k < cfg.depth for k in cfg.skip):
            raise ShapoError(f"SDF skip layers {cfg.skip} must lie in 1..{cfg.depth - 1}")
        self.cfg = cfg
        n_enc = 3 + 6 * cfg.pe_octaves
        w = cfg.width
        self.in_x = nn.Linear(n_enc, w, bias=False)
        self.in_z = nn.Linear(cfg.latent_dim, w)
        self.hidden = nn.ModuleList(nn.Linear(w, w) for _ in range(cfg.depth - 1))
        self.skip_x = nn.ModuleDict({str(k): nn.Linear(n_enc, w, bias=False) for k in cfg.skip})
        self.skip_z = nn.ModuleDict({str(k): nn.Linear(cfg.latent_dim, w, bias=False) for k in cfg.skip})
        self.out = nn.Linear(w, 1)
        self.act = nn.ReLU() if cfg.activation == "relu" else nn.Softplus(beta=100.0)
        # Start near the SDF of a sphere of radius ~0.25 rather than of nothing (geometric init, Atzmon & Lipman
        # 2020, loosely): a small output layer and a positive bias keep early steps from collapsing to one sign.
        with torch.no_grad():
            self.out.weight.mul_(0.1)
            self.out.bias.fill_(0.1)

    def forward(self, points: torch.Tensor, z_sdf: torch.Tensor) -> torch.Tensor:
        """points (B, N, 3), z_sdf (B, D) -> sdf (B, N)."""
        _check_inputs(points, [("z_sdf", z_sdf)], self.cfg.latent_dim)
        enc = fourier_features(points, self.cfg.pe_octaves)
        # In place: each pre-activation is a fresh tensor that nothing else reads (a linear layer's backward needs
        # its input and weight, not its output; ReLU's needs its output), which saves a copy of every hidden
        # activation per layer - memory traffic that cost a quarter of the matmul time on a CPU.
        h = self._act_(self.in_x(enc).add_(self.in_z(z_sdf)[:, None, :]))
        for k, layer in enumerate(self.hidden, start=1):
            pre = layer(h)
            if str(k) in self.skip_x:
                pre = pre.add_(self.skip_x[str(k)](enc)).add_(self.skip_z[str(k)](z_sdf)[:, None, :])
            h = self._act_(pre)
        return self.out(h)[..., 0]

    def _act_(self, x: torch.Tensor) -> torch.Tensor:
        return torch.relu_(x) if self.cfg.activation == "relu" else self.act(x)


class _Sine(nn.Module):
    def __init__(self, n_in: int, n_out: int, omega0: float) -> None:
        super().__init__()
        self.linear = nn.Linear(n_in, n_out)
        self.omega0 = omega0
        bound = (
            math.sqrt(6.0 / n_in) / omega0
        )  # SIREN's init: unit-variance pre-activations layer after layer
        nn.init.uniform_(self.linear.weight, -bound, bound)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return torch.sin(self.omega0 * self.linear(h))


class TextureField(nn.Module):
    """t(x, z_sdf, z_tex) -> rgb in [0, 1]: a SIREN whose first layer sees omega0 * W_x x + W_z [z_sdf; z_tex].

    The frequency omega0_first multiplies only the coordinate term; the codes enter as a per-object phase, so a
    small step in z changes colours smoothly (a large omega0 on the codes makes latent fitting chaotic).
    """

    def __init__(self, cfg: TextureNetConfig) -> None:
        super().__init__()
        self.cfg = cfg
        w = cfg.width
        self.in_x = nn.Linear(3, w)
        self.in_z = nn.Linear(2 * cfg.latent_dim, w, bias=False)
        nn.init.uniform_(self.in_x.weight, -1.0 / 3.0, 1.0 / 3.0)  # SIREN first layer: U(-1/n, 1/n), n = 3
        nn.init.uniform_(self.in_z.weight, -1.0, 1.0)
        self.hidden = nn.ModuleList(_Sine(w, w, cfg.omega0_hidden) for _ in range(cfg.depth))
        self.out = nn.Linear(w, 3)
        bound = math.sqrt(6.0 / w) / cfg.omega0_hidden
        nn.init.uniform_(self.out.weight, -bound, bound)
        nn.init.zeros_(self.out.bias)

    def forward(self, points: torch.Tensor, z_sdf: torch.Tensor, z_tex: torch.Tensor) -> torch.Tensor:
        """points (B, N, 3), z_sdf (B, D), z_tex (B, D) -> rgb (B, N, 3) in [0, 1]."""
        d = self.cfg.latent_dim
        _check_inputs(points, [("z_sdf", z_sdf), ("z_tex", z_tex)], d)
        phase = self.in_z(torch.cat([z_sdf, self.cfg.code_scale * z_tex], dim=-1))[:, None, :]
        h = torch.sin(self.cfg.omega0_first * self.in_x(points) + phase)
        for layer in self.hidden:
            h = layer(h)
        return torch.sigmoid(self.out(h))


__all__ = ["SDFField", "TextureField", "field_device", "fourier_features"]
