"""Compact agent checkpoints: a run's `best.pt` as fp16 (or bf16) safetensors, small enough to commit.

`write_compact` keeps the network's trainable tensors only: no optimizer or RNG state, and no frozen tensors
(parameters with requires_grad False in the freshly built policy, e.g. VLN-BERT's MiniLM word embeddings, which
come from the offline pretrained package): those are referenced by their digest in the sidecar and checked
against best.pt when writing. Floating tensors are cast to fp16 (or bf16); the sidecar records the run id, its key
(keys.run_key of spec.json), spec.json, the epoch, the dtype, `fp32_digest` (keys.tensors_digest of best.pt's
network, as evaluations record `checkpoint`) and `loaded_digest` (the same digest of the network load_compact
rebuilds). The file goes to `results/<profile>/artifacts/checkpoints/<run_id>.safetensors` with a manifest entry
of kind checkpoint (vlnrepro.artifacts); trainer.load_trained_policy falls back to it when `best.pt` is absent.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import torch

from vlnrepro.artifacts import (
    find_entry,
    load_artifact,
    load_listed,
    save_artifact,
    sidecar_path,
    tensors_sha256,
    update_manifest,
)
from vlnrepro.io_utils import DataError, read_json
from vlnrepro.training import keys
from vlnrepro.training.checkpoint import load_checkpoint

COMPACT_FORMAT = "vlnrepro.compact_checkpoint/1"
DTYPES = {"float16": torch.float16, "bfloat16": torch.bfloat16}
CHECKPOINTS = "checkpoints"


def compact_path(artifacts: str | Path, run_id: str) -> Path:
    """Where a run's compact checkpoint lives in an artifacts folder: `checkpoints/<run_id>.safetensors`."""
    return Path(artifacts) / CHECKPOINTS / f"{run_id}.safetensors"


def run_artifacts_dir(run_dir: str | Path) -> Path:
    """The artifacts folder of a run folder's profile: results/<profile>/runs/<id> -> results/<profile>/artifacts."""
    return Path(run_dir).parent.parent / "artifacts"


def dtype_name(dtype: torch.dtype) -> str:
    """'float16' | 'bfloat16' of a storage dtype (ValueError for another)."""
    for name, d in DTYPES.items():
        if d == dtype:
            return name
    raise ValueError(f"compact checkpoints are float16 or bfloat16, not {dtype}")


def frozen_names(policy: torch.nn.Module) -> list[str]:
    """State-dict names of the policy's frozen parameters (requires_grad False), sorted."""
    state = set(policy.state_dict())
    return sorted(n for n, p in policy.named_parameters(remove_duplicate=False) if not p.requires_grad and n in state)


