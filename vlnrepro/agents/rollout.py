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
from vlnrepro.agents.execution import execute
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


def _entry(position: np.ndarray, heading: float, stop: bool = False) -> dict[str, Any]:
    """One predictions-file entry."""
    return {"position": [float(v) for v in position], "heading": float(heading), "stop": bool(stop)}


def run_episode(space: ActionSpace, env: Env, policy: ChoiceFn, *, observe: Callable[[Env], Observation] = blank_observation,
                graph: nx.Graph | None = None, node: Hashable | None = None, predictor: Any = None,
                heatmap: Callable[[Observation], np.ndarray] | None = None, training: bool = False,
                rng: np.random.Generator | None = None) -> EpisodeResult:
    """Run from env's current state until STOP or the space's step limit (module doc)."""
    s = env.state
    traj = [_entry(s.position, s.heading)]
    if space.needs_graph and node is None:
        node = nearest_node(graph, s.position, env.navmesh)
    stopped, n, actions, collisions, escapes = False, 0, 0, 0, 0
    while n < space.max_steps and not stopped:
        obs = observe(env)
        cands = None
        if space.kind == SELECT:
            hm = heatmap(obs) if heatmap is not None and space.needs_predictor else None
            cands = build_candidates(space, obs, graph=graph, node=node, navmesh=env.navmesh, predictor=predictor,
                                     heatmap=hm, training=training, rng=rng)
        res = execute(space, env, cands, policy(obs, cands, node), graph=graph, node=node)
        n, actions, escapes = n + 1, actions + res.n_actions, escapes + res.escapes
        collisions += sum(res.collisions) + int(res.collided and not res.steps)
        node = res.node if res.node is not None else node
        traj += [_entry(st.position, st.heading) for st in res.steps]
        stopped = res.stopped
    if stopped:
        traj[-1]["stop"] = True
    return EpisodeResult(tuple(traj), stopped, n, actions, collisions, escapes)
