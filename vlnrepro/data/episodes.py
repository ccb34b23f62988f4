"""R2R-CE / RxR-CE episode files (`*.json.gz`) and dense ground truth (`*_gt.json.gz`): IO and validation.

Episode file: {"episodes": [{episode_id, trajectory_id, scene_id, start_position, start_rotation [x,y,z,w],
info: {geodesic_distance}, goals: [{position, radius}], instruction: {instruction_text,
instruction_tokens}, reference_path}], "instruction_vocab": {...}}. `scene_id` must be a relative '/' path
(no absolute path, no '..'; `vlnrepro.scenes.SceneResolver` resolves it). The test split has no goals, info or
reference_path; RxR-CE instructions have no tokens. Keys this module does not model are kept in
`Episode.extra` / `Episode.instruction_extra` so a load/save round trip is lossless.

Ground-truth file: {"<episode_id>": {"locations": [[x,y,z], ...], "actions": [int], "forward_steps": int}}.

Episode ids are ints when the file holds an int or a decimal string (R2R-CE ints, RxR-CE "123"), so
episodes and ground truth share keys. Instruction vocabularies follow VLN-CE's VocabDict (word_list,
word2idx_dict, stoi, itos, num_vocab, UNK_INDEX, PAD_INDEX) and `encode_instruction` reproduces the
token ids stored in R2R-CE (checked on every val_unseen episode).
"""

from __future__ import annotations

import gzip
import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from vlnrepro.io_utils import DataError, atomic_write_bytes, relative_path_problem

PathLike = str | os.PathLike
EpisodeId = int | str
_EPISODE_KEYS = {
    "episode_id", "trajectory_id", "scene_id", "start_position", "start_rotation", "info", "goals",
    "instruction", "reference_path",
}  # fmt: skip
_SPLIT_REGEX = re.compile(r"([^\w-]+)")


@dataclass(frozen=True)
class Episode:
    """One navigation episode (positions Habitat xyz floor level, rotation quaternion [x, y, z, w])."""

    episode_id: EpisodeId
    trajectory_id: EpisodeId
    scene_id: str
    start_position: np.ndarray
    start_rotation: np.ndarray
    instruction_text: str
    instruction_tokens: np.ndarray | None = None
    goals: tuple[tuple[np.ndarray, float], ...] = ()  # (position, radius) pairs
    geodesic_distance: float | None = None
    reference_path: np.ndarray | None = None  # (N, 3), absent on the test split
    instruction_extra: Mapping[str, Any] = field(default_factory=dict)
    extra: Mapping[str, Any] = field(default_factory=dict)

    @property
    def scan(self) -> str:
        """Scan id from scene_id ('mp3d/<scan>/<scan>.glb' -> '<scan>')."""
        return Path(self.scene_id).stem

    @property
    def goal_position(self) -> np.ndarray | None:
        """Position of the first goal (None without goals)."""
        return self.goals[0][0] if self.goals else None


# ---------------------------------------------------------------- validation helpers


def _ep_id(value: Any) -> EpisodeId:
    """Normalise an id: int or decimal string -> int; other strings stay."""
    if isinstance(value, bool):
        raise TypeError("boolean id")
    if isinstance(value, int):
        return value
    if isinstance(value, str) and value:
        return int(value) if value.isdigit() else value
    raise TypeError(f"expected an int or non-empty string, got {type(value).__name__}")


def _num_vector(path: Path, fld: str, value: Any, size: int | None) -> np.ndarray:
    """Finite float vector (of `size` if given) or DataError."""
    if not isinstance(value, (list, tuple)) or (size is not None and len(value) != size):
        want = f"{size} numbers" if size else "a list of numbers"
        raise DataError(path, fld, f"expected {want}, got {type(value).__name__} {str(value)[:40]}")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise DataError(path, fld, "expected numbers") from None
    if arr.ndim != 1 or not np.isfinite(arr).all():
        raise DataError(path, fld, "expected finite numbers")
    return arr


