"""Pinned trained artifacts: safetensors weights with a JSON sidecar, listed with their digests in a manifest.

A profile's committed artifacts live in `results/<profile>/artifacts/` (`artifacts_dir(cache_dir)`: beside the
cache folder): `depth_encoder.safetensors` (encoders.profile), `predictor.safetensors` (predictor.api) and
`checkpoints/<run_id>.safetensors` (training.compact), each with a sidecar `<name>.json` holding what the file
needs to be used (spec, configs), where it came from (code, machine) and its digests: `tensors_sha256` (the
tensors' names, dtypes, shapes and bytes: equal for equal weights, whatever the file layout), the file's
`sha256` and `bytes`. `manifest.json` lists every artifact {name, kind, path, sha256, bytes, meta_sha256} (+
`run_id` for checkpoints); `verify_manifest` names each missing or altered file and `load_listed` loads a file
only after checking its entry. A pinned file is never overwritten unless the caller passes `replace=True`.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from pathlib import Path
from typing import Any, Iterator, Mapping

import torch

from vlnrepro.io_utils import DataError, atomic_write_bytes, atomic_write_json, read_json, relative_path_problem

ARTIFACT_FORMAT = "vlnrepro.artifact/1"
SUFFIX = ".safetensors"
MANIFEST = "manifest.json"
KINDS = ("depth-encoder", "predictor", "checkpoint")
RESERVED = ("format", "tensors_sha256", "sha256", "bytes")  # sidecar fields save_artifact writes itself
ENTRY_FIELDS = ("name", "kind", "path", "sha256", "bytes")


class ArtifactExists(DataError):
    """A pinned artifact is already there and the caller did not ask to replace it."""


def artifacts_dir(cache_dir: str | os.PathLike) -> Path:
    """The artifacts folder of a profile: `<cache_dir>/../artifacts` (results/<profile>/artifacts)."""
    return Path(cache_dir).parent / "artifacts"


def sidecar_path(path: str | os.PathLike) -> Path:
    """The JSON sidecar `<name>.json` of `<name>.safetensors`."""
    return Path(path).with_suffix(".json")


def tensors_sha256(tensors: Mapping[str, Any]) -> str:
    """sha256 over a state dict's tensors sorted by name: name, dtype, shape and bytes (not the file; its first 16 hex
    are training.keys.tensors_digest)."""
    h = hashlib.sha256()
    for name, tensor in sorted(tensors.items()):
        if not isinstance(tensor, torch.Tensor):
            continue
        t = tensor.detach().cpu().contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


def file_sha256(path: str | os.PathLike) -> str:
    """sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def refuse_overwrite(path: str | os.PathLike, replace: bool = False) -> None:
    """Raise ArtifactExists when a pinned artifact (or its sidecar) is already at path, unless replace."""
    path = Path(path)
    for p in (path, sidecar_path(path)):
        if p.exists() and not replace:
            raise ArtifactExists(p, "<file>", "a pinned artifact is already here; pass replace=True (--replace) to overwrite it")


def _check_name(path: Path) -> None:
    """ValueError unless path is `<name>.safetensors` with a name that is not the manifest's."""
    if path.suffix != SUFFIX or path.stem == Path(MANIFEST).stem:
        raise ValueError(f"{path}: an artifact is named <name>{SUFFIX} (not {Path(MANIFEST).stem}{SUFFIX})")


def save_artifact(path: str | os.PathLike, tensors: Mapping[str, torch.Tensor], meta: Mapping[str, Any],
                  replace: bool = False) -> dict[str, Any]:
    """Write `<name>.safetensors` and its sidecar `<name>.json` (meta + digests) atomically; returns the sidecar."""
    from safetensors.torch import save

    path = Path(path)
    _check_name(path)
    clash = sorted(set(meta) & set(RESERVED))
    if clash:
        raise ValueError(f"save_artifact: meta keys {clash} are reserved for the sidecar's own fields")
    refuse_overwrite(path, replace)
    plain = {str(k): v.detach().cpu().contiguous().clone() for k, v in tensors.items()}
    data = save(plain, metadata={"format": ARTIFACT_FORMAT})
    atomic_write_bytes(path, data)
    doc = {"format": ARTIFACT_FORMAT, "tensors_sha256": tensors_sha256(plain), "sha256": hashlib.sha256(data).hexdigest(),
           "bytes": len(data), **dict(meta)}
    atomic_write_json(sidecar_path(path), doc)
    return doc


