"""The runtime setting: precision chosen from the CPU, one place for every stage, clear errors and warnings."""

from __future__ import annotations

import pytest
import yaml

from shapo_cli.errors import ShapoError
from shapo_cli.runtime import (
    PRECISIONS,
    CpuInfo,
    Runtime,
    cpu_info,
    has_native_bf16,
    make_runtime,
    resolve_precision,
)

AVX2 = CpuInfo("AMD EPYC", 2, "AVX2", native_bf16=False)
AMX = CpuInfo("Intel Xeon Platinum", 2, "AVX512", native_bf16=True)


def test_auto_picks_fp32_on_avx2_and_bf16_where_native():
    assert resolve_precision("auto", info=AVX2) == "fp32"
    assert resolve_precision("auto", info=AMX) == "bf16"
    for p in ("fp32", "bf16"):
        assert resolve_precision(p, info=AMX, warn=None) == p


def test_native_bf16_from_the_cpu_flags():
    # torch's CPUID reading (and /proc/cpuinfo) name the features; AVX512 alone is not bfloat16
    assert not has_native_bf16({"avx2": True, "avx512_f": True, "amx_bf16": False, "avx512_bf16": False})
    assert has_native_bf16({"amx_bf16": True})
    assert has_native_bf16({"avx512_bf16": True})
    info = cpu_info()
    assert info.cores >= 1 and info.capability and info.model


def test_bf16_on_a_cpu_without_it_warns_with_the_measured_slowdown(monkeypatch):
    import shapo_cli.runtime as rt

    monkeypatch.setattr(rt, "_measured_slowdown", lambda: 11.5)
    said: list[str] = []
    assert resolve_precision("bf16", info=AVX2, warn=said.append) == "bf16"  # it runs, as asked
    assert len(said) == 1 and "11.5x slower than fp32" in said[0] and "\n" not in said[0]
    said.clear()
    resolve_precision("bf16", info=AMX, warn=said.append)
    resolve_precision("fp32", info=AVX2, warn=said.append)
    assert said == []


def test_bf16_slowdown_is_measured():
    from shapo_cli.runtime import bf16_slowdown

    assert bf16_slowdown(points=64, width=32, layers=2, repeats=1) > 0


def test_unknown_precision_lists_the_choices():
    with pytest.raises(ShapoError, match="expected one of auto, fp32, bf16"):
        resolve_precision("fp16")
    with pytest.raises(ShapoError, match="--precision 'half'"):
        make_runtime(precision="half")
    with pytest.raises(ShapoError):
        Runtime(precision="auto")  # a Runtime holds a resolved precision
    assert PRECISIONS == ("auto", "fp32", "bf16")


def test_runtime_records_what_ran():
    r = make_runtime(threads=3, precision="fp32")
    rec = r.record()
    assert rec["precision"] == "fp32" and rec["threads"] == 3 and rec["requested_precision"] == "fp32"
    assert set(rec["cpu"]) == {"model", "cores", "capability", "native_bf16"}
    assert make_runtime(threads=None).threads >= 1
    assert "precision fp32" in r.describe()


def test_old_bf16_options_point_to_the_runtime_setting(tmp_path):
    from shapo_cli.detect.config import load_detect_config, upgrade_saved_config
    from shapo_cli.prior.config import PRESETS, config_from_dict, config_to_dict
    from shapo_cli.refine.config import load_refine_config

    (tmp_path / "r.yaml").write_text("bf16: false\n")
    with pytest.raises(ShapoError, match="--precision"):
        load_refine_config(tmp_path / "r.yaml", "infer")
    (tmp_path / "d.yaml").write_text(yaml.safe_dump({"train": {"bf16": True}}))
    with pytest.raises(ShapoError, match="--precision"):
        load_detect_config("tiny", tmp_path / "d.yaml")
    # files saved by older versions (the shipped weights among them) still load: the key is dropped
    assert "bf16" not in upgrade_saved_config({"train": {"bf16": True, "lr": 1e-3}})["train"]
    saved = config_to_dict(PRESETS["tiny"])
    saved["train"]["bf16"] = True
    assert config_from_dict(saved) == PRESETS["tiny"]


