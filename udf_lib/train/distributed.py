"""This process's place in a ``torchrun`` job. Under ``torchrun`` each of the ``N`` processes
takes every ``N``-th item of the global batch (the sharding of ``DistributedSampler``, which
cannot resume mid-epoch) and DistributedDataParallel averages the gradients; rank 0 alone
validates, logs and writes checkpoints.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist

__all__ = ["Distributed", "init_distributed", "shutdown_distributed", "broadcast_flag", "barrier"]


@dataclass(frozen=True)
class Distributed:
    """This process's place in a ``torchrun`` job (``world_size = 1``: not distributed)."""

    rank: int = 0
    world_size: int = 1
    device: torch.device = torch.device("cpu")

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def init_distributed(device: str | torch.device | None = None) -> Distributed:
    """Join the process group when started by ``torchrun`` (``WORLD_SIZE > 1`` in the
    environment): ``nccl`` on CUDA (one GPU per ``LOCAL_RANK``), ``gloo`` on CPU. Without
    torchrun: one process on ``device`` (default CUDA when available)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if device is None:
        device = "cuda" if torch.cuda.is_available() else "cpu"
    device = torch.device(device)
    if world <= 1:
        return Distributed(0, 1, device)
    rank, local = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    if device.type == "cuda":
        device = torch.device("cuda", local)
        torch.cuda.set_device(device)
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return Distributed(rank, world, device)


def shutdown_distributed() -> None:
    """Leave the process group, if this process joined one."""
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def broadcast_flag(flag: bool, env: Distributed) -> bool:
    """Rank 0's ``flag``, in every process (``flag`` itself when not distributed)."""
    if not env.enabled:
        return flag
    t = torch.tensor([1.0 if flag else 0.0])
    dist.broadcast(t, 0)
    return bool(t.item() > 0)


def barrier(env: Distributed) -> None:
    """Wait until every process of the job gets here (nothing when not distributed)."""
    if env.enabled:
        dist.barrier()
