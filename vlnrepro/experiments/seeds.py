"""Seed check of a sanity claim: the same comparison on every seed trained for both of its rows, and pooled.

The grid trains seed 0 of each row (docs/experiments.md §5: run id `...-s{seed}`) and a claim's verdict is computed on
those runs. A run trained with another seed (`train --seed 1`, outside the grid) and evaluated with `evaluate --run`
leaves the same per-episode files in its own folder; the seed check reads them (it never trains or evaluates):
for every seed whose two runs both have the split's per-episode stats, the metric of each and the paired difference,
with `best.pt` (the tables' rule) and `last.pt` (`evaluate --checkpoint last`: split `<S>_last`); and, when two or
more seeds have both, a pooled line: the per-episode difference averaged over those seeds, bootstrapped over the
episodes. The pooled interval holds the seeds fixed (it narrows the episode noise, not the seed noise), so it is
reported in the claim's detail and never replaces the verdict.
"""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd

from vlnrepro.experiments.agent_tables import METRICS, Row, contrast, row_metrics
from vlnrepro.experiments.failures import folder_export
from vlnrepro.experiments.results import Claim
from vlnrepro.stats import verdict

CHECKPOINTS = (("best", ""), ("last", "_last"))  # (label, split-name suffix of `evaluate --checkpoint`)
RULE = "best"  # the checkpoint the tables judge (trainer's model selection on val_seen)
COLUMNS = ("claim", "metric", "seeds", "checkpoint", "winner", "loser", "diff", "ci_lo", "ci_hi", "verdict", "episodes", "exports")
UNRECORDED = "not recorded"  # an evaluation that kept no predictor export (before `evaluate` recorded it)


def run_seeds(runs_dir: str | Path, row: Row) -> list[int]:
    """Seeds of the row's run folders under runs_dir (`<run id without the seed>s<k>`), ascending."""
    stem = row.run_id(0)[:-1]
    pattern = re.compile(re.escape(stem) + r"(\d+)$")
    found = (pattern.match(p.name) for p in Path(runs_dir).glob(f"{stem}*") if p.is_dir())
    return sorted(int(m.group(1)) for m in found if m)


def seed_stats(runs_dir: str | Path, row: Row, split: str, suffix: str = "") -> dict[int, dict[str, dict[str, Any]]]:
    """{seed: {episode id: stats}} of the row's runs that have per-episode stats for split + suffix (validated files)."""
    from vlnrepro.training.result_files import read_stats, result_paths

    out = {}
    for k in run_seeds(runs_dir, row):
        folder = Path(runs_dir) / row.run_id(k)
        name = row.split_name(split) + suffix
        if result_paths(folder, name)["stats_ep"].is_file():
            out[k] = read_stats(folder, name)[1]
    return out


def seed_exports(runs_dir: str | Path, row: Row, split: str, suffix: str, seeds: Sequence[int]) -> dict[int, str]:
    """{seed: the predictor export its evaluation recorded ("" when none): the table's record, else `evaluate`'s} of the
    row's runs."""
    from vlnrepro.training.cli import PROVENANCE

    return {k: folder_export(Path(runs_dir) / row.run_id(k), row.split_name(split) + suffix, ("evaluations.json", PROVENANCE))
            for k in seeds}


def _line(claim: str, seeds: Sequence[int], label: str, winner: Mapping[int, Mapping[str, Any]],
          loser: Mapping[int, Mapping[str, Any]], metric: str, seed: int, exports: Sequence[str] = ()) -> dict[str, Any]:
    """One seed-check line: winner and loser metric averaged over the seeds, the paired difference's interval, and the
    distinct predictor exports its evaluations recorded."""
    evals = {**{f"w{k}": winner[k] for k in seeds}, **{f"l{k}": loser[k] for k in seeds}}
    weights = {**{f"w{k}": 1.0 / len(seeds) for k in seeds}, **{f"l{k}": -1.0 / len(seeds) for k in seeds}}
    iv = contrast(evals, weights, metric, seed)
    return {"claim": claim, "metric": metric, "seeds": ",".join(map(str, seeds)), "checkpoint": label,
            "winner": float(np.mean([row_metrics(winner[k], [metric])[metric] for k in seeds])),
            "loser": float(np.mean([row_metrics(loser[k], [metric])[metric] for k in seeds])),
            "diff": iv.estimate, "ci_lo": iv.lo, "ci_hi": iv.hi, "verdict": verdict(iv), "episodes": iv.n_units,
            "exports": ", ".join(sorted({e or UNRECORDED for e in exports}))}


def seed_check(runs_dir: str | Path, pairs: Mapping[str, tuple[Row, Row]], split: str = "val_unseen",
               metric: str = "SR", seed: int = 0) -> pd.DataFrame:
    """Lines (COLUMNS) of every claim in pairs (claim id -> (winner row, loser row)): per seed both rows have, per
    checkpoint, and pooled over those seeds when there are two or more (`seeds` "0,1"); metric in the table's units."""
    if metric not in METRICS:
        raise KeyError(f"unknown metric {metric!r}; known: {sorted(METRICS)}")
    lines = []
    for claim, (win, lose) in pairs.items():
        for label, suffix in CHECKPOINTS:
            w, lo = seed_stats(runs_dir, win, split, suffix), seed_stats(runs_dir, lose, split, suffix)
            both = sorted(set(w) & set(lo))
            ew, el = seed_exports(runs_dir, win, split, suffix, both), seed_exports(runs_dir, lose, split, suffix, both)
            lines += [_line(claim, [k], label, w, lo, metric, seed, (ew[k], el[k])) for k in both]
            if len(both) > 1:
                lines.append(_line(claim, both, label, w, lo, metric, seed, [*ew.values(), *el.values()]))
    return pd.DataFrame.from_records(lines, columns=list(COLUMNS))


def pooled(check: pd.DataFrame, claim: str, checkpoint: str = RULE) -> dict[str, Any] | None:
    """The claim's pooled line of a seed check (None when fewer than two seeds have both runs)."""
    part = check[(check["claim"] == claim) & (check["checkpoint"] == checkpoint) & check["seeds"].str.contains(",")]
    return part.iloc[0].to_dict() if len(part) else None


def note_seed_check(claims: Sequence[Claim], check: pd.DataFrame) -> list[Claim]:
    """The claims, each with a pooled seed-check line saying so in its detail (the verdict is left as computed: it
    is the grid run's)."""
    out = []
    for c in claims:
        line = pooled(check, c.id) if len(check) else None
        out.append(c if line is None else replace(c, detail=(
            f"{c.detail}; seed check ({line['metric']}, {RULE}.pt, seeds {line['seeds']} pooled, seeds held fixed): "
            f"{line['diff']:+.2f} [{line['ci_lo']:+.2f}, {line['ci_hi']:+.2f}] over {line['episodes']} episodes, "
            f"{line['verdict']}{_exports_note(line['exports'])}; the verdict is the grid run's")))
    return out


def _exports_note(exports: str) -> str:
    """What the claim's note says of the pooled runs' predictor exports ("" when they share one recorded export)."""
    found = exports.split(", ")
    if len(found) == 1 and found[0] != UNRECORDED:
        return ""
    return f" (predictor exports of its evaluations: {exports.replace(UNRECORDED, 'some not recorded')})"
