"""The one candidate builder (docs/experiments.md §1): a pose + panorama features (+ graph / predictor) -> Candidates.

Per candidate: the relative clockwise angle from the agent's heading (ARCHITECTURE.md), the distance the
executor will try to move, the view containing the direction (`types.view_of_angle`) and the feature row
`views[view] ++ direction_encoding(angle)`; STOP is the last, all-zero row.

- `graph`, `mp3d-graph`: the agent sits on `node`; candidates are its neighbours (angle and horizontal
  distance from the node's position; payload = neighbour id; positions = the neighbour positions).
- `graph-select`: graph directions computed from the agent's actual position: the node nearest the agent
  (`nearest_node`) and that node's neighbours (the nearest node itself too, when the agent is more than half a
  step from it, so the agent can walk onto it); distance = one 0.25 m step; payload = node id; positions NaN.
- `fixed-select:D`: the 12 view directions (angle 30 deg * i, view i), distance D, payload = view index.
- `predictor` / `predictor-aug`: <= 5 NMS waypoints of the predicted heatmap (payload = the
  `vlnrepro.predictor.api.Candidate`); with `training=True`, `predictor-aug` re-samples each inside its view's
  sector (augment.py) from the explicit `rng`.
"""

from __future__ import annotations

from typing import Any, Hashable, Sequence

import networkx as nx
import numpy as np

from vlnrepro.agents.action_spaces import FORWARD_STEP, ActionSpace
from vlnrepro.agents.types import DIRECTION_DIM, N_VIEWS, SELECT, Candidates, Observation, direction_encoding, view_of_angle

SAME_FLOOR = 0.5  # metres: |dy| below which a node is on the agent's floor


