"""Run folders and checkpoints: the layout of a training run as named constants, and the only checkpoint I/O.

A run folder (``shapo train --out RUN``)::

    RUN/config.yaml          the full config (``asdict``), plus the command line and data folders
    RUN/metrics.csv          one row per logged step: loss terms, learning rate, images/s
    RUN/history.json         one record per epoch: mean training loss, validation mAP points
    RUN/curves.png           loss and validation mAP plot
    RUN/checkpoints/last.pt  model + optimizer + position (epoch, batch, step): what ``--resume`` reads
    RUN/checkpoints/best.pt  the same at the best validation score
    RUN/detector.pt          weights only (what inference loads), exported at the end
    RUN/summary.json         final figures (steps, time, best score, skipped frames)

Checkpoints are ``torch.save`` dicts of tensors and plain values, read with ``weights_only=True``.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from shapo_cli.errors import ShapoError
from shapo_cli.io.atomic import atomic_path
from shapo_cli.io.torch_files import load_torch_dict

CONFIG_FILE = "config.yaml"
METRICS_CSV = "metrics.csv"
HISTORY_JSON = "history.json"
PLOT_FILE = "curves.png"
CHECKPOINT_DIR = "checkpoints"
LAST_CHECKPOINT = "last.pt"
BEST_CHECKPOINT = "best.pt"
WEIGHTS_FILE = "detector.pt"
SUMMARY_JSON = "summary.json"

CHECKPOINT_FORMAT = "shapo-checkpoint"
CHECKPOINT_VERSION = 1


def last_checkpoint(run: str | os.PathLike) -> Path:
    return Path(run) / CHECKPOINT_DIR / LAST_CHECKPOINT


def best_checkpoint(run: str | os.PathLike) -> Path:
    return Path(run) / CHECKPOINT_DIR / BEST_CHECKPOINT


def save_checkpoint(path: str | os.PathLike, kind: str, model_config: dict[str, Any], **content: Any) -> Path:
    """Write a checkpoint atomically: ``kind`` (e.g. ``"detector"``), the architecture config, and ``content``
    (``state_dict``, ``optimizer``, ``step``, ... — tensors and plain values only)."""
    path = Path(path)
    blob = {
        "format": CHECKPOINT_FORMAT,
        "format_version": CHECKPOINT_VERSION,
        "kind": kind,
        "model_config": model_config,
        **content,
    }
    with atomic_path(path) as tmp:
        torch.save(blob, tmp)
    return path


def load_checkpoint(
    path: str | os.PathLike,
    kind: str,
    model_config: dict[str, Any] | None = None,
    upgrade: Callable[[dict[str, Any]], dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """Read a checkpoint of ``kind``; with ``model_config``, ShapoError unless the architecture is the same.

    ``upgrade`` maps the file's saved model config (one written by an older version) to the current fields before
    the comparison; the returned blob holds the upgraded ``model_config``.
    """
    path = Path(path)
    blob = load_torch_dict(path, "checkpoint", CHECKPOINT_FORMAT)
    if blob.get("format_version") != CHECKPOINT_VERSION:
        raise ShapoError(
            f"{path}: checkpoint format version {blob.get('format_version')}, this shapo reads {CHECKPOINT_VERSION}"
        )
    if blob.get("kind") != kind:
        raise ShapoError(f"{path}: a {blob.get('kind')!r} checkpoint, expected a {kind!r} one")
    if upgrade is not None and isinstance(blob.get("model_config"), dict):
        blob["model_config"] = upgrade(blob["model_config"])
    if model_config is not None and blob.get("model_config") != model_config:
        theirs = blob.get("model_config") or {}
        diff = sorted(k for k in set(theirs) | set(model_config) if theirs.get(k) != model_config.get(k))
        detail = ", ".join(f"{k}: {theirs.get(k)!r} in the file vs {model_config.get(k)!r}" for k in diff[:4])
        raise ShapoError(f"{path}: checkpoint of another architecture ({detail})")
    return blob
