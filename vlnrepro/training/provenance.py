"""Which machine trained (or evaluated) a run: CPU model, its vector instruction sets, library versions.

Two runs of one spec are bit-identical on one machine but not across machines (REPRODUCE.md, "Known limitations"),
so a run folder records the machine of every training start in `machines.json`, and evaluation entries carry a short
machine label. Provenance only: none of it is part of a run's or an evaluation's key (vlnrepro.training.keys).
"""

from __future__ import annotations

import platform
import sys
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Mapping

from vlnrepro.io_utils import DataError, atomic_write_json, read_json

MACHINES_FILE = "machines.json"
ISA_FLAGS = ("avx", "avx2", "fma", "avx512f", "avx512_vnni", "avx512_bf16", "amx_tile")  # what changes float kernels


def cpu_model(cpuinfo: str | None = None) -> str:
    """The CPU's model name (/proc/cpuinfo's first 'model name', else platform.processor(), else 'unknown')."""
    text = cpuinfo if cpuinfo is not None else _read("/proc/cpuinfo")
    for line in text.splitlines():
        if line.lower().startswith("model name") and ":" in line:
            return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown"


def isa_flags(cpuinfo: str | None = None) -> list[str]:
    """Which of ISA_FLAGS the CPU reports (/proc/cpuinfo's first 'flags' line; [] where it is absent)."""
    text = cpuinfo if cpuinfo is not None else _read("/proc/cpuinfo")
    for line in text.splitlines():
        if line.lower().startswith("flags") and ":" in line:
            have = set(line.split(":", 1)[1].split())
            return [f for f in ISA_FLAGS if f in have]
    return []


def _read(path: str) -> str:
    """A text file's content, '' when it cannot be read (not Linux)."""
    try:
        return Path(path).read_text(errors="replace")
    except OSError:
        return ""


def machine_info() -> dict[str, Any]:
    """CPU model, ISA flags, logical CPUs and the versions of Python, torch and numpy."""
    import os

    import numpy as np
    import torch

    cpuinfo = _read("/proc/cpuinfo")
    return {"cpu": cpu_model(cpuinfo), "isa": isa_flags(cpuinfo), "cpus": os.cpu_count() or 0, "python": sys.version.split()[0],
            "torch": torch.__version__, "numpy": np.__version__, "system": platform.system()}


def machine_label(info: Mapping[str, Any] | None = None) -> str:
    """A short one-line label: '<cpu> [<isa flags>], torch <version>'."""
    info = dict(info or machine_info())
    return f"{info.get('cpu', 'unknown')} [{' '.join(info.get('isa', []))}], torch {info.get('torch', '?')}"


def record_training(run_dir: str | Path, spec_digest: str, processes: int = 1, info: Mapping[str, Any] | None = None
                    ) -> bool:
    """Append this machine to run_dir/machines.json before a training (re)starts there; returns whether it did.

    Nothing is written for a finished run (result.json: nothing will be trained) or a folder of another spec (the
    trainer refuses it); `from_epoch` is the number of epochs already in train_log.csv (0 for a new run)."""
    from vlnrepro.training.keys import run_key

    run_dir = Path(run_dir)
    if (run_dir / "result.json").exists():
        return False
    spec_path = run_dir / "spec.json"
    if spec_path.exists() and run_key(read_json(spec_path)) != spec_digest:
        return False
    log = run_dir / "train_log.csv"
    done = max(0, len(log.read_text().splitlines()) - 1) if log.exists() else 0
    path = run_dir / MACHINES_FILE
    entries = read_json(path) if path.exists() else []
    if not isinstance(entries, list):
        raise DataError(path, "<document>", f"expected a JSON list of machine entries, got {type(entries).__name__}")
    entries.append({"event": "train", "from_epoch": done, "processes": int(processes), "spec": spec_digest,
                    "started_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"), **dict(info or machine_info())})
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_json(path, entries, indent=2)
    return True


def predictor_digest(predictor: Any) -> str:
    """First 16 hex of the state-dict digest of a waypoint predictor's network ("" without one): the export's weights,
    equal for equal weights, as `evaluate` (cli_evaluations.json) and the tables (evaluations.json) record it."""
    from vlnrepro.encoders.rgb import state_dict_digest

    model = getattr(getattr(predictor, "predictor", predictor), "model", None)
    return state_dict_digest(model)[:16] if model is not None and hasattr(model, "state_dict") else ""
