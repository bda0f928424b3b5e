"""Config files: a commented YAML mapping (``yaml.safe_load``) read into a nested frozen dataclass, and back.

One reader for every stage's config (refine, detect, prior, synth). Precedence, stated once: CLI options > a YAML
file > a preset > the dataclass defaults; each layer is applied with ``config_from_mapping(cls, data, where, base)``
over the one below. A nested dataclass field is a section (a mapping in the file); a section or key the class
does not have is an error naming the file and the key, with the nearest real key when one is close.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import types
import typing
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

from shapo_cli.errors import ShapoError

T = TypeVar("T")


def read_config_file(path: str | Path, what: str = "config") -> dict[str, Any]:
    """The YAML mapping in ``path`` ({} for an empty file); ShapoError naming the file otherwise."""
    try:
        data = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        reason = str(exc).replace("\n", " ")
        raise ShapoError(f"{path}: cannot read {what} ({reason})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ShapoError(f"{path}: expected a mapping of {what} options, got {type(data).__name__}")
    return data


def nearest(key: str, candidates: Iterable[str]) -> str | None:
    """The candidate closest to ``key`` (a misspelling), or None when none is close."""
    close = difflib.get_close_matches(key, list(candidates), n=1, cutoff=0.6)
    return close[0] if close else None


def unknown_key(where: str, key: str, candidates: Iterable[str], what: str = "option") -> ShapoError:
    """The one-line error for a key no config has: where, the key, and the nearest real one if any."""
    candidates = list(candidates)
    hint = nearest(key.rsplit(".", 1)[-1], candidates)
    prefix = key.rsplit(".", 1)[0] + "." if "." in key else ""
    if hint:
        tail = f"; did you mean {prefix + hint!r}?"
    elif len(candidates) <= 12:
        tail = f"; expected one of {', '.join(candidates)}"
    else:
        tail = f" (none of the {len(candidates)} known is close)"
    return ShapoError(f"{where}: unknown {what} {key!r}{tail}")


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _is_tuple(hint: Any) -> bool:
    origin = typing.get_origin(hint)
    if origin is tuple:
        return True
    if origin in (typing.Union, types.UnionType):
        return any(_is_tuple(a) for a in typing.get_args(hint))
    return False


def _dataclass_of(hint: Any) -> type | None:
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        return hint
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        for a in typing.get_args(hint):
            if dataclasses.is_dataclass(a) and isinstance(a, type):
                return a
    return None


def _plain_tuples(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


def config_from_mapping(
    cls: type[T],
    data: Mapping[str, Any],
    where: str,
    base: T | None = None,
    retired: Mapping[str, str] | None = None,
    drop: Iterable[str] = (),
    what: str = "option",
    _prefix: str = "",
) -> T:
    """``data`` (nested mappings, possibly partial) over ``base`` (default: ``cls()``) -> a new ``cls``.

    Lists become tuples where the field is a tuple; a field that is a dataclass is a section, read the same way;
    a dict field (not a dataclass) is merged key by key over the base's. ``retired``: dotted keys
    (``"train.bf16"``) that older files may carry -> the one-line hint given when one appears; ``drop``: dotted
    keys silently left out (files this program saved before they were retired). ``where`` names the source (the
    file) in every error, ``what`` the kind of key (``"synth option"``). An empty section (``None``) changes nothing. The dataclass's own checks (``__post_init__``) run on the result.
    """
    if not isinstance(data, Mapping):
        raise ShapoError(
            f"{where}: {_prefix.rstrip('.') or 'config'}: expected a mapping, got {type(data).__name__}"
        )
    retired = retired or {}
    drop = set(drop)
    obj = cls() if base is None else base
    known = {f.name: f for f in dataclasses.fields(cls) if f.init}
    hints = _hints(cls)
    updates: dict[str, Any] = {}
    for key, value in data.items():
        dotted = _prefix + str(key)
        if dotted in drop:
            continue
        if dotted in retired:
            raise ShapoError(f"{where}: option {dotted!r} was removed; {retired[dotted]}")
        if key not in known:
            raise unknown_key(where, dotted, known, what)
        current = getattr(obj, key)
        sub = _dataclass_of(hints.get(key))
        if sub is not None and value is None and isinstance(current, sub):
            continue
        if sub is not None and isinstance(value, Mapping):
            base_sub = current if isinstance(current, sub) else None
            updates[key] = config_from_mapping(sub, value, where, base_sub, retired, drop, what, dotted + ".")
        elif sub is not None and value is not None and not isinstance(value, sub):
            raise ShapoError(f"{where}: {dotted}: expected a mapping, got {type(value).__name__}")
        elif isinstance(current, dict) and isinstance(value, Mapping):
            updates[key] = {**current, **{k: _plain_tuples(v) for k, v in value.items()}}
        elif _is_tuple(hints.get(key)) and isinstance(value, list):
            updates[key] = tuple(value)
        else:
            updates[key] = value
    try:
        return dataclasses.replace(obj, **updates)
    except TypeError as exc:
        raise ShapoError(f"{where}: {exc}") from None


def config_to_mapping(cfg: Any) -> dict[str, Any]:
    """Plain nested dict of a dataclass config, YAML-safe (tuples become lists), for ``yaml.safe_dump``."""

    def plain(x: Any) -> Any:
        if isinstance(x, dict):
            return {k: plain(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [plain(v) for v in x]
        return x

    return plain(dataclasses.asdict(cfg))


def load_config(
    cls: type[T],
    path: str | Path | None,
    base: T | None = None,
    what: str = "config",
    retired: Mapping[str, str] | None = None,
) -> T:
    """``base`` (default ``cls()``) with the YAML file ``path`` (if any) over it."""
    if path is None:
        return cls() if base is None else base
    return config_from_mapping(cls, read_config_file(path, what), str(path), base, retired)


__all__ = [
    "config_from_mapping",
    "config_to_mapping",
    "load_config",
    "nearest",
    "read_config_file",
    "unknown_key",
]
