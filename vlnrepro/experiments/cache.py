"""Run cache: a run is keyed by a stable hash of its full spec, so rows shared by several tables train once.

Specs include the code version of what produces them (vlnrepro.code_version), so a code change makes a new entry
instead of silently reusing a stale one. Every lookup is logged to <root>/cache_usage.jsonl (reused or built)."""

from __future__ import annotations

import hashlib
import json
import shutil
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Any, Callable

from vlnrepro.io_utils import atomic_write_json, log_cache_use, read_json

RESULT_FILE = "result.json"
SPEC_FILE = "spec.json"


def _canonical(obj: Any) -> Any:
    """Spec as plain JSON types with sorted keys (dataclasses, tuples, paths converted)."""
    if is_dataclass(obj) and not isinstance(obj, type):
        return _canonical(asdict(obj))
    if isinstance(obj, dict):
        return {str(k): _canonical(obj[k]) for k in sorted(obj, key=str)}
    if isinstance(obj, (list, tuple)):
        return [_canonical(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, float) and obj.is_integer():
        return obj  # keep 1.0 distinct from 1 only through JSON's own rendering
    if hasattr(obj, "item"):
        return obj.item()
    return obj


def spec_hash(spec: Any, length: int = 16) -> str:
    """Stable hex hash of a run spec (canonical JSON; independent of key order and process)."""
    text = json.dumps(_canonical(spec), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:length]


class RunCache:
    """Directory of finished runs: <root>/<hash>/{spec.json, result.json, ...checkpoints}."""

    def __init__(self, root: str | Path):
        self.root = Path(root)

    @staticmethod
    def key(spec: Any) -> str:
        """The entry name of a spec (its stable hash)."""
        return spec_hash(spec)

    def run_dir(self, spec: Any) -> Path:
        """Working directory of a run (checkpoints live here, so a killed run resumes)."""
        return self.root / spec_hash(spec)

    def has(self, spec: Any) -> bool:
        """Whether the run finished before."""
        return (self.run_dir(spec) / RESULT_FILE).exists()

    def load(self, spec: Any) -> Any:
        """The stored result of a finished run."""
        return read_json(self.run_dir(spec) / RESULT_FILE)

    def get_or_run(self, spec: Any, run: Callable[[Path], Any]) -> Any:
        """Return the cached result, or call run(run_dir) (which may resume from checkpoints there) and store it."""
        run_dir = self.run_dir(spec)
        what = str(spec.get("what", "run")) if isinstance(spec, dict) else type(spec).__name__
        if (run_dir / RESULT_FILE).exists():
            log_cache_use(self.root, what, run_dir.name, reused=True)
            return read_json(run_dir / RESULT_FILE)
        log_cache_use(self.root, what, run_dir.name, reused=False)
        run_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_json(run_dir / SPEC_FILE, _canonical(spec))
        result = run(run_dir)
        atomic_write_json(run_dir / RESULT_FILE, result)
        return read_json(run_dir / RESULT_FILE)

    def invalidate(self, spec: Any) -> None:
        """Forget a run (and its checkpoints)."""
        shutil.rmtree(self.run_dir(spec), ignore_errors=True)
