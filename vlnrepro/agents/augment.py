"""Waypoint augmentation (`predictor-aug`, training only; paper §4, docs/experiments.md §1).

Each predicted waypoint is replaced by a cell sampled from the predicted heatmap restricted to the 30-degree
sector of the waypoint's view (its 10 angle bins x 12 distance bins, `vlnrepro.predictor.geometry.sector_bins`),
with probability proportional to the heatmap value (negative values count as 0; a sector with no positive value
is sampled uniformly). The sampled cell is always inside the sector, so the candidate keeps its view (and view
features); its angle, distance and direction encoding change.
"""

from __future__ import annotations

import numpy as np

from vlnrepro.agents.types import N_VIEWS
from vlnrepro.predictor.geometry import N_ANGLES, N_DISTS, cell_to_polar, sector_bins


def sample_in_sector(heatmap: np.ndarray, view: int, rng: np.random.Generator) -> tuple[int, int]:
    """(angle_bin, dist_bin) drawn from the heatmap restricted to view's sector (proportional to max(value, 0))."""
    h = np.asarray(heatmap, dtype=np.float64)
    if h.shape != (N_ANGLES, N_DISTS):
        raise ValueError(f"sample_in_sector: heatmap must have shape ({N_ANGLES}, {N_DISTS}), got {h.shape}")
    if not 0 <= int(view) < N_VIEWS:
        raise ValueError(f"sample_in_sector: view must be in 0..{N_VIEWS - 1}, got {view}")
    rows = sector_bins(int(view))
    w = np.clip(np.nan_to_num(h[rows], nan=0.0, posinf=0.0, neginf=0.0), 0.0, None).reshape(-1)
    total = w.sum()
    p = w / total if total > 0 else np.full(w.size, 1.0 / w.size)
    r, j = divmod(int(rng.choice(w.size, p=p)), N_DISTS)
    return int(rows[r]), int(j)


def augment_waypoints(views: np.ndarray, heatmap: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Re-sample each waypoint (given by its view) inside its sector -> (angles rad clockwise, distances m)."""
    cells = [sample_in_sector(heatmap, int(v), rng) for v in np.asarray(views, dtype=int).reshape(-1)]
    k = np.array([c[0] for c in cells], dtype=np.int64)
    j = np.array([c[1] for c in cells], dtype=np.int64)
    angle, dist = cell_to_polar(k, j)
    return np.asarray(angle, np.float64).reshape(-1), np.asarray(dist, np.float64).reshape(-1)
