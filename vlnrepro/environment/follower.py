"""ShortestPathFollower: VLN-CE low-level actions that follow the geodesic shortest path to a goal.

Each step: STOP once the geodesic distance is within `goal_radius`; otherwise aim at the first vertex of the
string-pulled shortest path from the current position, turn (TURN_LEFT / TURN_RIGHT) until the heading is
within turn_angle/2 of it, then MOVE_FORWARD. A forward step that would make no progress (collision) is
replaced by turning to the heading whose simulated forward step decreases the geodesic distance most.
The R2R-CE `_gt` files were made with goal radius 0.5 m (their last locations lie 0.20-0.50 m from the goal).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from vlnrepro.environment.agent import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT, wrap_angle
from vlnrepro.environment.geodesic import DistanceField, Geodesic
from vlnrepro.environment.motion import MotionModel
from vlnrepro.environment.rotation import direction_to_heading


@dataclass(frozen=True)
class FollowerConfig:
    """Stopping radius, look-ahead along the descent path, and a step cap."""

    goal_radius: float = 0.5
    lookahead: float = 5.0  # metres of the descent path considered when choosing the next vertex
    max_actions: int = 1000


class ShortestPathFollower:
    """Greedy geodesic follower over a MotionModel (does not render; deterministic)."""

    def __init__(self, motion: MotionModel, geodesic: Geodesic, config: FollowerConfig = FollowerConfig()):
        self.motion, self.geodesic, self.config = motion, geodesic, config

    def _target(self, p: np.ndarray, fld: DistanceField) -> np.ndarray:
        """First vertex of the string-pulled path from p (the farthest visible point of the descent path)."""
        nm = self.geodesic.navmesh
        cell = nm.world_to_grid(p)
        i, j = int(cell[0]) - fld.i0, int(cell[1]) - fld.j0
        h, w = fld.values.shape
        if not (0 <= i < h and 0 <= j < w) or not np.isfinite(fld.values[i, j]):
            cell = nm.world_to_grid(nm.snap(p, island=fld.island))
            i, j = int(cell[0]) - fld.i0, int(cell[1]) - fld.j0
        n_max = int(self.config.lookahead / nm.cell) + 1
        cells = fld.descend(i, j, n_max + 1)
        pts = nm.grid_to_world(cells[:n_max])
        if len(cells) <= n_max:
            pts = np.concatenate([pts, fld.goal[None]])
        pulled = self.geodesic.string_pull(np.concatenate([p[None], pts]))
        return pulled[1] if len(pulled) > 1 else fld.goal

    def next_action(self, position: np.ndarray, heading: float, fld: DistanceField, commit: float | None = None) -> tuple[int, float | None]:
        """(next low-level action toward the goal of fld, heading committed to by an escape turn or None)."""
        d = self.geodesic.distance_to_field(position, fld)
        if not math.isfinite(d) or d <= self.config.goal_radius:
            return STOP, None
        if commit is not None:
            diff = wrap_angle(commit - heading)
            if abs(diff) < 1e-6:
                return MOVE_FORWARD, None
            return (TURN_LEFT if diff > 0 else TURN_RIGHT), commit
        target = self._target(position, fld)
        want = direction_to_heading(target[0] - position[0], target[2] - position[2])
        diff = wrap_angle(want - heading)
        if abs(diff) > self.motion.agent.turn_angle / 2 + 1e-9:
            return (TURN_LEFT if diff > 0 else TURN_RIGHT), None
        q, _ = self.motion.forward(position, heading)
        if self.geodesic.distance_to_field(q, fld) < d - 1e-3:
            return MOVE_FORWARD, None
        escape = self._escape_heading(position, heading, d, fld)
        if escape is None:
            return STOP, None
        return self.next_action(position, heading, fld, commit=escape)

    def _escape_heading(self, p: np.ndarray, heading: float, d: float, fld: DistanceField) -> float | None:
        """Among headings reachable by whole turns, the one whose forward step reduces the distance most."""
        turn = self.motion.agent.turn_angle
        k_max = int(math.floor(math.pi / turn + 1e-9))
        best, best_d = None, d - 1e-3
        for k in sorted(range(-k_max, k_max + 1), key=abs):
            h = heading + k * turn
            q, _ = self.motion.forward(p, h)
            dq = self.geodesic.distance_to_field(q, fld)
            if dq < best_d - 1e-6:
                best, best_d = wrap_angle(h), dq
        return best

    def follow(self, env_or_state: Any, goal: np.ndarray) -> tuple[list[int], list[np.ndarray]]:
        """(actions ending with STOP, locations = start + position after every MOVE_FORWARD), as R2R-CE _gt.

        env_or_state: an Env (its current state is read, not changed) or a (position, heading) pair.
        """
        if hasattr(env_or_state, "state"):
            p, h = np.array(env_or_state.state.position, float), float(env_or_state.state.heading)
        else:
            p, h = np.array(env_or_state[0], float), float(env_or_state[1])
        fld = self.geodesic.field(np.asarray(goal, float))
        actions: list[int] = []
        locations = [p.copy()]
        commit: float | None = None
        if fld is None:
            return [STOP], locations
        for _ in range(self.config.max_actions - 1):
            a, commit = self.next_action(p, h, fld, commit)
            if a == STOP:
                break
            res = self.motion.apply(p, h, a)
            actions.append(a)
            p, h = res.position, res.heading
            if a == MOVE_FORWARD:
                locations.append(p.copy())
        actions.append(STOP)
        return actions, locations