def read_sidecar(path: str | os.PathLike) -> dict[str, Any]:
    """The sidecar of an artifact (DataError naming the sidecar when missing or not a JSON object)."""
    side = sidecar_path(path)
    if not side.exists():
        raise DataError(side, "<file>", f"missing: the sidecar of {Path(path).name}")
    doc = read_json(side)
    if not isinstance(doc, dict):
        raise DataError(side, "<document>", f"expected a JSON object, got {type(doc).__name__}")
    for field in RESERVED:
        if field not in doc:
            raise DataError(side, field, "missing")
    if doc["format"] != ARTIFACT_FORMAT:
        raise DataError(side, "format", f"expected {ARTIFACT_FORMAT!r}, got {doc['format']!r}")
    return doc


def load_artifact(path: str | os.PathLike) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """(tensors, sidecar) of an artifact, its bytes, file digest and tensors digest checked (DataError naming the field)."""
    from safetensors.torch import load

    path = Path(path)
    meta = read_sidecar(path)
    if not path.exists():
        raise DataError(path, "<file>", f"missing (listed by its sidecar {sidecar_path(path).name})")
    data = path.read_bytes()
    if len(data) != meta["bytes"]:
        raise DataError(path, "bytes", f"file altered: {len(data)} bytes, its sidecar records {meta['bytes']}")
    digest = hashlib.sha256(data).hexdigest()
    if digest != meta["sha256"]:
        raise DataError(path, "sha256", f"file altered: sha256 {digest[:16]}..., its sidecar records {str(meta['sha256'])[:16]}...")
    try:
        tensors = load(data)
    except Exception as exc:  # not a safetensors file
        raise DataError(path, "<file>", f"not a readable safetensors file: {exc}") from exc
    if tensors_sha256(tensors) != meta["tensors_sha256"]:
        raise DataError(path, "tensors_sha256", "tensors differ from the digest its sidecar records")
    return tensors, meta


# ---------------------------------------------------------------------------------------------------- manifest
def manifest_path(folder: str | os.PathLike) -> Path:
    """`<artifacts folder>/manifest.json`."""
    return Path(folder) / MANIFEST


def read_manifest(folder: str | os.PathLike) -> list[dict[str, Any]]:
    """The manifest's entries ([] without a manifest); DataError naming the entry and field when malformed."""
    path = manifest_path(folder)
    if not path.exists():
        return []
    doc = read_json(path)
    if not isinstance(doc, list):
        raise DataError(path, "<document>", f"expected a JSON list of entries, got {type(doc).__name__}")
    for i, entry in enumerate(doc):
        _check_entry(path, i, entry)
    return doc


def _check_entry(path: Path, i: int, entry: Any) -> None:
    """DataError naming `[i].field` of a malformed manifest entry."""
    if not isinstance(entry, dict):
        raise DataError(path, f"[{i}]", f"expected an object, got {type(entry).__name__}")
    for field in ENTRY_FIELDS:
        if field not in entry:
            raise DataError(path, f"[{i}].{field}", "missing")
    if entry["kind"] not in KINDS:
        raise DataError(path, f"[{i}].kind", f"{entry['kind']!r}: expected one of {KINDS}")
    if entry["kind"] == "checkpoint" and not entry.get("run_id"):
        raise DataError(path, f"[{i}].run_id", "missing (a checkpoint entry names its run)")
    problem = relative_path_problem(entry["path"])
    if problem:
        raise DataError(path, f"[{i}].path", problem)


@contextlib.contextmanager
def _locked(folder: Path) -> Iterator[None]:
    """An exclusive lock on `<folder>/manifest.json.lock` (read-modify-write of the manifest by one process at a time)."""
    import fcntl

    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / (MANIFEST + ".lock"), "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def entry_for(folder: str | os.PathLike, path: str | os.PathLike, kind: str, name: str | None = None, **extra: Any) -> dict[str, Any]:
    """The manifest entry of an artifact file inside folder (its digests as on disk now)."""
    folder, path = Path(folder), Path(path)
    if kind not in KINDS:
        raise ValueError(f"artifact kind {kind!r}: expected one of {KINDS}")
    try:
        rel = path.resolve().relative_to(folder.resolve()).as_posix()
    except ValueError:
        raise ValueError(f"{path}: not inside the artifacts folder {folder}") from None
    if kind == "checkpoint" and not extra.get("run_id"):
        raise ValueError(f"{path}: a checkpoint entry needs its run_id")
    return {"name": name or rel.removesuffix(SUFFIX), "kind": kind, "path": rel, "sha256": file_sha256(path),
            "bytes": path.stat().st_size, "meta_sha256": file_sha256(sidecar_path(path)), **extra}


