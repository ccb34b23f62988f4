"""The paper's reference numbers: tables copied into results/paper/ (data of this repo) and side-by-side comparison."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Sequence

import pandas as pd

from vlnrepro.io_utils import DataError

REPO_ROOT = Path(__file__).resolve().parents[2]
PAPER_DIR = REPO_ROOT / "results" / "paper"
SHARED_TABLES = REPO_ROOT.parent / "shared" / "paper" / "tables"


def sync_paper_tables(source: str | Path = SHARED_TABLES, dest: str | Path = PAPER_DIR) -> list[Path]:
    """Copy the paper's table CSVs from the shared folder into results/paper/ (run once; committed)."""
    source, dest = Path(source), Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    return [Path(shutil.copy2(f, dest / f.name)) for f in sorted(source.glob("*.csv"))]


def paper_table(name: str, paper_dir: str | Path = PAPER_DIR) -> pd.DataFrame:
    """One of the paper's tables, e.g. 'table3_waypoint_predictors' (prefix 'table3' also accepted)."""
    paper_dir = Path(paper_dir)
    path = paper_dir / f"{name}.csv"
    if not path.exists():
        matches = sorted(paper_dir.glob(f"{name}_*.csv"))
        if len(matches) != 1:
            known = ", ".join(p.stem for p in sorted(paper_dir.glob("*.csv")))
            raise DataError(paper_dir / f"{name}.csv", "name", f"no unique paper table {name!r}; known: {known}")
        path = matches[0]
    return pd.read_csv(path)


def paper_facts(paper_dir: str | Path = PAPER_DIR) -> dict[str, float]:
    """The paper's scalar facts (facts.csv) as {fact: value}."""
    df = paper_table("facts", paper_dir)
    return {str(r.fact): float(r.value) for r in df.itertuples()}


def compare(
    ours: pd.DataFrame,
    paper: pd.DataFrame,
    on: str | Sequence[str],
    metrics: Sequence[str] | None = None,
) -> pd.DataFrame:
    """Ours vs paper side by side: for each metric columns '<m> ours', '<m> paper', '<m> Δ' (ours - paper)."""
    keys = [on] if isinstance(on, str) else list(on)
    for df, who in ((ours, "ours"), (paper, "paper")):
        missing = [k for k in keys if k not in df.columns]
        if missing:
            raise KeyError(f"compare: {who} table lacks key column(s) {missing}")
    if metrics is None:
        metrics = [c for c in ours.columns if c in paper.columns and c not in keys]
    merged = ours[keys + list(metrics)].merge(paper[keys + list(metrics)], on=keys, how="outer", suffixes=(" ours", " paper"))
    out = merged[keys].copy()
    for m in metrics:
        out[f"{m} ours"] = merged[f"{m} ours"]
        out[f"{m} paper"] = merged[f"{m} paper"]
        out[f"{m} Δ"] = merged[f"{m} ours"] - merged[f"{m} paper"]
    return out
