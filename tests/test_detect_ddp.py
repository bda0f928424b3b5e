"""Data-parallel training: 2 processes under torchrun (gloo) end with the weights and losses of one process."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from detect_helpers import fake_prior_file, instance_names, make_synth

from shapo_cli.detect.config import load_detect_config
from shapo_cli.detect.data import CodeTable
from shapo_cli.detect.train import train_detector
from shapo_cli.runs import load_checkpoint


def _losses(run: Path) -> list[float]:
    with (run / "metrics.csv").open() as fh:
        return [float(r["total"]) for r in csv.DictReader(fh)]


def test_two_process_ddp_matches_single_process(tmp_path):
    data = make_synth(tmp_path / "synth", frames=8, factor=0.25)
    prior = fake_prior_file(tmp_path / "prior.pt", instance_names(data))
    # fp32 on every CPU: where bf16 is native, `auto` trains in bf16 autocast, which rounds the one batch of 4 and
    # the two half-batches differently (1.3e-4 apart in the second loss on an AVX-512-BF16 EPYC)
    opts = ["--preset", "tiny", "--max-steps", "2", "--batch-size", "4", "--epochs", "1", "--threads", "1"]
    opts += ["--precision", "fp32"]

    shapo = Path(sys.executable).parent / "shapo"
    env = {k: v for k, v in os.environ.items() if k not in ("WORLD_SIZE", "RANK", "LOCAL_RANK")}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2", str(shapo)]
    cmd += ["train", "--data", str(data), "--out", str(tmp_path / "ddp"), "--prior", str(prior), *opts]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]

    cfg = load_detect_config("tiny", overrides={"train": {"max_steps": 2, "batch_size": 4, "epochs": 1}})
    train_detector(data, tmp_path / "single", cfg, CodeTable.from_file(prior), precision="fp32")

    assert _losses(tmp_path / "ddp") == pytest.approx(_losses(tmp_path / "single"), rel=1e-4)
    summary = json.loads((tmp_path / "ddp" / "summary.json").read_text())
    assert summary["world_size"] == 2 and summary["rank_weight_max_diff"] == 0.0  # both ranks: same weights
    a = load_checkpoint(tmp_path / "ddp" / "detector.pt", "detector")["state_dict"]
    b = load_checkpoint(tmp_path / "single" / "detector.pt", "detector")["state_dict"]
    assert a.keys() == b.keys()
    for k in a:
        assert torch.allclose(a[k], b[k], rtol=1e-4, atol=1e-6), k
