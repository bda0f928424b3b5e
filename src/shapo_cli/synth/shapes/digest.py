"""Digests of the procedural objects, so that any drift in what ``generate_object`` makes fails loudly.

The shipped prior and detector were trained on these exact objects; a dependency release (manifold3d 4 changed
every multi-part object), a numpy change or a code edit that alters them must be noticed, not discovered in the
accuracy tables. The committed table is ``tests/data/object_digests.json``; regenerate it only when the change
is intended (and then retrain the weights):

    python -m shapo_cli.synth.shapes.digest tests/data/object_digests.json
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np

from shapo_cli.categories import CATEGORIES
from shapo_cli.mesh import ObjectMesh

#: Seeds of the table: the first instance, a small one and one from the held-out range of the splits.
DIGEST_SEEDS: tuple[int, ...] = (0, 7, 2_000_001)


def _sha(a: np.ndarray | None) -> str:
    if a is None:
        return "none"
    a = np.ascontiguousarray(a)
    h = hashlib.sha256(f"{a.dtype.str}{a.shape}".encode())
    h.update(a.tobytes())
    return h.hexdigest()[:16]


def object_digest(mesh: ObjectMesh) -> dict[str, object]:
    """Sizes and sha256 prefixes of one mesh's vertices (float64 bytes), faces and vertex colours."""
    return {
        "n_vertices": int(len(mesh.vertices)),
        "n_faces": int(len(mesh.faces)),
        "vertices": _sha(mesh.vertices),
        "faces": _sha(mesh.faces),
        "colors": _sha(mesh.vertex_colors),
    }


def digest_table(seeds: tuple[int, ...] = DIGEST_SEEDS) -> dict[str, dict[str, dict[str, object]]]:
    """``{category: {str(seed): object_digest}}`` over every category and ``seeds``."""
    from shapo_cli.synth.shapes import generate_object

    return {c: {str(s): object_digest(generate_object(c, s)) for s in seeds} for c in CATEGORIES}


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m shapo_cli.synth.shapes.digest OUT.json", file=sys.stderr)
        return 2
    from shapo_cli.io.atomic import write_text_atomic

    write_text_atomic(Path(args[0]), json.dumps(digest_table(), indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

__all__ = ["DIGEST_SEEDS", "digest_table", "object_digest"]
