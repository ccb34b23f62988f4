"""Paired comparison of two per-episode result files (ours or the released DC-VLN / VLN-CE `stats_ep_ckpt_*.json`).

Both files map episode id -> {metric: value}; the released files carry `steps_taken, distance_to_goal, success,
oracle_success, path_length, collisions, spl, ndtw` (fractions, metres), ours add `sdtw`. The comparison is made on
the episodes both files hold: the mean difference b - a of a metric and its paired-bootstrap 95% interval
(vlnrepro.stats, the same code the claims use); episodes where either value is missing or not finite are left out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vlnrepro.io_utils import DataError, read_json
from vlnrepro.stats import N_RESAMPLES, Interval, bootstrap, mean, verdict

RELEASED_KEYS = ("steps_taken", "distance_to_goal", "success", "oracle_success", "path_length", "collisions", "spl", "ndtw")


def read_episode_stats(path: str | Path) -> dict[str, dict[str, Any]]:
    """{episode id (str): {metric: value}} of a per-episode stats file; DataError naming the file and field."""
    path = Path(path)
    doc = read_json(path)
    if not isinstance(doc, dict):
        raise DataError(path, "<document>", "expected an object keyed by episode id")
    for eid, rec in doc.items():
        if not isinstance(rec, dict):
            raise DataError(path, str(eid), "expected an object of metrics")
        for key, value in rec.items():
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
                raise DataError(path, f"{eid}.{key}", f"expected a number or null, got {value!r}")
    return {str(k): v for k, v in doc.items()}


@dataclass(frozen=True)
class PairedComparison:
    """b - a of one metric on the shared episodes: mean, 95% interval, verdict of 'b > a', counts."""

    metric: str
    interval: Interval
    verdict: str
    shared: int
    only_a: int
    only_b: int


def compare_episode_files(a: str | Path, b: str | Path, metric: str = "success", n_resamples: int = N_RESAMPLES,
                          seed: int = 0) -> PairedComparison:
    """Paired bootstrap of metric(b) - metric(a) over the episodes both files hold."""
    sa, sb = read_episode_stats(a), read_episode_stats(b)
    shared = sorted(set(sa) & set(sb), key=lambda k: (len(k), k))
    diffs = []
    for eid in shared:
        va, vb = sa[eid].get(metric), sb[eid].get(metric)
        if va is None or vb is None or not (math.isfinite(float(va)) and math.isfinite(float(vb))):
            continue
        diffs.append(float(vb) - float(va))
    if not shared:
        raise DataError(b, "<episode ids>", f"no episode in common with {a}")
    iv = bootstrap(mean(np.asarray(diffs)), len(diffs), n_resamples, seed)
    return PairedComparison(metric, iv, verdict(iv), len(diffs), len(set(sa) - set(sb)), len(set(sb) - set(sa)))
