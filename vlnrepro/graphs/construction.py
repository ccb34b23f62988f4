"""The paper's Habitat-graph construction (App. A.1): repair a raw MP3D-like graph so it fits the navmesh.

Steps, each in its own function below, all driven by a frozen `ConstructionConfig`:

1. Projection: every node is dropped onto the navmesh floor under it (y := floor height when the floor is
   within the navmesh's y tolerance). The paper also moves nodes used by R2R-CE paths to the mean of the
   nearest reference-path points; our episodes are generated FROM the constructed graph, so none exist yet.
2. Adjustment: a node that is invalid (not navigable, or off the main island = the navmesh's largest) moves
   to the best of the 264 candidates on the rings (radius m, count) (0.10,18) (0.15,30) (0.20,36) (0.25,48)
   (0.30,60) (0.35,72). Only navigable candidates on the main island are scored, by the paper's three
   criteria as a weighted sum (our interpretation of "weighted sum of three measurements"):
       score = w_clearance * min(clearance, clearance_cap)          (1) distance to the closest obstacle
             - w_added * n_blocked                                  (2) incident edges that would need detour
                                                                        nodes (each needs at least one)
             - w_straightness * (sum_new / sum_orig - 1)            (3) straightness: summed length of the new
                                                                        edges (the straight edge if unobstructed,
                                                                        else the geodesic detour) over the
                                                                        original edge lengths
   If no candidate within 0.35 m is navigable, the node is first snapped to the nearest navigable point of
   the main island and the rings are searched around it. With `adjust_blocked_nodes`, valid nodes with a
   blocked incident edge also search the rings, their current position competing as a candidate, so they
   move only when that scores better (e.g. a small shift clears an edge without adding nodes).
3. Adding nodes: every blocked edge (its straight segment is not walkable by the agent) is replaced by a
   detour along the geodesic shortest path between its ends: for each step length in `detour_steps` the
   path is sampled (its corners always included) and the farthest unobstructed sample within
   `max_detour_edge` is taken greedily as the next node; the candidate set with the best criteria score
   (mean clearance, number of new nodes, straightness = detour length / original edge length) is added,
   and each new node is then nudged over the ring candidates away from obstacles (criterion 1).
   Edges between different islands (no path) are removed.
4. Merging: the closest pair of nodes nearer than `merge_distance` (0.5 m, horizontal, same floor, with an
   unobstructed segment between them) is merged into one node at their mean position, repeatedly; edges
   are rewired and self-loops dropped. (The paper's Criteria say edges shorter than 0.25 m are merged, its
   Merging paragraph says nodes within 0.5 m; we follow the latter, which also implies the former.)
5. Steps 2-4 repeat until every node is navigable, every edge unobstructed and >= `min_edge_length`
   (0.5 m), or `max_iterations` is reached (then offending nodes / edges are removed and counted).
6. Connectivity: other components on the main island are joined to the largest one through their
   geodesically nearest node pair (added as an edge, then repaired by steps 2-5); whatever stays
   disconnected is dropped (reported).
7. Fitting (`fit_points`): an episode start / end point with no node within `fit_distance` (0.8 m) geodesic
   becomes a new fixed node, connected to up to `fit_max_edges` unobstructed nodes within
   `fit_connect_range`, or through a detour to its geodesically nearest node; then steps 2-6 run again
   (fixed nodes never move, and a merge keeps the fixed node's position).

This needs the scene's navmesh: it cannot run on the real MP3D graphs (no MP3D meshes are available
offline); for those use the released Habitat-MP3D graphs (`vlnrepro.graphs.load_habitat_graph`).
Output node attributes: `position` (floor level), `kind` ("raw" | "detour" | "fit"), `fixed`; edge
`weight` = 3-D distance. Save with `vlnrepro.graphs.save_habitat_graph` (Habitat-MP3D JSON format).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import networkx as nx
import numpy as np
from scipy.spatial import cKDTree

from vlnrepro.environment.geodesic import Geodesic
from vlnrepro.environment.navmesh import NavMesh

RINGS: tuple[tuple[float, int], ...] = ((0.10, 18), (0.15, 30), (0.20, 36), (0.25, 48), (0.30, 60), (0.35, 72))


@dataclass(frozen=True)
class ConstructionConfig:
    """Parameters of the Habitat-graph construction (defaults: the paper's values where it gives them)."""

    rings: tuple[tuple[float, int], ...] = RINGS
    merge_distance: float = 0.5
    min_edge_length: float = 0.5
    fit_distance: float = 0.8
    clearance_cap: float = 0.5  # clearance beyond this earns no more score (metres)
    w_clearance: float = 1.0  # per metre of clearance
    w_added: float = 0.25  # per detour node needed
    w_straightness: float = 1.0  # per unit of (new length / original length - 1)
    detour_steps: tuple[float, ...] = (0.5, 1.0, 1.5, 2.0)
    max_detour_edge: float = 3.0
    refine_detour_nodes: bool = True
    adjust_blocked_nodes: bool = True
    max_iterations: int = 10
    reconnect_rounds: int = 3
    fit_connect_range: float = 3.0
    fit_max_edges: int = 3
    same_floor: float = 0.5  # |dy| below which two nodes are on the same floor

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of the fields."""
        return asdict(self)


def ring_offsets(rings: tuple[tuple[float, int], ...] = RINGS) -> np.ndarray:
    """(K, 2) x-z offsets of the ring candidates: `count` points evenly spaced on each ring (K = 264 for RINGS)."""
    out = [r * np.stack([np.cos(a), np.sin(a)], axis=1) for r, n in rings for a in [np.arange(n) * (2 * np.pi / n)]]
    return np.concatenate(out) if out else np.zeros((0, 2))


def _hdist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Horizontal (x-z) distance between points (..., 3)."""
    d = np.asarray(a, np.float64)[..., [0, 2]] - np.asarray(b, np.float64)[..., [0, 2]]
    return np.linalg.norm(d, axis=-1)


def segments_unobstructed(navmesh: NavMesh, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(K,) bool: batched version of `navmesh.unobstructed` for segments a[k] -> b[k] (sampled at <= cell/2)."""
    a, b = np.asarray(a, np.float64).reshape(-1, 3), np.asarray(b, np.float64).reshape(-1, 3)
    if len(a) == 0:
        return np.zeros(0, bool)
    n = int(math.ceil(float(_hdist(a, b).max()) / (navmesh.cell / 2))) + 1
    t = np.linspace(0.0, 1.0, max(n, 2))[None, :, None]
    xz = a[:, None, [0, 2]] * (1 - t) + b[:, None, [0, 2]] * t
    return np.all(navmesh.clearance_at(xz) >= navmesh.agent.radius, axis=1)


def islands_at(navmesh: NavMesh, pts: np.ndarray) -> np.ndarray:
    """(K,) island id of the grid cell under each point (-1: not navigable or off the grid; height not checked)."""
    ij = navmesh.world_to_grid(np.asarray(pts, np.float64).reshape(-1, 3))
    i, j = ij[:, 0], ij[:, 1]
    inside = (i >= 0) & (i < navmesh.shape[0]) & (j >= 0) & (j < navmesh.shape[1])
    out = np.full(len(ij), -1, np.int64)
    out[inside] = navmesh.islands[i[inside], j[inside]]
    return out


def chain_score(cfg: ConstructionConfig, clearances: np.ndarray, n_added: float, new_length: float, orig_length: float) -> float:
    """The criteria score of a node placement or a detour (higher is better; see module doc)."""
    clear = float(np.mean(np.minimum(clearances, cfg.clearance_cap))) if len(clearances) else cfg.clearance_cap
    straight = new_length / orig_length - 1.0 if orig_length > 1e-9 else 0.0
    return cfg.w_clearance * clear - cfg.w_added * n_added - cfg.w_straightness * straight


def densify(path: np.ndarray, step: float) -> np.ndarray:
    """Points every `step` metres along a polyline (N, 3), keeping all its corners and both ends."""
    out = [path[0]]
    for p, q in zip(path[:-1], path[1:]):
        k = max(1, int(math.ceil(float(np.linalg.norm(q - p)) / step)))
        out += [p + (q - p) * (i / k) for i in range(1, k + 1)]
    return np.array(out)


def merge_pairs(positions: np.ndarray, radius: float, same_floor: float) -> list[tuple[float, int, int]]:
    """(horizontal distance, i, j) of position pairs nearer than radius on the same floor, closest first."""
    if len(positions) < 2:
        return []
    pos = np.asarray(positions, np.float64)
    pairs = cKDTree(pos[:, [0, 2]]).query_pairs(radius, output_type="ndarray")
    out = [(float(_hdist(pos[i], pos[j])), int(i), int(j)) for i, j in pairs if abs(pos[i, 1] - pos[j, 1]) < same_floor]
    return sorted(p for p in out if p[0] < radius)


class _Builder:
    """Mutable state of one construction: the working graph, the navmesh queries and the counters."""

    def __init__(self, graph: nx.Graph, navmesh: NavMesh, cfg: ConstructionConfig, geodesic: Geodesic | None):
        self.g, self.nm, self.cfg = graph, navmesh, cfg
        self.geo = geodesic if geodesic is not None else Geodesic(navmesh)
        self.island = navmesh.largest_island
        self.offsets = ring_offsets(cfg.rings)
        self.counts = {k: 0 for k in ("projected", "moved", "snapped", "nodes_added", "merged", "edges_removed_unreachable",
                                      "forced_node_removals", "forced_edge_removals", "reconnections", "iterations")}
        self._next_id = 0

    # ---------------------------------------------------------------- queries
    def pos(self, n: Any) -> np.ndarray:
        """Current position of node n."""
        return self.g.nodes[n]["position"]

    def valid_points(self, pts: np.ndarray) -> np.ndarray:
        """(K,) bool: points navigable and on the main island."""
        pts = np.asarray(pts, np.float64).reshape(-1, 3)
        ok = np.asarray(self.nm.is_navigable(pts), bool).reshape(-1)
        return ok & (islands_at(self.nm, pts) == self.island)

    def node_valid(self, n: Any) -> bool:
        """Whether node n is navigable on the main island."""
        return bool(self.valid_points(self.pos(n))[0])

    def edge_clear(self, u: Any, v: Any) -> bool:
        """Whether the agent can walk straight along edge u-v."""
        return bool(self.nm.unobstructed(self.pos(u), self.pos(v)))

    def edge_short(self, u: Any, v: Any) -> bool:
        """Whether edge u-v is shorter than min_edge_length (horizontal)."""
        return float(_hdist(self.pos(u), self.pos(v))) < self.cfg.min_edge_length

    def on_floor(self, pts: np.ndarray) -> np.ndarray:
        """Points with y replaced by the navmesh floor height under them (kept where there is none)."""
        pts = np.array(pts, np.float64).reshape(-1, 3)
        fy = np.asarray(self.nm.floor_height(pts), np.float64).reshape(-1)
        ok = np.isfinite(fy)
        pts[ok, 1] = fy[ok]
        return pts

    def new_id(self, prefix: str) -> str:
        """A fresh node id with a prefix (a = added detour node, f = fitted point)."""
        while True:
            name = f"{prefix}{self._next_id:03d}"
            self._next_id += 1
            if name not in self.g:
                return name

    # ---------------------------------------------------------------- step 1: projection
    def project(self) -> None:
        """Drop every node onto the navmesh floor under it (within the navmesh y tolerance)."""
        for n in sorted(self.g.nodes):
            p = self.pos(n)
            fy = float(self.nm.floor_height(p))
            if math.isfinite(fy) and abs(fy - p[1]) <= self.nm.config.y_tolerance and abs(fy - p[1]) > 1e-3:
                self.g.nodes[n]["position"] = np.array([p[0], fy, p[2]])
                self.counts["projected"] += 1

    # ---------------------------------------------------------------- step 2: adjustment
    def best_position(self, centre: np.ndarray, neighbours: list[np.ndarray], include_centre: bool,
                      keep_edges: bool = False) -> np.ndarray | None:
        """Best valid ring candidate around centre (or centre itself) by the criteria score; None if none is valid.

        keep_edges: only candidates whose edges to all neighbours stay unobstructed (used for detour nodes).
        """
        offs = np.vstack([np.zeros((1, 2)), self.offsets]) if include_centre else self.offsets
        cand = np.repeat(np.asarray(centre, np.float64)[None], len(offs), axis=0)
        cand[:, [0, 2]] += offs
        cand = self.on_floor(cand)
        cand = cand[self.valid_points(cand)]
        if not len(cand):
            return None
        clear = np.minimum(self.nm.clearance_at(cand[:, [0, 2]]), self.cfg.clearance_cap)
        tie = 1e-6 * _hdist(cand, centre)  # ties: the nearer candidate
        if not neighbours:
            return cand[int(np.argmax(self.cfg.w_clearance * clear - tie))]
        nb = np.asarray(neighbours, np.float64)
        k, m = len(cand), len(nb)
        free = segments_unobstructed(self.nm, np.repeat(cand, m, axis=0), np.tile(nb, (k, 1))).reshape(k, m)
        if keep_edges:
            cand, clear, tie, free = cand[free.all(1)], clear[free.all(1)], tie[free.all(1)], free[free.all(1)]
            if not len(cand):
                return None
        length = _hdist(cand[:, None], nb[None])
        nb_ok = self.valid_points(nb)  # geodesics only to neighbours on the main island (others get a penalty)
        for j in range(m):
            rows = np.nonzero(~free[:, j])[0]
            fld = self.geo.field(nb[j]) if len(rows) and nb_ok[j] else None
            for i in rows:
                d = self.geo.distance_to_field(cand[i], fld) if fld is not None else math.inf
                length[i, j] = d if math.isfinite(d) else 2 * length[i, j] + 10.0
        orig = float(_hdist(np.asarray(centre)[None], nb).sum())
        straight = length.sum(1) / orig - 1.0 if orig > 1e-9 else np.zeros(len(cand))
        score = self.cfg.w_clearance * clear - self.cfg.w_added * (~free).sum(1) - self.cfg.w_straightness * straight
        return cand[int(np.argmax(score - tie))]

    def adjust_node(self, n: Any) -> bool:
        """Move an invalid node (or a valid node with blocked edges) to its best ring candidate; True if moved."""
        if self.g.nodes[n].get("fixed"):
            return False
        p = self.pos(n)
        nbs = [self.pos(m) for m in sorted(self.g.neighbors(n))]
        valid = self.node_valid(n)
        best = self.best_position(p, nbs, include_centre=valid)
        if best is None:
            snapped = self.nm.snap(p, island=self.island)
            self.counts["snapped"] += 1
            best = self.best_position(snapped, nbs, include_centre=True)
            best = snapped if best is None else best
        if np.allclose(best, p):
            return False
        self.g.nodes[n]["position"] = np.asarray(best, np.float64)
        self.counts["moved"] += 1
        return True

    def adjust(self) -> None:
        """Adjustment step over all nodes in id order."""
        for n in sorted(self.g.nodes):
            if not self.node_valid(n):
                self.adjust_node(n)
            elif self.cfg.adjust_blocked_nodes and any(not self.edge_clear(n, m) for m in self.g.neighbors(n)):
                self.adjust_node(n)

    # ---------------------------------------------------------------- step 3: adding nodes
    def greedy_chain(self, samples: np.ndarray) -> list[np.ndarray]:
        """Interior nodes picked greedily along path samples: the farthest unobstructed sample within max_detour_edge."""
        chain, a, last = [], 0, len(samples) - 1
        while a < last:
            k = a + 1
            for j in range(last, a + 1, -1):
                if float(_hdist(samples[a], samples[j])) <= self.cfg.max_detour_edge and self.nm.unobstructed(samples[a], samples[j]):
                    k = j
                    break
            if k != last:
                chain.append(samples[k])
            a = k
        return chain

    def refine_chain(self, start: np.ndarray, chain: list[np.ndarray], end: np.ndarray) -> list[np.ndarray]:
        """Nudge each detour node over its ring candidates (away from obstacles, keeping its two edges)."""
        out = list(chain)
        for i in range(len(out)):
            prev = start if i == 0 else out[i - 1]
            nxt = end if i == len(out) - 1 else out[i + 1]
            best = self.best_position(out[i], [prev, nxt], include_centre=True, keep_edges=True)
            if best is not None:
                out[i] = best
        return out

    def detour(self, pu: np.ndarray, pv: np.ndarray) -> list[np.ndarray] | None:
        """Best set of intermediate nodes replacing blocked segment pu-pv (None: no path between them)."""
        path = self.geo.shortest_path(pu, pv)
        if len(path) < 2:
            return None
        path = np.concatenate([pu[None], path[1:-1], pv[None]]) if len(path) > 2 else np.stack([pu, pv])
        orig = float(_hdist(pu, pv))
        best, best_score = None, -math.inf
        for step in self.cfg.detour_steps:
            chain = self.greedy_chain(densify(path, step))
            if self.cfg.refine_detour_nodes:
                chain = self.refine_chain(pu, chain, pv)
            pts = np.array([pu, *chain, pv])
            if not all(self.nm.unobstructed(a, b) for a, b in zip(pts[:-1], pts[1:])):
                continue
            length = float(_hdist(pts[:-1], pts[1:]).sum())
            clear = self.nm.clearance_at(np.array(chain)[:, [0, 2]]) if chain else np.zeros(0)
            score = chain_score(self.cfg, clear, len(chain), length, orig)
            if score > best_score:
                best, best_score = chain, score
        if best is None:  # the string-pulled corners are unobstructed by construction
            best = [p for p in path[1:-1]]
        return best

    def add_detours(self) -> None:
        """Replace every blocked edge by a detour of new nodes (or remove it when no path exists)."""
        for u, v in sorted(tuple(sorted(e)) for e in self.g.edges):
            if self.edge_clear(u, v):
                continue
            chain = self.detour(self.pos(u), self.pos(v))
            self.g.remove_edge(u, v)
            if chain is None:
                self.counts["edges_removed_unreachable"] += 1
                continue
            names = [u]
            for p in chain:
                name = self.new_id("a")
                self.g.add_node(name, position=np.asarray(p, np.float64), kind="detour", fixed=False)
                names.append(name)
                self.counts["nodes_added"] += 1
            names.append(v)
            self.g.add_edges_from(zip(names[:-1], names[1:]))

    # ---------------------------------------------------------------- step 4: merging
    def merge_two(self, a: Any, b: Any) -> None:
        """Merge node b into node a (a keeps its id; position = fixed one's or the count-weighted mean)."""
        ga, gb = self.g.nodes[a], self.g.nodes[b]
        wa, wb = ga.get("count", 1), gb.get("count", 1)
        if gb.get("fixed") and not ga.get("fixed"):
            pos = gb["position"]
        elif ga.get("fixed"):
            pos = ga["position"]
        else:
            pos = self.on_floor((wa * ga["position"] + wb * gb["position"]) / (wa + wb))[0]
            if not self.valid_points(pos)[0]:
                opts = [p for p in (ga["position"], gb["position"]) if self.valid_points(p)[0]]
                if opts:
                    pos = max(opts, key=lambda p: float(self.nm.clearance_at(p[[0, 2]])))
        for m in list(self.g.neighbors(b)):
            if m != a:
                self.g.add_edge(a, m)
        ga.update(position=np.asarray(pos, np.float64), count=wa + wb, fixed=bool(ga.get("fixed") or gb.get("fixed")))
        if ga.get("kind") != "fit" and gb.get("kind") == "fit":
            ga["kind"] = "fit"
        self.g.remove_node(b)
        self.counts["merged"] += 1

    def merge(self) -> None:
        """Merge the closest mergeable pair (nearer than merge_distance, unobstructed, not both fixed) until none."""
        while True:
            names = sorted(self.g.nodes)
            pos = np.array([self.pos(n) for n in names]).reshape(-1, 3)
            pick = None
            for _, i, j in merge_pairs(pos, self.cfg.merge_distance, self.cfg.same_floor):
                a, b = sorted((names[i], names[j]))
                if self.g.nodes[a].get("fixed") and self.g.nodes[b].get("fixed"):
                    continue
                if self.nm.unobstructed(pos[i], pos[j]):
                    pick = (a, b)
                    break
            if pick is None:
                return
            self.merge_two(*pick)

    # ---------------------------------------------------------------- step 5: iterate
    def problems(self) -> dict[str, int]:
        """Counts of invalid nodes, blocked edges, short edges and mergeable pairs of the current graph."""
        return check_graph(self.g, self.nm, self.cfg, island=self.island)

    def repair(self) -> None:
        """Repeat adjustment, adding nodes and merging until the graph is valid (or max_iterations)."""
        for _ in range(self.cfg.max_iterations):
            self.counts["iterations"] += 1
            self.adjust()
            self.add_detours()
            self.merge()
            p = self.problems()
            if p["invalid_nodes"] == 0 and p["blocked_edges"] == 0 and p["short_edges"] == 0:
                return
        self.force_valid()

    def force_valid(self) -> None:
        """Remove nodes and edges that still break the invariants after max_iterations."""
        bad = [n for n in self.g.nodes if not self.node_valid(n)]
        self.g.remove_nodes_from(bad)
        self.counts["forced_node_removals"] += len(bad)
        bad_e = [(u, v) for u, v in self.g.edges if not self.edge_clear(u, v) or self.edge_short(u, v)]
        self.g.remove_edges_from(bad_e)
        self.counts["forced_edge_removals"] += len(bad_e)

    # ---------------------------------------------------------------- step 6: connectivity
    def nearest_pair(self, comp: set, main: set) -> tuple[Any, Any] | None:
        """Geodesically nearest (a in comp, b in main) pair, trying the comp nodes nearest to main first."""
        main_l = sorted(main)
        main_pos = np.array([self.pos(n) for n in main_l])
        comp_l = sorted(comp, key=lambda n: (float(_hdist(self.pos(n)[None], main_pos).min()), n))[:10]
        best, best_d = None, math.inf
        for a in comp_l:
            d = self.geo.distances(main_pos, self.pos(a))
            k = int(np.argmin(d))
            if d[k] < best_d:
                best, best_d = (a, main_l[k]), float(d[k])
        return best

    def reconnect(self) -> None:
        """Join other components to the largest through their geodesically nearest pair; repair again."""
        for _ in range(self.cfg.reconnect_rounds):
            comps = sorted(nx.connected_components(self.g), key=lambda c: (-len(c), min(c)))
            if len(comps) <= 1:
                return
            added = 0
            for comp in comps[1:]:
                pair = self.nearest_pair(comp, comps[0])
                if pair is not None:
                    self.g.add_edge(*pair)
                    added += 1
            self.counts["reconnections"] += added
            if not added:
                return
            self.repair()

    def finish(self) -> int:
        """Keep the largest component (returns the number of dropped nodes) and set edge weights."""
        dropped = 0
        if self.g.number_of_nodes():
            largest = max(nx.connected_components(self.g), key=lambda c: (len(c), min(c)))
            drop = [n for n in self.g.nodes if n not in largest]
            self.g.remove_nodes_from(drop)
            dropped = len(drop)
        for u, v in self.g.edges:
            self.g.edges[u, v]["weight"] = float(np.linalg.norm(self.pos(u) - self.pos(v)))
        return dropped


def check_graph(graph: nx.Graph, navmesh: NavMesh, cfg: ConstructionConfig = ConstructionConfig(), island: int | None = None) -> dict[str, int]:
    """Invariant violations of a graph on a navmesh: invalid nodes, blocked / short edges, components."""
    isl = navmesh.largest_island if island is None else island
    pos = {n: np.asarray(graph.nodes[n]["position"], np.float64) for n in graph.nodes}
    invalid = sum(1 for p in pos.values() if not (navmesh.is_navigable(p) and navmesh.island_of(p) == isl))
    blocked = sum(1 for u, v in graph.edges if not navmesh.unobstructed(pos[u], pos[v]))
    short = sum(1 for u, v in graph.edges if float(_hdist(pos[u], pos[v])) < cfg.min_edge_length)
    comps = nx.number_connected_components(graph) if graph.number_of_nodes() else 0
    return {"invalid_nodes": invalid, "blocked_edges": blocked, "short_edges": short, "invalid_edges": blocked + short,
            "components": comps}


def _working_copy(raw: nx.Graph, keep_kind: bool = False) -> nx.Graph:
    """A plain copy of a graph (string node ids) with only the attributes the construction uses."""
    g = nx.Graph(scan=raw.graph.get("scan", ""), source="habitat")
    for n, attrs in raw.nodes(data=True):
        g.add_node(str(n), position=np.asarray(attrs["position"], np.float64).copy(),
                   kind=attrs.get("kind", "raw") if keep_kind else "raw", fixed=bool(attrs.get("fixed", False)), count=1)
    g.add_edges_from((str(u), str(v)) for u, v in raw.edges if u != v)
    return g


def _clean(g: nx.Graph) -> nx.Graph:
    """The output graph: position, kind, fixed per node; weight per edge."""
    for n in g.nodes:
        g.nodes[n].pop("count", None)
    return g


def construct_habitat_graph(raw_graph: nx.Graph, navmesh: NavMesh, cfg: ConstructionConfig = ConstructionConfig(),
                            geodesic: Geodesic | None = None) -> tuple[nx.Graph, dict[str, Any]]:
    """Build the Habitat-style graph of a raw graph on a navmesh (App. A.1) -> (graph, report); see module doc.

    Needs the scene navmesh, so it cannot run on the real MP3D graphs (no MP3D meshes offline).
    """
    g = _working_copy(raw_graph)
    b = _Builder(g, navmesh, cfg, geodesic)
    b.project()
    before = b.problems()
    b.repair()
    b.reconnect()
    dropped = b.finish()
    after = check_graph(g, navmesh, cfg, island=b.island)
    report = {"scan": g.graph["scan"], "raw_nodes": raw_graph.number_of_nodes(), "raw_edges": raw_graph.number_of_edges(),
              "invalid_nodes_before": before["invalid_nodes"], "invalid_edges_before": before["invalid_edges"],
              "blocked_edges_before": before["blocked_edges"], "short_edges_before": before["short_edges"],
              **b.counts, "dropped_nodes": dropped,
              "invalid_nodes_after": after["invalid_nodes"], "invalid_edges_after": after["invalid_edges"],
              "components_after": after["components"], "nodes": g.number_of_nodes(), "edges": g.number_of_edges()}
    return _clean(g), report


def fit_points(graph: nx.Graph, points: np.ndarray, navmesh: NavMesh, cfg: ConstructionConfig = ConstructionConfig(),
               geodesic: Geodesic | None = None) -> tuple[nx.Graph, dict[str, Any]]:
    """Fit episode start / end points: add a node for every point with no node within fit_distance geodesic.

    Returns (new graph, report {points, matched, added, unreachable, + repair counters}). New nodes are fixed
    (kind "fit"), connected to up to fit_max_edges unobstructed nodes within fit_connect_range, else by a
    detour to the geodesically nearest node; the graph is then repaired again (steps 2-6).
    """
    g = _working_copy(graph, keep_kind=True)
    b = _Builder(g, navmesh, cfg, geodesic)
    rep = {"points": 0, "matched": 0, "added": 0, "unreachable": 0}
    for p in np.asarray(points, np.float64).reshape(-1, 3):
        rep["points"] += 1
        _fit_one(b, p, rep)
    b.repair()
    b.reconnect()
    rep["dropped_nodes"] = b.finish()
    rep.update({k: v for k, v in b.counts.items() if k not in rep})
    return _clean(g), rep


def _fit_one(b: _Builder, point: np.ndarray, rep: dict[str, int]) -> None:
    """Match one point to a node within fit_distance geodesic, or add it as a new fixed node."""
    nm, cfg = b.nm, b.cfg
    p = nm.snap(point, island=b.island)
    names = sorted(b.g.nodes)
    pos = np.array([b.pos(n) for n in names]).reshape(-1, 3)
    geo = b.geo.distances(pos, p) if len(names) else np.zeros(0)
    if not np.isfinite(geo).any() and len(names):
        rep["unreachable"] += 1
        return
    if len(names) and float(np.min(geo)) <= cfg.fit_distance:
        rep["matched"] += 1
        return
    name = b.new_id("f")
    b.g.add_node(name, position=np.asarray(p, np.float64), kind="fit", fixed=True, count=1)
    rep["added"] += 1
    if not len(names):
        return
    near = np.argsort(_hdist(pos, p), kind="stable")
    links = [names[k] for k in near if _hdist(pos[k], p) <= cfg.fit_connect_range and nm.unobstructed(p, pos[k])]
    for m in links[: cfg.fit_max_edges]:
        b.g.add_edge(name, m)
    if not links:
        b.g.add_edge(name, names[int(np.nanargmin(np.where(np.isfinite(geo), geo, np.nan)))])  # detoured by repair()
