"""The one executor (docs/experiments.md §1): run a choice of an action space through an `Env`, or simulate it.

A choice is first planned on the env's own `MotionModel` (deterministic, the env is not touched), as a list of
low-level operations (`TurnBy` / MOVE_FORWARD / teleports); `execute` then replays the plan through `Env.step` /
`Env.teleport`, so `Env.path_so_far` and the returned sub-steps agree, and `simulate` (used by the oracles to
score candidates) returns exactly what `execute` would do.

- teleport (`graph`, `mp3d-graph`): teleport to the candidate node, facing the direction travelled; one sub-step.
- walk (`graph-select`, `fixed-select:D`, `predictor[-aug]`): turn RIGHT by the candidate angle, then
  int(distance / 0.25) forward steps with the agent's sliding rule (Env/MotionModel, AgentConfig.allow_sliding).
- physics (`lowlevel`, `fixed:D`): STOP / TURN_LEFT / TURN_RIGHT (the agent's turn angle) / FORWARD = one step
  (`lowlevel`) or D / 0.25 steps (`fixed:D`, which walks like a select space, escape included).
- graph-teleport: turns of 15 deg; FORWARD teleports to the neighbour of the agent's node whose direction is
  within 15 deg (half a view) of the heading (the closest one), heading kept; with none, the agent stays
  (`collided` = True, no sub-step).

Deadlock escape (agents without sliding, i.e. RXR_AGENT; walks only, not the single `lowlevel` step): a forward
sub-step is *stuck* when it collides and moves less than STUCK_MOVE (without sliding a blocked step does not move
at all). The routine then probes the headings offset by ESCAPE_PROBES_DEG (30 deg right, 30 left, 60 right,
60 left, 90 right, 90 left) and takes the first whose forward step moves at least ESCAPE_MIN_MOVE * 0.25 m: turn
to it, step, turn back to the walk's heading (one sub-step, marked collided; `escapes` += 1). When no probe
moves, the blocked attempt is recorded and the rest of the walk is skipped (the same pose would be stuck again).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Hashable

import networkx as nx
import numpy as np

from vlnrepro.agents.action_spaces import GRAPH_TELEPORT_TOLERANCE_DEG, ActionSpace, forward_steps
from vlnrepro.agents.candidates import node_position, nearest_node, relative_polar
from vlnrepro.agents.types import SELECT, Candidates
from vlnrepro.environment.agent import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT, TurnBy, wrap_angle
from vlnrepro.environment.env import AgentState, Env
from vlnrepro.environment.motion import MotionModel

ESCAPE_PROBES_DEG = (30.0, -30.0, 60.0, -60.0, 90.0, -90.0)  # clockwise-positive offsets from the blocked heading
ESCAPE_MIN_MOVE = 0.5  # a probe is taken if its forward step moves >= this fraction of forward_step
STUCK_MOVE = 0.01  # metres: a colliding forward step that moves less than this is stuck


@dataclass(frozen=True)
class SubStep:
    """One recorded position: after a 0.25 m forward sub-step or a teleport."""

    position: np.ndarray
    heading: float
    collided: bool


@dataclass(frozen=True)
class ExecutionResult:
    """What a choice did: its sub-steps (start excluded), final pose, STOP, escapes fired, node reached (graph spaces)."""

    steps: tuple[SubStep, ...]
    position: np.ndarray
    heading: float
    stopped: bool = False
    escapes: int = 0
    node: Hashable | None = None
    collided: bool = False
    n_actions: int = 0  # low-level operations applied (turns, forward steps, teleports)

    @property
    def positions(self) -> list[np.ndarray]:
        """Position after every sub-step."""
        return [s.position for s in self.steps]

    @property
    def collisions(self) -> list[bool]:
        """Collision flag of every sub-step."""
        return [s.collided for s in self.steps]

    def travelled(self, start: np.ndarray) -> float:
        """Horizontal length of the path start -> sub-steps."""
        pts = np.array([np.asarray(start, np.float64)] + self.positions)
        return float(np.hypot(*np.diff(pts[:, [0, 2]], axis=0).T).sum()) if len(pts) > 1 else 0.0


@dataclass(frozen=True)
class _Teleport:
    """A planned teleport."""

    position: np.ndarray
    heading: float


class _Planner:
    """Simulates low-level operations on a MotionModel from a pose, recording them for replay."""

    def __init__(self, motion: MotionModel, position: np.ndarray, heading: float):
        self.motion, self.p, self.h = motion, np.asarray(position, np.float64).copy(), float(heading)
        self.ops: list[Any] = []
        self.steps: list[SubStep] = []
        self.escapes = 0
        self.collided = False

    def act(self, action: Any) -> bool:
        """Apply one low-level action; returns its collision flag (forward steps are recorded as sub-steps)."""
        r = self.motion.apply(self.p, self.h, action)
        self.ops.append(action)
        self.p, self.h = r.position, r.heading
        if not isinstance(action, TurnBy) and int(action) == MOVE_FORWARD:
            self.steps.append(SubStep(self.p.copy(), self.h, r.collided))
            self.collided |= r.collided
        return r.collided

    def teleport(self, position: np.ndarray, heading: float) -> None:
        """Teleport (snapped onto the map as Env.teleport does)."""
        p = _placed(self.motion, position)
        h = float(math.remainder(heading, 2 * math.pi))
        self.ops.append(_Teleport(p, h))
        self.p, self.h = p, h
        self.steps.append(SubStep(p.copy(), h, False))

    def result(self, stopped: bool = False, node: Hashable | None = None) -> ExecutionResult:
        """The ExecutionResult of what was planned."""
        return ExecutionResult(tuple(self.steps), self.p.copy(), self.h, stopped, self.escapes, node, self.collided, len(self.ops))


def _placed(motion: MotionModel, position: np.ndarray) -> np.ndarray:
    """Where Env places the agent for a requested position (snapped when off the map, else on the floor)."""
    nm = motion.navmesh
    p = np.asarray(position, np.float64).reshape(3)
    if not nm.is_navigable(p):
        return nm.snap(p)
    return np.array([p[0], float(nm.floor_height(p)), p[2]])


def _escape_offset(motion: MotionModel, p: np.ndarray, h: float) -> float | None:
    """First probe offset (radians, clockwise) whose forward step moves >= ESCAPE_MIN_MOVE steps; None if none."""
    need = ESCAPE_MIN_MOVE * motion.agent.forward_step
    for deg in ESCAPE_PROBES_DEG:
        q, _ = motion.forward(p, wrap_angle(h - math.radians(deg)))
        if math.hypot(q[0] - p[0], q[2] - p[2]) >= need:
            return math.radians(deg)
    return None


def _walk(plan: _Planner, n_steps: int, escape: bool) -> None:
    """n forward sub-steps along the current heading, with the deadlock escape when enabled (module doc)."""
    for _ in range(n_steps):
        r = plan.motion.apply(plan.p, plan.h, MOVE_FORWARD)
        stuck = r.collided and math.hypot(r.position[0] - plan.p[0], r.position[2] - plan.p[2]) < STUCK_MOVE
        if not (escape and stuck):
            plan.act(MOVE_FORWARD)
            continue
        off = _escape_offset(plan.motion, plan.p, plan.h)
        if off is None:
            plan.act(MOVE_FORWARD)  # the blocked attempt, recorded; the rest would be stuck the same way
            return
        plan.escapes += 1
        plan.act(TurnBy.clockwise(off))
        plan.act(MOVE_FORWARD)
        plan.act(TurnBy.clockwise(-off))
        plan.steps[-1] = SubStep(plan.steps[-1].position, plan.h, True)
        plan.collided = True


def _escape_enabled(env: Env) -> bool:
    """The deadlock escape runs for agents without sliding."""
    return not env.agent.allow_sliding


def _plan_select(space: ActionSpace, env: Env, candidates: Candidates, choice: int,
                 s: AgentState) -> tuple[_Planner, Hashable | None]:
    """Plan a candidate choice from pose s -> (planner, node reached by a teleport or None)."""
    plan = _Planner(env.motion, s.position, s.heading)
    if not 0 <= choice <= candidates.k:
        raise IndexError(f"{space.name}: choice {choice} out of range 0..{candidates.k} (STOP = {candidates.k})")
    if choice == candidates.stop_index:
        return plan, None
    angle = float(candidates.angle[choice])
    if space.execution == "teleport":
        target = candidates.positions[choice]
        if not np.all(np.isfinite(target)):
            raise ValueError(f"{space.name}: candidate {choice} has no position to teleport to")
        plan.teleport(target, s.heading - angle)
        return plan, candidates.payload[choice] if candidates.payload else None
    plan.act(TurnBy.clockwise(angle))
    _walk(plan, forward_steps(float(candidates.distance[choice])), _escape_enabled(env))
    return plan, None


def aligned_neighbour(graph: nx.Graph, node: Hashable, heading: float, tolerance: float) -> Hashable | None:
    """The neighbour of node whose direction is closest to heading, if within tolerance (radians); else None."""
    nbrs = sorted(graph.neighbors(node), key=str)
    if not nbrs:
        return None
    pos = np.array([node_position(graph, n) for n in nbrs])
    angle, dist = relative_polar(node_position(graph, node), heading, pos)
    off = np.abs((angle + np.pi) % (2 * np.pi) - np.pi)
    off[dist < 1e-6] = np.inf
    i = int(np.argmin(off))
    return nbrs[i] if off[i] <= tolerance + 1e-9 else None


def _plan_lowlevel(space: ActionSpace, env: Env, action: int, graph: nx.Graph | None, node: Hashable | None,
                   s: AgentState) -> tuple[_Planner, Hashable | None]:
    """Plan a low-level action of lowlevel / fixed:D / graph-teleport from pose s -> (planner, node afterwards)."""
    plan = _Planner(env.motion, s.position, s.heading)
    if action not in (STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT):
        raise ValueError(f"{space.name}: unknown low-level action {action!r} (expected 0..3)")
    if space.execution == "graph-teleport":
        if graph is None:
            raise ValueError(f"{space.name}: needs a graph")
        node = nearest_node(graph, s.position, env.navmesh) if node is None else node
    if action in (TURN_LEFT, TURN_RIGHT):
        if space.turn_deg is None:
            plan.act(action)
        else:
            plan.act(TurnBy(math.radians(space.turn_deg) * (1 if action == TURN_LEFT else -1)))
    elif action == MOVE_FORWARD and space.execution == "graph-teleport":
        v = aligned_neighbour(graph, node, s.heading, math.radians(GRAPH_TELEPORT_TOLERANCE_DEG))
        if v is None:
            plan.collided = True
        else:
            plan.teleport(node_position(graph, v), s.heading)
            node = v
    elif action == MOVE_FORWARD:
        n = forward_steps(space.forward_distance or env.agent.forward_step)
        _walk(plan, n, escape=_escape_enabled(env) and n > 1)
    return plan, node


def _plan(space: ActionSpace, env: Env, candidates: Candidates | None, choice: int, graph: nx.Graph | None,
          node: Hashable | None, pose: AgentState | None = None) -> tuple[ExecutionResult, list[Any]]:
    """Plan any choice from pose (default: the env's state) -> (its result, the low-level operations realising it)."""
    choice, s = int(choice), env.state if pose is None else pose
    if space.kind == SELECT:
        if candidates is None:
            raise ValueError(f"{space.name}: a select action space needs the candidates the choice indexes")
        plan, reached = _plan_select(space, env, candidates, choice, s)
        return plan.result(stopped=choice == candidates.stop_index, node=reached), plan.ops
    plan, reached = _plan_lowlevel(space, env, choice, graph, node, s)
    return plan.result(stopped=choice == STOP, node=reached), plan.ops


def simulate(space: ActionSpace, env: Env, candidates: Candidates | None, choice: int, *, graph: nx.Graph | None = None,
             node: Hashable | None = None, pose: AgentState | None = None) -> ExecutionResult:
    """What executing `choice` from pose (default: env's state) would do, without changing env (same as `execute`)."""
    return _plan(space, env, candidates, choice, graph, node, pose)[0]


def execute(space: ActionSpace, env: Env, candidates: Candidates | None, choice: int, *, graph: nx.Graph | None = None,
            node: Hashable | None = None) -> ExecutionResult:
    """Run `choice` (candidate index incl. STOP, or low-level action id) through env; returns its sub-steps."""
    result, ops = _plan(space, env, candidates, choice, graph, node)
    for op in ops:
        if isinstance(op, _Teleport):
            env.teleport(op.position, op.heading)
        else:
            env.step(op, render=False)
    s = env.state
    if not np.allclose(s.position, result.position, atol=1e-6):
        raise RuntimeError(f"{space.name}: env ended at {s.position}, the plan at {result.position} (non-deterministic motion?)")
    return result
