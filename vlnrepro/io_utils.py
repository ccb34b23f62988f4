"""Atomic file writes and input errors that name the file and field."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import Any, Callable

import numpy as np


class DataError(ValueError):
    """Bad input data; the message names the file and the offending field."""

    def __init__(self, path: str | os.PathLike, field: str, problem: str):
        self.path, self.field, self.problem = str(path), field, problem
        super().__init__(f"{path}: field {field!r}: {problem}")


def _json_default(obj: Any) -> Any:
    """Serialise numpy scalars and arrays in JSON."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def atomic_write(path: str | os.PathLike, write: Callable[[str], None]) -> Path:
    """Call write(tmp_path) then rename tmp onto path, so readers never see a partial file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Atomically write bytes."""
    return atomic_write(path, lambda tmp: Path(tmp).write_bytes(data))


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Atomically write text (UTF-8)."""
    return atomic_write(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))


def atomic_write_json(path: str | os.PathLike, obj: Any, indent: int = 2) -> Path:
    """Atomically write JSON (numpy values converted, keys kept in order)."""
    return atomic_write_text(path, json.dumps(obj, indent=indent, default=_json_default) + "\n")


def atomic_save_torch(path: str | os.PathLike, obj: Any) -> Path:
    """Atomically torch.save a checkpoint."""
    import torch

    return atomic_write(path, lambda tmp: torch.save(obj, tmp))


def atomic_save_npz(path: str | os.PathLike, **arrays: np.ndarray) -> Path:
    """Atomically write a compressed .npz."""

    def _write(tmp: str) -> None:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)

    return atomic_write(path, _write)


def read_json(path: str | os.PathLike) -> Any:
    """Read JSON, raising DataError naming the file on a parse failure."""
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DataError(path, "<document>", f"not valid JSON: {exc}") from exc


def relative_path_problem(value: Any) -> str | None:
    """Why `value` is not a safe relative '/'-separated path (absolute, '..', drive, backslash, NUL), or None."""
    if not isinstance(value, str) or not value.strip():
        return "expected a non-empty string"
    if "\x00" in value:
        return "contains a NUL character"
    if "\\" in value:
        return "contains a backslash (use '/' separators)"
    if value.startswith(("/", "~")) or PureWindowsPath(value).drive:
        return f"{value!r} is absolute; it must be relative to its root"
    if ".." in PurePosixPath(value).parts:
        return f"{value!r} contains '..'; it must stay inside its root"
    return None


CACHE_USAGE_FILE = "cache_usage.jsonl"


def log_cache_use(root: str | os.PathLike, what: str, key: str, reused: bool) -> None:
    """Append one line {t, what, key, reused} to <root>/cache_usage.jsonl (how a regeneration reports its cache hits)."""
    import time

    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    line = json.dumps({"t": time.time(), "what": what, "key": key, "reused": bool(reused)}) + "\n"
    with open(root / CACHE_USAGE_FILE, "a", encoding="utf-8") as fh:  # one short write per line: safe to append
        fh.write(line)


def read_cache_usage(root: str | os.PathLike, since: float = 0.0) -> list[dict[str, Any]]:
    """Every cache_usage.jsonl line under root (recursively) logged at or after `since` (unreadable lines skipped)."""
    out = []
    for path in sorted(Path(root).rglob(CACHE_USAGE_FILE)):
        for line in path.read_text(encoding="utf-8").splitlines():
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(rec, dict) and rec.get("t", 0) >= since:
                out.append({**rec, "log": str(path.parent)})
    return out
