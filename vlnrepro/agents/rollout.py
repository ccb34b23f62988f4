"""One episode of any action space with any policy (oracle, random, a network): candidates -> choice -> execution.

The trajectory is the predictions-file list (docs/experiments.md §5): one entry per 0.25 m sub-step or teleport,
the start included, `stop` True on the last entry when the policy called STOP. The episode ends on STOP or after
`space.max_steps` decisions / low-level actions (action_spaces.py), whichever comes first.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Hashable

import networkx as nx
import numpy as np

from vlnrepro.agents.action_spaces import ActionSpace
from vlnrepro.agents.candidates import build_candidates, nearest_node
from vlnrepro.agents.execution import ExecutionResult, execute
from vlnrepro.agents.types import N_VIEWS, SELECT, Candidates, Observation
from vlnrepro.environment.env import Env

ChoiceFn = Callable[[Observation, Candidates | None, Hashable | None], int]


@dataclass(frozen=True)
class EpisodeResult:
    """Trajectory entries {"position": [x,y,z], "heading": h, "stop": bool}, counts, and whether STOP was called."""

    trajectory: tuple[dict[str, Any], ...]
    stopped: bool
    decisions: int
    actions: int
    collisions: int
    escapes: int

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) trajectory positions (start included)."""
        return np.array([e["position"] for e in self.trajectory], np.float64)


def blank_observation(env: Env, dim: int = 1) -> Observation:
    """An Observation of the env's pose with all-zero features (for oracles, which need no features)."""
    s = env.state
    z = np.zeros((N_VIEWS, dim), np.float32)
    return Observation(z, z, s.position, s.heading)


def trajectory_entry(position: np.ndarray, heading: float, stop: bool = False) -> dict[str, Any]:
    """One predictions-file entry."""
    return {"position": [float(v) for v in position], "heading": float(heading), "stop": bool(stop)}


@dataclass
class Tally:
    """What an episode in flight has done so far (run_episode's; the engine's Live extends it)."""

    trajectory: list[dict[str, Any]]
    node: Hashable | None = None
    done: bool = False
    stopped: bool = False
    decisions: int = 0
    actions: int = 0
    collisions: int = 0
    escapes: int = 0
    prev: Any = None  # previous choice's candidate features (select) or low-level action id + 1


def record_decision(tally: Tally, space: ActionSpace, res: ExecutionResult, prev: Any) -> None:
    """Add an executed decision to an episode: counters (a STOP is an action; a blocked step without sub-steps is a
    collision), node, sub-steps, previous action, and the end (STOP, or the space's decision limit). The one place
    this bookkeeping lives."""
    tally.decisions += 1
    tally.actions += res.n_actions + int(res.stopped)
    tally.escapes += res.escapes
    tally.collisions += sum(res.collisions) + int(res.collided and not res.steps)
    tally.node = res.node if res.node is not None else tally.node
    tally.trajectory += [trajectory_entry(st.position, st.heading) for st in res.steps]
    tally.prev = prev
    if res.stopped:
        tally.stopped = tally.done = True
        tally.trajectory[-1]["stop"] = True
    elif tally.decisions >= space.max_steps:
        tally.done = True


def run_episode(space: ActionSpace, env: Env, policy: ChoiceFn, *, observe: Callable[[Env], Observation] = blank_observation,
                graph: nx.Graph | None = None, node: Hashable | None = None, predictor: Any = None,
                heatmap: Callable[[Observation], np.ndarray] | None = None, training: bool = False,
                rng: np.random.Generator | None = None) -> EpisodeResult:
    """Run from env's current state until STOP or the space's step limit (module doc)."""
    s = env.state
    if space.needs_graph and node is None:
        node = nearest_node(graph, s.position, env.navmesh)
    t = Tally([trajectory_entry(s.position, s.heading)], node)
    while not t.done:
        obs = observe(env)
        cands = None
        if space.kind == SELECT:
            hm = heatmap(obs) if heatmap is not None and space.needs_predictor else None
            cands = build_candidates(space, obs, graph=graph, node=t.node, navmesh=env.navmesh, predictor=predictor,
                                     heatmap=hm, training=training, rng=rng)
        choice = policy(obs, cands, t.node)
        res = execute(space, env, cands, choice, graph=graph, node=t.node)
        record_decision(t, space, res, cands.features[choice] if cands is not None else choice + 1)
    return EpisodeResult(tuple(t.trajectory), t.stopped, t.decisions, t.actions, t.collisions, t.escapes)
