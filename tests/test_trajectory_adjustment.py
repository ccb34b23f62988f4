"""R2R-CE trajectory adjustment (App. A.2) on hand-made graphs, plus a small real-data check."""

from __future__ import annotations

import itertools
from pathlib import Path

import networkx as nx
import numpy as np
import pytest

from vlnrepro.data.episodes import Episode
from vlnrepro.data.trajectory_adjustment import (
    AdjustmentConfig,
    _Adjacency,
    adjust_episodes,
    adjust_trajectory,
    adjustment_counts,
    batched_dtw,
    batched_ndtw,
    candidate_paths,
    densify,
    endpoint_pairs,
    k_shortest_simple_paths,
    nearest_nodes,
    references_from_episodes,
)
from vlnrepro.metrics import dtw, ndtw

DATA = Path("../shared/data")
needs_data = pytest.mark.skipif(not DATA.exists(), reason="real data (../shared/data) absent")


def _graph(points: dict, edges: list[tuple]) -> nx.Graph:
    """Graph with Habitat positions and Euclidean weights."""
    g = nx.Graph()
    for n, p in points.items():
        g.add_node(n, position=np.asarray(p, float))
    for u, v in edges:
        g.add_edge(u, v, weight=float(np.linalg.norm(g.nodes[u]["position"] - g.nodes[v]["position"])))
    return g


def _grid(n: int, step: float = 1.0) -> nx.Graph:
    """n x n grid graph in the x-z plane, node (i, j) at (i*step, 0, j*step)."""
    pts = {(i, j): (i * step, 0.0, j * step) for i in range(n) for j in range(n)}
    edges = [((i, j), (i + 1, j)) for i in range(n - 1) for j in range(n)]
    edges += [((i, j), (i, j + 1)) for i in range(n) for j in range(n - 1)]
    return _graph(pts, edges)


def test_batched_dtw_matches_metrics() -> None:
    rng = np.random.default_rng(0)
    ref = rng.normal(size=(17, 3))
    queries = [rng.normal(size=(m, 3)) for m in (1, 5, 17, 30)]
    got = batched_dtw(ref, queries)
    want = [dtw(q, ref) for q in queries]
    np.testing.assert_allclose(got, want, rtol=1e-10)
    np.testing.assert_allclose(batched_ndtw(ref, queries), [ndtw(q, ref) for q in queries], rtol=1e-10)


def test_densify_keeps_vertices_and_spacing() -> None:
    pts = np.array([[0, 0, 0], [1.0, 0, 0], [1.0, 0, 0.1]])
    d = densify(pts, 0.25)
    assert len(d) == 6  # 4 sub-segments on the 1 m edge, 1 on the 0.1 m edge, plus the end
    np.testing.assert_allclose(d[[0, 4, 5]], pts)
    assert np.linalg.norm(np.diff(d, axis=0), axis=1).max() <= 0.25 + 1e-12


def test_nearest_nodes_prefers_same_floor() -> None:
    ids = ["a", "b", "c", "up"]
    pos = np.array([[0, 0, 0], [2, 0, 0], [3, 0, 0], [0, 1.5, 0.0]])
    assert nearest_nodes(ids, pos, np.array([0.1, 0, 0]), 3, max_floor_diff=1.0) == ["a", "b", "c"]
    assert nearest_nodes(ids, pos, np.array([0.1, 0, 0]), 3, max_floor_diff=2.0) == ["a", "up", "b"]


def test_nine_pairs_and_path_cap() -> None:
    pairs = endpoint_pairs(["s1", "s2", "s3"], ["e1", "e2", "e3"])
    assert len(pairs) == 9 and len(set(pairs)) == 9
    g = _grid(4)
    adj = _Adjacency(g)
    for cap in (1, 7, 50):
        ours = list(k_shortest_simple_paths(adj, (0, 0), (3, 3), cap))
        theirs = list(candidate_paths(g, (0, 0), (3, 3), cap))
        assert len(ours) == len(theirs) == cap
        lengths = [length for length, _ in ours]
        assert lengths == sorted(lengths)
        np.testing.assert_allclose(lengths, [nx.path_weight(g, p, "weight") for p in theirs])
        assert all(len(set(p)) == len(p) for _, p in ours)  # simple
    # without pruning every pair contributes min(cap, #simple paths): 9 pairs x 5 paths.
    ref = densify(np.array([[0, 0, 0], [3, 0, 3.0]]), 0.25)
    res = adjust_trajectory(g, ref, AdjustmentConfig(max_paths=5, prune=False))
    assert res.n_pairs == 9 and res.n_pairs_enumerated == 9 and res.n_candidates == 45


