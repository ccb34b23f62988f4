"""Drawing connectivity graphs on a top-down (x, z) map."""

from __future__ import annotations

from typing import Any

import networkx as nx
import numpy as np


def draw_graph(graph: nx.Graph, ax: Any, color: str = "tab:blue", node_size: float = 12.0, label: str | None = None,
               lw: float = 1.0) -> None:
    """Edges as lines and nodes as dots in the horizontal plane (x right, z down as in draw_topdown)."""
    if len(graph) == 0:
        return
    pos = {n: np.asarray(d["position"], float) for n, d in graph.nodes(data=True)}
    for a, b in graph.edges:
        ax.plot([pos[a][0], pos[b][0]], [pos[a][2], pos[b][2]], "-", color=color, lw=lw, alpha=0.7)
    xy = np.array([[p[0], p[2]] for p in pos.values()])
    ax.scatter(xy[:, 0], xy[:, 1], s=node_size, color=color, zorder=3, label=label)
