"""Teacher actions (docs/experiments.md §2), one `Oracle` per episode (it keeps the episode's progress).

- graph (`graph`, `mp3d-graph`, `graph-select`): Dijkstra lengths to the goal node over edge 'weight'. `graph`:
  the candidate minimising weight(node, candidate) + dijkstra(candidate) (the next node of a shortest path);
  STOP at the goal node. `graph-select` (the agent walks between nodes): the oracle walks the Dijkstra path node
  by node: it keeps a target node (first the node nearest the start), passes to the target's next node on a
  shortest path once the agent is within one 0.25 m step of it, and picks the candidate that is the target (else
  the candidate whose direction is closest to the target's); STOP when the reached target is the goal node. 
  STALL_DECISIONS decisions in a row without getting STALL_PROGRESS closer to the target (a wall, a slide) count
  as reaching it.
  Keeping the target avoids the ping-pong of re-choosing from the nearest node, which flips between two nodes
  half-way along an edge.
- continuous R2R (`fixed-select:D`, `predictor[-aug]`): each candidate is simulated with the agent's motion rule
  (`execution.simulate`, the env is not moved); the one ending at the least geodesic distance to the goal;
  STOP when the agent's geodesic distance is < ORACLE_STOP_RADIUS (1.5 m), and also when it is < SUCCESS_RADIUS
  (3 m) and no candidate gets closer (large fixed distances would otherwise jump back and forth over the goal).
- continuous RxR (dataset="rxr"): the reference path is resampled every RXR_RESAMPLE m; from the progress so far,
  the sub-goal is the last point of the first run of resampled points within RXR_RING (3 m) geodesic of the agent,
  i.e. where the path ahead leaves the 3 m ring (a later stretch of the path that comes back near the agent is
  not taken); the previous sub-goal when no point is within the ring. The candidate minimising
  geodesic(end, sub-goal) + the horizontal distance it actually travels; STOP when the sub-goal is the path's
  last point and the agent is < 1.5 m (geodesic) from the goal.
- follower (`lowlevel`, `fixed:D`): `ShortestPathFollower.next_action` (environment/follower.py) on the env's
  motion model; goal radius 0.5 m (the R2R-CE `_gt` files) for `lowlevel`, max(0.5, D / 2) for `fixed:D`, so a
  D-metre FORWARD can land inside it instead of oscillating around the goal. `fixed:D` also checks the follower's
  FORWARD with the real D-metre move (simulated): if it does not get closer, the oracle turns towards the
  heading (a whole number of turns) whose D-move gets closest; if none does, towards the first move of the best
  pair of D-moves (first moves: the FIXED_LOOKAHEAD best); if no pair gets closer either, STOP.
- graph-follower (`graph-teleport`): the follower on the graph: among the headings reachable by whole 15 deg turns,
  the one whose FORWARD teleports to the neighbour with the least weight + dijkstra (fewest turns on ties):
  FORWARD if it is the current heading, else a turn towards it; STOP at the goal node. (A neighbour hidden behind
  a better-aligned one is never chosen, so the oracle cannot oscillate trying to face it.)
Unreachable candidates (inf geodesic / no graph path) are never chosen; when every candidate is unreachable,
the oracle says STOP. Nothing here raises on inf.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Hashable

import networkx as nx
import numpy as np

from vlnrepro.agents.action_spaces import FORWARD_STEP, GRAPH_TELEPORT_TOLERANCE_DEG, GRAPH_TELEPORT_TURN_DEG, ActionSpace
from vlnrepro.agents.candidates import nearest_node, node_position, relative_polar
from vlnrepro.agents.execution import aligned_neighbour, simulate
from vlnrepro.agents.types import Candidates
from vlnrepro.environment.agent import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT, wrap_angle
from vlnrepro.environment.env import AgentState, Env
from vlnrepro.environment.follower import FollowerConfig, ShortestPathFollower
from vlnrepro.environment.geodesic import DistanceField

ORACLE_STOP_RADIUS = 1.5
RXR_RING = 3.0
RXR_RESAMPLE = 0.25  # metres between resampled reference-path points
FOLLOWER_GOAL_RADIUS = 0.5
STALL_PROGRESS = 0.05  # graph-select: getting less than this closer to the target node is no progress ...
STALL_DECISIONS = 4  # ... and this many decisions without progress count as reaching it
SUCCESS_RADIUS = 3.0  # metres (metrics: success = STOP within 3 m)
MIN_MOVE = 0.1  # continuous teachers: a candidate whose execution moves less than this is blocked; never chosen while another moves
FIXED_LOOKAHEAD = 4  # fixed:D: first moves tried by the two-move look-ahead when no single D-move gets closer
DATASETS = ("r2r", "rxr")


def argmin_finite(costs: np.ndarray, stop_index: int) -> int:
    """Index of the least finite cost (first on ties), or stop_index when none is finite."""
    c = np.asarray(costs, np.float64).reshape(-1)
    finite = np.isfinite(c)
    if not finite.any():
        return stop_index
    return int(np.argmin(np.where(finite, c, np.inf)))


def resample_path(path: np.ndarray, spacing: float = RXR_RESAMPLE) -> np.ndarray:
    """Points along a polyline (N, 3) at most `spacing` apart (the vertices kept)."""
    p = np.asarray(path, np.float64).reshape(-1, 3)
    out = [p[:1]]
    for a, b in zip(p[:-1], p[1:]):
        n = max(1, math.ceil(float(np.linalg.norm(b - a)) / spacing))
        t = (np.arange(1, n + 1) / n)[:, None]
        out.append(a + t * (b - a))
    return np.concatenate(out) if len(p) else p


def field_distance(env: Env, p: np.ndarray, fld: DistanceField) -> float:
    """Geodesic distance p -> the field's goal, also for points the motion model accepts off the island grid.

    The motion model accepts a position by interpolated clearance while the island grid labels cells by their
    centres, so a sliding agent can end in a cell labelled -1 where `Geodesic` answers inf; such a point is
    snapped onto the goal's island (within the geodesic snap distance) and the gap added.
    """
    d = env.geo.distance_to_field(p, fld)
    if math.isfinite(d) or not env.navmesh.is_navigable(p):
        return d
    q = env.navmesh.snap(p, island=fld.island)
    gap = float(np.hypot(q[0] - p[0], q[2] - p[2]))
    if gap > env.geo.config.snap_distance:
        return math.inf
    return env.geo.distance_to_field(q, fld) + gap


def on_island(env: Env, p: np.ndarray, fld: DistanceField) -> np.ndarray:
    """p, or its snap onto the field's island when only the snapped point has a finite distance (see field_distance)."""
    if math.isfinite(env.geo.distance_to_field(p, fld)) or not math.isfinite(field_distance(env, p, fld)):
        return np.asarray(p, np.float64)
    return env.navmesh.snap(p, island=fld.island)


