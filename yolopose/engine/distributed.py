"""Process-group setup for ``torchrun`` (DistributedDataParallel): gloo on CPU, nccl on GPU.

A plain ``python -m yolopose.cli train`` runs as a world of one; under ``torchrun`` the
environment variables ``RANK``, ``LOCAL_RANK`` and ``WORLD_SIZE`` define the world.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class World:
    """This process's place in the training world; ``device`` is the one it computes on."""

    rank: int
    local_rank: int
    size: int
    device: torch.device

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.size > 1


def init_world(device: str) -> World:
    """Join the ``torchrun`` process group if there is one (backend from ``device``)."""
    if device not in ("cpu", "cuda"):
        raise ValueError(f"device must be 'cpu' or 'cuda', got {device!r}")
    if device == "cuda" and not torch.cuda.is_available():
        raise RuntimeError("--device cuda was asked for but CUDA is not available; use --device cpu")
    size = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    if device == "cuda":
        torch.cuda.set_device(local_rank)
        dev = torch.device("cuda", local_rank)
    else:
        dev = torch.device("cpu")
    if size > 1 and not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device == "cuda" else "gloo")
    return World(rank=rank, local_rank=local_rank, size=size, device=dev)


def barrier(world: World) -> None:
    if world.distributed:
        dist.barrier()


def all_gather_tensor(world: World, tensor: torch.Tensor) -> torch.Tensor:
    """(...) tensor of every rank (same shape everywhere) -> (world, ...) on every rank."""
    if not world.distributed:
        return tensor.unsqueeze(0)
    backend_device = world.device if world.device.type == "cuda" else torch.device("cpu")
    local = tensor.to(backend_device)
    out = [torch.empty_like(local) for _ in range(world.size)]
    dist.all_gather(out, local)
    return torch.stack(out).to(tensor.device)


def all_reduce_mean(world: World, values: torch.Tensor) -> torch.Tensor:
    """Mean of a float tensor over all ranks (identity in a world of one)."""
    if not world.distributed:
        return values
    out = values.detach().clone().to(world.device)
    dist.all_reduce(out)
    return out / world.size


def shutdown(world: World) -> None:
    if world.distributed and dist.is_initialized():
        dist.destroy_process_group()