def test_threads_are_runtime_not_prior_config():
    """Priors and checkpoints saved with train.threads / latent.threads still load and resume; the configs have
    no threads (--threads, ``train_prior(threads=...)``, ``fit_latent(threads=...)``)."""
    from dataclasses import fields

    from shapo_cli.prior.config import PRESETS, LatentFitConfig, TrainConfig, config_from_dict, config_to_dict
    from shapo_cli.prior.train import _same_run

    assert "threads" not in {f.name for f in fields(TrainConfig)} | {f.name for f in fields(LatentFitConfig)}
    saved = config_to_dict(PRESETS["tiny"])
    saved["train"]["threads"], saved["latent"]["threads"] = 2, 1
    assert config_from_dict(saved) == PRESETS["tiny"]
    old = {"config": saved, "names": ["a"]}
    assert _same_run(old) == _same_run({"config": config_to_dict(PRESETS["tiny"]), "names": ["a"]})


@pytest.mark.parametrize("command", ["infer", "optimize", "export", "fit-prior", "train"])
def test_every_compute_command_takes_precision(command):
    from typer.testing import CliRunner

    from shapo_cli.cli import app

    r = CliRunner().invoke(app, [command, "--help"])
    assert r.exit_code == 0 and "--precision" in r.output


def test_cli_rejects_an_unknown_precision(tmp_path):
    from typer.testing import CliRunner

    from shapo_cli.cli import app, main  # noqa: F401  (main maps ShapoError to one line)

    r = CliRunner().invoke(
        app, ["export", "--category", "mug", "--out", str(tmp_path / "m.ply"), "--precision", "x"]
    )
    assert r.exit_code != 0
    assert "expected one of auto, fp32, bf16" in str(r.exception) + r.output


def test_check_device_names_the_option():
    import torch

    from shapo_cli.runtime import check_device

    assert check_device("cpu") == torch.device("cpu")
    with pytest.raises(ShapoError, match="--device 'tpu': expected cpu or cuda"):
        check_device("tpu")
    if not torch.cuda.is_available():
        with pytest.raises(ShapoError, match="no CUDA device"):
            check_device("cuda:0")


def test_threads_are_runtime_not_detector_config(tmp_path):
    """A run folder saved with train.threads (older runs) still resumes with its config.yaml; a config a user
    writes with it gets the one-line hint; the torch threads are train_detector(threads=...) / --threads."""
    import inspect
    from dataclasses import fields

    from shapo_cli.detect.config import TrainConfig, config_to_dict, load_detect_config
    from shapo_cli.detect.train import train_detector

    assert "threads" not in {f.name for f in fields(TrainConfig)}
    assert inspect.signature(train_detector).parameters["threads"].default == 1
    tiny = load_detect_config("tiny")
    saved = config_to_dict(tiny)
    saved["train"]["threads"] = 1
    (tmp_path / "config.yaml").write_text(yaml.safe_dump({"config": saved}))  # a run folder's dump
    assert load_detect_config("tiny", tmp_path / "config.yaml") == tiny
    (tmp_path / "mine.yaml").write_text(yaml.safe_dump({"train": {"threads": 2}}))
    with pytest.raises(ShapoError, match="--threads"):
        load_detect_config("tiny", tmp_path / "mine.yaml")


def test_openmp_threads_sleep_unless_the_user_chose():
    """Importing shapo_cli before torch makes OpenMP's idle threads sleep (PASSIVE); a user's value is kept."""
    import os
    import subprocess
    import sys

    code = "import shapo_cli, os; print(os.environ['OMP_WAIT_POLICY'])"
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "PASSIVE"
    env["OMP_WAIT_POLICY"] = "ACTIVE"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "ACTIVE"
