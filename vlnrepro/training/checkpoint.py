"""Training checkpoints: written atomically after every epoch, read back with `weights_only=True`, checked.

A checkpoint holds the model and optimizer states, the torch RNG state, the run's numpy generator state (as
plain ints), the epoch count, the training log and the hash of the run spec it belongs to; resuming from it
continues the same run bit for bit. These files are not committed (`*.pt` is git-ignored); a run's committed form
is its compact checkpoint (vlnrepro.training.compact: fp16 trainable tensors of best.pt, listed in the profile's
artifacts manifest), which trainer.load_trained_policy loads when best.pt is absent.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch

from vlnrepro.io_utils import DataError, atomic_save_torch

REQUIRED = ("spec_hash", "epoch", "model", "optimizer", "torch_rng", "numpy_rng", "log")


def numpy_state(rng: np.random.Generator) -> dict[str, Any]:
    """The generator's bit-generator state as plain Python values (loadable with weights_only=True)."""
    state = rng.bit_generator.state
    return {"bit_generator": state["bit_generator"], "state": {k: int(v) for k, v in state["state"].items()},
            "has_uint32": int(state["has_uint32"]), "uinteger": int(state["uinteger"])}


def restore_numpy(state: Mapping[str, Any]) -> np.random.Generator:
    """A PCG64 generator in the saved state."""
    rng = np.random.Generator(np.random.PCG64())
    rng.bit_generator.state = {"bit_generator": state["bit_generator"], "state": dict(state["state"]),
                               "has_uint32": state["has_uint32"], "uinteger": state["uinteger"]}
    return rng


def save_checkpoint(path: str | Path, *, spec_hash: str, epoch: int, model: torch.nn.Module, optimizer: torch.optim.Optimizer,
                    rng: np.random.Generator, log: list[dict[str, Any]], extra: Mapping[str, Any] | None = None) -> Path:
    """Atomically write the checkpoint of a finished epoch."""
    return atomic_save_torch(path, {"spec_hash": spec_hash, "epoch": int(epoch), "model": model.state_dict(),
                                    "optimizer": optimizer.state_dict(), "torch_rng": torch.get_rng_state(),
                                    "numpy_rng": numpy_state(rng), "log": list(log), "extra": dict(extra or {})})


def load_checkpoint(path: str | Path, spec_hash: str | None = None) -> dict[str, Any]:
    """Read a checkpoint safely (weights_only); DataError naming the file and field when corrupt or of another run."""
    path = Path(path)
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise
    except Exception as exc:  # truncated file, pickle of a foreign object, ...
        raise DataError(path, "<checkpoint>", f"not a readable checkpoint: {type(exc).__name__}: {exc}") from exc
    if not isinstance(ckpt, dict):
        raise DataError(path, "<checkpoint>", f"expected a dict, got {type(ckpt).__name__}")
    for key in REQUIRED:
        if key not in ckpt:
            raise DataError(path, key, "missing")
    if spec_hash is not None and ckpt["spec_hash"] != spec_hash:
        raise DataError(path, "spec_hash", f"checkpoint belongs to run {ckpt['spec_hash']}, not {spec_hash}")
    return ckpt