def update_manifest(folder: str | os.PathLike, path: str | os.PathLike, kind: str, name: str | None = None, **extra: Any) -> dict[str, Any]:
    """Add or replace (same name) the entry of an artifact in `<folder>/manifest.json`, atomically; returns it."""
    folder = Path(folder)
    entry = entry_for(folder, path, kind, name, **extra)
    with _locked(folder):
        entries = [e for e in read_manifest(folder) if e["name"] != entry["name"]]
        entries.append(entry)
        atomic_write_json(manifest_path(folder), sorted(entries, key=lambda e: e["name"]))
    return entry


def _problems(folder: Path, entry: Mapping[str, Any]) -> list[tuple[Path, str, str]]:
    """(file, field, problem) of one entry's files: missing, or altered (size / sha256 / sidecar)."""
    path = folder / entry["path"]
    if not path.exists():
        return [(path, "<file>", "missing")]
    out = []
    if path.stat().st_size != entry["bytes"]:
        out.append((path, "bytes", f"altered: {path.stat().st_size} bytes, the manifest records {entry['bytes']}"))
    elif file_sha256(path) != entry["sha256"]:
        out.append((path, "sha256", "altered: its sha256 differs from the manifest's"))
    side = sidecar_path(path)
    if not side.exists():
        out.append((side, "<file>", "missing"))
    elif "meta_sha256" in entry and file_sha256(side) != entry["meta_sha256"]:
        out.append((side, "meta_sha256", "altered: its sha256 differs from the manifest's"))
    return out


def entry_problems(folder: str | os.PathLike, entry: Mapping[str, Any]) -> list[str]:
    """What is wrong with one entry's files (missing, altered), each line naming the entry, the file and the field."""
    return [f"{entry['name']}: {p}: {field}: {msg}" for p, field, msg in _problems(Path(folder), entry)]


def verify_manifest(folder: str | os.PathLike) -> list[str]:
    """Every problem of an artifacts folder: missing / altered files of its entries, artifact files it does not list."""
    folder = Path(folder)
    try:
        entries = read_manifest(folder)
    except DataError as exc:
        return [str(exc)]
    problems = [p for e in entries for p in entry_problems(folder, e)]
    listed = {e["path"] for e in entries}
    for path in sorted(folder.rglob(f"*{SUFFIX}")) if folder.exists() else []:
        rel = path.relative_to(folder).as_posix()
        if rel not in listed:
            problems.append(f"{rel}: {path} is not listed in {manifest_path(folder)}")
    return problems


def find_entry(folder: str | os.PathLike, kind: str, **match: Any) -> dict[str, Any] | None:
    """The manifest entry of `kind` whose fields equal `match` (e.g. run_id=...), or None."""
    for entry in read_manifest(folder):
        if entry["kind"] == kind and all(entry.get(k) == v for k, v in match.items()):
            return entry
    return None


def load_listed(folder: str | os.PathLike, path: str | os.PathLike) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """load_artifact of a file inside folder after checking its manifest entry (DataError: unlisted, missing, altered)."""
    folder, path = Path(folder), Path(path)
    try:
        rel = path.resolve().relative_to(folder.resolve()).as_posix()
    except ValueError:
        raise ValueError(f"{path}: not inside the artifacts folder {folder}") from None
    entry = next((e for e in read_manifest(folder) if e["path"] == rel), None)
    if entry is None:
        raise DataError(manifest_path(folder), "path", f"{rel} is not listed (pin it with its command, which adds the entry)")
    problems = _problems(folder, entry)
    if problems:
        raise DataError(*problems[0])
    return load_artifact(folder / entry["path"])


def same_spec(a: Any, b: Any) -> bool:
    """Whether two spec documents are equal once written as JSON (tuples as lists, keys unordered)."""
    norm = lambda x: json.loads(json.dumps(x, sort_keys=True, default=str))  # noqa: E731
    return norm(a) == norm(b)