def test_k_shortest_matches_networkx_on_random_graphs() -> None:
    rng = np.random.default_rng(3)
    for trial in range(6):
        n = 14
        pts = {k: (rng.uniform(0, 6), 0.0, rng.uniform(0, 6)) for k in range(n)}
        g = nx.random_geometric_graph(n, 0.45, seed=trial)
        edges = list(g.edges)
        gg = _graph(pts, edges)
        adj = _Adjacency(gg)
        s, t = 0, n - 1
        ours = [length for length, _ in k_shortest_simple_paths(adj, s, t, 40)] if nx.has_path(gg, s, t) else []
        theirs = [nx.path_weight(gg, p, "weight") for p in candidate_paths(gg, s, t, 40)]
        np.testing.assert_allclose(ours, theirs)


def test_straight_reference_is_matched_and_kept() -> None:
    g = _grid(5)
    ref = densify(np.array([[0.0, 0, 0], [4.0, 0, 0], [4.0, 0, 3.0]]), 0.25)
    res = adjust_trajectory(g, ref)
    assert res.best_path == tuple([(i, 0) for i in range(5)] + [(4, j) for j in range(1, 4)])
    assert res.best_ndtw == pytest.approx(1.0) and res.kept


def test_far_reference_is_dropped() -> None:
    g = _grid(3)
    ref = densify(np.array([[0.0, 0, 5.0], [2.0, 0, 9.0]]), 0.25)  # 3-7 m away from every node
    res = adjust_trajectory(g, ref)
    assert res.best_ndtw < 0.92 and not res.kept
    assert res.best_path  # a best path still exists, it is just too far


def test_offset_reference_scores_between() -> None:
    g = _grid(4)
    ref = densify(np.array([[0.0, 0, 0.3], [3.0, 0, 0.3]]), 0.25)  # 0.3 m beside the row j = 0
    res = adjust_trajectory(g, ref)
    assert res.best_path == ((0, 0), (1, 0), (2, 0), (3, 0))
    assert res.best_ndtw == pytest.approx(np.exp(-0.3 / 3), rel=1e-9)


def test_pruning_gives_the_brute_force_answer() -> None:
    rng = np.random.default_rng(7)
    g = _grid(5, step=1.2)
    for _ in range(5):
        ctrl = np.column_stack([rng.uniform(0, 4.8, 4), np.zeros(4), rng.uniform(0, 4.8, 4)])
        ref = densify(ctrl, 0.25)
        fast = adjust_trajectory(g, ref, AdjustmentConfig(max_paths=30, prune=True))
        slow = adjust_trajectory(g, ref, AdjustmentConfig(max_paths=30, prune=False))
        assert fast.best_ndtw == pytest.approx(slow.best_ndtw, rel=1e-12)
        assert fast.best_path == slow.best_path
        assert fast.n_candidates <= slow.n_candidates


def test_disconnected_pairs_and_episode_table() -> None:
    g = _graph({"a": (0, 0, 0), "b": (1, 0, 0), "c": (20, 0, 0)}, [("a", "b")])
    eps = [
        Episode(k, 1, "mp3d/s/s.glb", np.zeros(3), np.array([0, 0, 0, 1.0]), "go", reference_path=np.array([[0, 0, 0], [1.0, 0, 0]]))
        for k in range(3)
    ]
    refs = references_from_episodes(eps)
    df = adjust_episodes(eps, {"s": g}, refs, progress=False)
    assert len(df) == 3 and df["kept"].all() and df["cached"].tolist() == [False, True, True]
    assert df.loc[0, "best_path"] == ("a", "b")
    sub = adjust_episodes(eps, {"s": g}, refs, max_episodes=2, seed=0, progress=False)
    counts = adjustment_counts({"x": sub}, totals={"x": 3})
    assert counts.loc["x", "episodes"] == 2 and counts.loc["x", "kept_projected"] == 3
    with pytest.raises(KeyError, match="no graph"):
        adjust_episodes(eps, {}, refs, progress=False)


def test_same_start_and_end_node() -> None:
    g = _graph({"a": (0, 0, 0), "b": (5, 0, 0)}, [("a", "b")])
    res = adjust_trajectory(g, np.array([[0.1, 0, 0], [0.0, 0, 0.1]]), AdjustmentConfig(k_nodes=1))
    assert res.best_path == ("a",) and res.kept


@needs_data
def test_real_val_seen_sample() -> None:
    from vlnrepro.data import load_episodes, load_gt
    from vlnrepro.data.trajectory_adjustment import references_from_gt
    from vlnrepro.graphs import load_habitat_graph

    base = DATA / "r2r_ce/R2R_VLNCE_v1-2_preprocessed/val_seen"
    eps = load_episodes(base / "val_seen.json.gz")[:6]
    refs = references_from_gt(load_gt(base / "val_seen_gt.json.gz"))
    graphs = {e.scan: load_habitat_graph(DATA / f"habitat_mp3d_connectivity_graphs/{e.scan}.json") for e in eps}
    df = adjust_episodes(eps, graphs, refs, progress=False)
    assert len(df) == 6 and (df["best_ndtw"] > 0.8).all() and df["kept"].mean() >= 0.5
    assert all(len(p) >= 2 for p in df["best_path"])
    for p, scan in zip(df["best_path"], df["scan"]):
        assert all(graphs[scan].has_edge(a, b) for a, b in itertools.pairwise(p))
