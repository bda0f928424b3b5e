"""Data-parallel training under ``torchrun``: the process group, the model wrapper and the few collectives the
training loop needs. On one process (``WORLD_SIZE`` unset or 1) every function here is a no-op or the identity.

Every rank caches the dataset and takes its stride of each global batch (``data.epoch_batches``);
DistributedDataParallel averages the gradients (gloo on CPU, nccl on CUDA); rank 0 validates, logs and writes
the run folder.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist

from shapo_cli.runtime import check_device


@dataclass(frozen=True)
class DistInfo:
    """This process's place in the run: its rank, the number of processes, and its device."""

    rank: int = 0
    world: int = 1
    device: torch.device = torch.device("cpu")

    @property
    def main(self) -> bool:
        """Rank 0: the process that validates, logs and writes."""
        return self.rank == 0


def init_distributed(device: str | None = None) -> DistInfo:
    """Join the torchrun process group when ``WORLD_SIZE`` > 1 (gloo on CPU, nccl with CUDA; each rank on its
    local GPU); on one process, ``device`` (``cpu`` | ``cuda[:N]``, None: cpu)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo() if device is None else DistInfo(0, 1, check_device(device))
    cuda = torch.cuda.is_available()
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if cuda else "gloo")
    rank = dist.get_rank()
    local = torch.device(f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}") if cuda else torch.device("cpu")
    return DistInfo(rank, dist.get_world_size(), local)


def wrap_model(model: torch.nn.Module, info: DistInfo) -> torch.nn.Module:
    """``model`` under DistributedDataParallel when there are several processes, else itself."""
    if info.world <= 1:
        return model
    return torch.nn.parallel.DistributedDataParallel(
        model, device_ids=None if info.device.type == "cpu" else [info.device]
    )


def mean_over_ranks(values: torch.Tensor, info: DistInfo) -> torch.Tensor:
    """The mean of a CPU tensor over the processes (itself on one process)."""
    if info.world > 1:  # on the device: nccl reduces CUDA tensors only
        values = values.to(info.device).clone()
        dist.all_reduce(values)
        values = values.cpu() / info.world
    return values


def broadcast_from_main(values: torch.Tensor, info: DistInfo) -> torch.Tensor:
    """Rank 0's copy of a CPU tensor on every process (itself on one process)."""
    if info.world > 1:
        values = values.to(info.device)
        dist.broadcast(values, 0)
        values = values.cpu()
    return values


def rank_weight_spread(model: torch.nn.Module, info: DistInfo) -> float:
    """Largest difference of any weight between ranks (0 on one process): the data-parallel sanity check."""
    if info.world <= 1:
        return 0.0
    flat = torch.cat([p.detach().float().reshape(-1) for p in model.parameters()])
    hi, lo = flat.clone(), flat.clone()
    dist.all_reduce(hi, op=dist.ReduceOp.MAX)
    dist.all_reduce(lo, op=dist.ReduceOp.MIN)
    return float((hi - lo).max())


def barrier(info: DistInfo) -> None:
    """Wait for every process (nothing on one process)."""
    if info.world > 1:
        dist.barrier()


__all__ = [
    "DistInfo",
    "barrier",
    "broadcast_from_main",
    "check_device",
    "init_distributed",
    "mean_over_ranks",
    "rank_weight_spread",
    "wrap_model",
]
