"""Training activations kept on disk instead of in memory, bit for bit: a runtime memory strategy, not part of a run.

The trainer runs one backward per batch, so autograd keeps every decision's activations until then; a VLN-BERT
low-level batch near the 500-action cap needs more memory than two processes have on a 24 GiB machine (REPRODUCE.md,
"Known limitations", Table 4 row 10). Under `offload_activations(folder, memory_budget)` the tensors autograd saves for
backward that are large and not parameters (activations, and the per-decision inputs and features they come from)
stay in memory while they add up to at most `memory_budget` bytes; beyond it each one is written to a file as the raw
bytes of its storage and read back, with the same strides and offset, when backward needs it, and the file goes when
autograd drops it. Short unrolls never touch the disk; long ones spill what does not fit. Backward reads the same
bytes it would have kept, so losses and gradients are identical (tests check it with dropout on); only memory and
time change. On glibc the context also fixes malloc's mmap threshold (64 kB, for the rest of the process): under
saved-tensor hooks the default, self-raising threshold let the heap fragment until each batch's peak grew by
hundreds of MB. Nothing of this enters a run's spec or cache key: the trainer does not import this module
(`train --offload-activations DIR` installs it around the trainer's call).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import shutil
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import torch

MIN_BYTES = 64 * 1024  # smaller saved tensors stay in memory (their files would cost more than they save)
MMAP_THRESHOLD = 64 * 1024  # glibc allocations from this size are mapped and unmapped, never left in the heap
M_MMAP_THRESHOLD = -3  # mallopt's parameter number (malloc.h)


def fix_mmap_threshold(nbytes: int = MMAP_THRESHOLD) -> bool:
    """Fix glibc malloc's mmap threshold for this process (which also stops its dynamic raising); False where
    the C library is not glibc or refuses."""
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name)
        return bool(libc.mallopt(M_MMAP_THRESHOLD, int(nbytes)))
    except (OSError, AttributeError, TypeError):
        return False


@dataclass
class OffloadStats:
    """What one offloading context did: activations held in memory (under the budget) and written to disk, and
    the other saved tensors (parameters, small ones) kept as they are; storages shared by views count once per save."""

    held: int = 0
    written: int = 0
    written_bytes: int = 0
    kept: int = 0
    kept_small_bytes: int = 0  # saved tensors under min_bytes, left as they are
    peak_memory_bytes: int = 0
    peak_disk_bytes: int = 0
    memory_bytes: int = field(default=0, repr=False)
    disk_bytes: int = field(default=0, repr=False)


class _InMemory:
    """An activation held in memory under the budget (its bytes leave the count when autograd drops it)."""

    __slots__ = ("t", "nbytes", "stats")

    def __init__(self, t: torch.Tensor, nbytes: int, stats: OffloadStats) -> None:
        """Hold t and count its storage against the budget."""
        self.t, self.nbytes, self.stats = t, nbytes, stats
        stats.memory_bytes += nbytes
        stats.peak_memory_bytes = max(stats.peak_memory_bytes, stats.memory_bytes)

    def __del__(self) -> None:
        """Give its bytes back to the budget."""
        self.stats.memory_bytes -= self.nbytes


class _OnDisk:
    """A saved tensor's storage in a file (removed when autograd drops the handle)."""

    def __init__(self, path: Path, t: torch.Tensor, nbytes: int, stats: OffloadStats) -> None:
        """Write t's whole storage (so that views keep their strides and offset) to path."""
        self.path, self.dtype, self.nbytes, self.stats = path, t.dtype, nbytes, stats
        self.size, self.stride, self.offset = tuple(t.size()), tuple(t.stride()), t.storage_offset()
        raw = torch.empty(0, dtype=torch.uint8).set_(t.untyped_storage())
        raw.numpy().tofile(path)
        stats.disk_bytes += nbytes
        stats.peak_disk_bytes = max(stats.peak_disk_bytes, stats.disk_bytes)

    def load(self) -> torch.Tensor:
        """The tensor as it was saved: same dtype, values, size, stride and storage offset."""
        try:
            raw = np.fromfile(self.path, dtype=np.uint8)
        except FileNotFoundError as exc:
            raise RuntimeError(f"{self.path}: an offloaded activation is gone; run backward inside offload_activations "
                               "(its folder is removed when the block ends)") from exc
        flat = torch.from_numpy(raw).view(self.dtype)
        return torch.as_strided(flat, self.size, self.stride, self.offset)

    def __del__(self) -> None:
        """Remove the file (autograd has freed this saved tensor)."""
        try:
            os.unlink(self.path)
            self.stats.disk_bytes -= self.nbytes
        except (OSError, AttributeError, TypeError):  # already gone, or the interpreter is shutting down
            pass


def _is_parameter(t: torch.Tensor) -> bool:
    """A leaf that requires grad, or a view of one: held by the model anyway, so a file would only copy it. Tensors
    that need no grad are leaves too but are often fresh per decision (inputs, features, masks): activations."""
    base = t._base if t._base is not None else t
    return base.is_leaf and base.requires_grad


def _passes_through(t: torch.Tensor) -> bool:
    """Whether a saved tensor stays as it is whatever its size: a parameter, or not strided on the CPU (a sparse
    tensor has no storage to write)."""
    return t.layout != torch.strided or t.device.type != "cpu" or _is_parameter(t)


@contextmanager
def offload_activations(folder: str | Path, memory_budget: int = 0, min_bytes: int = MIN_BYTES,
                        mmap_threshold: int | None = MMAP_THRESHOLD) -> Iterator[OffloadStats]:
    """Within the block, large non-parameter tensors saved for backward beyond memory_budget bytes (0: all of them)
    live in files under a fresh subfolder of folder, which is removed when the block ends (backward must run
    inside). mmap_threshold: fix_mmap_threshold's value on entry (kept after the block; None: leave malloc as it is)."""
    if mmap_threshold is not None:
        fix_mmap_threshold(mmap_threshold)
    root = Path(folder)
    root.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="activations-", dir=root))
    stats = OffloadStats()
    counter = iter(range(1 << 62))

    def pack(t: torch.Tensor) -> Any:
        """The tensor itself (parameters, small ones), a held activation under the budget, or a file beyond it."""
        if _passes_through(t):
            stats.kept += 1
            return t
        nbytes = t.untyped_storage().nbytes()
        if nbytes < min_bytes:
            stats.kept += 1
            stats.kept_small_bytes += nbytes
            return t
        if stats.memory_bytes + nbytes <= memory_budget:
            stats.held += 1
            return _InMemory(t, nbytes, stats)
        stats.written += 1
        stats.written_bytes += nbytes
        return _OnDisk(work / f"{next(counter)}.bin", t, nbytes, stats)

    def unpack(obj: Any) -> torch.Tensor:
        """The saved tensor back (read from its file where it was written)."""
        if isinstance(obj, _OnDisk):
            return obj.load()
        return obj.t if isinstance(obj, _InMemory) else obj

    try:
        with torch.autograd.graph.saved_tensors_hooks(pack, unpack):
            yield stats
    finally:
        shutil.rmtree(work, ignore_errors=True)