def goal_distances(env: Env, points: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """field_distance of many points (N, 3) to goal (all inf when the goal is off the map)."""
    fld = env.geo.field(np.asarray(goal, np.float64))
    pts = np.asarray(points, np.float64).reshape(-1, 3)
    if fld is None:
        return np.full(len(pts), math.inf)
    return np.array([field_distance(env, p, fld) for p in pts])


def snapped_geodesic(env: Env) -> Callable[[np.ndarray, np.ndarray], float]:
    """dist(a, b): geodesic a -> b, a position just off the walkable cells (after a slide) snapped onto b's island as
    the oracles do (field_distance); inf only when b is off the map or a has no island near it."""
    return lambda a, b: float(goal_distances(env, np.asarray(a, np.float64)[None], b)[0])


def moving(start: np.ndarray, ends: np.ndarray, min_move: float = MIN_MOVE) -> np.ndarray:
    """Which simulated executions move the agent at least min_move metres (horizontally) from start."""
    e = np.asarray(ends, np.float64).reshape(-1, 3)
    return np.hypot(e[:, 0] - start[0], e[:, 2] - start[2]) >= min_move


def grid_point(env: Env, p: np.ndarray, window: int = 3) -> np.ndarray:
    """p if it lies on an island cell, else the centre of the nearest island cell within `window` cells (else p)."""
    nm = env.navmesh
    p = np.asarray(p, np.float64)
    if nm.island_of(p) >= 0:
        return p
    i, j = (int(v) for v in nm.world_to_grid(p))
    i0, j0 = max(i - window, 0), max(j - window, 0)
    sub = nm.islands[i0:i + window + 1, j0:j + window + 1]
    cells = np.argwhere(sub >= 0) + np.array([i0, j0])
    if not len(cells):
        return p
    centres = nm.grid_to_world(cells)
    return centres[int(np.argmin(np.hypot(centres[:, 0] - p[0], centres[:, 2] - p[2])))]


def distances_from(env: Env, p: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Geodesic distances from p to many points (one distance field at p; geodesics are symmetric)."""
    src = grid_point(env, p)
    fld = env.geo.field(src)
    pts = np.asarray(points, np.float64).reshape(-1, 3)
    if fld is None:
        return np.full(len(pts), math.inf)
    gap = float(np.hypot(src[0] - p[0], src[2] - p[2]))
    return np.array([field_distance(env, q, fld) for q in pts]) + gap


class _RememberingFollower(ShortestPathFollower):
    """The follower, remembering its path target for the last (position, field): a turn in place asks the same
    question again and gets the same answer without another string pull."""

    def __init__(self, *args: Any, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self._last: tuple[bytes, DistanceField, np.ndarray] | None = None

    def _target(self, p: np.ndarray, fld: DistanceField) -> np.ndarray:
        """ShortestPathFollower._target, computed once per exact position and field."""
        key = np.asarray(p, np.float64).tobytes()
        if self._last is None or self._last[0] != key or self._last[1] is not fld:
            self._last = (key, fld, super()._target(p, fld))
        return self._last[2]


class Oracle:
    """The teacher of one action space for one episode (module doc); `act` gives the teacher's choice."""

    def __init__(self, space: ActionSpace, env: Env, goal: np.ndarray, *, graph: nx.Graph | None = None,
                 goal_node: Hashable | None = None, reference_path: np.ndarray | None = None, dataset: str = "r2r"):
        if dataset not in DATASETS:
            raise ValueError(f"Oracle: dataset must be one of {DATASETS}, got {dataset!r}")
        if space.oracle in ("graph", "graph-follower") and graph is None:
            raise ValueError(f"Oracle for {space.name!r}: needs the graph")
        if dataset == "rxr" and space.oracle == "continuous" and reference_path is None:
            raise ValueError(f"Oracle for {space.name!r} (rxr): needs the reference path")
        self.space, self.env, self.graph, self.dataset = space, env, graph, dataset
        self.goal = np.asarray(goal, np.float64).reshape(3)
        self.goal_node = goal_node
        if graph is not None and goal_node is None:
            self.goal_node = nearest_node(graph, self.goal, env.navmesh)
        self._dijkstra: dict[Hashable, float] | None = None
        self._commit: float | None = None
        self._walker: _RememberingFollower | None = None
        self._target: Hashable | None = None  # graph-select: the node being walked to
        self._best_gap, self._stalls = math.inf, 0  # graph-select: closest approach to the target, decisions since
        self._ref = None if reference_path is None else resample_path(reference_path)
        self.progress = 0  # rxr: index of the current sub-goal in the resampled reference path
        self.subgoal: np.ndarray | None = None

    # ------------------------------------------------------------------ graph
    def graph_distance(self, node: Hashable) -> float:
        """Dijkstra length node -> goal node over edge 'weight' (inf when disconnected)."""
        if self._dijkstra is None:
            self._dijkstra = dict(nx.single_source_dijkstra_path_length(self.graph, self.goal_node, weight="weight"))
        return float(self._dijkstra.get(node, math.inf))

    def _edge(self, u: Hashable, v: Hashable) -> float:
        """Edge weight u-v (horizontal distance if the edge has none)."""
        w = self.graph.get_edge_data(u, v, default={}).get("weight")
        if w is None:
            w = float(np.hypot(*(node_position(self.graph, u) - node_position(self.graph, v))[[0, 2]]))
        return float(w)

    def _current_node(self, node: Hashable | None) -> Hashable:
        """The agent's node: given, or the node nearest the agent."""
        return nearest_node(self.graph, self.env.state.position, self.env.navmesh) if node is None else node

    def _next_node(self, u: Hashable) -> Hashable | None:
        """The neighbour of u on a shortest graph path to the goal node (None when u is it or it is unreachable)."""
        if u == self.goal_node:
            return None
        nbrs = sorted(self.graph.neighbors(u), key=str)
        i = argmin_finite(np.array([self._edge(u, n) + self.graph_distance(n) for n in nbrs]), -1)
        return None if i < 0 else nbrs[i]

    def _graph_choice(self, cands: Candidates, node: Hashable | None) -> int:
        """Dijkstra teacher of graph / mp3d-graph (the next node of a shortest path; STOP at the goal node)."""
        u = self._current_node(node)
        if u == self.goal_node:
            return cands.stop_index
        costs = [self._edge(u, n) + self.graph_distance(n) for n in cands.payload]
        return argmin_finite(np.array(costs), cands.stop_index)

    def _target_reached(self, p: np.ndarray) -> bool:
        """graph-select: within one step of the target node, or STALL_DECISIONS decisions without getting closer."""
        gap = float(np.hypot(*(node_position(self.graph, self._target) - p)[[0, 2]]))
        if gap <= FORWARD_STEP + 1e-9:
            return True
        if gap < self._best_gap - STALL_PROGRESS:
            self._best_gap, self._stalls = gap, 0
        else:
            self._stalls += 1
        return self._stalls >= STALL_DECISIONS

    def _graph_select_choice(self, cands: Candidates) -> int:
        """graph-select: walk the Dijkstra path node by node (the target node is kept until reached)."""
        p = self.env.state.position
        if self._target is None:
            self._target = self._current_node(None)
        for _ in range(self.graph.number_of_nodes()):  # pass every node reached (or stalled at); bounded
            if not self._target_reached(p):
                break
            nxt = self._next_node(self._target)
            if nxt is None:
                return cands.stop_index
            self._target, self._best_gap, self._stalls = nxt, math.inf, 0
        if not math.isfinite(self.graph_distance(self._target)):
            return cands.stop_index
        if self._target in cands.payload:
            return cands.payload.index(self._target)
        angle, _ = relative_polar(p, self.env.state.heading, node_position(self.graph, self._target)[None])
        off = np.abs((cands.angle - angle[0] + np.pi) % (2 * np.pi) - np.pi)
        return int(np.argmin(off)) if cands.k else cands.stop_index

    def _graph_follower(self, node: Hashable | None) -> int:
        """graph-teleport: over the headings reachable by 15 deg turns, the one whose FORWARD reaches the best node."""
        u = self._current_node(node)
        if u == self.goal_node:
            return STOP
        h, turn = self.env.state.heading, math.radians(self.space.turn_deg or GRAPH_TELEPORT_TURN_DEG)
        tol = math.radians(GRAPH_TELEPORT_TOLERANCE_DEG)
        k_max = int(math.floor(math.pi / turn + 1e-9))
        best, best_key = None, (math.inf, math.inf)
        for k in sorted(range(-k_max, k_max + 1), key=abs):
            v = aligned_neighbour(self.graph, u, wrap_angle(h + k * turn), tol)
            key = (math.inf, abs(k)) if v is None else (self._edge(u, v) + self.graph_distance(v), abs(k))
            if key < best_key:
                best, best_key = k, key
        if best is None or not math.isfinite(best_key[0]):
            return STOP
        return MOVE_FORWARD if best == 0 else (TURN_LEFT if best > 0 else TURN_RIGHT)

    # ------------------------------------------------------------------ continuous
    def _update_subgoal(self) -> np.ndarray:
        """RxR sub-goal: where the path ahead first leaves the RXR_RING geodesic ring (module doc); else the last one."""
        p = self.env.state.position
        ahead = self._ref[self.progress:]
        far = np.hypot(ahead[:, 0] - p[0], ahead[:, 2] - p[2]) > RXR_RING  # geodesic >= horizontal distance
        if not far.all():
            i0 = int(np.argmin(far))
            end = i0 + int(np.argmax(far[i0:])) if far[i0:].any() else len(ahead)
            d = distances_from(self.env, p, ahead[i0:end])
            inside = np.isfinite(d) & (d <= RXR_RING)
            run = len(inside) if inside.all() else int(np.argmin(inside))
            if run:
                self.progress += i0 + run - 1
                self.subgoal = self._ref[self.progress]
        if self.subgoal is None:
            self.subgoal = self._ref[self.progress]
        return self.subgoal

    def _continuous_choice(self, cands: Candidates) -> int:
        """R2R / RxR teacher over simulated candidate executions."""
        env, start = self.env, self.env.state.position
        d_now = float(goal_distances(env, start, self.goal)[0])
        if self.dataset == "r2r":
            if d_now < ORACLE_STOP_RADIUS:
                return cands.stop_index
            ends = np.array([simulate(self.space, env, cands, i).position for i in range(cands.k)]).reshape(-1, 3)
            d = goal_distances(env, ends, self.goal)
            if d_now < SUCCESS_RADIUS and not np.any(d < d_now):
                return cands.stop_index
            moves = moving(start, ends)
            return argmin_finite(np.where(moves, d, np.inf) if moves.any() else d, cands.stop_index)
        sub = self._update_subgoal()
        if self.progress == len(self._ref) - 1 and d_now < ORACLE_STOP_RADIUS:
            return cands.stop_index
        results = [simulate(self.space, env, cands, i) for i in range(cands.k)]
        ends = np.array([r.position for r in results]).reshape(-1, 3)
        costs = goal_distances(env, ends, sub) + np.array([r.travelled(start) for r in results])
        moves = moving(start, ends)
        return argmin_finite(np.where(moves, costs, np.inf) if moves.any() else costs, cands.stop_index)

    def _follower(self) -> int:
        """Shortest-path follower's next action (goal radius per module doc); fixed:D checks its D-metre FORWARD."""
        fld = self.env.geo.field(self.goal)
        if fld is None:
            return STOP
        radius = max(FOLLOWER_GOAL_RADIUS, (self.space.forward_distance or FORWARD_STEP) / 2)
        if self._walker is None:
            self._walker = _RememberingFollower(self.env.motion, self.env.geo, FollowerConfig(goal_radius=radius))
        follower = self._walker
        s = self.env.state
        committed = self._commit is not None
        action, self._commit = follower.next_action(on_island(self.env, s.position, fld), s.heading, fld, self._commit)
        if action != MOVE_FORWARD or (self.space.n_forward_steps or 1) <= 1 or committed:
            return int(action)
        return self._fixed_forward(fld)

    def _fixed_forward(self, fld: DistanceField) -> int:
        """fixed:D: FORWARD if the D-metre move gets closer, else turn to the best heading (module doc)."""
        env, s = self.env, self.env.state
        d_now = field_distance(env, s.position, fld)
        if field_distance(env, self._forward_end(s.position, s.heading), fld) < d_now - 1e-3:
            return MOVE_FORWARD
        turn = env.agent.turn_angle
        k_max = int(math.floor(math.pi / turn + 1e-9))
        ks = sorted(range(-k_max, k_max + 1), key=abs)  # +-180 deg twice when turns divide it: harmless
        ends = {k: self._forward_end(s.position, wrap_angle(s.heading + k * turn)) for k in ks}
        one = {k: field_distance(env, q, fld) for k, q in ends.items()}
        best = min(ks, key=lambda k: (one[k], abs(k)))
        if not one[best] < d_now - 1e-3:
            best = self._two_moves(ks, ends, one, d_now, fld)
            if best is None:
                return STOP
        if best == 0:
            return MOVE_FORWARD
        self._commit = wrap_angle(s.heading + best * turn)
        return TURN_LEFT if best > 0 else TURN_RIGHT

    def _two_moves(self, ks: list[int], ends: dict[int, np.ndarray], one: dict[int, float], d_now: float,
                   fld: DistanceField) -> int | None:
        """The first heading of the best pair of D-moves (first moves limited to the FIXED_LOOKAHEAD closest), if it gets closer."""
        env, h, turn = self.env, self.env.state.heading, self.env.agent.turn_angle
        moved = [k for k in ks if math.isfinite(one[k]) and np.hypot(*(ends[k] - env.state.position)[[0, 2]]) > 1e-3]
        firsts = sorted(moved, key=lambda k: (one[k], abs(k)))[:FIXED_LOOKAHEAD]
        best, best_d = None, d_now - 1e-3
        for k in firsts:
            d2 = min(field_distance(env, self._forward_end(ends[k], wrap_angle(h + j * turn)), fld) for j in ks)
            if d2 < best_d:
                best, best_d = k, d2
        return best

    def _forward_end(self, position: np.ndarray, heading: float) -> np.ndarray:
        """Where this space's FORWARD would end from a pose (simulated; env unchanged)."""
        return simulate(self.space, self.env, None, MOVE_FORWARD, pose=AgentState(position, heading)).position

    # ------------------------------------------------------------------ public
    def act(self, candidates: Candidates | None = None, node: Hashable | None = None) -> int:
        """The teacher's choice: an index into candidates (STOP = last) or a low-level action id."""
        kind = self.space.oracle
        if kind in ("graph", "continuous"):
            if candidates is None:
                raise ValueError(f"Oracle for {self.space.name!r}: needs the candidates")
            if kind == "continuous":
                return self._continuous_choice(candidates)
            if self.space.source == "graph-position":
                return self._graph_select_choice(candidates)
            return self._graph_choice(candidates, node)
        return self._graph_follower(node) if kind == "graph-follower" else self._follower()


def oracle_action(space: ActionSpace, env: Env, candidates: Candidates | None, goal: np.ndarray, *,
                  graph: nx.Graph | None = None, goal_node: Hashable | None = None, reference_path: np.ndarray | None = None,
                  dataset: str = "r2r", node: Hashable | None = None, progress_state: Oracle | None = None) -> int:
    """One teacher choice; pass the episode's `Oracle` as progress_state to keep RxR progress / follower commitments."""
    oracle = progress_state if progress_state is not None else Oracle(
        space, env, goal, graph=graph, goal_node=goal_node, reference_path=reference_path, dataset=dataset)
    return oracle.act(candidates, node)
