"""Reading shapo's torch files (prior databases, checkpoints): data only, never code."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

from shapo_cli.errors import ShapoError


def load_torch_dict(path: str | os.PathLike, what: str, format_name: str) -> dict[str, Any]:
    """The dict saved in ``path`` whose ``"format"`` is ``format_name``, loaded with ``weights_only=True``.

    ``what`` names the kind of file in the errors ("checkpoint", "prior database"): ShapoError when the file is
    missing, unreadable (or holds anything but tensors and plain containers), or of another format.
    """
    path = Path(path)
    if not path.is_file():
        raise ShapoError(f"{path}: {what} not found")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise ShapoError(f"{path}: not a readable {what} ({type(exc).__name__}: {exc})") from None
    if not isinstance(blob, dict) or blob.get("format") != format_name:
        raise ShapoError(f"{path}: not a shapo {what}")
    return blob
