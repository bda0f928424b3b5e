"""Digests of the procedural objects, so that any drift in what ``generate_object`` makes fails loudly.

The shipped prior and detector were trained on these exact objects; a dependency release (manifold3d 4 changed
every multi-part object), a numpy change or a code edit that alters them must be noticed, not discovered in the
accuracy tables. The committed table is ``tests/data/object_digests.json``; regenerate it only when the change
is intended (and then retrain the weights):

    python -m shapo_cli.synth.shapes.digest tests/data/object_digests.json

The wide library has its own table, ``tests/data/object_digests_wide.json``, which also holds the sha256 of
every photograph its labels are cut from (a package release that changes one changes the objects):

    python -m shapo_cli.synth.shapes.digest tests/data/object_digests_wide.json --library wide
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
#: Seeds of the wide library's table.
WIDE_DIGEST_SEEDS: tuple[int, ...] = (0, 3, 7, 2_000_001)
#: Vertices are hashed as integer multiples of this (canonical units, |x| < 1). numpy's AVX-512 and AVX2
#: paths of sin, cos and the like differ in the last bit (up to 1.4e-16 measured on the classic and wide
#: objects), so raw float64 bytes would tell the CPUs apart; a nanometre-of-the-diagonal grid does not, and any
#: real change to a generator moves vertices by far more.
VERTEX_QUANTUM: float = 1e-9


def _sha(a: np.ndarray | None) -> str:
    if a is None:
        return "none"
    a = np.ascontiguousarray(a)
    h = hashlib.sha256(f"{a.dtype.str}{a.shape}".encode())
    h.update(a.tobytes())
    return h.hexdigest()[:16]


def quantised_vertices(vertices: np.ndarray, quantum: float = VERTEX_QUANTUM) -> np.ndarray:
    """(V, 3) float vertices -> (V, 3) int64 multiples of ``quantum`` (rounded to nearest): what is hashed."""
    return np.rint(np.asarray(vertices, dtype=np.float64) / quantum).astype(np.int64)


def object_digest(mesh: ObjectMesh) -> dict[str, object]:
    """Sizes and sha256 prefixes of one mesh's vertices (on the ``VERTEX_QUANTUM`` grid), faces and vertex
    colours."""
    return {
        "n_vertices": int(len(mesh.vertices)),
        "n_faces": int(len(mesh.faces)),
        "vertices": _sha(quantised_vertices(mesh.vertices)),
        "faces": _sha(mesh.faces),
        "colors": _sha(mesh.vertex_colors),
    }


def wide_object_digest(mesh: ObjectMesh) -> dict[str, object]:
    """``object_digest`` plus the wide library's real size (mm), material and material mask."""
    out = object_digest(mesh)
    material = json.dumps(mesh.meta.get("material"), sort_keys=True)
    out["size_mm"] = round(float(mesh.meta["size_m"]) * 1000.0, 6)
    out["material"] = hashlib.sha256(material.encode()).hexdigest()[:16]
    mask = mesh.meta.get("material_mask")
    out["material_mask"] = _sha(None if mask is None else np.asarray(mask))
    return out


def digest_table(
    seeds: tuple[int, ...] = DIGEST_SEEDS, library: str = "classic"
) -> dict[str, dict[str, dict[str, object]]]:
    """``{category: {str(seed): object_digest}}`` over every category and ``seeds`` of ``library`` (the wide
    library's entries are ``wide_object_digest``)."""
    from shapo_cli.synth.shapes import generate_object

    digest = object_digest if library == "classic" else wide_object_digest
    return {c: {str(s): digest(generate_object(c, s, library)) for s in seeds} for c in CATEGORIES}


def wide_digest_table() -> dict[str, object]:
    """The wide library's table: ``{"photos": {name: sha256}, "objects": digest_table(WIDE_DIGEST_SEEDS)}``."""
    from shapo_cli.synth.textures import label_photo_digests

    return {"photos": label_photo_digests(), "objects": digest_table(WIDE_DIGEST_SEEDS, "wide")}


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) not in (1, 3) or (
        len(args) == 3 and (args[1] != "--library" or args[2] not in ("classic", "wide"))
    ):
        print(
            "usage: python -m shapo_cli.synth.shapes.digest OUT.json [--library classic|wide]",
            file=sys.stderr,
        )
        return 2
    from shapo_cli.io.atomic import write_text_atomic

    table = wide_digest_table() if args[-1] == "wide" else digest_table()
    write_text_atomic(Path(args[0]), json.dumps(table, indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

__all__ = [
    "DIGEST_SEEDS",
    "WIDE_DIGEST_SEEDS",
    "digest_table",
    "object_digest",
    "quantised_vertices",
    "wide_digest_table",
    "wide_object_digest",
]
