"""Connectivity-graph statistics: node counts, degrees, edge lengths, per scan and overall.

Convention that reproduces the paper's Sec. 4.2 numbers on the real graphs (checked on all 90 scans):
- nodes     = nodes with at least one edge (`n_connected_nodes`; isolated nodes are not counted),
- degree    = 2E / n_connected_nodes (mean over connected nodes),
- edge length = horizontal (x-z plane) distance between the two floor positions.
The plain counts (`n_nodes` including isolated nodes, 2E/N over all nodes, 3-D edge length = `weight`)
are reported beside them.
"""

from __future__ import annotations

from typing import Mapping

import networkx as nx
import numpy as np
import pandas as pd


def edge_lengths(graph: nx.Graph, horizontal: bool = True) -> np.ndarray:
    """Edge lengths in metres: horizontal (x-z) distance, or 3-D distance of the node positions."""
    if graph.number_of_edges() == 0:
        return np.zeros(0)
    a = np.array([graph.nodes[u]["position"] for u, _ in graph.edges], dtype=np.float64)
    b = np.array([graph.nodes[v]["position"] for _, v in graph.edges], dtype=np.float64)
    d = a - b
    if horizontal:
        d = d[:, [0, 2]]
    return np.linalg.norm(d, axis=1)


def degrees(graph: nx.Graph, connected_only: bool = True) -> np.ndarray:
    """Node degrees (only of nodes with at least one edge when connected_only)."""
    deg = np.array([d for _, d in graph.degree()], dtype=np.int64)
    return deg[deg > 0] if connected_only else deg


def _safe_mean(x: np.ndarray) -> float:
    """Mean, NaN for an empty array."""
    return float(x.mean()) if len(x) else float("nan")


def _components(graph: nx.Graph) -> int:
    """Connected components among the nodes that have at least one edge."""
    return nx.number_connected_components(graph.subgraph(n for n, d in graph.degree() if d > 0))


def _summary(n_all: int, n_edges: int, n_comp: int, deg: np.ndarray, horiz: np.ndarray, full: np.ndarray) -> dict:
    """The statistics row from counts, degrees and edge lengths."""
    has_edges = len(horiz) > 0
    return {
        "n_nodes": int(n_all),
        "n_connected_nodes": int(len(deg)),
        "n_isolated_nodes": int(n_all - len(deg)),
        "n_edges": int(n_edges),
        "n_components": int(n_comp),
        "mean_degree": 2.0 * n_edges / len(deg) if len(deg) else float("nan"),
        "mean_degree_all_nodes": 2.0 * n_edges / n_all if n_all else float("nan"),
        "mean_edge_length_m": _safe_mean(horiz),
        "mean_edge_length_3d_m": _safe_mean(full),
        "median_edge_length_m": float(np.median(horiz)) if has_edges else float("nan"),
        "min_edge_length_m": float(horiz.min()) if has_edges else float("nan"),
        "max_edge_length_m": float(horiz.max()) if has_edges else float("nan"),
    }


def graph_stats(graph: nx.Graph) -> dict[str, float]:
    """Statistics of one graph (paper convention in n_connected_nodes / mean_degree / mean_edge_length_m)."""
    return _summary(
        graph.number_of_nodes(),
        graph.number_of_edges(),
        _components(graph),
        degrees(graph),
        edge_lengths(graph, horizontal=True),
        edge_lengths(graph, horizontal=False),
    )


def _pool(arrays: list[np.ndarray], dtype: type) -> np.ndarray:
    """Concatenate arrays (empty list -> empty array)."""
    return np.concatenate(arrays) if arrays else np.zeros(0, dtype)


def _overall(graphs: Mapping[str, nx.Graph]) -> dict[str, float]:
    """Statistics pooled over all graphs (sums of counts, means over all nodes / edges)."""
    gs = list(graphs.values())
    return _summary(
        sum(g.number_of_nodes() for g in gs),
        sum(g.number_of_edges() for g in gs),
        sum(_components(g) for g in gs),
        _pool([degrees(g) for g in gs], np.int64),
        _pool([edge_lengths(g, True) for g in gs], np.float64),
        _pool([edge_lengths(g, False) for g in gs], np.float64),
    )


def stats_table(graphs: Mapping[str, nx.Graph]) -> pd.DataFrame:
    """One row per scan plus an 'overall' row pooled over all scans (index = scan)."""
    rows = {scan: graph_stats(g) for scan, g in sorted(graphs.items())}
    rows["overall"] = _overall(graphs)
    df = pd.DataFrame.from_dict(rows, orient="index")
    df.index.name = "scan"
    return df


def pooled_distributions(graphs: Mapping[str, nx.Graph]) -> dict[str, np.ndarray]:
    """Degrees (connected nodes) and horizontal edge lengths pooled over all graphs, for histograms."""
    gs = list(graphs.values())
    return {
        "degree": _pool([degrees(g) for g in gs], np.int64),
        "edge_length_m": _pool([edge_lengths(g) for g in gs], np.float64),
    }
