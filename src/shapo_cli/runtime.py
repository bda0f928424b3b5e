"""Where shapo runs: the device, the CPU threads and the numeric precision, decided once from the machine.

bfloat16 autocast is 2-3x faster than float32 on CPUs with native bfloat16 (AMX-BF16, AVX512-BF16) and 8-12x
slower on those without (AVX2): there it runs in software. So the precision is never a fixed default: ``auto``
picks bf16 only where the running CPU has it natively, fp32 elsewhere; an explicit ``bf16`` on a CPU without it
runs, with a one-line warning giving the slowdown measured on the spot. Every stage (infer, optimize, export,
fit-prior, train) and every benchmark takes its precision from here, and records it with ``Runtime.record()``.
"""

from __future__ import annotations

import contextlib
import functools
import os
import platform
import sys
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import torch

from shapo_cli.errors import ShapoError

#: The values of ``--precision``; ``auto`` resolves to one of the other two.
PRECISIONS: tuple[str, ...] = ("auto", "fp32", "bf16")


@dataclass(frozen=True)
class CpuInfo:
    """The running CPU as far as the precision choice goes.

    model: the CPU's name; cores: CPUs this process may run on; capability: torch's SIMD level
    (``torch.backends.cpu.get_cpu_capability()``: DEFAULT, AVX2, AVX512, ...); native_bf16: AMX-BF16 or
    AVX512-BF16 present.
    """

    model: str
    cores: int
    capability: str
    native_bf16: bool

    def describe(self) -> str:
        bf16 = "native bf16" if self.native_bf16 else "no native bf16"
        return f"{self.model}, {self.cores} cores, torch capability {self.capability}, {bf16}"

    def to_dict(self) -> dict[str, Any]:
        return {
            "model": self.model,
            "cores": self.cores,
            "capability": self.capability,
            "native_bf16": self.native_bf16,
        }


def has_native_bf16(flags: Mapping[str, Any]) -> bool:
    """True when CPU feature flags (torch's ``_get_cpu_capability()`` keys or /proc/cpuinfo names) include
    AMX-BF16 or AVX512-BF16."""
    return any(bool(flags.get(k)) for k in ("amx_bf16", "avx512_bf16"))


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def _cpu_flags() -> dict[str, Any]:
    try:  # torch's own reading of CPUID (a private API: fall back to /proc/cpuinfo)
        return dict(torch._C._cpu._get_cpu_capability())
    except Exception:
        pass
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.lower().startswith("flags"):
                    return {name: True for name in line.split(":", 1)[1].split()}
    except OSError:
        pass
    return {}


def available_cores() -> int:
    """CPUs this process may run on (its affinity mask, not the machine's count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


@functools.cache
def cpu_info() -> CpuInfo:
    """The running CPU (read once per process)."""
    return CpuInfo(
        model=_cpu_model(),
        cores=available_cores(),
        capability=str(torch.backends.cpu.get_cpu_capability()),
        native_bf16=has_native_bf16(_cpu_flags()),
    )


def check_precision(value: str, option: str = "--precision") -> str:
    """``value`` if it is one of ``PRECISIONS``, else a ShapoError listing them."""
    if value not in PRECISIONS:
        raise ShapoError(f"{option} {value!r}: expected one of {', '.join(PRECISIONS)}")
    return value


def bf16_slowdown(points: int = 1024, width: int = 192, layers: int = 4, repeats: int = 3) -> float:
    """Measured time ratio bf16 autocast / fp32 of a small MLP on this CPU (one thread; about 0.1-0.5 s)."""
    g = torch.Generator().manual_seed(0)
    x = torch.randn(points, width, generator=g)
    ws = [torch.randn(width, width, generator=g) / width**0.5 for _ in range(layers)]

    def run(bf16: bool) -> float:
        best = float("inf")
        for _ in range(repeats):
            t = time.perf_counter()
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16), torch.no_grad():
                h = x
                for w in ws:
                    h = torch.relu(h @ w)
            best = min(best, time.perf_counter() - t)
        return best

    old = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        run(False), run(True)  # warm-up
        return run(True) / max(run(False), 1e-9)
    finally:
        torch.set_num_threads(old)


_WARNED: set[str] = set()


@functools.cache
def _measured_slowdown() -> float:
    return bf16_slowdown()


def _stderr_warning(message: str) -> None:
    """Print ``message`` as a warning on stderr, once per process (the CLI and the engine both resolve)."""
    if message not in _WARNED:
        _WARNED.add(message)
        print(f"warning: {message}", file=sys.stderr)


def resolve_precision(
    requested: str,
    device: str | torch.device = "cpu",
    info: CpuInfo | None = None,
    warn: Callable[[str], None] | None = _stderr_warning,
    option: str = "--precision",
) -> str:
    """``auto | fp32 | bf16`` -> ``fp32 | bf16`` for the running device.

    ``auto``: on a CPU, bf16 only where it is native (``CpuInfo.native_bf16``); on CUDA, bf16 where the device
    supports it. An explicit ``bf16`` on a CPU without native bfloat16 is kept, after ``warn`` (one line, with the
    slowdown measured here); pass ``warn=None`` to skip the measurement and the warning.
    """
    check_precision(requested, option)
    dev = torch.device(device)
    if dev.type == "cuda":
        if requested == "auto":
            return "bf16" if torch.cuda.is_available() and torch.cuda.is_bf16_supported() else "fp32"
        return requested
    info = info or cpu_info()
    if requested == "auto":
        return "bf16" if info.native_bf16 else "fp32"
    if requested == "bf16" and not info.native_bf16 and warn is not None:
        warn(
            f"{option} bf16 on {info.model} ({info.capability}, no native bfloat16): measured "
            f"{_measured_slowdown():.1f}x slower than fp32 here; {option} auto would use fp32"
        )
    return requested


def autocast(precision: str, device: str | torch.device = "cpu") -> contextlib.AbstractContextManager:
    """``torch.autocast`` to bfloat16 when ``precision`` is ``bf16``, a no-op for ``fp32``."""
    dev = torch.device(device)
    if precision == "bf16":
        return torch.autocast(dev.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()


def default_threads(workers: int = 1) -> int:
    """Torch threads per process: all cores for one process, an equal share (at least one) per worker."""
    return max(1, available_cores() // max(1, int(workers)))


@contextlib.contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run a block with ``n`` torch CPU threads, restoring the previous number after."""
    old = torch.get_num_threads()
    torch.set_num_threads(max(1, int(n)))
    try:
        yield
    finally:
        torch.set_num_threads(old)


