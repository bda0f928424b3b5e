"""Reading the literature's result pickles without running their code: an unpickler that admits only data.

Published NOCS / object-deformnet / CenterSnap result files are pickles of dicts of NumPy arrays, lists,
numbers and strings. A pickle can name any importable callable, so ``pickle.load`` on a downloaded file is
arbitrary code execution; it can also make a few bytes allocate gigabytes (a ``BYTEARRAY8`` opcode that
declares 4 GiB, ``_reconstruct`` of a huge shape, ``bytearray(2**32)``, a codec applied again and again).

``load_pickle`` therefore admits only what result pickles contain:

- opcodes: no out-of-band buffers, extension registry, persistent ids or ``INST``/``OBJ`` instantiation, checked
  on the whole stream before anything is built, by ``pickletools.genops``, which reads only what is there: so
  every length an opcode declares (``BINBYTES8``, ``BYTEARRAY8`` of protocol-5 arrays) is known to be in the
  file before the unpickler allocates it;
- globals: NumPy's array and scalar reconstruction (``numpy.core.multiarray._reconstruct``, ``scalar``,
  ``numpy.core.numeric._frombuffer``, ``numpy.dtype``; their ``numpy._core`` spellings of NumPy >= 2),
  ``_codecs.encode`` with the ``latin1`` codec (how Python 3 spells ``bytes`` in protocol 2) and
  ``collections.OrderedDict`` and ``complex``: each wrapped so that it checks its arguments first. ``numpy.ndarray`` is a
  marker that only ``_reconstruct`` accepts, never a callable;
- sizes: every array and scalar counts against a total of ``DATA_LIMIT_FACTOR`` times the file's size (arrays'
  bytes are in the file, so a real result never comes near it) and ``io.limits.max_input_bytes()``;
- the result: dicts, lists, tuples, strings, bytes, numbers, booleans, None and NumPy arrays / scalars of plain
  dtypes (bool, integers, floats, complex, fixed-width strings); anything else (an object array, a set, a
  structured dtype) is refused.

Any refusal is a ShapoError naming the file and what was refused.
"""

from __future__ import annotations

import collections
import importlib
import io
import os
import pickle
import pickletools
from pathlib import Path
from typing import Any

import numpy as np

from shapo_cli.errors import ShapoError
from shapo_cli.io.limits import max_input_bytes, read_regular_file

#: Built arrays and scalars may hold at most this many times the pickle's own size in bytes (plus 1 MiB).
DATA_LIMIT_FACTOR = 4
_REFUSED_OPCODES = frozenset(
    {
        "NEXT_BUFFER",
        "READONLY_BUFFER",
        "EXT1",
        "EXT2",
        "EXT4",
        "PERSID",
        "BINPERSID",
        "INST",
        "OBJ",
    }
)
#: dtype kinds of plain data: bool, signed / unsigned integers, floats, complex, bytes, unicode.
_PLAIN_KINDS = frozenset("biufcSU")


class _NdarrayMarker:
    """What the pickle gets for ``numpy.ndarray``: only ``_reconstruct`` accepts it; it cannot be called."""


_NDARRAY = _NdarrayMarker()


def _numpy_core_module(sub: str) -> Any:
    for base in ("numpy._core", "numpy.core"):
        try:
            return importlib.import_module(f"{base}.{sub}")
        except ImportError:
            continue
    raise ImportError(sub)


def _plain_dtype(dtype: Any, source: str) -> np.dtype:
    if not isinstance(dtype, np.dtype):
        raise ShapoError(f"{source}: refusing to load pickle: an array's dtype is a {type(dtype).__name__}")
    if dtype.kind not in _PLAIN_KINDS or dtype.hasobject or dtype.fields is not None or dtype.subdtype:
        raise ShapoError(
            f"{source}: refusing to load pickle: dtype {dtype} is not plain data (bool, numbers, strings)"
        )
    return dtype


