"""R2R-CE trajectory adjustment (App. A.2): the best-matching discrete graph path of each continuous episode.

For each continuous reference trajectory R: take the k=3 graph nodes nearest to its start and to its end
(3-D Euclidean, among nodes on the same floor), enumerate up to 200 shortest simple paths
(networkx.shortest_simple_paths, edge weight) for each of the 9 (start, end) node pairs, densify every
path along its edges at the reference spacing (0.25 m), score nDTW(path, R) (exp(-DTW / (|R| * 3)),
3-D Euclidean), keep the best path, and drop the episode when the best nDTW < 0.92.

The start and end points are the reference's first and last points. Speed (the result is identical to
scoring every one of the up to 9 x 200 paths; tested against that brute force and against networkx):
- paths are enumerated by Yen's algorithm with Lawler's rule and A* spur searches (same sequence as
  networkx.shortest_simple_paths, ~20x faster), and episodes of one trajectory share one search;
- DTW is vectorised over a batch of candidate paths;
- provably safe lower bounds on DTW skip work (`prune`):
  * boundary terms: any warping path matches first with first and last with last, so
    DTW >= c0 + c1 with c0 = |p_0 - r_0|, c1 = |p_end - r_end|; a pair whose bound is no better than the
    best score so far is skipped;
  * length: summing |p_{i+1} - p_i| <= c_k + |r_{j+1} - r_j| + c_{k+1} over the warping path gives
    |L_P - L_R| <= 2 DTW - c0 - c1. Paths come in order of increasing length, so once a path with
    L_P >= L_R has (L_P - L_R + c0 + c1) / 2 >= the best DTW, no later path of that pair can beat it;
  * matching: every reference point and every path point is matched at least once, so
    DTW >= sum_j min_i |p_i - r_j| and DTW >= sum_i min_j |p_i - r_j|; candidates whose bound reaches the
    best DTW skip the dynamic programme.
Ties keep the earlier path.
"""

from __future__ import annotations

import hashlib
import heapq
import itertools
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

import networkx as nx
import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from vlnrepro.data.episodes import Episode, load_episodes, load_gt


@dataclass(frozen=True)
class AdjustmentConfig:
    """Parameters of the App. A.2 procedure (paper values as defaults)."""

    k_nodes: int = 3  # nearest nodes to the start and to the end
    max_paths: int = 200  # shortest simple paths per (start, end) pair
    ndtw_threshold: float = 0.92  # drop episodes whose best nDTW is lower
    dtw_threshold: float = 3.0  # nDTW normaliser (success distance)
    spacing: float = 0.25  # densification of graph paths (and of sparse references), metres
    max_floor_diff: float = 1.0  # nearest nodes must lie within this height of the point (same floor)
    batch_size: int = 32  # candidate paths scored per vectorised DTW call
    prune: bool = True  # provably safe lower-bound pruning (same result, faster)


@dataclass(frozen=True)
class Adjustment:
    """Result for one reference trajectory."""

    best_path: tuple[Any, ...]  # graph node ids, () when no pair is connected
    best_ndtw: float
    kept: bool
    n_candidates: int  # candidate paths enumerated (scored or excluded by a bound)
    n_pairs: int  # (start, end) pairs considered
    n_pairs_enumerated: int  # pairs whose paths were enumerated (others skipped by the bound)


# ---------------------------------------------------------------- geometry


def densify(points: np.ndarray, spacing: float) -> np.ndarray:
    """Polyline resampled so consecutive points are <= spacing apart; original vertices are kept."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) < 2:
        return pts.copy()
    seg = np.diff(pts, axis=0)
    n_sub = np.maximum(1, np.ceil(np.linalg.norm(seg, axis=1) / spacing - 1e-9).astype(int))
    parts = [pts[i] + seg[i] * (np.arange(n)[:, None] / n) for i, n in enumerate(n_sub)]
    return np.concatenate(parts + [pts[-1:]], axis=0)


def polyline_length(points: np.ndarray) -> float:
    """Sum of 3-D segment lengths."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()) if len(pts) > 1 else 0.0


