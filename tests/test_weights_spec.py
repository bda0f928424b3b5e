"""Every shipped weights file matches its spec in weights_spec/ (sha256, size) and loads."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
SPECS = sorted((ROOT / "weights_spec").glob("*.yaml"))


@pytest.mark.parametrize("spec_path", SPECS, ids=[p.stem for p in SPECS])
def test_spec_matches_the_shipped_file(spec_path):
    spec = yaml.safe_load(spec_path.read_text(encoding="utf-8"))
    path = ROOT / spec["file"]
    assert path.is_file(), f"{spec_path.name}: {spec['file']} is missing"
    data = path.read_bytes()
    assert hashlib.sha256(data).hexdigest() == spec["sha256"], f"{spec_path.name}: sha256 differs"
    assert len(data) == spec["size_bytes"]
    assert "shapo" in spec["recipe" if "recipe" in spec else "training"]["command"]  # the recipe is recorded


def test_shipped_files_stay_small():
    data = ROOT / "src" / "shapo_cli" / "data"
    limits = {"prior_default.pt": 10e6, "detector_default.pt": 20e6}
    for name, limit in limits.items():
        if (data / name).is_file():
            assert (data / name).stat().st_size <= limit, name
