"""Atomic writes: write to a temporary name beside the target, then rename, so nothing is half-written.

A folder (``atomic_dir``) is built under ``.<name>.<host>-<pid>-<random>.tmp`` beside its target, the host and
process that own it in its name: a run killed before its rename leaves that folder, and the next ``atomic_dir``
of the same target removes it once its owner is provably gone (same host, no such process). Replacing an existing
folder swaps the two atomically where the system can (Linux ``renameat2(RENAME_EXCHANGE)``), else moves the old
one aside under ``.<name>.<host>-<pid>-<random>.old`` first; an aside folder whose owner died before the new one
took its place is put back.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import hashlib
import os
import re
import shutil
import socket
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; on success it is renamed onto ``target``, on error removed.

    The temporary name keeps the target's suffix so that writers which pick a format by suffix still work.
    """
    target = Path(target)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(
            prefix=f".{target.stem}.", suffix=f".tmp{target.suffix}", dir=target.parent
        )
    except OSError as exc:  # name the file the caller asked for, not the temporary one (a read-only folder)
        raise type(exc)(exc.errno, f"cannot write ({exc.strerror or exc})", str(target)) from exc
    os.close(fd)
    tmp_path = Path(tmp)
    # mkstemp creates the file 0600; give the result the permissions a plain open() would have.
    os.chmod(tmp_path, 0o666 & ~_umask())
    try:
        yield tmp_path
        os.replace(tmp_path, target)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def write_bytes_atomic(target: str | os.PathLike, data: bytes) -> None:
    with atomic_path(target) as tmp:
        tmp.write_bytes(data)


def write_text_atomic(target: str | os.PathLike, text: str) -> None:
    with atomic_path(target) as tmp:
        tmp.write_text(text, encoding="utf-8")


def _host_tag() -> str:
    return hashlib.sha1(socket.gethostname().encode("utf-8", "replace")).hexdigest()[:8]


def _owner_tag() -> str:
    return f"{_host_tag()}-{os.getpid()}"


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # EPERM: someone else's process; anything else: cannot tell, so alive
        return True
    return True


def stale_temp_dirs(target: str | os.PathLike) -> list[Path]:
    """``target``'s temporary and aside folders (see the module docstring) whose owner process is gone."""
    target = Path(target)
    pattern = re.compile(rf"^\.{re.escape(target.name)}\.([0-9a-f]{{8}})-(\d+)-[^/]*\.(tmp|old)$")
    host = _host_tag()
    found = []
    with contextlib.suppress(OSError):
        for p in target.parent.iterdir():
            m = pattern.match(p.name)
            if m and m.group(1) == host and not _pid_alive(int(m.group(2))) and p.is_dir():
                found.append(p)
    return sorted(found)


def clean_stale_temp_dirs(target: str | os.PathLike) -> list[Path]:
    """Remove what an interrupted ``atomic_dir`` of ``target`` left (owner gone); an old folder moved aside by a
    swap that never finished is put back when ``target`` is missing. Returns the folders handled."""
    target = Path(target)
    handled = stale_temp_dirs(target)
    for p in handled:
        if p.suffix == ".old" and not target.exists():
            with contextlib.suppress(OSError):
                os.replace(p, target)
                continue
        shutil.rmtree(p, ignore_errors=True)
    return handled


_AT_FDCWD = -100
_RENAME_EXCHANGE = 2


def exchange_paths(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """Swap two existing paths in one atomic step (Linux ``renameat2``); False where the system cannot."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    if fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False  # a file system without the exchange
    raise OSError(err, os.strerror(err), str(a), None, str(b))


@contextlib.contextmanager
def atomic_dir(target: str | os.PathLike, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary folder beside ``target``; renamed onto ``target`` when the block succeeds.

    An existing ``target`` is replaced only with ``overwrite=True``: the complete new folder and the old one swap
    places (atomically where the system can), then the old one is removed. Stale temporary folders of ``target``
    (their owner process gone) are removed first.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    clean_stale_temp_dirs(target)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.{_owner_tag()}-", suffix=".tmp", dir=target.parent))
    os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp creates the folder 0700
    try:
        yield tmp
        if target.exists():
            if not overwrite:
                raise FileExistsError(f"{target}: already exists")
            if not exchange_paths(tmp, target):
                aside = tmp.with_suffix(".old")
                os.replace(target, aside)
                try:
                    os.replace(tmp, target)
                except BaseException:
                    os.replace(aside, target)
                    raise
                tmp = aside
            shutil.rmtree(tmp, ignore_errors=True)  # the old folder, now under the temporary name
        else:
            os.replace(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
