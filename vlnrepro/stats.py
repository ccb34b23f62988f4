"""Paired bootstrap over shared units (nodes, episodes) and the three-way verdict of a claimed difference.

A statistic is a function of a (B, N) matrix of resampled unit indices (row b = the N units drawn, with
replacement, in resample b) returning (B,) values, so the same draws are applied to every arm of a comparison
(paired). Ratio statistics (pooled percentages, means over the units that have a value) are sums over the
drawn units: ``ratio(num, den)(idx) = num[idx].sum(1) / den[idx].sum(1)``. The point estimate is the statistic
of the sample itself (idx = [0..N-1]).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np

Statistic = Callable[[np.ndarray], np.ndarray]
N_RESAMPLES = 10_000
HELD, NOT_HELD, INCONCLUSIVE = "held", "not held", "inconclusive"


@dataclass(frozen=True)
class Interval:
    """Point estimate and percentile 95% interval of a bootstrapped statistic."""

    estimate: float
    lo: float
    hi: float
    n_units: int
    n_resamples: int

    @property
    def ci95(self) -> list[float]:
        """[lo, hi]."""
        return [self.lo, self.hi]


def ratio(num: np.ndarray, den: np.ndarray) -> Statistic:
    """Ratio of sums num / den over the drawn units (NaN where the denominator is 0)."""
    num, den = np.asarray(num, float), np.asarray(den, float)

    def stat(idx: np.ndarray) -> np.ndarray:
        d = den[idx].sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(d > 0, num[idx].sum(axis=1) / np.where(d > 0, d, 1.0), np.nan)

    return stat


def mean(values: np.ndarray) -> Statistic:
    """Mean of per-unit values over the drawn units."""
    values = np.asarray(values, float)
    return ratio(values, np.ones_like(values))


def bootstrap_all(stats: Mapping[str, Statistic], n_units: int, n_resamples: int = N_RESAMPLES, seed: int = 0,
                  chunk: int = 0) -> dict[str, Interval]:
    """Percentile bootstrap of several statistics on the same resamples of n_units (seeded, chunked to bound memory)."""
    nan = Interval(float("nan"), float("nan"), float("nan"), n_units, 0)
    if n_units <= 0:
        return {k: nan for k in stats}
    rng = np.random.default_rng(seed)
    chunk = chunk or max(1, min(n_resamples, 4_000_000 // n_units))
    values: dict[str, list[np.ndarray]] = {k: [] for k in stats}
    for start in range(0, n_resamples, chunk):
        idx = rng.integers(0, n_units, size=(min(chunk, n_resamples - start), n_units))
        for k, stat in stats.items():
            values[k].append(stat(idx))
    ones = np.arange(n_units)[None, :]
    out = {}
    for k, stat in stats.items():
        est = float(stat(ones)[0])
        vals = np.concatenate(values[k])
        vals = vals[np.isfinite(vals)]
        lo, hi = np.percentile(vals, [2.5, 97.5]) if len(vals) else (float("nan"), float("nan"))
        out[k] = Interval(est, float(lo), float(hi), n_units, n_resamples)
    return out


def bootstrap(stat: Statistic, n_units: int, n_resamples: int = N_RESAMPLES, seed: int = 0, chunk: int = 0) -> Interval:
    """Percentile bootstrap of one statistic (see bootstrap_all)."""
    return bootstrap_all({"stat": stat}, n_units, n_resamples, seed, chunk)["stat"]


def verdict(interval: Interval) -> str:
    """'held' when the 95% interval is above zero, 'not held' when below, 'inconclusive' otherwise (or NaN)."""
    if not (np.isfinite(interval.lo) and np.isfinite(interval.hi)):
        return INCONCLUSIVE if np.isfinite(interval.estimate) else NOT_HELD
    if interval.lo > 0:
        return HELD
    if interval.hi < 0:
        return NOT_HELD
    return INCONCLUSIVE


def combine_verdicts(verdicts: list[str]) -> str:
    """All held -> held; any not held -> not held; otherwise inconclusive."""
    if verdicts and all(v == HELD for v in verdicts):
        return HELD
    if any(v == NOT_HELD for v in verdicts) or not verdicts:
        return NOT_HELD
    return INCONCLUSIVE
