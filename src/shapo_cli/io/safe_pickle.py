"""Reading the literature's result pickles without running their code: an unpickler that admits only data.

Published NOCS / object-deformnet / CenterSnap result files are pickles of dicts of NumPy arrays, lists,
numbers and strings. A pickle can name any importable callable, so ``pickle.load`` on a downloaded file is
arbitrary code execution; ``load_pickle`` resolves only the globals NumPy needs to rebuild arrays and
scalars (``numpy.core.multiarray._reconstruct``, ``numpy.ndarray``, ``numpy.dtype``,
``numpy.core.multiarray.scalar``, ``numpy.core.numeric._frombuffer``, their ``numpy._core`` spellings of
NumPy >= 2) and a few plain builtins. Anything else is refused with a ShapoError naming the file and the global.
"""

from __future__ import annotations

import importlib
import io
import os
import pickle
from pathlib import Path
from typing import Any

from shapo_cli.errors import ShapoError

#: (module, name) pairs a result pickle may reference; ``numpy.core`` is read as ``numpy._core`` on NumPy 2.
_NUMPY_GLOBALS = frozenset(
    {
        ("multiarray", "_reconstruct"),
        ("multiarray", "scalar"),
        ("numeric", "_frombuffer"),
    }
)
_NUMPY_TOP = frozenset({"ndarray", "dtype"})
_BUILTINS = frozenset(
    {
        "set",
        "frozenset",
        "bytearray",
        "complex",
        "slice",
        "range",
        "tuple",
        "list",
        "dict",
        "int",
        "float",
        "bool",
    }
)
#: Protocol-2 pickles written by Python 3 spell ``bytes`` as ``_codecs.encode(str, "latin1")``; it runs no code.
_OTHER = frozenset({("_codecs", "encode"), ("collections", "OrderedDict")})


def _numpy_core_module(sub: str) -> Any:
    for base in ("numpy._core", "numpy.core"):
        try:
            return importlib.import_module(f"{base}.{sub}")
        except ImportError:
            continue
    raise ImportError(sub)


class _DataOnlyUnpickler(pickle.Unpickler):
    def __init__(self, file: io.BufferedIOBase, source: str) -> None:
        super().__init__(file, encoding="latin1")
        self._source = source

    def find_class(self, module: str, name: str) -> Any:
        parts = module.split(".")
        if parts[0] == "numpy":
            if len(parts) == 1 and name in _NUMPY_TOP:
                import numpy

                return getattr(numpy, name)
            if len(parts) == 3 and parts[1] in ("core", "_core") and (parts[2], name) in _NUMPY_GLOBALS:
                return getattr(_numpy_core_module(parts[2]), name)
            if module == "numpy.dtypes" and name.endswith("DType"):
                import numpy.dtypes

                return getattr(numpy.dtypes, name)
        elif module in ("builtins", "__builtin__") and name in _BUILTINS:
            import builtins

            return getattr(builtins, name)
        elif (module, name) in _OTHER:
            return getattr(importlib.import_module(module), name)
        raise ShapoError(
            f"{self._source}: refusing to load pickle: it references {module}.{name}, which is not plain data "
            "(only NumPy arrays, numbers, strings, lists and dicts are read)"
        )


def loads_pickle(data: bytes, source: str = "<pickle>") -> Any:
    """Unpickle bytes admitting only NumPy arrays/scalars and plain builtins; raises ShapoError otherwise."""
    try:
        return _DataOnlyUnpickler(io.BytesIO(data), source).load()
    except ShapoError:
        raise
    except Exception as exc:  # corrupt or truncated files raise many exception types
        raise ShapoError(f"{source}: not a readable pickle ({type(exc).__name__}: {exc})") from None


def load_pickle(path: str | os.PathLike) -> Any:
    """Read a result pickle from ``path`` through the data-only unpickler."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ShapoError(f"{path}: no such file") from None
    except OSError as exc:
        raise ShapoError(f"{path}: cannot read ({exc})") from None
    return loads_pickle(data, str(path))
