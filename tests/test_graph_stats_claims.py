"""Sec. 4.2 / App. A.1 graph-statistics claims (vlnrepro.experiments.graph_stats) on hand-made overall rows."""

from __future__ import annotations

import pandas as pd
import pytest

from vlnrepro.experiments.graph_stats import benchmark_graph_claims, paper_comparison, real_graph_claims

FACTS = {"mp3d_graph_nodes_90_envs": 100, "mp3d_graph_mean_degree": 4.07, "mp3d_graph_mean_edge_length_m": 2.26,
         "habitat_graph_nodes_90_envs": 130, "habitat_graph_mean_degree": 3.31, "habitat_graph_mean_edge_length_m": 1.87}


def _table(nodes: int, degree: float, edge: float) -> pd.DataFrame:
    """A stats_table-shaped frame with only its 'overall' row."""
    row = {"n_connected_nodes": nodes, "mean_degree": degree, "mean_edge_length_m": edge, "n_nodes": nodes + 2,
           "n_edges": int(nodes * degree / 2), "mean_degree_all_nodes": degree * 0.98, "mean_edge_length_3d_m": edge + 0.01}
    return pd.DataFrame([row], index=pd.Index(["overall"], name="scan"))


def _by_id(claims: list) -> dict:
    return {c.id: c for c in claims}


def test_real_graphs_equal_to_the_paper_hold_every_claim() -> None:
    tables = {"MP3D": _table(100, 4.071, 2.262), "Habitat-MP3D": _table(130, 3.309, 1.874)}
    comparison = paper_comparison(tables, FACTS)
    assert list(comparison.index) == ["MP3D", "Habitat-MP3D"]
    assert comparison.loc["Habitat-MP3D", "nodes paper"] == 130 and comparison.loc["MP3D", "degree ours"] == pytest.approx(4.071)
    claims = _by_id(real_graph_claims(tables, comparison))
    assert set(claims) == {"G.nodes", "G.degree", "G.edge", "G.paper.mp3d", "G.paper.habitat-mp3d"}
    assert all(c.held and c.verdict() == "held" and c.ci95 is None for c in claims.values())
    assert claims["G.nodes"].margin == 30 and claims["G.degree"].margin == pytest.approx(4.071 - 3.309)
    assert claims["G.paper.habitat-mp3d"].margin == pytest.approx(0.005 - 0.004)


def test_a_statistic_off_by_more_than_the_rounding_or_the_wrong_way_is_not_held() -> None:
    tables = {"MP3D": _table(100, 4.07, 2.26), "Habitat-MP3D": _table(90, 3.32, 2.30)}
    claims = _by_id(real_graph_claims(tables, paper_comparison(tables, FACTS)))
    assert not claims["G.nodes"].held and claims["G.nodes"].margin == -10  # fewer nodes, not more
    assert claims["G.degree"].held and not claims["G.edge"].held
    assert claims["G.paper.mp3d"].held
    assert not claims["G.paper.habitat-mp3d"].held and claims["G.paper.habitat-mp3d"].verdict() == "not held"


def test_benchmark_claims_count_invalid_nodes_and_edges_left() -> None:
    raw, built = _table(50, 4.0, 2.1), _table(70, 3.2, 1.6)
    report = pd.DataFrame([{"invalid_nodes_before": 9, "invalid_edges_before": 14, "invalid_nodes_after": 0, "invalid_edges_after": 2}],
                          index=["overall"])
    claims = _by_id(benchmark_graph_claims(raw, built, report))
    assert set(claims) == {"G.bench.nodes", "G.bench.degree", "G.bench.edge", "G.bench.valid"}
    assert claims["G.bench.nodes"].held and claims["G.bench.degree"].held and claims["G.bench.edge"].held
    assert not claims["G.bench.valid"].held and claims["G.bench.valid"].margin == -2
    assert "after 0 / 2" in claims["G.bench.valid"].detail
