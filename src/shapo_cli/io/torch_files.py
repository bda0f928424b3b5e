"""Reading shapo's torch files (prior databases, checkpoints): data only, never code."""

from __future__ import annotations

import os
import pickle
import re
from pathlib import Path
from typing import Any

import torch

from shapo_cli.errors import ShapoError
from shapo_cli.io.limits import max_input_bytes


def load_torch_file(path: str | os.PathLike, what: str) -> Any:
    """Whatever ``path`` holds, loaded with ``weights_only=True`` (tensors and plain containers only).

    ShapoError naming the file when it is missing, not a regular file, above the input size limit, corrupt, or
    holds anything else. The message never repeats torch's advice to load with ``weights_only=False``: a file
    that needs it runs code, which shapo never does.
    """
    path = Path(path)
    if not path.is_file():
        raise ShapoError(f"{path}: {what} not found")
    size = path.stat().st_size
    if size > max_input_bytes():
        raise ShapoError(
            f"{path}: {size / 2**20:.0f} MiB, more than the input limit of {max_input_bytes() / 2**20:.0f} MiB"
        )
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        found = re.search(r"GLOBAL ([\w.]+)", str(exc))
        detail = f"it references {found.group(1)}" if found else "it holds objects other than tensors"
        raise ShapoError(
            f"{path}: refusing to load {what}: {detail}, which is not plain data (shapo loads tensors, numbers, "
            "strings, lists and dicts only)"
        ) from None
    except MemoryError:
        raise ShapoError(f"{path}: not a readable {what} (it needs more memory than there is)") from None
    except Exception as exc:  # corrupt, truncated or not a torch file at all: many exception types
        raise ShapoError(
            f"{path}: not a readable {what} (corrupt, truncated or not a torch file: {type(exc).__name__})"
        ) from None


def load_torch_dict(path: str | os.PathLike, what: str, format_name: str | None = None) -> dict[str, Any]:
    """The dict saved in ``path`` whose ``"format"`` is ``format_name``, loaded with ``weights_only=True``.

    ``what`` names the kind of file in the errors ("checkpoint", "prior database"): ShapoError when the file is
    missing, unreadable (or holds anything but tensors and plain containers), not a dict, or of another format
    (``format_name`` None: any dict).
    """
    blob = load_torch_file(path, what)
    if not isinstance(blob, dict) or (format_name is not None and blob.get("format") != format_name):
        raise ShapoError(f"{path}: not a shapo {what}")
    return blob
