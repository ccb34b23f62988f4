"""Sec. 4.2 / App. A.1 graph statistics beside the paper's, and their claims (notebook A1_graph_statistics).

Real graphs: the MP3D connectivity graphs vs the paper's Habitat-MP3D graphs (more nodes, lower mean degree, shorter
edges, and each set's overall numbers equal to the paper's to its rounding). Benchmark graphs: our raw MP3D-like
graphs vs the ones our App. A.1 construction builds from them (the same three changes, and every constructed node
navigable and edge unobstructed). The claims are deterministic comparisons of totals, not bootstrapped: they carry
an id (`G.*`) but no interval.
"""

from __future__ import annotations

from typing import Any, Mapping

import pandas as pd

from vlnrepro.experiments.results import Claim

PAPER_FACTS = {  # graph set -> paper facts keys of (nodes over 90 environments, mean degree, mean edge length m)
    "MP3D": ("mp3d_graph_nodes_90_envs", "mp3d_graph_mean_degree", "mp3d_graph_mean_edge_length_m"),
    "Habitat-MP3D": ("habitat_graph_nodes_90_envs", "habitat_graph_mean_degree", "habitat_graph_mean_edge_length_m"),
}
ROUNDING = 0.005  # the paper prints degree and edge length to 2 decimals


def paper_comparison(tables: Mapping[str, pd.DataFrame], facts: Mapping[str, Any]) -> pd.DataFrame:
    """Overall statistics of each real graph set (`stats_table` outputs by set name) beside the paper's, index 'graph'."""
    rows = []
    for name, t in tables.items():
        o, (nodes, degree, edge) = t.loc["overall"], (facts[k] for k in PAPER_FACTS[name])
        rows.append({"graph": name,
                     "nodes ours": int(o.n_connected_nodes), "nodes paper": int(nodes),
                     "degree ours": float(o.mean_degree), "degree paper": float(degree),
                     "edge m ours": float(o.mean_edge_length_m), "edge m paper": float(edge),
                     "all nodes (incl. isolated)": int(o.n_nodes), "edges": int(o.n_edges),
                     "degree all nodes": float(o.mean_degree_all_nodes), "edge m 3-D": float(o.mean_edge_length_3d_m)})
    return pd.DataFrame(rows).set_index("graph")


def _shape_claims(raw: pd.Series, built: pd.Series, prefix: str, names: tuple[str, str, str], unit: str = "m") -> list[Claim]:
    """More nodes, lower mean degree, shorter mean edges in `built` than in `raw` ('overall' rows of stats tables)."""
    return [
        Claim(names[0], bool(built.n_connected_nodes > raw.n_connected_nodes), float(built.n_connected_nodes - raw.n_connected_nodes),
              f"{int(built.n_connected_nodes)} vs {int(raw.n_connected_nodes)}", id=f"{prefix}.nodes"),
        Claim(names[1], bool(built.mean_degree < raw.mean_degree), float(raw.mean_degree - built.mean_degree),
              f"{built.mean_degree:.3f} vs {raw.mean_degree:.3f}", id=f"{prefix}.degree"),
        Claim(names[2], bool(built.mean_edge_length_m < raw.mean_edge_length_m),
              float(raw.mean_edge_length_m - built.mean_edge_length_m),
              f"{built.mean_edge_length_m:.3f} {unit} vs {raw.mean_edge_length_m:.3f} {unit}", id=f"{prefix}.edge"),
    ]


def real_graph_claims(tables: Mapping[str, pd.DataFrame], comparison: pd.DataFrame) -> list[Claim]:
    """G.nodes / G.degree / G.edge (Habitat-MP3D vs MP3D) and G.paper.<set> (overall numbers = the paper's, rounded)."""
    claims = _shape_claims(tables["MP3D"].loc["overall"], tables["Habitat-MP3D"].loc["overall"], "G",
                           ("Habitat graphs have more nodes than MP3D", "Habitat graphs have a lower mean degree",
                            "Habitat graphs have shorter mean edges"))
    for name in PAPER_FACTS:
        r = comparison.loc[name]
        worst = max(abs(r["degree ours"] - r["degree paper"]), abs(r["edge m ours"] - r["edge m paper"]))
        same = r["nodes ours"] == r["nodes paper"] and worst <= ROUNDING
        claims.append(Claim(f"{name} statistics equal the paper's to its rounding", bool(same), float(ROUNDING - worst),
                            f"nodes {int(r['nodes ours'])} vs {int(r['nodes paper'])}; degree {r['degree ours']:.3f} vs "
                            f"{r['degree paper']}; edge {r['edge m ours']:.3f} vs {r['edge m paper']} m",
                            id=f"G.paper.{name.lower()}"))
    return claims


def benchmark_graph_claims(raw: pd.DataFrame, constructed: pd.DataFrame, report: pd.DataFrame) -> list[Claim]:
    """G.bench.nodes / .degree / .edge (constructed vs raw benchmark graphs, `stats_table` outputs) and G.bench.valid
    (`construction_report_table`'s overall row: no invalid node or edge left after construction)."""
    claims = _shape_claims(raw.loc["overall"], constructed.loc["overall"], "G.bench",
                           ("benchmark: construction adds nodes (as MP3D -> Habitat-MP3D)",
                            "benchmark: constructed graphs have a lower mean degree",
                            "benchmark: constructed graphs have shorter mean edges"))
    o = report.loc["overall"]
    claims.append(Claim("benchmark: every constructed node navigable and edge unobstructed",
                        bool(o.invalid_nodes_after == 0 and o.invalid_edges_after == 0),
                        float(-(o.invalid_nodes_after + o.invalid_edges_after)),
                        f"invalid before {int(o.invalid_nodes_before)} nodes / {int(o.invalid_edges_before)} edges; after "
                        f"{int(o.invalid_nodes_after)} / {int(o.invalid_edges_after)}", id="G.bench.valid"))
    return claims
