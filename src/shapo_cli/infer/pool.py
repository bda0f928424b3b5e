"""Worker processes that the batch runner owns, and the signals that stop a batch.

``WorkerPool`` starts N spawned processes and gives each at most one task at a time, so that at most N frames
are in flight and a stop request leaves nothing queued. The workers never outlive the process that started
them: on Linux the kernel sends them SIGKILL when it dies (``prctl(PR_SET_PDEATHSIG)``), and everywhere a thread
in each worker exits it once its parent process id changes (the parent died and the worker was re-parented).
Workers ignore SIGINT (Ctrl-C reaches the whole process group): the parent decides whether a frame in flight is
finished or abandoned. A worker that dies (killed for memory, a crash) fails its task and is replaced.

``StopSignals`` turns SIGINT and SIGTERM into a stop request the batch loop reads, or, while ``armed`` (a frame
running in this process), into ``FrameInterrupted`` raised where the frame is.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Hashable
from multiprocessing.connection import Connection, wait
from typing import Any

#: Seconds between two looks of a worker at its parent's process id (the fallback of the parent-death signal).
PARENT_POLL_S = 0.5
_PR_SET_PDEATHSIG = 1


class FrameInterrupted(BaseException):
    """SIGINT or SIGTERM arrived while a frame ran in this process (a BaseException: no ``except Exception``
    on the way swallows it)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class WorkerStartError(RuntimeError):
    """A worker's initializer failed (e.g. weights that do not load): the pool cannot run anything."""


class StopSignals:
    """Context manager: SIGINT / SIGTERM set ``signum`` (the first one) and count; the previous handlers come back
    on exit. Installed only in the main thread (elsewhere Python allows no handlers; it then does nothing)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.signum: int | None = None
        self.count = 0
        self.at: float | None = None
        self.armed = False
        self._old: dict[int, Any] = {}

    @property
    def name(self) -> str | None:
        return None if self.signum is None else signal.Signals(self.signum).name

    def _handle(self, signum: int, _frame) -> None:
        self.count += 1
        if self.signum is None:
            self.signum, self.at = signum, time.monotonic()
        if self.armed:
            self.armed = False
            raise FrameInterrupted(signum)

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():
            for s in self.SIGNALS:
                self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for s, old in self._old.items():
            signal.signal(s, old)
        self._old.clear()


# ----------------------------------------------------------------------------------------- worker side
def _watch_parent(parent_pid: int) -> None:
    while True:
        time.sleep(PARENT_POLL_S)
        if os.getppid() != parent_pid:
            os._exit(1)


def die_with_parent(parent_pid: int) -> None:
    """Make this process exit when ``parent_pid`` (its parent) dies, by any signal, SIGKILL included."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    if os.getppid() != parent_pid:  # it died before the signal was asked for
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True, name="parent-watch").start()


def _worker_main(
    conn: Connection,
    parent_pid: int,
    initializer: Callable[..., None] | None,
    initargs: tuple,
    fn: Callable[..., Any],
) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when to stop
    die_with_parent(parent_pid)
    try:
        if initializer is not None:
            initializer(*initargs)
    except BaseException as exc:  # reported to the parent, which stops the pool
        from shapo_cli.errors import ShapoError

        conn.send(
            ("start-failed", str(exc) if isinstance(exc, ShapoError) else f"{type(exc).__name__}: {exc}")
        )
        return
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        key, args = msg
        try:
            out = ("ok", fn(*args))
        except BaseException as exc:
            tb = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))[-4000:]
            out = ("error", (f"{type(exc).__name__}: {exc}", tb))
        conn.send((key, out))


# ----------------------------------------------------------------------------------------- parent side
class _Worker:
    def __init__(self, ctx, initializer, initargs, fn) -> None:
        self.conn, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(
            target=_worker_main,
            args=(child, os.getpid(), initializer, initargs, fn),
            daemon=True,
            name="shapo-worker",
        )
        self.proc.start()
        child.close()
        self.key: Hashable | None = None  # the task it runs