def _cast(name: str, tensor: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    """A floating tensor in `dtype` (others unchanged); ValueError when a finite value overflows."""
    if not tensor.is_floating_point():
        return tensor
    out = tensor.detach().to(dtype)
    if bool(torch.isfinite(tensor).all()) and not bool(torch.isfinite(out).all()):
        raise ValueError(f"{name}: values overflow {dtype_name(dtype)}; use bfloat16")
    return out


def restored_state(stored: Mapping[str, torch.Tensor], reference: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The full state: stored tensors cast back to the reference's dtypes, the others (frozen) from the reference."""
    return {n: stored[n].to(t.dtype) if n in stored else t for n, t in reference.items()}


def _run(run_dir: Path) -> tuple[dict[str, Any], Any, str]:
    """(spec.json document, RunSpec, run key) of a run folder."""
    from vlnrepro.training.trainer import RunSpec

    spec_path = run_dir / "spec.json"
    if not spec_path.exists():
        raise FileNotFoundError(f"{run_dir}: not a run folder (no spec.json)")
    doc = read_json(spec_path)
    return doc, RunSpec.from_doc(doc, spec_path), keys.run_key(doc)


def _frozen_checked(best: Path, model: Mapping[str, torch.Tensor], fresh: Mapping[str, torch.Tensor], frozen: list[str]) -> None:
    """DataError when best.pt's frozen tensors are not the freshly built network's (they could not be dropped)."""
    for n in frozen:
        if n not in model or model[n].shape != fresh[n].shape or not torch.equal(model[n], fresh[n]):
            raise DataError(best, f"model.{n}", "a frozen tensor differs from the freshly built network's: it cannot be left out")


def write_compact(run_dir: str | Path, out_path: str | Path, dtype: torch.dtype = torch.float16, world: Any = None, *,
                  artifacts: str | Path | None = None, machine: Mapping[str, Any] | None = None, replace: bool = False) -> dict[str, Any]:
    """Write run_dir's best.pt as a compact checkpoint at out_path (+ sidecar, + manifest entry); returns the sidecar.

    `world` builds the run's network (default trainer.run_world of its spec); `artifacts` is the folder whose manifest
    lists it (default the `artifacts` folder above out_path, else its parent); never overwrites unless `replace`."""
    from vlnrepro.training.trainer import build_run_policy, run_world

    run_dir, out_path = Path(run_dir), Path(out_path)
    doc, spec, key = _run(run_dir)
    ckpt = load_checkpoint(run_dir / "best.pt", key)
    policy = build_run_policy(spec, world if world is not None else run_world(spec))
    fresh = {n: t.detach().clone() for n, t in policy.state_dict().items()}
    frozen = frozen_names(policy)
    _frozen_checked(run_dir / "best.pt", ckpt["model"], fresh, frozen)
    try:
        policy.load_state_dict(ckpt["model"])
    except RuntimeError as exc:
        raise DataError(run_dir / "best.pt", "model", f"does not fit the run's network: {exc}") from exc
    stored = {n: _cast(n, t, dtype) for n, t in ckpt["model"].items() if n not in frozen}
    loaded = restored_state(stored, fresh)
    meta = {"kind": "checkpoint", "compact_format": COMPACT_FORMAT, "run_id": run_dir.name, "run_key": key, "spec": doc,
            "epoch": int(ckpt["epoch"]), "dtype": dtype_name(dtype), "fp32_digest": keys.tensors_digest(ckpt["model"]),
            "trainable_fp32_sha256": tensors_sha256({n: ckpt["model"][n] for n in stored}),
            "loaded_digest": keys.tensors_digest(loaded), "max_abs_rounding": _max_abs_error(ckpt["model"], loaded),
            "frozen": {"names": frozen, "sha256": tensors_sha256({n: fresh[n] for n in frozen}),
                       "source": "the freshly built network (trainer.build_run_policy)"},
            "parameters": {"stored": sum(t.numel() for t in stored.values()), "frozen": sum(fresh[n].numel() for n in frozen)},
            "machine": dict(machine or {})}
    side = save_artifact(out_path, stored, meta, replace=replace)
    update_manifest(_manifest_folder(out_path, artifacts), out_path, "checkpoint", run_id=run_dir.name)
    return side


def _max_abs_error(a: Mapping[str, torch.Tensor], b: Mapping[str, torch.Tensor]) -> float:
    """Largest absolute difference between two states' floating tensors."""
    diffs = [float((a[n].double() - b[n].double()).abs().max()) for n in a if a[n].is_floating_point() and a[n].numel()]
    return max(diffs, default=0.0)


def _manifest_folder(out_path: Path, artifacts: str | Path | None) -> Path:
    """The given artifacts folder, else the nearest ancestor of out_path named `artifacts`, else its parent."""
    if artifacts is not None:
        return Path(artifacts)
    return next((p for p in out_path.parents if p.name == "artifacts"), out_path.parent)


def load_compact(path: str | Path, policy: torch.nn.Module, run_key: str | None = None,
                 listed_in: str | Path | None = None) -> dict[str, Any]:
    """Load a compact checkpoint into a freshly built policy: trainable tensors from the file (cast back), frozen ones
    kept from the policy after checking their digest; returns the sidecar. `run_key`: the run it must belong to;
    `listed_in`: the artifacts folder whose manifest entry is checked first. DataError naming the file and field."""
    path = Path(path)
    tensors, meta = load_listed(listed_in, path) if listed_in is not None else load_artifact(path)
    side = sidecar_path(path)
    for field in ("compact_format", "run_key", "frozen"):
        if field not in meta:
            raise DataError(side, field, "missing")
    if meta["compact_format"] != COMPACT_FORMAT:
        raise DataError(side, "compact_format", f"expected {COMPACT_FORMAT!r}, got {meta['compact_format']!r}")
    if run_key is not None and meta["run_key"] != run_key:
        raise DataError(side, "run_key", f"the checkpoint belongs to run {meta['run_key']}, not {run_key}")
    state = policy.state_dict()
    _check_frozen(side, meta["frozen"], state, frozen_names(policy))
    expected = set(state) - set(meta["frozen"]["names"])
    if set(tensors) != expected:
        missing, extra = sorted(expected - set(tensors)), sorted(set(tensors) - expected)
        raise DataError(path, "<tensors>", f"do not fit the network: missing {missing[:5]}, unexpected {extra[:5]}")
    try:
        policy.load_state_dict(restored_state(tensors, state), strict=True)
    except RuntimeError as exc:
        raise DataError(path, "<tensors>", f"do not fit the network: {exc}") from exc
    return meta


def _check_frozen(side: Path, recorded: Mapping[str, Any], state: Mapping[str, torch.Tensor], frozen: list[str]) -> None:
    """DataError when the built network's frozen tensors are not the ones the checkpoint was written against."""
    if sorted(recorded.get("names", [])) != frozen:
        raise DataError(side, "frozen.names", f"the network freezes {frozen[:5]}..., the checkpoint recorded {recorded.get('names', [])[:5]}...")
    if tensors_sha256({n: state[n] for n in frozen}) != recorded.get("sha256"):
        raise DataError(side, "frozen.sha256", "the freshly built network's frozen tensors differ from those the run was trained "
                                               "with (another pretrained package?)")


def committed_compact(run_dir: str | Path) -> tuple[Path, Path] | None:
    """(artifacts folder, file) of the compact checkpoint its profile's manifest lists for a run folder, or None."""
    folder = run_artifacts_dir(run_dir)
    entry = find_entry(folder, "checkpoint", run_id=Path(run_dir).name)
    return None if entry is None else (folder, folder / entry["path"])