class _DataOnlyUnpickler(pickle.Unpickler):
    def __init__(self, file: io.BufferedIOBase, source: str, budget: int) -> None:
        super().__init__(file, encoding="latin1")
        self._source = source
        self._budget = budget

    def _spend(self, nbytes: int) -> None:
        self._budget -= nbytes
        if self._budget < 0:
            raise ShapoError(
                f"{self._source}: refusing to load pickle: it builds more data than it could hold "
                f"(limit {DATA_LIMIT_FACTOR}x its size)"
            )

    # ---- the admitted callables, each checking its arguments before it allocates anything
    def _reconstruct(self, subtype: Any, shape: Any, dtype: Any) -> np.ndarray:
        if subtype is not _NDARRAY:
            raise ShapoError(f"{self._source}: refusing to load pickle: _reconstruct of a non-ndarray type")
        dims = shape if isinstance(shape, tuple) else (shape,)
        if not all(isinstance(d, int) and 0 <= d for d in dims) or len(dims) > 32:
            raise ShapoError(f"{self._source}: refusing to load pickle: bad array shape {shape!r}")
        count = 1
        for d in dims:
            count *= d
        self._spend(count)  # the placeholder numpy pickles is shape (0,) with dtype 'b': nothing
        return _numpy_core_module("multiarray")._reconstruct(np.ndarray, dims, dtype)

    def _scalar(self, dtype: Any, data: Any = None) -> Any:
        dtype = _plain_dtype(dtype, self._source)
        self._spend(dtype.itemsize)
        return _numpy_core_module("multiarray").scalar(dtype, data)

    def _frombuffer(self, buf: Any, dtype: Any, shape: Any, order: Any) -> np.ndarray:
        dtype = _plain_dtype(dtype, self._source)
        self._spend(len(buf) if hasattr(buf, "__len__") else 0)
        return _numpy_core_module("numeric")._frombuffer(buf, dtype, shape, order)

    def _dtype(self, spec: Any, align: Any = False, copy: Any = False) -> np.dtype:
        if not isinstance(spec, str | bytes) or not isinstance(align, bool) or not isinstance(copy, bool):
            raise ShapoError(f"{self._source}: refusing to load pickle: numpy.dtype({spec!r}, ...)")
        return np.dtype(spec, align, copy)

    def _encode(self, text: Any, encoding: Any = "utf-8") -> bytes:
        if not isinstance(text, str) or str(encoding).lower().replace("-", "") != "latin1":
            raise ShapoError(
                f"{self._source}: refusing to load pickle: _codecs.encode is read only as bytes (latin1)"
            )
        self._spend(len(text))
        return text.encode("latin1")

    def _complex(self, real: Any = 0.0, imag: Any = 0.0) -> complex:
        if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in (real, imag)):
            raise ShapoError(f"{self._source}: refusing to load pickle: complex() of non-numbers")
        return complex(real, imag)

    def find_class(self, module: str, name: str) -> Any:
        parts = module.split(".")
        if parts[0] == "numpy":
            if len(parts) == 1 and name == "ndarray":
                return _NDARRAY
            if len(parts) == 1 and name == "dtype":
                return self._dtype
            if len(parts) == 3 and parts[1] in ("core", "_core"):
                if (parts[2], name) == ("multiarray", "_reconstruct"):
                    return self._reconstruct
                if (parts[2], name) == ("multiarray", "scalar"):
                    return self._scalar
                if (parts[2], name) == ("numeric", "_frombuffer"):
                    return self._frombuffer
        elif (module, name) == ("_codecs", "encode"):
            return self._encode
        elif module in ("builtins", "__builtin__") and name == "complex":
            return self._complex
        elif (module, name) == ("collections", "OrderedDict"):
            return collections.OrderedDict
        raise ShapoError(
            f"{self._source}: refusing to load pickle: it references {module}.{name}, which is not plain data "
            "(only NumPy arrays, numbers, strings, lists and dicts are read)"
        )


def _check_opcodes(data: bytes, source: str) -> None:
    for op, _arg, _pos in pickletools.genops(io.BytesIO(data)):
        if op.name in _REFUSED_OPCODES:
            raise ShapoError(
                f"{source}: refusing to load pickle: it uses the {op.name} opcode, not plain data"
            )


def _check_result(obj: Any, source: str) -> None:
    """ShapoError unless ``obj`` is made only of the plain types of the module docstring (walked iteratively)."""
    stack, seen = [obj], set()
    while stack:
        x = stack.pop()
        if x is None or isinstance(x, bool | int | float | complex | str | bytes):
            continue
        if id(x) in seen:
            continue
        seen.add(id(x))
        if isinstance(x, np.ndarray):
            if type(x) is not np.ndarray:
                raise ShapoError(f"{source}: refusing to load pickle: an array of type {type(x).__name__}")
            _plain_dtype(x.dtype, source)
        elif isinstance(x, np.generic):
            _plain_dtype(x.dtype, source)
        elif type(x) in (dict, collections.OrderedDict):
            stack.extend(x.keys())
            stack.extend(x.values())
        elif type(x) in (list, tuple):
            stack.extend(x)
        else:
            raise ShapoError(
                f"{source}: refusing to load pickle: it holds a {type(x).__name__}, which is not plain data"
            )


def loads_pickle(data: bytes, source: str = "<pickle>") -> Any:
    """Unpickle bytes admitting only NumPy arrays/scalars and plain builtins; raises ShapoError otherwise."""
    budget = DATA_LIMIT_FACTOR * len(data) + (1 << 20)
    try:
        _check_opcodes(data, source)
        obj = _DataOnlyUnpickler(io.BytesIO(data), source, min(budget, max_input_bytes())).load()
    except ShapoError:
        raise
    except MemoryError:
        raise ShapoError(f"{source}: refusing to load pickle: it needs more memory than there is") from None
    except Exception as exc:  # corrupt or truncated files raise many exception types
        raise ShapoError(f"{source}: not a readable pickle ({type(exc).__name__}: {exc})") from None
    _check_result(obj, source)
    return obj


def load_pickle(path: str | os.PathLike) -> Any:
    """Read a result pickle from ``path`` through the data-only unpickler."""
    path = Path(path)
    return loads_pickle(read_regular_file(path), str(path))
