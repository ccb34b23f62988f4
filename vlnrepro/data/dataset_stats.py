"""Dataset statistics per split (episodes, trajectories, instruction length, path length, nodes, houses) and samples.

Works on any R2R-CE-schema file: the benchmark episodes of `vlnrepro.data.benchmark_episodes` and, when present,
the real R2R-CE files (`<data_root>/r2r_ce/R2R_VLNCE_v1-2_preprocessed/<split>/<split>.json.gz`). Instruction
length counts words as `vlnrepro.data.instructions.word_count` (alphanumeric runs); path length is the reference
path's polyline length (NaN on a test split without reference paths).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from vlnrepro.data.episodes import Episode, load_episodes
from vlnrepro.data.instructions import word_count
from vlnrepro.metrics import path_length

R2R_CE_DIR = Path("r2r_ce") / "R2R_VLNCE_v1-2_preprocessed"
R2R_CE_SPLITS = ("train", "val_seen", "val_unseen", "test")
COLUMNS = ["episodes", "trajectories", "words_mean", "words_std", "path_length_m", "geodesic_m", "nodes_per_path", "houses"]


def split_stats(episodes: Sequence[Episode]) -> dict[str, float]:
    """One row of statistics for a list of episodes."""
    words = np.array([word_count(e.instruction_text) for e in episodes], float)
    by_traj = {e.trajectory_id: e for e in episodes}.values()  # one episode per path for path statistics
    paths = [e.reference_path for e in by_traj if e.reference_path is not None]
    geo = [e.geodesic_distance for e in by_traj if e.geodesic_distance is not None]
    nan = float("nan")
    return {
        "episodes": len(episodes),
        "trajectories": len(by_traj),
        "words_mean": float(words.mean()) if len(words) else nan,
        "words_std": float(words.std()) if len(words) else nan,
        "path_length_m": float(np.mean([path_length(p) for p in paths])) if paths else nan,
        "geodesic_m": float(np.mean(geo)) if geo else nan,
        "nodes_per_path": float(np.mean([len(p) for p in paths])) if paths else nan,
        "houses": len({e.scan for e in episodes}),
    }


def stats_table(files: Mapping[str, str | os.PathLike]) -> pd.DataFrame:
    """Statistics of several episode files, one row per split (index 'split')."""
    rows = {split: split_stats(load_episodes(path)) for split, path in files.items()}
    df = pd.DataFrame.from_dict(rows, orient="index", columns=COLUMNS)
    df.index.name = "split"
    return df


def r2r_ce_files(data_root: str | os.PathLike) -> dict[str, Path]:
    """The real R2R-CE episode files present under data_root (empty when the data is absent)."""
    root = Path(data_root) / R2R_CE_DIR
    files = {s: root / s / f"{s}.json.gz" for s in R2R_CE_SPLITS}
    return {s: p for s, p in files.items() if p.exists()}


def comparison_table(benchmark_files: Mapping[str, str | os.PathLike], data_root: str | os.PathLike | None = None,
                     label: str = "benchmark") -> pd.DataFrame:
    """Benchmark rows ('<label>/<split>') followed by real R2R-CE rows ('R2R-CE/<split>') when the data is present."""
    parts = [stats_table(benchmark_files).rename(index=lambda s: f"{label}/{s}")]
    real = r2r_ce_files(data_root) if data_root is not None else {}
    if real:
        parts.append(stats_table(real).rename(index=lambda s: f"R2R-CE/{s}"))
    df = pd.concat(parts)
    df.index.name = "split"
    return df


def sample_instructions(episodes: Sequence[Episode], n: int = 5, seed: int = 0) -> list[tuple[int | str, str, str]]:
    """n random (episode_id, scene, instruction) triples, seeded."""
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(episodes), size=min(n, len(episodes)), replace=False) if episodes else []
    return [(episodes[int(k)].episode_id, episodes[int(k)].scan, episodes[int(k)].instruction_text) for k in sorted(pick)]


def format_samples(episodes: Sequence[Episode], n: int = 5, seed: int = 0) -> str:
    """Readable block of sampled instructions (for notebooks and scripts)."""
    lines = []
    for eid, scan, text in sample_instructions(episodes, n, seed):
        lines.append(f"[{eid} {scan}, {word_count(text)} words] {text}")
    return "\n".join(lines)


def print_samples(episodes: Sequence[Episode], n: int = 5, seed: int = 0) -> None:
    """Print sampled instructions."""
    print(format_samples(episodes, n, seed))
