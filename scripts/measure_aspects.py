"""Print the range of height over larger horizontal extent (y / max(x, z)) of the procedural objects, per
library and category, over the first N train seeds: the figures behind ``categories.ASPECT_RANGE``.

    .venv/bin/python scripts/measure_aspects.py [N]     # N = 200: about 2 minutes on one core
"""

from __future__ import annotations

import sys

from shapo_cli.categories import ASPECT_RANGE, CATEGORIES, box_aspect
from shapo_cli.synth.shapes import LIBRARIES, generate_object
from shapo_cli.synth.splits import split_seed_range


def main(n: int = 200) -> None:
    seeds = split_seed_range("train")[:n]
    print(
        f"{'category':8s} "
        + " ".join(f"{lib + ' min':>11s} {lib + ' max':>11s}" for lib in LIBRARIES)
        + "   ASPECT_RANGE"
    )
    for c in CATEGORIES:
        cells = []
        for lib in LIBRARIES:
            a = [box_aspect(generate_object(c, s, lib).extents) for s in seeds]
            cells.append(f"{min(a):11.2f} {max(a):11.2f}")
        print(f"{c:8s} " + " ".join(cells) + f"   {ASPECT_RANGE[c]}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 200)
