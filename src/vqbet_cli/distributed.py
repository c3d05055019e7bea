"""Training on several processes with torch.distributed: the process group, and the few
collectives the training stages need.

Every process of a training runs the same stages on its own shard of the data; gradients
are averaged by DistributedDataParallel, the tokenizer's EMA codebooks by the sums below.
Rank 0 alone writes artefacts. Started by `vqbet train --nproc N` (one machine) or by
`torchrun` (several: it sets RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR and MASTER_PORT).
With one process every function here is the identity, so a single-process training is
exactly what it was before.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from datetime import timedelta
from typing import Any

import torch
import torch.distributed as dist

from vqbet_cli.errors import UsageError

# Rank 0 evaluates during training while the others wait at their next collective.
COLLECTIVE_TIMEOUT = timedelta(hours=2)


@dataclass(frozen=True)
class World:
    """This process's place in the training: its rank among `size` processes."""

    rank: int = 0
    size: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        """The process that writes artefacts, logs and progress."""
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.size > 1


def launched_world() -> World:
    """The world the launcher (torchrun, `--nproc`) put this process in, from its
    environment; one process where none did."""
    size = int(os.environ.get("WORLD_SIZE", "1"))
    if size <= 1:
        return World()
    return World(int(os.environ["RANK"]), size, int(os.environ.get("LOCAL_RANK", "0")))


def current_world() -> World:
    """The initialised process group's world (one process where there is none)."""
    if not (dist.is_available() and dist.is_initialized()):
        return World()
    return World(dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", "0")))


def join_world(device: torch.device) -> tuple[World, torch.device]:
    """Join the launcher's process group (gloo on CPU, NCCL on CUDA), once; return the
    world and the device this rank trains on (its own GPU on CUDA)."""
    world = launched_world()
    if not world.distributed:
        return world, device
    if device.type == "cuda":
        torch.cuda.set_device(world.local_rank)
        device = torch.device("cuda", world.local_rank)
    elif device.type != "cpu":
        raise UsageError(f"training on several processes runs on cpu or cuda, not {device.type}")
    if not dist.is_initialized():
        backend = "nccl" if device.type == "cuda" else "gloo"
        dist.init_process_group(backend, timeout=COLLECTIVE_TIMEOUT)
    return current_world(), device


def leave_world() -> None:
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def barrier() -> None:
    if current_world().distributed:
        dist.barrier()


def all_reduce_sum_(tensor: torch.Tensor) -> torch.Tensor:
    """Sum `tensor` over the processes, in place."""
    if current_world().distributed:
        dist.all_reduce(tensor, op=dist.ReduceOp.SUM)
    return tensor


def gather_rows(x: torch.Tensor) -> torch.Tensor:
    """Every process's rows of `x` (the same shape on each), concatenated in rank order."""
    world = current_world()
    if not world.distributed:
        return x
    parts = [torch.empty_like(x) for _ in range(world.size)]
    dist.all_gather(parts, x.contiguous())
    return torch.cat(parts)


def gather_objects(obj: Any) -> list[Any]:
    """Every process's `obj`, in rank order (a list of one without a process group)."""
    world = current_world()
    if not world.distributed:
        return [obj]
    gathered: list[Any] = [None] * world.size
    dist.all_gather_object(gathered, obj)
    return gathered


def mean_over_ranks(values: dict[str, float]) -> dict[str, float]:
    """Each metric averaged over the processes (their own batches' values)."""
    if not current_world().distributed or not values:
        return values
    keys = sorted(values)
    total = all_reduce_sum_(torch.tensor([float(values[k]) for k in keys], dtype=torch.float64))
    return {k: float(v) / current_world().size for k, v in zip(keys, total.tolist(), strict=True)}


def state_digest(module: torch.nn.Module) -> str:
    """A hash of a module's parameters and buffers: equal on every rank of a healthy run."""
    digest = hashlib.sha256()
    for name, value in sorted(module.state_dict().items()):
        digest.update(name.encode())
        digest.update(value.detach().cpu().reshape(-1).view(torch.uint8).numpy().tobytes())
    return digest.hexdigest()[:16]


def rank_batch_size(batch_size: int, world: World, what: str) -> int:
    """Each process's share of a batch of `batch_size` rows."""
    if batch_size % world.size:
        raise UsageError(
            f"{what} {batch_size} does not split over {world.size} processes: choose a"
            f" multiple of {world.size}"
        )
    return batch_size // world.size


def seed_rank_stream(seed: int, world: World) -> None:
    """Give a process other than rank 0 its own stream of torch's global generator (its
    dropout masks); rank 0 keeps the stream a single-process training has."""
    if world.rank:
        torch.manual_seed(rank_seed(seed, world))


def rank_seed(seed: int, world: World) -> int:
    """The seed of a process's own random stream (dropout, its batches): `seed` itself on
    rank 0, so that one process draws what a training without torch.distributed did."""
    return seed + 1_000_003 * world.rank


class LossForward(torch.nn.Module):
    """A model whose forward is its training loss: what DistributedDataParallel wraps, so
    that its gradient hooks see the loss pass."""

    def __init__(self, model: torch.nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, *args: Any, **kwargs: Any) -> Any:
        return self.model.loss(*args, **kwargs)


def data_parallel(module: torch.nn.Module, device: torch.device) -> torch.nn.Module:
    """`module` wrapped in DistributedDataParallel in a distributed training (itself
    otherwise). Buffers are not broadcast: they are constant (normalisers, a frozen
    tokenizer) or kept equal by the stage itself (the EMA codebooks)."""
    if not current_world().distributed:
        return module
    from torch.nn.parallel import DistributedDataParallel

    return DistributedDataParallel(
        module,
        device_ids=[device.index] if device.type == "cuda" else None,
        forward_sync_buffers=False,
    )
