"""The procedural objects are the ones the shipped weights were trained on (vertices to 1e-9, the rest
exact).

A failure names the category and seed that drifted. If the change is intended, regenerate the table
(``python -m shapo_cli.synth.shapes.digest tests/data/object_digests.json``) and retrain the prior and detector:
their training instances, the synth splits and every synth figure in the docs describe these objects.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from shapo_cli.categories import CATEGORIES
from shapo_cli.synth.shapes import generate_object
from shapo_cli.synth.shapes.digest import DIGEST_SEEDS, VERTEX_QUANTUM, object_digest

TABLE = json.loads((Path(__file__).parent / "data" / "object_digests.json").read_text())


def test_table_covers_every_category_and_seed():
    assert sorted(TABLE) == sorted(CATEGORIES)
    for category in CATEGORIES:
        assert sorted(TABLE[category], key=int) == [str(s) for s in DIGEST_SEEDS]


@pytest.mark.parametrize("seed", DIGEST_SEEDS)
@pytest.mark.parametrize("category", CATEGORIES)
def test_object_digest(category, seed):
    got = object_digest(generate_object(category, seed))
    want = TABLE[category][str(seed)]
    drift = {k: (want[k], got[k]) for k in want if got[k] != want[k]}
    assert not drift, f"procedural {category} seed {seed} changed (table, now): {drift}"


def test_vertex_digest_ignores_last_bit_but_not_a_real_change():
    """What differs between numpy's SIMD paths (one ulp) keeps the digest; a 10-quantum move of one vertex
    does not."""
    mesh = generate_object("mug", 0)
    want = object_digest(mesh)["vertices"]
    ulp = np.nextafter(mesh.vertices, np.inf)  # every coordinate one ulp up (at most 5.6e-17 here)
    assert object_digest(replace(mesh, vertices=ulp))["vertices"] == want
    moved = mesh.vertices.copy()
    moved[0, 0] += 10 * VERTEX_QUANTUM
    assert object_digest(replace(mesh, vertices=moved))["vertices"] != want
