"""Disjoint object-instance seed ranges per split: an instance is identified by (category, seed).

Train, val and test draw object instances from non-overlapping seed ranges, so a model evaluated on the test
split never saw any of its objects. Scene seeds (layout, camera, lighting) are separate from instance seeds.
"""

from __future__ import annotations

from shapo_cli.errors import ShapoError

SPLITS: tuple[str, ...] = ("train", "val", "test")
#: Size of each split's instance-seed range; split k owns seeds [k * SPLIT_SEED_SPAN, (k + 1) * SPLIT_SEED_SPAN).
SPLIT_SEED_SPAN = 1_000_000


def split_seed_range(split: str) -> range:
    """The instance seeds owned by ``split``."""
    if split not in SPLITS:
        raise ShapoError(f"unknown split {split!r}; expected one of {', '.join(SPLITS)}")
    k = SPLITS.index(split)
    return range(k * SPLIT_SEED_SPAN, (k + 1) * SPLIT_SEED_SPAN)


def split_of_seed(seed: int) -> str:
    """The split whose range holds an instance seed."""
    k = int(seed) // SPLIT_SEED_SPAN
    if not 0 <= k < len(SPLITS):
        raise ShapoError(f"instance seed {seed} is outside every split's range")
    return SPLITS[k]


#: Object libraries (``synth.shapes.LIBRARIES``) and the mark their instance names carry before the seed.
LIBRARY_MARKS: dict[str, str] = {"classic": "", "wide": "w"}


def instance_name(category: str, seed: int, library: str = "classic") -> str:
    """Stable instance/model id of a procedural object: ``mug_1000042`` (classic), ``mug_w1000042`` (wide)."""
    if library not in LIBRARY_MARKS:
        raise ShapoError(f"unknown object library {library!r}; expected one of {', '.join(LIBRARY_MARKS)}")
    return f"{category}_{LIBRARY_MARKS[library]}{int(seed):07d}"


def parse_instance_name(name: str) -> tuple[str, int]:
    """Inverse of ``instance_name``: ``'mug_1000042'`` -> ``('mug', 1000042)``."""
    category, _, seed = name.rpartition("_")
    if not category or not seed.isdigit():
        raise ShapoError(f"{name!r} is not a procedural instance name (CATEGORY_SEED)")
    return category, int(seed)


def parse_library_instance_name(name: str) -> tuple[str, str, int]:
    """(library, category, seed) of any library's instance name: ``'mug_w0000042'`` -> ``('wide', 'mug', 42)``."""
    category, _, rest = name.rpartition("_")
    for library, mark in LIBRARY_MARKS.items():
        if mark and rest.startswith(mark) and rest[len(mark) :].isdigit() and category:
            return library, category, int(rest[len(mark) :])
    category, seed = parse_instance_name(name)
    return "classic", category, seed