def _points(path: Path, fld: str, value: Any, min_len: int = 1) -> np.ndarray:
    """(N, 3) finite float array or DataError."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise DataError(path, fld, "expected a list of [x, y, z] points") from None
    if arr.ndim != 2 or arr.shape[1] != 3 or len(arr) < min_len:
        raise DataError(path, fld, f"expected >= {min_len} [x, y, z] points, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise DataError(path, fld, "contains non-finite values")
    return arr


def _number(path: Path, fld: str, value: Any, minimum: float = -math.inf) -> float:
    """Finite number >= minimum or DataError."""
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or value < minimum:
        raise DataError(path, fld, f"expected a finite number >= {minimum}, got {value!r}")
    return float(value)


def _tokens(path: Path, fld: str, value: Any) -> np.ndarray:
    """Integer token ids (1-D) or DataError."""
    if not isinstance(value, list) or not all(isinstance(t, int) and not isinstance(t, bool) for t in value):
        raise DataError(path, fld, "expected a list of integer token ids")
    return np.asarray(value, dtype=np.int64)


def _goals(path: Path, fld: str, value: Any) -> tuple[tuple[np.ndarray, float], ...]:
    """Goals [{position, radius}] or DataError."""
    if not isinstance(value, list) or not value:
        raise DataError(path, fld, "expected a non-empty list of {position, radius}")
    out = []
    for k, goal in enumerate(value):
        if not isinstance(goal, dict) or "position" not in goal:
            raise DataError(path, f"{fld}[{k}].position", "missing")
        radius = goal.get("radius")
        radius = 3.0 if radius is None else _number(path, f"{fld}[{k}].radius", radius, 0.0)
        out.append((_num_vector(path, f"{fld}[{k}].position", goal["position"], 3), radius))
    return tuple(out)


def parse_episode(path: PathLike, record: Any, index: int = 0) -> Episode:
    """Validate one episode record; a DataError names the file, the episode id and the field."""
    path = Path(path)
    if not isinstance(record, dict):
        raise DataError(path, f"episodes[{index}]", "expected an object")
    try:
        eid = _ep_id(record.get("episode_id"))
    except TypeError as exc:
        raise DataError(path, f"episodes[{index}].episode_id", str(exc)) from None
    pre = f"episode {eid}"
    for key in ("trajectory_id", "scene_id", "start_position", "start_rotation", "instruction"):
        if key not in record:
            raise DataError(path, f"{pre}.{key}", "missing")
    try:
        tid = _ep_id(record["trajectory_id"])
    except TypeError as exc:
        raise DataError(path, f"{pre}.trajectory_id", str(exc)) from None
    problem = relative_path_problem(record["scene_id"])
    if problem is not None:
        raise DataError(path, f"{pre}.scene_id", problem)
    rot = _num_vector(path, f"{pre}.start_rotation", record["start_rotation"], 4)
    if abs(np.linalg.norm(rot) - 1.0) > 1e-3:
        raise DataError(path, f"{pre}.start_rotation", f"quaternion norm {np.linalg.norm(rot):.4f} is not 1")
    instr = record["instruction"]
    if not isinstance(instr, dict) or not isinstance(instr.get("instruction_text"), str):
        raise DataError(path, f"{pre}.instruction.instruction_text", "missing or not a string")
    tokens = instr.get("instruction_tokens")
    info = record.get("info")
    if info is not None and not isinstance(info, dict):
        raise DataError(path, f"{pre}.info", "expected an object")
    geo = None if not info or "geodesic_distance" not in info else info["geodesic_distance"]
    return Episode(
        episode_id=eid,
        trajectory_id=tid,
        scene_id=record["scene_id"],
        start_position=_num_vector(path, f"{pre}.start_position", record["start_position"], 3),
        start_rotation=rot,
        instruction_text=instr["instruction_text"],
        instruction_tokens=None if tokens is None else _tokens(path, f"{pre}.instruction.instruction_tokens", tokens),
        goals=() if record.get("goals") is None else _goals(path, f"{pre}.goals", record["goals"]),
        geodesic_distance=None if geo is None else _number(path, f"{pre}.info.geodesic_distance", geo, 0.0),
        reference_path=None
        if record.get("reference_path") is None
        else _points(path, f"{pre}.reference_path", record["reference_path"]),
        instruction_extra={k: v for k, v in instr.items() if k not in ("instruction_text", "instruction_tokens")},
        extra={k: v for k, v in record.items() if k not in _EPISODE_KEYS}
        | ({"info": {k: v for k, v in info.items() if k != "geodesic_distance"}} if info and len(info) > 1 else {}),
    )


# ---------------------------------------------------------------- reading


def _read_gz_json(path: PathLike) -> Any:
    """Read a (possibly gzipped) JSON file; DataError naming the file on a parse failure."""
    path = Path(path)
    try:
        raw = path.read_bytes()
        if raw[:2] == b"\x1f\x8b":
            raw = gzip.decompress(raw)
        return json.loads(raw)
    except FileNotFoundError:
        raise
    except (OSError, EOFError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DataError(path, "<document>", f"not valid (gzipped) JSON: {exc}") from exc


def load_episode_file(path: PathLike) -> tuple[list[Episode], dict[str, Any] | None]:
    """Episodes and the instruction vocabulary (None when the file has none)."""
    path = Path(path)
    doc = _read_gz_json(path)
    if not isinstance(doc, dict) or not isinstance(doc.get("episodes"), list):
        raise DataError(path, "episodes", "missing or not a list")
    episodes = [parse_episode(path, rec, k) for k, rec in enumerate(doc["episodes"])]
    seen: set[EpisodeId] = set()
    for ep in episodes:
        if ep.episode_id in seen:
            raise DataError(path, f"episode {ep.episode_id}.episode_id", "duplicate episode id")
        seen.add(ep.episode_id)
    vocab = doc.get("instruction_vocab")
    if vocab is not None:
        _check_vocab(path, vocab)
    return episodes, vocab


def load_episodes(path: PathLike) -> list[Episode]:
    """Validated episodes of an R2R-CE / RxR-CE `.json.gz` (or plain `.json`) file."""
    return load_episode_file(path)[0]


def load_instruction_vocab(path: PathLike) -> dict[str, Any] | None:
    """The `instruction_vocab` of an episode file (None when absent)."""
    return load_episode_file(path)[1]


def load_gt(path: PathLike) -> dict[EpisodeId, dict[str, Any]]:
    """Dense ground truth: episode id -> {"locations": (N, 3), "actions": (M,) int, "forward_steps": int}."""
    path = Path(path)
    doc = _read_gz_json(path)
    if not isinstance(doc, dict):
        raise DataError(path, "<document>", "expected an object keyed by episode id")
    out: dict[EpisodeId, dict[str, Any]] = {}
    for key, rec in doc.items():
        pre = f"episode {key}"
        if not isinstance(rec, dict):
            raise DataError(path, pre, "expected an object")
        for name in ("locations", "actions", "forward_steps"):
            if name not in rec:
                raise DataError(path, f"{pre}.{name}", "missing")
        fs = rec["forward_steps"]
        if not isinstance(fs, int) or isinstance(fs, bool) or fs < 0:
            raise DataError(path, f"{pre}.forward_steps", f"expected an int >= 0, got {fs!r}")
        out[_ep_id(key)] = {
            "locations": _points(path, f"{pre}.locations", rec["locations"]),
            "actions": _tokens(path, f"{pre}.actions", rec["actions"]),
            "forward_steps": fs,
        }
    return out


# ---------------------------------------------------------------- writing


def episode_record(ep: Episode) -> dict[str, Any]:
    """The JSON record of an episode (inverse of parse_episode)."""
    rec: dict[str, Any] = {
        "episode_id": ep.episode_id,
        "trajectory_id": ep.trajectory_id,
        "scene_id": ep.scene_id,
        "start_position": np.asarray(ep.start_position, float).tolist(),
        "start_rotation": np.asarray(ep.start_rotation, float).tolist(),
    }
    extra = dict(ep.extra)
    info = dict(extra.pop("info", {}))
    if ep.geodesic_distance is not None:
        info["geodesic_distance"] = float(ep.geodesic_distance)
    if info:
        rec["info"] = info
    if ep.goals:
        rec["goals"] = [{"position": np.asarray(p, float).tolist(), "radius": float(r)} for p, r in ep.goals]
    instr: dict[str, Any] = {"instruction_text": ep.instruction_text}
    if ep.instruction_tokens is not None:
        instr["instruction_tokens"] = np.asarray(ep.instruction_tokens).astype(int).tolist()
    rec["instruction"] = instr | dict(ep.instruction_extra)
    if ep.reference_path is not None:
        rec["reference_path"] = np.asarray(ep.reference_path, float).tolist()
    return rec | extra


def _write_gz_json(path: PathLike, obj: Any) -> Path:
    """Atomically write gzipped JSON (deterministic: mtime 0)."""
    data = json.dumps(obj, separators=(",", ":")).encode("utf-8")
    return atomic_write_bytes(path, gzip.compress(data, mtime=0))


def save_episodes(episodes: Iterable[Episode], path: PathLike, instruction_vocab: Mapping[str, Any] | None = None) -> Path:
    """Atomically write episodes as R2R-CE `.json.gz` (with `instruction_vocab` when given)."""
    doc: dict[str, Any] = {"episodes": [episode_record(ep) for ep in episodes]}
    if instruction_vocab is not None:
        doc["instruction_vocab"] = dict(instruction_vocab)
    return _write_gz_json(path, doc)


def save_gt(gt: Mapping[EpisodeId, Mapping[str, Any]], path: PathLike) -> Path:
    """Atomically write dense ground truth as `_gt.json.gz` (keys written as strings)."""
    doc = {
        str(k): {
            "locations": np.asarray(v["locations"], float).tolist(),
            "actions": np.asarray(v["actions"]).astype(int).tolist(),
            "forward_steps": int(v["forward_steps"]),
        }
        for k, v in gt.items()
    }
    return _write_gz_json(path, doc)


# ---------------------------------------------------------------- instruction vocabulary (VLN-CE VocabDict)


def tokenize(text: str) -> list[str]:
    """VLN-CE's tokenizer: lower-case, space before "'s", drop "," and "?", split on non-word runs (kept)."""
    text = text.lower().replace("'s", " 's").replace(",", "").replace("?", "")
    return [t.strip() for t in _SPLIT_REGEX.split(text) if t.strip()]


