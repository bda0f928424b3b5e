"""scripts/set_detector_decode.py: decoding options of a weights file change, its network does not."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import torch

from shapo_cli.detect.config import load_detect_config
from shapo_cli.detect.model import ShapoDetector
from shapo_cli.detect.weights import export_weights, load_detector

ROOT = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location(
        "set_detector_decode", ROOT / "scripts/set_detector_decode.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_sets_decode_options_and_keeps_the_network(tmp_path, capsys):
    cfg = load_detect_config("tiny")
    src = export_weights(tmp_path / "a.pt", ShapoDetector(cfg.model), cfg, {"note": "kept"})
    out = tmp_path / "b.pt"
    assert _script().main([str(src), str(out), "flip_average=true", "peak_threshold=0.4"]) == 0
    model_a, cfg_a = load_detector(src)
    model_b, cfg_b = load_detector(out)
    assert not cfg_a.decode.flip_average and cfg_b.decode.flip_average and cfg_b.decode.peak_threshold == 0.4
    assert cfg_b.model == cfg_a.model and cfg_b.train == cfg_a.train
    a, b = model_a.state_dict(), model_b.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert torch.load(out, weights_only=True)["meta"] == {"note": "kept"}


def test_refuses_unknown_options_and_wrong_types(tmp_path, capsys):
    cfg = load_detect_config("tiny")
    src = export_weights(tmp_path / "a.pt", ShapoDetector(cfg.model), cfg)
    for bad in ("bogus=1", "flip_average=maybe", "min_distance=1.5", "flip_average"):
        assert _script().main([str(src), str(tmp_path / "b.pt"), bad]) == 1
        assert bad.split("=")[0] in capsys.readouterr().err
    assert not (tmp_path / "b.pt").exists()
