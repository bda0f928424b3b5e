"""Detector weights on disk: what inference loads (``load_detector``) and what training exports
(``export_weights``). A weights file holds the model state and the full ``DetectConfig``; a training checkpoint
(``runs``) holds more, and loads the same way."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from shapo_cli.detect.config import (
    DetectConfig,
    config_from_dict,
    config_to_dict,
    upgrade_saved_config,
    upgrade_saved_model,
)
from shapo_cli.detect.model import ShapoDetector
from shapo_cli.errors import ShapoError
from shapo_cli.runs import load_checkpoint, save_checkpoint

#: The ``kind`` of detector files (``runs.save_checkpoint``): a prior's file is refused where a detector's is due.
KIND = "detector"
#: File name of the shipped detector inside the package's data folder.
DEFAULT_DETECTOR_NAME = "detector_default.pt"


def export_weights(
    path: str | os.PathLike, model: ShapoDetector, cfg: DetectConfig, meta: dict | None = None
) -> Path:
    """Weights-only detector file (what inference loads): model state + the full config."""
    state = {k: v.detach().clone() for k, v in model.state_dict().items()}
    return save_checkpoint(
        path,
        KIND,
        config_to_dict(cfg)["model"],
        state_dict=state,
        config=config_to_dict(cfg),
        meta=meta or {},
    )


def default_detector_path() -> Path:
    """Path of the detector shipped in the package (``shapo_cli/data/detector_default.pt``)."""
    from importlib import resources

    return Path(str(resources.files("shapo_cli") / "data" / DEFAULT_DETECTOR_NAME))


def load_detector_file(path: str | os.PathLike, model_cfg: dict[str, Any] | None) -> dict[str, Any]:
    """A detector checkpoint or weights file, its saved model config upgraded to the current fields; with
    ``model_cfg`` (``config_to_dict(cfg)["model"]``), the file's architecture must match it."""
    return load_checkpoint(path, KIND, model_cfg, upgrade=upgrade_saved_model)


def load_detector(
    path: str | os.PathLike | None = None, cfg: DetectConfig | None = None
) -> tuple[ShapoDetector, DetectConfig]:
    """A detector from a weights file or a checkpoint (None: the shipped default), in eval mode.

    ``cfg`` given: its architecture must match the file's (ShapoError otherwise)."""
    if path is None:
        path = default_detector_path()
        if not path.is_file():
            raise ShapoError(
                f"{path}: no default detector shipped yet; train one with `shapo train` and pass it"
            )
    blob = load_detector_file(path, None if cfg is None else config_to_dict(cfg)["model"])
    if cfg is None:
        cfg = config_from_dict(upgrade_saved_config(blob.get("config") or {"model": blob["model_config"]}))
    model = ShapoDetector(cfg.model)
    try:
        model.load_state_dict(blob["state_dict"])
    except RuntimeError as exc:
        raise ShapoError(
            f"{path}: weights do not fit the architecture ({str(exc).splitlines()[0]})"
        ) from None
    model.eval()
    return model, cfg


__all__ = [
    "DEFAULT_DETECTOR_NAME",
    "KIND",
    "default_detector_path",
    "export_weights",
    "load_detector",
    "load_detector_file",
]
