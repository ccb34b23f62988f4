"""The files an evaluated split leaves in a run folder (docs/experiments.md §5), written atomically and read back validated.

- `stats_ep_ckpt_{S}.json`: {episode_id: {steps_taken, distance_to_goal, success, oracle_success, path_length,
  collisions, spl, ndtw, sdtw}} (fractions, metres; a non-finite value, e.g. an unreachable goal, is null).
- `stats_ckpt_{S}.json`: the mean of every key over the episodes (nulls skipped) plus `num_episodes`.
- `predictions_{S}.json.gz`: VLN-CE's R2R inference format {episode_id: [{"position": [x,y,z], "heading": h,
  "stop": bool}, ...]}, one entry per 0.25 m sub-step, the start included.
- `spec.json`: what was run.
S is a split name (`split_name`), e.g. `val_unseen`, or `{split}_{actions}` for another evaluation action space.
"""

from __future__ import annotations

import gzip
import json
import math
import re
from pathlib import Path
from typing import Any, Mapping, Sequence

from vlnrepro.io_utils import DataError, atomic_write_bytes, atomic_write_json, read_json

STAT_KEYS = ("steps_taken", "distance_to_goal", "success", "oracle_success", "path_length", "collisions", "spl", "ndtw", "sdtw")
_SPLIT_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.:-]*")
_DATASET_SUFFIXES = (".json.gz", ".json")


def split_name(dataset_file: str | Path, split: str | None = None) -> str:
    """The split S of the result files: `split`, else the dataset file's stem ('val_unseen.json.gz' -> 'val_unseen')."""
    name = split
    if name is None:
        name = Path(dataset_file).name
        for suffix in _DATASET_SUFFIXES:
            if name.endswith(suffix):
                name = name[: -len(suffix)]
                break
    if not _SPLIT_RE.fullmatch(name):
        raise ValueError(f"split name {name!r} is not a plain file-name part (letters, digits, '_', '-', '.', ':')")
    return name


def run_id(dataset: str, agent: str, actions: str, seed: int, variant: str | None = None) -> str:
    """`{dataset}-{agent}-{actions}[-{variant}]-s{seed}` (docs/experiments.md §5)."""
    parts = [dataset, agent, actions] + ([variant] if variant else []) + [f"s{int(seed)}"]
    return "-".join(parts)


def result_paths(out_dir: str | Path, split: str) -> dict[str, Path]:
    """{"stats", "stats_ep", "predictions"} paths of a split in a run folder."""
    out, s = Path(out_dir), split_name("", split)
    return {"stats": out / f"stats_ckpt_{s}.json", "stats_ep": out / f"stats_ep_ckpt_{s}.json",
            "predictions": out / f"predictions_{s}.json.gz"}


def _finite_or_none(value: Any) -> float | int | bool | None:
    """A JSON-safe number: non-finite floats become None."""
    if isinstance(value, bool) or value is None:
        return value
    if isinstance(value, int):
        return value
    v = float(value)
    return v if math.isfinite(v) else None


def aggregate_stats(per_episode: Mapping[Any, Mapping[str, Any]]) -> dict[str, float | int | None]:
    """Mean of every STAT_KEY over episodes (None values skipped; None when all are) plus num_episodes."""
    out: dict[str, float | int | None] = {}
    for key in STAT_KEYS:
        vals = [float(v[key]) for v in per_episode.values() if v.get(key) is not None and math.isfinite(float(v[key]))]
        out[key] = sum(vals) / len(vals) if vals else None
    out["num_episodes"] = len(per_episode)
    return out


def write_stats(out_dir: str | Path, split: str, per_episode: Mapping[Any, Mapping[str, Any]]) -> dict[str, Path]:
    """Atomically write stats_ep_ckpt_{S}.json (per episode id) and stats_ckpt_{S}.json (aggregate)."""
    paths = result_paths(out_dir, split)
    clean = {str(eid): {k: _finite_or_none(stats[k]) for k in STAT_KEYS} for eid, stats in per_episode.items()}
    atomic_write_json(paths["stats_ep"], clean, indent=2)
    atomic_write_json(paths["stats"], aggregate_stats(clean), indent=2)
    return {"stats": paths["stats"], "stats_ep": paths["stats_ep"]}


def prediction_entry(position: Sequence[float], heading: float, stop: bool) -> dict[str, Any]:
    """One step of VLN-CE's R2R inference format."""
    return {"position": [float(x) for x in position], "heading": float(heading), "stop": bool(stop)}