@dataclass(frozen=True)
class Runtime:
    """Device, CPU threads and the resolved precision of one run (see ``make_runtime``).

    precision: ``fp32`` or ``bf16`` (what runs); requested: what was asked (``auto``, ``fp32`` or ``bf16``).
    """

    device: str = "cpu"
    threads: int = 1
    precision: str = "fp32"
    requested: str = "fp32"

    def __post_init__(self) -> None:
        if self.precision not in ("fp32", "bf16"):
            raise ShapoError(
                f"runtime precision {self.precision!r}: expected fp32 or bf16 (resolve auto first)"
            )
        check_precision(self.requested)
        if self.threads < 1:
            raise ShapoError(f"runtime threads {self.threads}: must be >= 1")

    @property
    def bf16(self) -> bool:
        return self.precision == "bf16"

    def autocast(self) -> contextlib.AbstractContextManager:
        return autocast(self.precision, self.device)

    def describe(self) -> str:
        how = f"{self.requested} -> " if self.requested != self.precision else ""
        where = cpu_info().describe() if torch.device(self.device).type == "cpu" else self.device
        return f"precision {how}{self.precision}, {self.threads} threads, {self.device} ({where})"

    def record(self) -> dict[str, Any]:
        """What a run folder or a pose JSON's extras keep of it."""
        return {
            "device": self.device,
            "threads": self.threads,
            "precision": self.precision,
            "requested_precision": self.requested,
            "cpu": cpu_info().to_dict(),
        }


def check_device(device: str) -> torch.device:
    """``cpu`` or ``cuda[:N]`` as a torch device; ShapoError naming ``--device`` otherwise, or without CUDA."""
    if device != "cpu" and not device.startswith("cuda"):
        raise ShapoError(f"--device {device!r}: expected cpu or cuda[:N]")
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise ShapoError(f"--device {device}: this torch build has no CUDA device")
    return torch.device(device)


def move_prior(prior, device: str | torch.device):
    """Move a prior's two fields (its SDF and texture networks) to ``device`` in place; returns the prior. The
    refinement and the mesh decoding run where the fields are."""
    for field_ in (prior.sdf, prior.texture):
        if isinstance(field_, torch.nn.Module):
            field_.to(device)
    return prior


def make_runtime(
    device: str = "cpu",
    threads: int | None = None,
    precision: str = "auto",
    workers: int = 1,
    warn: Callable[[str], None] | None = _stderr_warning,
) -> Runtime:
    """A Runtime: ``precision`` resolved for ``device`` (``resolve_precision``), ``threads`` None -> all cores
    shared among ``workers`` processes (``default_threads``)."""
    n = default_threads(workers) if threads is None or threads <= 0 else int(threads)
    resolved = resolve_precision(precision, device, warn=warn)
    return Runtime(device=str(device), threads=n, precision=resolved, requested=precision)


__all__ = [
    "PRECISIONS",
    "CpuInfo",
    "Runtime",
    "autocast",
    "available_cores",
    "bf16_slowdown",
    "check_device",
    "check_precision",
    "cpu_info",
    "default_threads",
    "has_native_bf16",
    "make_runtime",
    "move_prior",
    "resolve_precision",
    "torch_threads",
]
