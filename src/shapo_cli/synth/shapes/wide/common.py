"""Shared pieces of the wide object library: drawing a real-world size, materials, photographic labels."""

from __future__ import annotations

import numpy as np

from shapo_cli.mesh import ObjectMesh, sample_texture
from shapo_cli.synth import textures
from shapo_cli.synth.shapes import common as c
from shapo_cli.synth.shapes.wide.ranges import DIMENSION_JITTER
from shapo_cli.synth.splits import instance_name

#: Material kinds -> ranges of (specular weight, Phong shininess, metallic, transparency) the renderer uses
#: (``synth.render.Material``): matte paper and stoneware, satin plastics, glossy glazes and lacquers,
#: metal (highlights take the surface colour), transparent-looking glass and PET.
MATERIALS: dict[str, tuple[tuple[float, float], ...]] = {
    "matte": ((0.02, 0.08), (4.0, 10.0), (0.0, 0.0), (0.0, 0.0)),
    "satin": ((0.1, 0.25), (12.0, 25.0), (0.0, 0.0), (0.0, 0.0)),
    "glossy": ((0.3, 0.6), (30.0, 90.0), (0.0, 0.0), (0.0, 0.0)),
    "metallic": ((0.5, 0.9), (20.0, 60.0), (0.6, 0.9), (0.0, 0.0)),
    "transparent": ((0.4, 0.8), (60.0, 120.0), (0.0, 0.0), (0.5, 0.8)),
}


def wide_rng(category: str, seed: int) -> np.random.Generator:
    """The generator of one wide instance (a stream apart from the classic library's)."""
    return c.object_rng(f"wide/{category}", seed)


def pick(rng: np.random.Generator, table: dict) -> tuple[str, tuple]:
    """A random row (name, values) of one of ``ranges``' tables."""
    names = list(table)
    name = names[int(rng.integers(len(names)))]
    return name, table[name]


def jitter(rng: np.random.Generator, value: float, amount: float = DIMENSION_JITTER) -> float:
    """``value`` times a uniform factor in [1 - amount, 1 + amount]."""
    return float(value) * float(rng.uniform(1.0 - amount, 1.0 + amount))


def material(rng: np.random.Generator, kind: str) -> dict[str, float]:
    """A material of ``kind`` (``MATERIALS``) as the dict ``synth.render.Material`` takes."""
    spec, shine, metal, transp = (float(rng.uniform(*r)) for r in MATERIALS[kind])
    return {"kind": kind, "specular": spec, "shininess": shine, "metallic": metal, "transparency": transp}


def label_colors(rng: np.random.Generator, u: np.ndarray, v: np.ndarray, aspect: float) -> np.ndarray:
    """Colours (N, 3) float in [0, 1] of a printed photographic label at label coordinates (N,) u (around,
    [0, 1)) and v (up, [0, 1]); ``aspect``: the label's width over its height (``textures.print_label``)."""
    img = textures.print_label(rng, aspect)
    return sample_texture(img, np.stack([u, v], axis=1)).astype(np.float64)


def finish(
    category: str, seed: int, part: c.Part, meta: dict, metres_per_unit: float, mat: dict[str, float]
) -> ObjectMesh:
    """``shapes.common.finish`` plus the wide library's name, real size (``meta["size_m"]``) and material."""
    diag = float(np.linalg.norm(part.vertices.max(0) - part.vertices.min(0)))
    mesh = c.finish(category, seed, part, meta)
    mesh.name = instance_name(category, seed, library="wide")
    mesh.meta.update({"library": "wide", "size_m": diag * metres_per_unit, "material": dict(mat)})
    return mesh