def relative_polar(origin: np.ndarray, heading: float, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(angles clockwise from heading in [0, 2pi), horizontal distances) of points (K, 3) seen from origin."""
    d = np.asarray(points, np.float64).reshape(-1, 3) - np.asarray(origin, np.float64).reshape(1, 3)
    world = np.arctan2(-d[:, 0], -d[:, 2])  # heading of each direction (forward = (-sin h, -cos h))
    angle = np.mod(heading - world, 2 * np.pi)
    angle[angle >= 2 * np.pi] = 0.0
    return angle, np.hypot(d[:, 0], d[:, 2])


def make_candidates(obs: Observation, angle: np.ndarray, distance: np.ndarray, payload: Sequence[Any] = (),
                    positions: np.ndarray | None = None) -> Candidates:
    """Candidates with view = view_of_angle(angle) and features = views[view] ++ direction encoding (+ STOP row)."""
    angle = np.mod(np.asarray(angle, np.float64).reshape(-1), 2 * np.pi)
    distance = np.asarray(distance, np.float64).reshape(-1)
    if distance.shape != angle.shape:
        raise ValueError(f"make_candidates: {len(angle)} angles but {len(distance)} distances")
    views = obs.views
    if views.shape[0] != N_VIEWS:
        raise ValueError(f"make_candidates: observation has {views.shape[0]} views, expected {N_VIEWS}")
    view = view_of_angle(angle).reshape(-1)
    feats = np.zeros((len(angle) + 1, views.shape[1] + DIRECTION_DIM), np.float32)
    if len(angle):
        feats[:-1] = np.concatenate([views[view], direction_encoding(angle)], axis=1)
    pos = np.full((len(angle), 3), np.nan) if positions is None else np.asarray(positions, np.float64).reshape(-1, 3)
    return Candidates(angle, distance, view, feats, tuple(payload), pos)


def node_position(graph: nx.Graph, node: Hashable) -> np.ndarray:
    """A node's 'position' (3,) or a clear KeyError."""
    if node not in graph:
        raise KeyError(f"graph {graph.graph.get('scan', '?')}: no node {node!r}")
    return np.asarray(graph.nodes[node]["position"], np.float64).reshape(3)


def nearest_node(graph: nx.Graph, position: np.ndarray, navmesh: Any = None) -> Hashable:
    """The node nearest (horizontally) to position on its floor, preferring nodes in straight sight on the navmesh."""
    if graph.number_of_nodes() == 0:
        raise ValueError("nearest_node: empty graph")
    p = np.asarray(position, np.float64)
    nodes = list(graph.nodes)
    pos = np.array([node_position(graph, n) for n in nodes])
    d = np.hypot(pos[:, 0] - p[0], pos[:, 2] - p[2]) + 1e3 * (np.abs(pos[:, 1] - p[1]) > SAME_FLOOR)
    order = np.argsort(d, kind="stable")
    if navmesh is not None:
        for i in order[:8]:
            if navmesh.unobstructed(p, pos[i]):
                return nodes[int(i)]
    return nodes[int(order[0])]


def _neighbours(graph: nx.Graph, node: Hashable) -> list[Hashable]:
    """Neighbours of node in a deterministic order."""
    return sorted(graph.neighbors(node), key=str)


def graph_candidates(obs: Observation, graph: nx.Graph, node: Hashable) -> Candidates:
    """`graph` / `mp3d-graph`: the neighbours of the agent's node, seen from the node's position."""
    nbrs = _neighbours(graph, node)
    pos = np.array([node_position(graph, n) for n in nbrs]).reshape(-1, 3)
    angle, dist = relative_polar(node_position(graph, node), obs.heading, pos)
    keep = dist > 1e-6
    return make_candidates(obs, angle[keep], dist[keep], [n for n, k in zip(nbrs, keep) if k], pos[keep])


def graph_select_candidates(obs: Observation, graph: nx.Graph, navmesh: Any = None, node: Hashable | None = None) -> Candidates:
    """`graph-select`: directions from the agent's position to the nearest node (if > half a step away) and its neighbours."""
    u = nearest_node(graph, obs.position, navmesh) if node is None else node
    targets = _neighbours(graph, u)
    pos_u = node_position(graph, u)
    if np.hypot(*(pos_u - obs.position)[[0, 2]]) > FORWARD_STEP / 2:
        targets = [u] + targets
    pos = np.array([node_position(graph, n) for n in targets]).reshape(-1, 3)
    angle, dist = relative_polar(obs.position, obs.heading, pos)
    keep = dist > 1e-6
    return make_candidates(obs, angle[keep], np.full(int(keep.sum()), FORWARD_STEP), [n for n, k in zip(targets, keep) if k])


def view_candidates(obs: Observation, distance: float) -> Candidates:
    """`fixed-select:D`: the 12 view directions (view i at 30 deg * i clockwise), each with distance D."""
    angle = np.arange(N_VIEWS) * (2 * np.pi / N_VIEWS)
    return make_candidates(obs, angle, np.full(N_VIEWS, float(distance)), list(range(N_VIEWS)))


def predicted_waypoints(obs: Observation, predictor: Any = None, heatmap: np.ndarray | None = None) -> tuple[list[Any], np.ndarray]:
    """(NMS waypoints as predictor.api.Candidate, heatmap (120, 12)) from a predictor and/or a given heatmap."""
    from vlnrepro.predictor.api import peak_to_candidate
    from vlnrepro.predictor.nms import NMSConfig, nms

    if heatmap is None:
        if predictor is None:
            raise ValueError("predictor candidates: give a WaypointPredictor or a heatmap")
        return predictor.predict_waypoints({"rgb": obs.rgb, "depth": obs.depth})
    heatmap = np.asarray(heatmap, np.float32)
    if predictor is not None:
        return predictor.decode(heatmap), heatmap
    return [peak_to_candidate(p) for p in nms(heatmap, NMSConfig())], heatmap


def predictor_candidates(obs: Observation, predictor: Any = None, heatmap: np.ndarray | None = None,
                         augment: bool = False, rng: np.random.Generator | None = None) -> Candidates:
    """`predictor` (`predictor-aug` with augment=True): the NMS waypoints, optionally re-sampled in their sectors."""
    wps, hm = predicted_waypoints(obs, predictor, heatmap)
    angle = np.array([w.angle for w in wps], np.float64)
    dist = np.array([w.distance for w in wps], np.float64)
    if augment and wps:
        from vlnrepro.agents.augment import augment_waypoints

        if rng is None:
            raise ValueError("predictor-aug training candidates need an explicit rng (np.random.Generator)")
        angle, dist = augment_waypoints(np.array([w.view for w in wps]), hm, rng)
    return make_candidates(obs, angle, dist, wps)


def build_candidates(space: ActionSpace, obs: Observation, *, graph: nx.Graph | None = None, node: Hashable | None = None,
                     navmesh: Any = None, predictor: Any = None, heatmap: np.ndarray | None = None,
                     training: bool = False, rng: np.random.Generator | None = None) -> Candidates:
    """Candidates (+ STOP last) of a select action space at obs's pose (module doc); ValueError for low-level spaces."""
    if space.kind != SELECT:
        raise ValueError(f"action space {space.name!r} is low-level: it has no candidate list")
    if space.needs_graph and graph is None:
        raise ValueError(f"action space {space.name!r} needs a graph ({space.graph})")
    if space.source == "graph":
        return graph_candidates(obs, graph, nearest_node(graph, obs.position, navmesh) if node is None else node)
    if space.source == "graph-position":
        return graph_select_candidates(obs, graph, navmesh)
    if space.source == "views":
        return view_candidates(obs, float(space.forward_distance))
    return predictor_candidates(obs, predictor, heatmap, augment=space.augment and training, rng=rng)