def nearest_nodes(
    node_ids: Sequence[Any], positions: np.ndarray, point: np.ndarray, k: int, max_floor_diff: float
) -> list[Any]:
    """The k nodes nearest to point (3-D), preferring nodes within max_floor_diff in height.

    When fewer than k nodes lie on the point's floor, the nearest other nodes fill the list.
    """
    d = np.linalg.norm(positions - point, axis=1)
    off_floor = np.abs(positions[:, 1] - point[1]) > max_floor_diff
    order = np.lexsort((d, off_floor))  # same-floor nodes first, each group by distance
    return [node_ids[i] for i in order[:k]]


# ---------------------------------------------------------------- batched DTW


def _cost_tensor(reference: np.ndarray, queries: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Point distances (B, n_ref, M) of queries padded to a common length M, and the query lengths."""
    ref = np.asarray(reference, dtype=np.float64).reshape(-1, 3)
    lens = np.array([len(q) for q in queries], dtype=np.int64)
    if len(ref) == 0 or (lens == 0).any():
        raise ValueError("DTW needs non-empty sequences")
    q = np.zeros((len(queries), int(lens.max()), 3))
    for b, qb in enumerate(queries):
        q[b, : lens[b]] = qb
    diff = q[:, None, :, :] - ref[None, :, None, :]
    return np.sqrt(np.einsum("bnmk,bnmk->bnm", diff, diff)), lens


def _dtw_from_cost_tensor(cost: np.ndarray, lens: np.ndarray) -> np.ndarray:
    """Exact DTW of each (n_ref, M) cost slice, ending at column lens[b] - 1."""
    b_n, n_ref, m = cost.shape
    prev = np.full((b_n, m + 1), np.inf)
    prev[:, 0] = 0.0  # D[-1, -1] = 0
    pad = np.full((b_n, 1), np.inf)
    for i in range(n_ref):
        c = cost[:, i, :]
        t = c + np.minimum(prev[:, 1:], prev[:, :-1])
        s = np.cumsum(c, axis=1)
        prev = np.concatenate([pad, s + np.minimum.accumulate(t - s, axis=1)], axis=1)
    return prev[np.arange(b_n), lens]


def _matching_bounds(cost: np.ndarray, lens: np.ndarray) -> np.ndarray:
    """Per query: max(sum_j min_i c[j, i], sum_i min_j c[j, i]), a lower bound on its DTW.

    Every reference point and every query point is matched at least once by any warping path.
    """
    valid = np.arange(cost.shape[2])[None, :] < lens[:, None]  # (B, M)
    masked = np.where(valid[:, None, :], cost, np.inf)
    ref_side = masked.min(axis=2).sum(axis=1)
    query_side = np.where(valid, cost.min(axis=1), 0.0).sum(axis=1)
    return np.maximum(ref_side, query_side)


def batched_dtw(reference: np.ndarray, queries: Sequence[np.ndarray]) -> np.ndarray:
    """Exact DTW (3-D Euclidean) of each query against one reference, vectorised over queries.

    Rows of the accumulated matrix run over the reference; each row's in-row recurrence
    D[j] = min(t[j], c[j] + D[j-1]) is solved as a min-plus scan with prefix sums. Queries are padded
    to a common length; padding never influences a query's own last column.
    """
    if len(queries) == 0:
        return np.zeros(0)
    return _dtw_from_cost_tensor(*_cost_tensor(reference, queries))


def batched_ndtw(reference: np.ndarray, queries: Sequence[np.ndarray], threshold: float = 3.0) -> np.ndarray:
    """nDTW = exp(-DTW / (|R| * threshold)) of each query against the reference."""
    ref = np.asarray(reference, dtype=np.float64).reshape(-1, 3)
    return np.exp(-batched_dtw(ref, queries) / (len(ref) * threshold))


# ---------------------------------------------------------------- candidate paths


class _Adjacency:
    """Adjacency lists, positions and densified edges of a graph for fast repeated searches."""

    def __init__(self, graph: nx.Graph, spacing: float = 0.25):
        self.graph = graph
        self.spacing = spacing
        self.nbrs = {n: [(m, float(d["weight"])) for m, d in graph.adj[n].items()] for n in graph.nodes}
        self.weight = {(n, m): w for n, lst in self.nbrs.items() for m, w in lst}
        self.pos = {n: np.asarray(graph.nodes[n]["position"], dtype=np.float64) for n in graph.nodes}
        self._ids = list(graph.nodes)
        self._xyz = np.array([self.pos[n] for n in self._ids]).reshape(-1, 3)
        self._heuristics: dict[Any, dict[Any, float]] = {}
        self._edge_points: dict[tuple[Any, Any], np.ndarray] = {}

    def heuristic(self, target: Any) -> dict[Any, float]:
        """Euclidean distance of every node to target (an admissible, consistent A* heuristic)."""
        if target not in self._heuristics:
            d = np.linalg.norm(self._xyz - self.pos[target], axis=1)
            self._heuristics[target] = dict(zip(self._ids, d.tolist()))
        return self._heuristics[target]

    def path_points(self, path: Sequence[Any]) -> np.ndarray:
        """The path densified along its edges at `spacing` (same points as densify of its node positions)."""
        parts = []
        for a, b in zip(path[:-1], path[1:]):
            if (a, b) not in self._edge_points:
                self._edge_points[(a, b)] = densify(np.array([self.pos[a], self.pos[b]]), self.spacing)[:-1]
            parts.append(self._edge_points[(a, b)])
        parts.append(self.pos[path[-1]][None])
        return np.concatenate(parts, axis=0)

    def astar(
        self, source: Any, target: Any, banned_nodes: set, banned_first: set, limit: float = np.inf
    ) -> tuple[float, list[Any]] | None:
        """Shortest path avoiding banned nodes and the first steps source -> banned_first (Euclidean A*).

        Returns None when no such path exists or when every such path is longer than limit.
        """
        h = self.heuristic(target)
        if h[source] > limit:
            return None
        heap = [(h[source], 0.0, 0, source)]
        parent: dict[Any, Any] = {source: None}
        best_g = {source: 0.0}
        done: set = set()
        tie = itertools.count(1)
        while heap:
            _, g, _, node = heapq.heappop(heap)
            if node in done:
                continue
            if node == target:
                path = [node]
                while parent[path[-1]] is not None:
                    path.append(parent[path[-1]])
                return g, path[::-1]
            done.add(node)
            for nxt, w in self.nbrs[node]:
                if nxt in banned_nodes or nxt in done or (node == source and nxt in banned_first):
                    continue
                g2 = g + w
                if g2 < best_g.get(nxt, np.inf) and g2 + h[nxt] <= limit:
                    best_g[nxt], parent[nxt] = g2, node
                    heapq.heappush(heap, (g2 + h[nxt], g2, next(tie), nxt))
        return None


def k_shortest_simple_paths(adj: _Adjacency, source: Any, target: Any, max_paths: int) -> Iterator[tuple[float, list[Any]]]:
    """(length, path) of up to max_paths shortest simple paths in order of length (Yen with Lawler's rule).

    Same sequence as networkx.shortest_simple_paths (up to the order of equal-length paths; tested), but
    each new path spurs only from its deviation node onwards, and the spur searches use A* limited to
    lengths that can still enter the top max_paths (longer than the r-th queued candidate, r = paths still
    to yield, cannot).
    """
    if source == target:
        yield 0.0, [source]
        return
    first = adj.astar(source, target, set(), set())
    if first is None:
        return
    n_accepted = 0
    children: dict[tuple[Any, ...], set] = {}  # accepted prefix -> next nodes used by accepted paths
    seen = {tuple(first[1])}
    heap = [(first[0], 0, first[1], 0)]
    tie = itertools.count(1)
    while heap:
        length, _, path, dev = heapq.heappop(heap)
        n_accepted += 1
        yield length, path
        if n_accepted == max_paths:
            return
        for i in range(len(path) - 1):
            children.setdefault(tuple(path[: i + 1]), set()).add(path[i + 1])
        remaining = max_paths - n_accepted
        limit = heapq.nsmallest(remaining, heap)[-1][0] if len(heap) >= remaining else np.inf
        root_len = sum(adj.weight[(a, b)] for a, b in zip(path[:dev], path[1 : dev + 1]))
        for i in range(dev, len(path) - 1):
            root = path[: i + 1]
            spur = adj.astar(path[i], target, set(root[:-1]), children[tuple(root)], limit - root_len)
            if spur is not None:
                cand = root[:-1] + spur[1]
                key = tuple(cand)
                if key not in seen:
                    seen.add(key)
                    heapq.heappush(heap, (root_len + spur[0], next(tie), cand, i))
            root_len += adj.weight[(path[i], path[i + 1])]


def candidate_paths(graph: nx.Graph, source: Any, target: Any, max_paths: int) -> Iterator[list[Any]]:
    """Up to max_paths shortest simple paths source -> target via networkx (reference implementation)."""
    if source == target:
        yield [source]
        return
    if not nx.has_path(graph, source, target):
        return
    yield from itertools.islice(nx.shortest_simple_paths(graph, source, target, weight="weight"), max_paths)


def endpoint_pairs(starts: Sequence[Any], ends: Sequence[Any]) -> list[tuple[Any, Any]]:
    """All (start node, end node) pairs: k x k."""
    return [(s, e) for s in starts for e in ends]


@dataclass
class _Best:
    """Running best path of one search."""

    dtw: float = np.inf
    path: tuple[Any, ...] = ()
    n_scored: int = 0


def _score_batch(paths: list[list[Any]], adj: _Adjacency, ref: np.ndarray, best: _Best, use_bounds: bool) -> None:
    """Score a batch of paths and update the running best (strictly better only: earlier paths win ties).

    With use_bounds, candidates whose matching lower bound already reaches the best DTW skip the DP.
    """
    cost, lens = _cost_tensor(ref, [adj.path_points(p) for p in paths])
    best.n_scored += len(paths)
    todo = np.flatnonzero(_matching_bounds(cost, lens) < best.dtw) if use_bounds else np.arange(len(paths))
    if len(todo) == 0:
        return
    dtw = _dtw_from_cost_tensor(cost[todo], lens[todo])
    k = int(np.argmin(dtw))
    if dtw[k] < best.dtw:
        best.dtw, best.path = float(dtw[k]), tuple(paths[todo[k]])


def _search_pair(adj: _Adjacency, pair: tuple[Any, Any], ref: np.ndarray, cfg: AdjustmentConfig, best: _Best) -> None:
    """Score the candidate paths of one (start, end) pair, stopping early when the length bound allows."""
    pos = adj.pos
    ref_len = polyline_length(ref)
    c_ends = float(np.linalg.norm(pos[pair[0]] - ref[0]) + np.linalg.norm(pos[pair[1]] - ref[-1]))
    batch: list[list[Any]] = []
    for length, path in k_shortest_simple_paths(adj, pair[0], pair[1], cfg.max_paths):
        if cfg.prune and length >= ref_len and (length - ref_len + c_ends) / 2.0 >= best.dtw:
            break
        batch.append(path)
        if len(batch) == cfg.batch_size:
            _score_batch(batch, adj, ref, best, cfg.prune)
            batch = []
    if batch:
        _score_batch(batch, adj, ref, best, cfg.prune)


def adjust_trajectory(
    graph: nx.Graph | _Adjacency, reference: np.ndarray, config: AdjustmentConfig = AdjustmentConfig()
) -> Adjustment:
    """Best discrete path on the graph for one continuous reference (App. A.2)."""
    ref = np.asarray(reference, dtype=np.float64).reshape(-1, 3)
    if len(ref) == 0:
        raise ValueError("empty reference trajectory")
    adj = graph if isinstance(graph, _Adjacency) else _Adjacency(graph, config.spacing)
    pos = adj.pos
    ids = list(pos)
    if not ids:
        return Adjustment((), 0.0, False, 0, 0, 0)
    arr = np.array([pos[n] for n in ids])
    starts = nearest_nodes(ids, arr, ref[0], config.k_nodes, config.max_floor_diff)
    ends = nearest_nodes(ids, arr, ref[-1], config.k_nodes, config.max_floor_diff)
    pairs = endpoint_pairs(starts, ends)
    c_ends = [float(np.linalg.norm(pos[s] - ref[0]) + np.linalg.norm(pos[e] - ref[-1])) for s, e in pairs]
    order = np.argsort(c_ends, kind="stable") if config.prune else np.arange(len(pairs))
    best, enumerated = _Best(), 0
    for k in order:
        if config.prune and c_ends[k] >= best.dtw:
            continue
        enumerated += 1
        _search_pair(adj, pairs[k], ref, config, best)
    ndtw = float(np.exp(-best.dtw / (len(ref) * config.dtw_threshold))) if best.path else 0.0
    return Adjustment(best.path, ndtw, ndtw >= config.ndtw_threshold, best.n_scored, len(pairs), enumerated)


# ---------------------------------------------------------------- episodes and splits


def references_from_gt(gt: Mapping[Any, Mapping[str, Any]]) -> dict[Any, np.ndarray]:
    """Dense reference locations per episode id from a loaded `_gt` file."""
    return {k: np.asarray(v["locations"], dtype=np.float64) for k, v in gt.items()}


def references_from_episodes(episodes: Sequence[Episode], spacing: float = 0.25) -> dict[Any, np.ndarray]:
    """Reference paths densified at spacing (for splits without `_gt`, e.g. R2R-CE train offline)."""
    out = {}
    for ep in episodes:
        if ep.reference_path is None:
            raise ValueError(f"episode {ep.episode_id} has no reference_path")
        out[ep.episode_id] = densify(ep.reference_path, spacing)
    return out


def _reference_key(scan: str, ref: np.ndarray) -> tuple[str, str]:
    """Cache key of a (scan, reference) pair: episodes of one trajectory share it."""
    return scan, hashlib.sha1(np.ascontiguousarray(ref, dtype=np.float64).tobytes()).hexdigest()


def subsample(episodes: Sequence[Episode], max_episodes: int | None, seed: int) -> list[Episode]:
    """A seeded random subset of at most max_episodes episodes (in original order); all when None."""
    if max_episodes is None or max_episodes >= len(episodes):
        return list(episodes)
    keep = np.sort(np.random.default_rng(seed).choice(len(episodes), size=max_episodes, replace=False))
    return [episodes[i] for i in keep]


def adjust_episodes(
    episodes: Sequence[Episode],
    graphs: Mapping[str, nx.Graph],
    references: Mapping[Any, np.ndarray],
    config: AdjustmentConfig = AdjustmentConfig(),
    max_episodes: int | None = None,
    seed: int = 0,
    progress: bool = True,
    desc: str = "adjust",
) -> pd.DataFrame:
    """Per-episode adjustment results (one row per episode; identical references are searched once)."""
    chosen = subsample(episodes, max_episodes, seed)
    cache: dict[tuple[str, str], tuple[Adjustment, float]] = {}
    adjacency: dict[str, _Adjacency] = {}
    rows = []
    for ep in tqdm(chosen, desc=desc, disable=not progress):
        if ep.scan not in graphs:
            raise KeyError(f"episode {ep.episode_id}: no graph for scan {ep.scan!r}")
        if ep.episode_id not in references:
            raise KeyError(f"episode {ep.episode_id}: no reference trajectory")
        ref = np.asarray(references[ep.episode_id], dtype=np.float64)
        key = _reference_key(ep.scan, ref)
        cached = key in cache
        if not cached:
            t0 = time.perf_counter()
            if ep.scan not in adjacency:
                adjacency[ep.scan] = _Adjacency(graphs[ep.scan], config.spacing)
            cache[key] = (adjust_trajectory(adjacency[ep.scan], ref, config), time.perf_counter() - t0)
        res, seconds = cache[key]
        rows.append(
            {
                "episode_id": ep.episode_id,
                "trajectory_id": ep.trajectory_id,
                "scan": ep.scan,
                "n_reference": len(ref),
                "reference_length_m": polyline_length(ref),
                "n_reference_path_nodes": None if ep.reference_path is None else len(ep.reference_path),
                "best_ndtw": res.best_ndtw,
                "kept": res.kept,
                "best_path": res.best_path,
                "n_path_nodes": len(res.best_path),
                "n_candidates": res.n_candidates,
                "n_pairs_enumerated": res.n_pairs_enumerated,
                "seconds": 0.0 if cached else seconds,
                "cached": cached,
            }
        )
    return pd.DataFrame(rows)


def unique_references(episodes: Sequence[Episode], references: Mapping[Any, np.ndarray]) -> int:
    """Number of distinct (scan, reference) searches a split needs (episodes of one trajectory share one)."""
    return len({_reference_key(ep.scan, np.asarray(references[ep.episode_id], dtype=np.float64)) for ep in episodes})


def estimated_seconds(results: pd.DataFrame, n_unique: int) -> float:
    """Projected time of a full split: mean time per searched reference x distinct references."""
    searched = results.loc[~results["cached"], "seconds"]
    return float(searched.mean() * n_unique) if len(searched) else float("nan")


def adjustment_counts(results: Mapping[str, pd.DataFrame], totals: Mapping[str, int] | None = None) -> pd.DataFrame:
    """Per split: episodes processed, kept, kept fraction, mean best nDTW, seconds; projected full-split count."""
    rows = {}
    for split, df in results.items():
        n, kept = len(df), int(df["kept"].sum()) if len(df) else 0
        total = (totals or {}).get(split, n)
        rows[split] = {
            "episodes": n,
            "kept": kept,
            "dropped": n - kept,
            "kept_fraction": kept / n if n else float("nan"),
            "total_episodes": total,
            "kept_projected": round(kept / n * total) if n else float("nan"),
            "mean_best_ndtw": float(df["best_ndtw"].mean()) if n else float("nan"),
            "mean_path_nodes_kept": float(df.loc[df["kept"], "n_path_nodes"].mean()) if kept else float("nan"),
            "seconds": float(df["seconds"].sum()) if n else 0.0,
        }
    out = pd.DataFrame.from_dict(rows, orient="index")
    out.index.name = "split"
    return out


# ---------------------------------------------------------------- R2R-CE splits on disk and per-profile budgets

R2R_CE_DIR = "r2r_ce/R2R_VLNCE_v1-2_preprocessed"
R2R_CE_SPLITS = ("train", "val_seen", "val_unseen")


@dataclass(frozen=True)
class SplitBudget:
    """Episodes per split for the adjustment notebook (None = all)."""

    train: int | None
    val_seen: int | None
    val_unseen: int | None

    def of(self, split: str) -> int | None:
        """The budget of a split (splits without their own budget, e.g. test, share val_unseen's)."""
        return getattr(self, split, self.val_unseen)


# smoke: CI-sized; full: every episode (measured 18 min on the 2-core machine: val 2 min, train 16 min).
PROFILE_BUDGETS = {
    "smoke": SplitBudget(train=50, val_seen=50, val_unseen=50),
    "full": SplitBudget(train=None, val_seen=None, val_unseen=None),
    "paper": SplitBudget(train=None, val_seen=None, val_unseen=None),
}


def r2r_ce_split(data_root: str | Path, split: str, spacing: float = 0.25) -> tuple[list[Episode], dict[Any, np.ndarray], str]:
    """Episodes, references and the reference source of a real R2R-CE split.

    References are the dense `_gt` locations when the split has a `_gt` file (val_seen, val_unseen);
    otherwise (train, whose `_gt` is not available offline) the reference_path densified at `spacing`.
    """
    base = Path(data_root) / R2R_CE_DIR / split
    episodes = load_episodes(base / f"{split}.json.gz")
    gt_path = base / f"{split}_gt.json.gz"
    if gt_path.exists():
        return episodes, references_from_gt(load_gt(gt_path)), "_gt locations"
    return episodes, references_from_episodes(episodes, spacing), f"reference_path densified at {spacing} m"
