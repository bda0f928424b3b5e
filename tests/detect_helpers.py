"""Shared fixtures of the detector tests: tiny synth folders, fake code tables and prior files (made on the fly)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from shapo_cli.detect.data import CodeTable
from shapo_cli.synth.config import SynthConfig
from shapo_cli.synth.dataset import generate_dataset
from shapo_cli.types import REAL275_INTRINSICS


def make_synth(root: Path, frames: int = 8, seed: int = 0, factor: float = 0.5, split: str = "train") -> Path:
    """A small synth folder (REAL275 camera scaled by ``factor``; 1-3 objects, two instances per category)."""
    cfg = SynthConfig(
        intrinsics=REAL275_INTRINSICS.scaled(factor),
        objects_per_frame=(1, 3),
        instances_per_category=2,
        frames_per_scene=2,
    )
    generate_dataset(root, cfg, frames, seed=seed, split=split, contact_sheet=False)
    return root


def instance_names(root: Path) -> set[str]:
    names = set()
    for p in Path(root).rglob("*_poses.json"):
        names |= {o["model_id"] for o in json.loads(p.read_text())["objects"]}
    return names


def fake_codes(names: set[str], seed: int = 0, dim: int = 64) -> CodeTable:
    rng = np.random.default_rng(seed)
    return CodeTable(
        {
            n: (rng.normal(0, 0.1, dim).astype(np.float32), rng.normal(0, 0.1, dim).astype(np.float32))
            for n in sorted(names)
        },
        "<fake>",
    )


def fake_prior_file(path: Path, names: set[str], seed: int = 0) -> Path:
    """A prior database with random codes for ``names``, written with the prior module's own API."""
    from shapo_cli.prior.config import preset
    from shapo_cli.prior.database import Prior, save_prior
    from shapo_cli.prior.fields import SDFField, TextureField

    cfg = preset("tiny")
    names = sorted(names)
    g = torch.Generator().manual_seed(seed)
    prior = Prior(
        cfg,
        SDFField(cfg.sdf),
        TextureField(cfg.texture),
        names,
        [n.rpartition("_")[0] for n in names],
        0.1 * torch.randn(len(names), cfg.sdf.latent_dim, generator=g),
        0.1 * torch.randn(len(names), cfg.texture.latent_dim, generator=g),
    )
    return save_prior(prior, path)


def sphere_prior_file(path: Path, names: list[str], steps: int = 200, radius: float = 0.3) -> Path:
    """A tiny prior whose SDF is fitted in about a second to a sphere, with zero codes for ``names``
    (``category_SEED``): enough for smoke tests of refinement and the pipeline."""
    from shapo_cli.prior.config import preset
    from shapo_cli.prior.database import Prior, save_prior
    from shapo_cli.prior.fields import SDFField, TextureField

    torch.manual_seed(0)
    cfg = preset("tiny")
    sdf, tex = SDFField(cfg.sdf), TextureField(cfg.texture)
    opt = torch.optim.Adam(sdf.parameters(), lr=3e-3)
    z = torch.zeros(1, cfg.sdf.latent_dim)
    for _ in range(steps):
        x = torch.rand(1, 1024, 3) - 0.5
        loss = (sdf(x, z) - (x.norm(dim=-1) - radius)).abs().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    n = len(names)
    prior = Prior(
        cfg,
        sdf,
        tex,
        list(names),
        [name.rpartition("_")[0] for name in names],
        torch.zeros(n, cfg.sdf.latent_dim),
        torch.zeros(n, cfg.texture.latent_dim),
    )
    return save_prior(prior, path)
