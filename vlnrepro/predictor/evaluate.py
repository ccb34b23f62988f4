"""Table 3 metrics of a waypoint predictor: |Δ|, %Open, Chamfer and Hausdorff distance per node.

Per node: predicted waypoints = NMS peaks (bin centres); target waypoints = the node's graph
neighbours in range at their exact horizontal (angle, distance). Both sets are compared as 2-D
points in the node's horizontal frame (x right, y forward; no mirroring of x, unlike the released
evaluation). Definitions:
- |Δ| = |#pred - #target|; the summary gives the mean of absolute values (abs_delta) and the signed
  mean (signed_delta, pred - target).
- %Open = 100 * (predicted waypoints whose straight path from the node is unobstructed) / (all
  predicted waypoints), pooled over nodes; NaN without an `unobstructed` callable or predictions.
- Chamfer = ½(mean pred->nearest target + mean target->nearest pred); Hausdorff = max of the two
  one-sided maxima; metres.
- Empty sets: a node whose predicted set is empty (no peak above threshold) has no Chamfer /
  Hausdorff (NaN in the per-node table); such nodes are left out of those two means and counted in
  the summary as n_empty_pred. |Δ| still counts them. (Data nodes always have >= 1 target.)
"""

from __future__ import annotations

from dataclasses import replace
from typing import Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from vlnrepro.metrics import chamfer, count_difference, hausdorff, pct_open
from vlnrepro.predictor.api import WaypointPredictor
from vlnrepro.predictor.data import PredictorData
from vlnrepro.predictor.geometry import cell_to_polar, polar_to_local_xy, polar_to_world
from vlnrepro.predictor.nms import NMSConfig, Peak, nms

Unobstructed = Callable[[np.ndarray, np.ndarray], bool]
TABLE3_COLUMNS = ("abs_delta", "pct_open", "chamfer", "hausdorff")


def peaks_polar(peaks: Sequence[Peak]) -> np.ndarray:
    """(P, 2) [angle, distance] of NMS peaks at their bin centres."""
    if not peaks:
        return np.zeros((0, 2))
    a, d = cell_to_polar(np.array([p.angle_bin for p in peaks]), np.array([p.dist_bin for p in peaks]))
    return np.stack([a, d], axis=1)


def node_metrics(pred_polar: np.ndarray, target_polar: np.ndarray) -> dict[str, float]:
    """Count difference and point-set distances of one node (see module docstring for empty sets)."""
    pred = polar_to_local_xy(pred_polar)
    target = polar_to_local_xy(target_polar)
    out = {"n_pred": len(pred), "n_target": len(target), "delta": float(len(pred) - len(target))}
    out["abs_delta"] = abs(out["delta"])
    both = len(pred) > 0 and len(target) > 0
    out["chamfer"] = chamfer(pred, target) if both else float("nan")
    out["hausdorff"] = hausdorff(pred, target) if both else float("nan")
    return out


def _resolve(unobstructed: Unobstructed | Mapping[str, Unobstructed] | None, scene: str) -> Unobstructed | None:
    """The straight-line test for a scene (single callable or per-scene mapping)."""
    if unobstructed is None or callable(unobstructed):
        return unobstructed
    if scene not in unobstructed:
        raise KeyError(f"evaluate: no unobstructed() for scene {scene!r}")
    return unobstructed[scene]


def evaluate_heatmaps(
    heatmaps: np.ndarray,
    data: PredictorData,
    nms_cfg: NMSConfig = NMSConfig(),
    unobstructed: Unobstructed | Mapping[str, Unobstructed] | None = None,
) -> tuple[pd.DataFrame, dict[str, float]]:
    """Per-node metrics DataFrame and a summary dict (Table 3 columns + counts) for (N,120,12) heatmaps."""
    if len(heatmaps) != len(data):
        raise ValueError(f"evaluate_heatmaps: {len(heatmaps)} heatmaps for {len(data)} nodes")
    rows, open_flags = [], []
    for i, hm in enumerate(heatmaps):
        pred = peaks_polar(nms(hm, nms_cfg))
        row = {"scene": str(data.scene[i]), "node": str(data.node[i]), **node_metrics(pred, data.neighbour_polar(i))}
        fn = _resolve(unobstructed, row["scene"])
        if fn is not None:
            world = polar_to_world(data.position[i], float(data.heading[i]), pred[:, 0], pred[:, 1]).reshape(-1, 3)
            flags = [bool(fn(data.position[i], w)) for w in world]
            open_flags.append(flags)
            row["n_open"] = sum(flags)
        else:
            row["n_open"] = np.nan
        rows.append(row)
    df = pd.DataFrame(rows)
    return df, summarize(df, open_flags if unobstructed is not None else None)


def summarize(df: pd.DataFrame, open_flags: list[list[bool]] | None) -> dict[str, float]:
    """Summary of a per-node table: abs_delta, signed_delta, pct_open, chamfer, hausdorff and counts."""
    counts = count_difference(df["n_pred"].to_numpy(), df["n_target"].to_numpy()) if len(df) else count_difference([], [])
    empty = int(df["chamfer"].isna().sum()) if len(df) else 0
    return {
        "abs_delta": counts["abs_delta"],
        "signed_delta": counts["signed_delta"],
        "pct_open": pct_open(open_flags) if open_flags is not None else float("nan"),
        "chamfer": float(df["chamfer"].mean()) if len(df) > empty else float("nan"),
        "hausdorff": float(df["hausdorff"].mean()) if len(df) > empty else float("nan"),
        "n_nodes": int(len(df)),
        "n_empty_pred": empty,
        "mean_pred": float(df["n_pred"].mean()) if len(df) else float("nan"),
        "mean_target": float(df["n_target"].mean()) if len(df) else float("nan"),
    }


def evaluate_predictor(
    predictor: WaypointPredictor,
    data: PredictorData,
    unobstructed: Unobstructed | Mapping[str, Unobstructed] | None = None,
) -> tuple[pd.DataFrame, dict[str, float]]:
    """Run the predictor on every node of `data` and compute the Table 3 metrics (uses predictor.cfg NMS)."""
    heatmaps = predictor.heatmaps({"rgb": data.rgb, "depth": data.depth})
    return evaluate_heatmaps(heatmaps, data, predictor.cfg, unobstructed)


def select_threshold(
    heatmaps: np.ndarray,
    data: PredictorData,
    nms_cfg: NMSConfig = NMSConfig(),
    thresholds: Sequence[float] = tuple(np.arange(0.5, 8.01, 0.5)),
    metric: str = "abs_delta",
) -> tuple[float, pd.DataFrame]:
    """Pick the NMS score threshold minimising a summary metric on (validation) heatmaps; returns (best, table)."""
    rows = []
    for t in thresholds:
        _, s = evaluate_heatmaps(heatmaps, data, replace(nms_cfg, threshold=float(t)))
        rows.append({"threshold": float(t), **s})
    table = pd.DataFrame(rows)
    best = table.loc[table[metric].fillna(np.inf).idxmin(), "threshold"]
    return float(best), table
