"""The procedural object libraries: one parametric, seeded generator per NOCS category and library.

``generate_object(category, seed, library)`` returns a watertight, vertex-coloured ``ObjectMesh`` in the NOCS
canonical frame (centred on its tight bbox, y up, bbox diagonal 1), reproducible from (library, category,
seed): byte for byte on one CPU, and across CPUs up to the last bit of some vertices (numpy's SIMD kernels of
sin/cos differ there; ``digest.VERTEX_QUANTUM``). ``FACING`` documents each category's fixed canonical
orientation (the same in both libraries).

Libraries: ``classic``, the objects the shipped prior and detector were trained on (the default, frozen by
tests/data/object_digests.json), and ``wide`` (``shapes.wide``), sampled from measured real-world
dimensions, materials and photographic labels (docs/object_library.md).
"""

from __future__ import annotations

from collections.abc import Callable

from shapo_cli.categories import CATEGORIES
from shapo_cli.errors import ShapoError
from shapo_cli.mesh import ObjectMesh
from shapo_cli.synth.shapes import bottle, bowl, camera, can, laptop, mug

_GENERATORS: dict[str, Callable[[int], ObjectMesh]] = {
    "bottle": bottle.generate,
    "bowl": bowl.generate,
    "camera": camera.generate,
    "can": can.generate,
    "laptop": laptop.generate,
    "mug": mug.generate,
}
assert tuple(_GENERATORS) == CATEGORIES

#: The object libraries, the default first.
LIBRARIES: tuple[str, ...] = ("classic", "wide")

#: One line per category describing its canonical facing (see each module's docstring).
FACING: dict[str, str] = {
    "bottle": bottle.FACING,
    "bowl": bowl.FACING,
    "camera": camera.FACING,
    "can": can.FACING,
    "laptop": laptop.FACING,
    "mug": mug.FACING,
}


def check_library(library: str) -> str:
    """``library`` if it names one of ``LIBRARIES``, else ShapoError."""
    if library not in LIBRARIES:
        raise ShapoError(f"unknown object library {library!r}; expected one of {', '.join(LIBRARIES)}")
    return library


def generate_object(category: str, seed: int, library: str = "classic") -> ObjectMesh:
    """The procedural instance ``(category, seed)`` of ``library``: a watertight coloured mesh in the NOCS
    canonical frame.

    ``name`` is ``instance_name(category, seed, library)``; the same inputs give the same arrays (module
    docstring). Wide instances also carry ``meta["size_m"]`` (their real bbox diagonal, metres) and
    ``meta["material"]``.
    Raises ShapoError for an unknown category or library or a negative seed.
    """
    gen = _GENERATORS.get(category)
    if gen is None:
        raise ShapoError(f"unknown object category {category!r}; expected one of {', '.join(CATEGORIES)}")
    if int(seed) != seed or seed < 0:
        raise ShapoError(f"object seed must be a non-negative integer, got {seed!r}")
    if check_library(library) == "wide":
        from shapo_cli.synth.shapes.wide import generate_wide

        return generate_wide(category, int(seed))
    return gen(int(seed))


__all__ = ["FACING", "LIBRARIES", "check_library", "generate_object"]
