"""Navigation metrics (TL NE OSR SR SPL nDTW SDTW) and waypoint-predictor metrics (|Δ| %Open Chamfer Hausdorff).

Pure numpy. Conventions follow the paper's released code (docs/design.md §8):
- TL: sum of Euclidean steps of the executed path (all sub-steps).
- NE: distance (geodesic by default in evaluation; any `dist`) from the final position to the goal.
- SR: NE <= threshold (3 m) and the agent called STOP; `strict=True` selects `<`.
- OSR: some visited position within threshold of the goal.
- SPL: SR * d0 / max(d0, TL), d0 = shortest start-goal distance.
- nDTW: exp(-DTW(P, R) / (|R| * threshold)), exact DTW with point distance `dist`; SDTW = SR * nDTW.
Distances are callables `dist(p, q) -> float` (None = Euclidean), so geodesic or graph distances plug in.
Unreachable points have distance inf: NE = inf gives SR = 0, and `aggregate` reports the mean NE over
finite values together with the count of unreachable episodes.
"""

from __future__ import annotations

from typing import Callable, Iterable, Sequence

import numpy as np
import pandas as pd
from scipy.spatial.distance import cdist

Dist = Callable[[np.ndarray, np.ndarray], float]
SUCCESS_THRESHOLD = 3.0
PERCENT_METRICS = ("OSR", "SR", "SPL", "nDTW", "SDTW")