def write_predictions(out_dir: str | Path, split: str, predictions: Mapping[Any, Sequence[Mapping[str, Any]]]) -> Path:
    """Atomically write predictions_{S}.json.gz (gzip, mtime 0: byte-identical for identical trajectories)."""
    doc = {str(eid): [prediction_entry(e["position"], e["heading"], e["stop"]) for e in steps] for eid, steps in predictions.items()}
    data = json.dumps(doc, separators=(",", ":")).encode("utf-8")
    return atomic_write_bytes(result_paths(out_dir, split)["predictions"], gzip.compress(data, mtime=0))


LEADERBOARD_FORMATS = ("r2r", "rxr")


def leaderboard_text(predictions: Mapping[Any, Sequence[Mapping[str, Any]]], fmt: str,
                     instruction_ids: Mapping[Any, Any] | None = None) -> str:
    """A split's trajectories in VLN-CE's leaderboard formats: r2r = JSON {episode_id: [{position, heading, stop}]};
    rxr = JSON lines {instruction_id, path} (instruction_ids: episode id -> instruction id, default the episode id)."""
    if fmt == "r2r":
        return json.dumps({str(k): [prediction_entry(e["position"], e["heading"], e["stop"]) for e in v] for k, v in predictions.items()})
    if fmt == "rxr":
        ids = instruction_ids or {}
        return "".join(json.dumps({"instruction_id": int(ids.get(k, k)), "path": [list(map(float, e["position"])) for e in v]}) + "\n"
                       for k, v in predictions.items())
    raise ValueError(f"leaderboard format {fmt!r}: expected one of {LEADERBOARD_FORMATS}")


def _check_number(path: Path, fld: str, value: Any) -> None:
    """A stat value is a number or null, else DataError."""
    if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
        raise DataError(path, fld, f"expected a number or null, got {value!r}")


def read_stats(out_dir: str | Path, split: str) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """(aggregate, {episode_id: stats}) of a split, validated (DataError names the file and field)."""
    paths = result_paths(out_dir, split)
    agg, per = read_json(paths["stats"]), read_json(paths["stats_ep"])
    for path, doc in ((paths["stats"], agg), (paths["stats_ep"], per)):
        if not isinstance(doc, dict):
            raise DataError(path, "<document>", "expected a JSON object")
    for key in STAT_KEYS + ("num_episodes",):
        if key not in agg:
            raise DataError(paths["stats"], key, "missing")
        _check_number(paths["stats"], key, agg[key])
    for eid, stats in per.items():
        if not isinstance(stats, dict):
            raise DataError(paths["stats_ep"], eid, "expected an object")
        for key in STAT_KEYS:
            if key not in stats:
                raise DataError(paths["stats_ep"], f"{eid}.{key}", "missing")
            _check_number(paths["stats_ep"], f"{eid}.{key}", stats[key])
    return agg, per


def read_predictions(out_dir: str | Path, split: str) -> dict[str, list[dict[str, Any]]]:
    """{episode_id: [{"position", "heading", "stop"}, ...]} of a split, validated."""
    path = result_paths(out_dir, split)["predictions"]
    try:
        doc = json.loads(gzip.decompress(path.read_bytes()))
    except (OSError, EOFError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DataError(path, "<document>", f"not gzipped JSON: {exc}") from exc
    if not isinstance(doc, dict):
        raise DataError(path, "<document>", "expected an object keyed by episode id")
    for eid, steps in doc.items():
        if not isinstance(steps, list) or not steps:
            raise DataError(path, eid, "expected a non-empty list of steps")
        for k, step in enumerate(steps):
            ok = isinstance(step, dict) and isinstance(step.get("position"), list) and len(step["position"]) == 3 \
                and isinstance(step.get("heading"), (int, float)) and isinstance(step.get("stop"), bool)
            if not ok:
                raise DataError(path, f"{eid}[{k}]", "expected {position: [x, y, z], heading: number, stop: bool}")
    return doc


def write_spec(out_dir: str | Path, spec: Mapping[str, Any]) -> Path:
    """Atomically write spec.json (what was run)."""
    return atomic_write_json(Path(out_dir) / "spec.json", dict(spec))


def spec_digest(spec: Mapping[str, Any]) -> str:
    """Stable 16-hex digest of a run spec (canonical JSON, sorted keys)."""
    import hashlib
    import json

    return hashlib.sha256(json.dumps(spec, sort_keys=True, separators=(",", ":"), default=str).encode()).hexdigest()[:16]