class WorkerPool:
    """``n`` worker processes (multiprocessing context ``ctx``, spawn by default), each running
    ``initializer(*initargs)`` once and then ``fn(*args)`` per task, one task at a time.

    ``submit`` hands a task to an idle worker; ``wait`` returns finished tasks as ``(key, status, value)`` with
    status ``ok`` (value: fn's result), ``error`` (value: (message, traceback)) or ``died`` (value: a message; the
    worker was replaced). ``abandon`` kills the busy workers and returns their keys. Use as a context manager: on
    exit every worker is told to stop, then terminated if it does not within ``join_s``.
    """

    def __init__(
        self,
        n: int,
        fn: Callable[..., Any],
        initializer: Callable[..., None] | None = None,
        initargs: tuple = (),
        ctx=None,
        join_s: float = 2.0,
    ) -> None:
        import multiprocessing as mp

        self._ctx = ctx or mp.get_context("spawn")
        self._fn, self._init, self._initargs = fn, initializer, initargs
        self._join_s = join_s
        self._workers = [self._spawn() for _ in range(n)]

    def _spawn(self) -> _Worker:
        return _Worker(self._ctx, self._init, self._initargs, self._fn)

    @property
    def idle(self) -> int:
        return sum(w.key is None for w in self._workers)

    @property
    def busy(self) -> list[Hashable]:
        return [w.key for w in self._workers if w.key is not None]

    def submit(self, key: Hashable, args: tuple) -> None:
        w = next(w for w in self._workers if w.key is None)
        w.conn.send((key, args))
        w.key = key

    def wait(self, timeout: float, respawn: bool = True) -> list[tuple[Hashable, str, Any]]:
        """Tasks finished within ``timeout`` s (maybe none); a dead worker is replaced when ``respawn``.

        Raises WorkerStartError when a worker cannot start.
        """
        by_handle: dict[Any, _Worker] = {}
        for w in self._workers:
            by_handle[w.conn] = w
            by_handle[w.proc.sentinel] = w
        done: list[tuple[Hashable, str, Any]] = []
        for handle in wait(list(by_handle), timeout):
            w = by_handle[handle]
            if w not in self._workers:
                continue  # its other handle was handled
            msg = None
            with contextlib.suppress(EOFError, OSError):
                if w.conn.poll():
                    msg = w.conn.recv()
            if msg is not None and msg[0] == "start-failed":
                raise WorkerStartError(msg[1])
            if msg is not None:
                key, (status, value) = msg
                w.key = None
                done.append((key, status, value))
                continue
            if w.proc.is_alive() and handle is not w.proc.sentinel:
                continue  # its pipe closed as it exits: the sentinel follows
            w.proc.join(self._join_s)
            if w.key is not None:
                done.append((w.key, "died", f"worker process died ({describe_exit(w.proc.exitcode)})"))
            w.conn.close()
            if respawn:
                self._workers[self._workers.index(w)] = self._spawn()
            else:
                self._workers.remove(w)
        return done

    def abandon(self) -> list[Hashable]:
        """Kill the busy workers (SIGTERM, then SIGKILL) and wait for them; returns the keys they ran."""
        keys = []
        for w in self._workers:
            if w.key is not None:
                keys.append(w.key)
                w.proc.terminate()
        for w in self._workers:
            if w.key is not None:
                _reap(w.proc, self._join_s)
                w.key = None
                w.conn.close()
        self._workers = [w for w in self._workers if not w.conn.closed]
        return keys

    def close(self) -> None:
        for w in self._workers:
            with contextlib.suppress(OSError, ValueError):
                w.conn.send(None)
        deadline = time.monotonic() + self._join_s
        for w in self._workers:
            w.proc.join(max(0.0, deadline - time.monotonic()))
        for w in self._workers:
            if w.proc.is_alive():
                w.proc.terminate()
            _reap(w.proc, self._join_s)
            with contextlib.suppress(OSError):
                w.conn.close()
        self._workers = []

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _reap(proc, join_s: float) -> None:
    proc.join(join_s)
    if proc.is_alive():
        proc.kill()
        proc.join()


def describe_exit(code: int | None) -> str:
    """``-9`` -> ``killed by SIGKILL, e.g. out of memory``; a positive code -> ``exit code N``."""
    if code is None:
        return "still running"
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        hint = ", e.g. out of memory" if -code == signal.SIGKILL else ""
        return f"killed by {name}{hint}"
    return f"exit code {code}"


__all__ = [
    "FrameInterrupted",
    "StopSignals",
    "WorkerPool",
    "WorkerStartError",
    "describe_exit",
    "die_with_parent",
]
