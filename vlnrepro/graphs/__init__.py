"""Connectivity graphs: MP3D / Habitat-MP3D IO and statistics (raw synthesis and construction in sibling modules)."""

from vlnrepro.graphs.io import (
    load_habitat_graph,
    load_mp3d_connectivity,
    mp3d_pose_to_habitat,
    read_habitat_graph,
    read_mp3d_connectivity,
    save_habitat_graph,
    save_mp3d_connectivity,
)
from vlnrepro.graphs.stats import degrees, edge_lengths, graph_stats, pooled_distributions, stats_table


def __getattr__(name: str):
    """Lazy exports of the benchmark-graph modules (they import the environment, ~0.5 s)."""
    lazy = {
        "RawGraphConfig": "synthesis", "synthesize_raw_graph": "synthesis",
        "ConstructionConfig": "construction", "construct_habitat_graph": "construction",
        "fit_points": "construction", "check_graph": "construction", "ring_offsets": "construction",
        "benchmark_graphs": "benchmark", "construction_report_table": "benchmark",
    }
    if name in lazy:
        import importlib

        return getattr(importlib.import_module(f"vlnrepro.graphs.{lazy[name]}"), name)
    raise AttributeError(f"module 'vlnrepro.graphs' has no attribute {name!r}")

__all__ = [
    "degrees",
    "edge_lengths",
    "graph_stats",
    "load_habitat_graph",
    "load_mp3d_connectivity",
    "mp3d_pose_to_habitat",
    "pooled_distributions",
    "read_habitat_graph",
    "read_mp3d_connectivity",
    "save_habitat_graph",
    "save_mp3d_connectivity",
    "stats_table",
]
