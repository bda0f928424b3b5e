"""The prior database file (ShAPO §3.3): both networks, their configs, per-instance codes, category means, metadata.

This module is the only reader and writer of the file. Layout (a ``torch.save`` dict of tensors and plain
Python values, so that ``torch.load(weights_only=True)`` reads it without executing code):

- ``format``: ``"shapo-prior"``; ``format_version``: ``FORMAT_VERSION``;
- ``config``: ``config_to_dict(PriorConfig)``;
- ``sdf_state`` / ``texture_state``: the fields' state dicts (float32);
- ``names`` (I,), ``categories`` (I,): instance and category names; ``z_sdf`` / ``z_tex``: (I, 64) codes;
- ``category_mean_sdf`` / ``category_mean_tex``: {category: (64,)};
- ``meta``: training metadata (data, timing, final losses, quality report).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import torch

from shapo_cli.categories import CATEGORIES
from shapo_cli.errors import ShapoError
from shapo_cli.io.atomic import atomic_path
from shapo_cli.io.torch_files import load_torch_dict
from shapo_cli.prior.config import PriorConfig, config_from_dict, config_to_dict
from shapo_cli.prior.fields import SDFField, TextureField

FORMAT = "shapo-prior"
FORMAT_VERSION = 1
#: File name of the shipped prior inside the package's data folder.
DEFAULT_PRIOR_NAME = "prior_default.pt"


@dataclass(eq=False)
class Prior:
    """A trained shape/appearance prior: frozen fields plus the codes of every training instance."""

    config: PriorConfig
    sdf: SDFField
    texture: TextureField
    names: list[str]
    categories: list[str]
    z_sdf: torch.Tensor  # (I, D)
    z_tex: torch.Tensor  # (I, D)
    category_mean_sdf: dict[str, torch.Tensor] = field(default_factory=dict)
    category_mean_tex: dict[str, torch.Tensor] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.category_mean_sdf:
            self.category_mean_sdf, self.category_mean_tex = category_means(
                self.categories, self.z_sdf, self.z_tex
            )
        self.sdf.eval().requires_grad_(False)
        self.texture.eval().requires_grad_(False)

    @property
    def latent_dim(self) -> int:
        return self.config.sdf.latent_dim

    def instance_codes(self, name: str) -> tuple[torch.Tensor, torch.Tensor]:
        """(z_sdf (D,), z_tex (D,)) of a training instance; ShapoError naming a few known ones otherwise."""
        try:
            i = self.names.index(name)
        except ValueError:
            sample = ", ".join(self.names[:5])
            raise ShapoError(
                f"instance {name!r} is not in this prior ({len(self.names)} instances, e.g. {sample})"
            ) from None
        return self.z_sdf[i].clone(), self.z_tex[i].clone()

    def category_codes(self, category: str) -> tuple[torch.Tensor, torch.Tensor]:
        """The category-mean (z_sdf (D,), z_tex (D,)); ShapoError for a category the prior has not seen."""
        if category not in self.category_mean_sdf:
            known = ", ".join(sorted(self.category_mean_sdf)) or "none"
            raise ShapoError(f"unknown category {category!r} for this prior; it knows {known}")
        return self.category_mean_sdf[category].clone(), self.category_mean_tex[category].clone()

    def check_code(self, name: str, z: torch.Tensor) -> torch.Tensor:
        """z as a float32 (D,) tensor, or ShapoError naming ``name`` when its length is wrong."""
        z = torch.as_tensor(z, dtype=torch.float32).flatten()
        if z.numel() != self.latent_dim:
            raise ShapoError(f"{name}: expected {self.latent_dim} values, got {z.numel()}")
        if not torch.isfinite(z).all():
            raise ShapoError(f"{name}: contains NaN or inf")
        return z


def category_means(
    categories: list[str], z_sdf: torch.Tensor, z_tex: torch.Tensor
) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """Per-category mean codes, in NOCS category order first, then any others alphabetically."""
    order = [c for c in CATEGORIES if c in categories] + sorted(set(categories) - set(CATEGORIES))
    ms, mt = {}, {}
    for c in order:
        idx = torch.tensor([i for i, x in enumerate(categories) if x == c])
        ms[c] = z_sdf[idx].mean(0)
        mt[c] = z_tex[idx].mean(0)
    return ms, mt


def save_prior(prior: Prior, path: str | os.PathLike) -> Path:
    """Write the database atomically (a temporary file renamed into place); returns the path."""
    path = Path(path)
    blob = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "config": config_to_dict(prior.config),
        "sdf_state": {k: v.detach().clone() for k, v in prior.sdf.state_dict().items()},
        "texture_state": {k: v.detach().clone() for k, v in prior.texture.state_dict().items()},
        "names": list(prior.names),
        "categories": list(prior.categories),
        "z_sdf": prior.z_sdf.detach().float().clone(),
        "z_tex": prior.z_tex.detach().float().clone(),
        "category_mean_sdf": {k: v.detach().clone() for k, v in prior.category_mean_sdf.items()},
        "category_mean_tex": {k: v.detach().clone() for k, v in prior.category_mean_tex.items()},
        "meta": _plain(prior.meta),
    }
    with atomic_path(path) as tmp:
        torch.save(blob, tmp)
    return path


def _plain(meta: dict[str, Any]) -> dict[str, Any]:
    """Metadata as JSON-safe Python values (numpy scalars, paths, versions become numbers or strings), so the
    file stays loadable with ``weights_only=True``."""

    def default(o: Any) -> Any:
        if hasattr(o, "tolist"):
            return o.tolist()
        return str(o)

    return json.loads(json.dumps(meta, default=default))


def default_prior_path() -> Path:
    """Path of the prior shipped in the package (``shapo_cli/data/prior_default.pt``)."""
    return Path(str(resources.files("shapo_cli") / "data" / DEFAULT_PRIOR_NAME))


def load_prior(path: str | os.PathLike | None = None) -> Prior:
    """Read a database (None: the shipped default); ShapoError naming the file when it is missing,
    unreadable, of another format version, or inconsistent."""
    path = default_prior_path() if path is None else Path(path)
    blob = load_torch_dict(path, "prior database", FORMAT)
    version = blob.get("format_version")
    if version != FORMAT_VERSION:
        raise ShapoError(
            f"{path}: prior database format version {version}, this shapo reads version {FORMAT_VERSION}; "
            "retrain it with `shapo fit-prior`"
        )
    try:
        cfg = config_from_dict(blob["config"])
        sdf = SDFField(cfg.sdf)
        sdf.load_state_dict(blob["sdf_state"])
        tex = TextureField(cfg.texture)
        tex.load_state_dict(blob["texture_state"])
        names, cats = list(blob["names"]), list(blob["categories"])
        z_sdf, z_tex = blob["z_sdf"].float(), blob["z_tex"].float()
        if z_sdf.shape != (len(names), cfg.sdf.latent_dim) or z_tex.shape != (
            len(names),
            cfg.texture.latent_dim,
        ):
            raise ValueError(
                f"code tables {tuple(z_sdf.shape)}/{tuple(z_tex.shape)} do not match {len(names)} names"
            )
        return Prior(
            cfg,
            sdf,
            tex,
            names,
            cats,
            z_sdf,
            z_tex,
            dict(blob["category_mean_sdf"]),
            dict(blob["category_mean_tex"]),
            dict(blob.get("meta", {})),
        )
    except ShapoError:
        raise
    except Exception as exc:
        raise ShapoError(f"{path}: corrupt prior database ({type(exc).__name__}: {exc})") from None


__all__ = [
    "DEFAULT_PRIOR_NAME",
    "FORMAT_VERSION",
    "Prior",
    "category_means",
    "default_prior_path",
    "load_prior",
    "save_prior",
]
