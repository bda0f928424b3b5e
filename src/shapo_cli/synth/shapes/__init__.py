"""The procedural object library: one parametric, seeded generator per NOCS category.

``generate_object(category, seed)`` returns a watertight, vertex-coloured ``ObjectMesh`` in the NOCS canonical
frame (centred on its tight bbox, y up, bbox diagonal 1), reproducible byte for byte from (category, seed).
``FACING`` documents each category's fixed canonical orientation.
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

#: One line per category describing its canonical facing (see each module's docstring).
FACING: dict[str, str] = {
    "bottle": bottle.FACING,
    "bowl": bowl.FACING,
    "camera": camera.FACING,
    "can": can.FACING,
    "laptop": laptop.FACING,
    "mug": mug.FACING,
}


def generate_object(category: str, seed: int) -> ObjectMesh:
    """The procedural instance ``(category, seed)``: a watertight coloured mesh in the NOCS canonical frame.

    ``name`` is ``instance_name(category, seed)``; the same inputs give byte-identical arrays. Raises
    ShapoError for an unknown category or a negative seed.
    """
    gen = _GENERATORS.get(category)
    if gen is None:
        raise ShapoError(f"unknown object category {category!r}; expected one of {', '.join(CATEGORIES)}")
    if int(seed) != seed or seed < 0:
        raise ShapoError(f"object seed must be a non-negative integer, got {seed!r}")
    return gen(int(seed))


__all__ = ["FACING", "generate_object"]