def make_instruction_vocab(words: Sequence[str]) -> dict[str, Any]:
    """A VLN-CE vocabulary dict; '<pad>' (0) and '<unk>' (1) are put first when missing."""
    word_list = ["<pad>", "<unk>"] + [w for w in dict.fromkeys(words) if w not in ("<pad>", "<unk>")]
    w2i = {w: k for k, w in enumerate(word_list)}
    return {
        "word_list": word_list,
        "word2idx_dict": w2i,
        "stoi": dict(w2i),
        "itos": list(word_list),
        "num_vocab": len(word_list),
        "UNK_INDEX": 1,
        "PAD_INDEX": 0,
    }


def build_instruction_vocab(texts: Iterable[str]) -> dict[str, Any]:
    """Vocabulary of all tokens in the texts (sorted, as R2R-CE's)."""
    return make_instruction_vocab(sorted({t for text in texts for t in tokenize(text)}))


def encode_instruction(text: str, vocab: Mapping[str, Any], max_len: int = 200) -> np.ndarray:
    """Token ids of an instruction, unknown words -> UNK_INDEX, padded / cut to max_len with PAD_INDEX."""
    w2i, unk, pad = vocab["word2idx_dict"], int(vocab["UNK_INDEX"]), int(vocab["PAD_INDEX"])
    ids = [w2i.get(t, unk) for t in tokenize(text)][:max_len]
    return np.asarray(ids + [pad] * (max_len - len(ids)), dtype=np.int64)


def _check_vocab(path: Path, vocab: Any) -> None:
    """Minimal structural check of an instruction vocabulary."""
    if not isinstance(vocab, dict):
        raise DataError(path, "instruction_vocab", "expected an object")
    for key in ("word_list", "word2idx_dict", "UNK_INDEX", "PAD_INDEX"):
        if key not in vocab:
            raise DataError(path, f"instruction_vocab.{key}", "missing")
    if not isinstance(vocab["word_list"], list) or not isinstance(vocab["word2idx_dict"], dict):
        raise DataError(path, "instruction_vocab.word_list", "expected a list and word2idx_dict an object")
