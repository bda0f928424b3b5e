"""The wide object library: per-category generators sampled from measured real-world dimensions
(``ranges``), with materials and photographic labels (``common``); docs/object_library.md has the tables and
their sources. Selected with ``library="wide"`` (``shapes.generate_object``), never by default.
"""

from __future__ import annotations

from collections.abc import Callable

from shapo_cli.categories import CATEGORIES
from shapo_cli.mesh import ObjectMesh
from shapo_cli.synth.shapes.wide import bottle, bowl, camera, can, laptop, mug

_GENERATORS: dict[str, Callable[[int], ObjectMesh]] = {
    "bottle": bottle.generate,
    "bowl": bowl.generate,
    "camera": camera.generate,
    "can": can.generate,
    "laptop": laptop.generate,
    "mug": mug.generate,
}


def generate_wide(category: str, seed: int) -> ObjectMesh:
    """The wide instance ``(category, seed)``; arguments checked by ``shapes.generate_object``."""
    return _GENERATORS[category](seed)


assert tuple(_GENERATORS) == CATEGORIES


__all__ = ["generate_wide"]