def _points(path: Iterable[Sequence[float]] | np.ndarray) -> np.ndarray:
    """Array (N, D) of float64 points; a single point becomes (1, D); empty stays (0, D)."""
    arr = np.asarray(path, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr.reshape(1, -1) if arr.size else arr.reshape(0, 3)
    if arr.ndim != 2:
        raise ValueError(f"expected an (N, D) array of points, got shape {arr.shape}")
    return arr


def pairwise_distances(a: np.ndarray, b: np.ndarray, dist: Dist | None = None) -> np.ndarray:
    """(len(a), len(b)) matrix of point distances (Euclidean when dist is None)."""
    a, b = _points(a), _points(b)
    if dist is None:
        return cdist(a, b) if len(a) and len(b) else np.zeros((len(a), len(b)))
    return np.array([[float(dist(p, q)) for q in b] for p in a], dtype=np.float64).reshape(len(a), len(b))


def path_length(path: Iterable[Sequence[float]] | np.ndarray) -> float:
    """Sum of Euclidean distances between consecutive points (TL)."""
    pts = _points(path)
    if len(pts) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


def _dtw_antidiagonal(cost: np.ndarray) -> float:
    """Exact DTW by anti-diagonal wavefront (handles inf costs)."""
    n, m = cost.shape
    acc = np.full((n + 1, m + 1), np.inf)
    acc[0, 0] = 0.0
    for k in range(2, n + m + 1):  # cells (i, j) with i + j = k, 1-based
        i = np.arange(max(1, k - m), min(n, k - 1) + 1)
        j = k - i
        best = np.minimum(np.minimum(acc[i - 1, j], acc[i, j - 1]), acc[i - 1, j - 1])
        acc[i, j] = cost[i - 1, j - 1] + best
    return float(acc[n, m])


def _dtw_rows(cost: np.ndarray) -> float:
    """Exact DTW row by row: the in-row recurrence is a min-plus scan solved with prefix sums."""
    n, m = cost.shape
    prev = np.concatenate([[0.0], np.full(m, np.inf)])  # row 0 of the accumulated matrix
    for i in range(n):
        c = cost[i]
        t = c + np.minimum(prev[1:], prev[:-1])  # from above or diagonal
        s = np.cumsum(c)
        row = s + np.minimum.accumulate(t - s)  # D[j] = min(t[j], c[j] + D[j-1])
        prev = np.concatenate([[np.inf], row])
    return float(prev[-1])


def dtw_from_costs(cost: np.ndarray) -> float:
    """Exact DTW over a cost matrix (n, m), vectorised; inf costs propagate (unreachable points)."""
    cost = np.asarray(cost, dtype=np.float64)
    n, m = cost.shape
    if n == 0 or m == 0:
        return 0.0 if n == m else float("inf")
    if not np.isfinite(cost).all():
        return _dtw_antidiagonal(cost)
    return _dtw_rows(cost if n <= m else cost.T)


def dtw(query: np.ndarray, reference: np.ndarray, dist: Dist | None = None) -> float:
    """Exact dynamic-time-warping distance between two point sequences."""
    return dtw_from_costs(pairwise_distances(query, reference, dist))


def ndtw(query: np.ndarray, reference: np.ndarray, dist: Dist | None = None, threshold: float = SUCCESS_THRESHOLD) -> float:
    """Normalised DTW in [0, 1]: exp(-DTW / (|R| * threshold))."""
    ref = _points(reference)
    if len(ref) == 0:
        raise ValueError("nDTW needs a non-empty reference path")
    return float(np.exp(-dtw(query, ref, dist) / (len(ref) * threshold)))


def sdtw(
    query: np.ndarray,
    reference: np.ndarray,
    success: bool | float,
    dist: Dist | None = None,
    threshold: float = SUCCESS_THRESHOLD,
) -> float:
    """Success-weighted nDTW: SR * nDTW."""
    return float(success) * ndtw(query, reference, dist, threshold)


def spl(success: bool | float, shortest_distance: float, path_length: float) -> float:
    """Success weighted by (normalised inverse) path length: SR * d0 / max(d0, TL)."""
    denom = max(float(shortest_distance), float(path_length))
    if not np.isfinite(shortest_distance) or denom <= 0.0:
        return float(success) if denom <= 0.0 else 0.0
    return float(success) * float(shortest_distance) / denom


def point_distance(p: np.ndarray, q: np.ndarray, dist: Dist | None = None) -> float:
    """Distance between two points (Euclidean when dist is None)."""
    if dist is None:
        return float(np.linalg.norm(np.asarray(p, float) - np.asarray(q, float)))
    return float(dist(np.asarray(p, float), np.asarray(q, float)))


def is_within(distance: float, threshold: float = SUCCESS_THRESHOLD, strict: bool = False) -> bool:
    """distance <= threshold (released-code convention) or < threshold when strict."""
    return bool(distance < threshold) if strict else bool(distance <= threshold)


def navigation_error(path: np.ndarray, goal: np.ndarray, dist: Dist | None = None) -> float:
    """NE: distance from the final position to the goal."""
    pts = _points(path)
    return point_distance(pts[-1], goal, dist)


def oracle_success(
    path: np.ndarray, goal: np.ndarray, dist: Dist | None = None, threshold: float = SUCCESS_THRESHOLD, strict: bool = False
) -> bool:
    """OSR: some visited position within threshold of the goal."""
    return any(is_within(point_distance(p, goal, dist), threshold, strict) for p in _points(path))


def episode_metrics(
    path: np.ndarray,
    reference: np.ndarray,
    goal: np.ndarray,
    shortest_distance: float,
    called_stop: bool = True,
    dist: Dist | None = None,
    threshold: float = SUCCESS_THRESHOLD,
    strict: bool = False,
    dtw_dist: Dist | None = None,
) -> dict[str, float]:
    """All navigation metrics of one episode (fractions; TL and NE in metres).

    `dist` is used for NE/OSR (geodesic in the paper), `dtw_dist` for nDTW (Euclidean in the paper).
    """
    pts = _points(path)
    ne = navigation_error(pts, goal, dist)
    sr = float(called_stop and is_within(ne, threshold, strict))
    tl = path_length(pts)
    nd = ndtw(pts, reference, dtw_dist, threshold)
    return {
        "TL": tl,
        "NE": ne,
        "OSR": float(oracle_success(pts, goal, dist, threshold, strict)),
        "SR": sr,
        "SPL": spl(sr, shortest_distance, tl),
        "nDTW": nd,
        "SDTW": sr * nd,
    }


def episode_table(rows: Iterable[dict], index: Sequence | None = None) -> pd.DataFrame:
    """Per-episode metrics as a DataFrame (one row per episode)."""
    df = pd.DataFrame(list(rows))
    if index is not None:
        df.index = pd.Index(list(index), name="episode_id")
    return df


def aggregate(per_episode: pd.DataFrame) -> pd.Series:
    """Aggregate results: TL/NE means in metres; OSR SR SPL nDTW SDTW in percent.

    NE is averaged over episodes with a finite NE; `n_unreachable` counts the others.
    """
    out: dict[str, float] = {"episodes": float(len(per_episode))}
    for col in per_episode.columns:
        values = per_episode[col].astype(float).to_numpy()
        if col == "NE":
            finite = np.isfinite(values)
            out["NE"] = float(values[finite].mean()) if finite.any() else float("inf")
            out["n_unreachable"] = float((~finite).sum())
        elif col in PERCENT_METRICS:
            out[col] = 100.0 * float(values.mean()) if len(values) else float("nan")
        elif col == "TL":
            out[col] = float(values.mean()) if len(values) else float("nan")
    return pd.Series(out)


# ---------------------------------------------------------------- predictor metrics


def count_difference(n_pred: Sequence[int], n_target: Sequence[int]) -> dict[str, float]:
    """|Δ| = mean |#pred - #target| over nodes, plus the signed mean (pred - target)."""
    diff = np.asarray(n_pred, float) - np.asarray(n_target, float)
    if diff.size == 0:
        return {"abs_delta": float("nan"), "signed_delta": float("nan")}
    return {"abs_delta": float(np.abs(diff).mean()), "signed_delta": float(diff.mean())}


def pct_open(open_flags_per_node: Iterable[Sequence[bool]]) -> float:
    """%Open pooled over nodes: open predicted waypoints / all predicted waypoints (percent)."""
    flags = [bool(f) for node in open_flags_per_node for f in node]
    return 100.0 * float(np.mean(flags)) if flags else float("nan")


def _one_sided(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """For each point of a, the distance to the nearest point of b."""
    return cdist(a, b).min(axis=1)


def _point_sets(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Both inputs as (N, 2) float arrays (empty allowed)."""
    a = np.asarray(a, float).reshape(-1, 2)
    b = np.asarray(b, float).reshape(-1, 2)
    return a, b


def chamfer(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Chamfer distance ½(mean a->b + mean b->a) of 2-D point sets.

    Both empty -> 0.0; exactly one empty -> inf (no nearest point exists).
    """
    a, b = _point_sets(a, b)
    if len(a) == 0 and len(b) == 0:
        return 0.0
    if len(a) == 0 or len(b) == 0:
        return float("inf")
    return 0.5 * float(_one_sided(a, b).mean() + _one_sided(b, a).mean())


def hausdorff(a: np.ndarray, b: np.ndarray) -> float:
    """Hausdorff distance max(max a->b, max b->a) of 2-D point sets; empty sets as in chamfer."""
    a, b = _point_sets(a, b)
    if len(a) == 0 and len(b) == 0:
        return 0.0
    if len(a) == 0 or len(b) == 0:
        return float("inf")
    return float(max(_one_sided(a, b).max(), _one_sided(b, a).max()))


def example_paths(reference: np.ndarray) -> dict[str, tuple[np.ndarray, bool]]:
    """Teaching examples around a straight reference (name -> (path, called_stop)): identical, offset,
    detour, stopped short, and wandering off."""
    ref = _points(reference)
    offset = ref + np.array([0.0, 0.0, 1.0])
    bump = np.sin(np.linspace(0.0, np.pi, len(ref))) * 3.0
    detour = ref + np.stack([np.zeros(len(ref)), np.zeros(len(ref)), bump], axis=1)
    short = ref[: int(len(ref) * 0.6)]
    away = np.stack([np.zeros(len(ref)), np.zeros(len(ref)), -np.linspace(0.0, 10.0, len(ref))], axis=1)
    return {"identical": (ref, True), "offset 1 m": (offset, True), "detour": (detour, True),
            "stopped short": (short, True), "wrong way": (away, True)}
