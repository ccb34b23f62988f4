"""Data-parallel training over processes: `torchrun --nproc_per_node N -m vlnrepro train ...`.

Every process holds the whole policy and walks the same seeded episode order; from each batch it runs the
episodes of its own houses (the train houses dealt round-robin over the ranks in sorted order, so a process
builds and caches only its houses' navmeshes and lattices). Its summed cross-entropy is normalized by the
number of loss terms of the whole batch, across processes, and the gradients are summed with `all_reduce`:
N processes take the optimizer steps one process takes on the whole batch. Backend gloo on CPU, nccl with
CUDA. Rank 0 alone writes checkpoints and logs. Gradients are reduced here rather than through
`DistributedDataParallel`: one batch is many forward calls of the policy (one per decision), a different
number in each process, which DDP's per-forward gradient hooks do not fit.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Iterable, Sequence

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class Group:
    """This process's place among the training processes."""

    rank: int = 0
    size: int = 1

    @property
    def writer(self) -> bool:
        """Whether this process writes the run's files (rank 0)."""
        return self.rank == 0


SINGLE = Group()


def init_from_env() -> Group:
    """Join the process group torchrun describes (WORLD_SIZE > 1 in the environment); one process otherwise."""
    if int(os.environ.get("WORLD_SIZE", "1")) > 1 and not (dist.is_available() and dist.is_initialized()):
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    return current()


def close(group: Group) -> None:
    """Leave the process group (after the last collective call)."""
    if group.size > 1 and dist.is_initialized():
        dist.destroy_process_group()


def current() -> Group:
    """The initialized process group's rank and size (SINGLE without one)."""
    if dist.is_available() and dist.is_initialized():
        return Group(dist.get_rank(), dist.get_world_size())
    return SINGLE


def house_owners(scene_ids: Iterable[str], size: int) -> dict[str, int]:
    """Rank of each house: sorted houses dealt round-robin over `size` processes."""
    return {h: i % size for i, h in enumerate(sorted(set(scene_ids)))}


def mine(tasks: Sequence[Any], owners: dict[str, int], group: Group) -> list[Any]:
    """The tasks (EpisodeTask) whose house this process owns (all of them in a single process)."""
    if group.size == 1:
        return list(tasks)
    return [t for t in tasks if owners[t.episode.scene_id] == group.rank]


def sum_scalar(value: float, group: Group) -> float:
    """Sum of a number over the processes (float64)."""
    if group.size == 1:
        return value
    t = torch.tensor([float(value)], dtype=torch.float64)
    dist.all_reduce(t)
    return float(t.item())


def gather(obj: Any, group: Group) -> list[Any]:
    """Every process's object, in rank order."""
    if group.size == 1:
        return [obj]
    out: list[Any] = [None] * group.size
    dist.all_gather_object(out, obj)
    return out


def all_reduce_gradients(params: Iterable[torch.nn.Parameter], group: Group) -> None:
    """Sum the gradients over the processes (one flat all_reduce); a parameter no process used keeps grad None."""
    if group.size == 1:
        return
    params = [p for p in params if p.requires_grad]
    used = torch.tensor([p.grad is not None for p in params], dtype=torch.float64)
    dist.all_reduce(used)
    live = [p for p, u in zip(params, used.tolist()) if u > 0]
    if not live:
        return
    flat = torch.cat([(p.grad if p.grad is not None else torch.zeros_like(p)).reshape(-1) for p in live])
    dist.all_reduce(flat)
    offset = 0
    for p in live:
        n = p.numel()
        p.grad = flat[offset: offset + n].view_as(p).clone()
        offset += n
