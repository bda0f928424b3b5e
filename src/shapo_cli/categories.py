"""The NOCS category list, shared by every stage (class ids 1..6, symmetry flags)."""

from __future__ import annotations

from shapo_cli.errors import ShapoError

#: NOCS categories in class-id order: class id = index + 1 (0 is background in NOCS).
CATEGORIES: tuple[str, ...] = ("bottle", "bowl", "camera", "can", "laptop", "mug")
CLASS_IDS: dict[str, int] = {name: i + 1 for i, name in enumerate(CATEGORIES)}
#: Rotationally symmetric about the canonical y axis. Mug is symmetric only when its handle is hidden.
SYMMETRIC_CATEGORIES: frozenset[str] = frozenset({"bottle", "bowl", "can"})
#: Height over the larger horizontal extent (y / max(x, z)) of the procedural objects: (min, max) over both
#: libraries, the first 200 train seeds of each category (``scripts/measure_aspects.py``). A laptop's depends on
#: how far its lid is open.
ASPECT_RANGE: dict[str, tuple[float, float]] = {
    "bottle": (1.57, 4.86),
    "bowl": (0.23, 0.62),
    "camera": (0.53, 1.27),
    "can": (0.73, 2.76),
    "laptop": (0.04, 0.73),
    "mug": (0.55, 1.57),
}


def box_aspect(extents) -> float:
    """Height over the larger horizontal extent, y / max(x, z), of a box's extents (3,) (any unit): what
    ``ASPECT_RANGE`` bounds."""
    x, y, z = (float(v) for v in extents)
    return y / max(x, z, 1e-9)


def class_id_of(category: str) -> int:
    """Class id (1..6) of a category name; raises ShapoError for an unknown name."""
    try:
        return CLASS_IDS[category]
    except KeyError:
        raise ShapoError(f"unknown category {category!r}; expected one of {', '.join(CATEGORIES)}") from None


def category_of(class_id: int) -> str:
    """Category name of a NOCS class id (1..6); raises ShapoError outside that range."""
    if not 1 <= int(class_id) <= len(CATEGORIES):
        raise ShapoError(f"class id {class_id} outside 1..{len(CATEGORIES)}")
    return CATEGORIES[int(class_id) - 1]


def is_symmetric(category: str, handle_visible: bool | None = True) -> bool:
    """True when only the y axis of the rotation is observable (bottle/bowl/can, mug with hidden handle)."""
    if category in SYMMETRIC_CATEGORIES:
        return True
    return category == "mug" and handle_visible is False
