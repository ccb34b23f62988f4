"""Low-level motion: forward steps with cylinder collision (sliding or staying put) and turns."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vlnrepro.environment.agent import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT, Action, AgentConfig, TurnBy, wrap_angle
from vlnrepro.environment.navmesh import NavMesh


@dataclass(frozen=True)
class StepResult:
    """Outcome of one low-level action."""

    position: np.ndarray
    heading: float
    collided: bool


class MotionModel:
    """Moves the agent cylinder over a NavMesh's clearance field: a position is valid iff clearance >= radius."""

    def __init__(self, navmesh: NavMesh, agent: AgentConfig | None = None):
        self.navmesh = navmesh
        self.agent = agent if agent is not None else navmesh.agent
        if self.agent.radius > navmesh.config.max_clearance:
            raise ValueError("MotionModel: agent radius exceeds the NavMesh clearance cap")
        self._ds = navmesh.cell / 2

    def valid(self, xz: np.ndarray) -> np.ndarray:
        """Whether the cylinder fits at x-z point(s) (..., 2)."""
        return self.navmesh.clearance_at(xz) >= self.agent.radius

    def _advance(self, start: np.ndarray, delta: np.ndarray) -> tuple[np.ndarray, bool]:
        """Move start (2,) by delta (2,) until the first invalid point; (reached point, blocked)."""
        length = math.hypot(delta[0], delta[1])
        if length < 1e-12:
            return start, False
        n = max(1, math.ceil(length / self._ds))
        t = np.arange(1, n + 1) / n
        ok = self.valid(start[None] + t[:, None] * delta[None])
        if ok.all():
            return start + delta, False
        k = int(np.argmin(ok))
        t_lo = t[k - 1] if k > 0 else 0.0
        fine = t_lo + (t[k] - t_lo) * np.arange(1, 9) / 9  # refine the contact point
        ok_f = self.valid(start[None] + fine[:, None] * delta[None])
        if not ok_f[0]:
            return start + t_lo * delta, True
        last = int(np.argmin(ok_f)) - 1 if not ok_f.all() else len(fine) - 1
        return start + fine[last] * delta, True

    def _wall_normal(self, xz: np.ndarray) -> np.ndarray:
        """Unit gradient of the clearance field at xz (points away from the nearest obstacle)."""
        h = self._ds
        probe = xz[None] + np.array([[h, 0], [-h, 0], [0, h], [0, -h]])
        c = self.navmesh.clearance_at(probe)
        g = np.array([c[0] - c[1], c[2] - c[3]])
        n = float(np.hypot(*g))
        return g / n if n > 1e-12 else np.zeros(2)

    def try_step(self, start: np.ndarray, end: np.ndarray, allow_sliding: bool | None = None) -> tuple[np.ndarray, bool]:
        """Move from start toward end (3,) in the x-z plane; returns (final position on the floor, collided)."""
        slide = self.agent.allow_sliding if allow_sliding is None else allow_sliding
        s = np.asarray(start, np.float64)[[0, 2]]
        delta = np.asarray(end, np.float64)[[0, 2]] - s
        reached, blocked = self._advance(s, delta)
        if blocked and not slide:
            reached = s
        elif blocked:
            for _ in range(2):  # slide along the wall, twice for corners
                rest = s + delta - reached
                n = self._wall_normal(reached)
                into = float(rest @ n)
                if into >= 0 or not np.any(n):
                    break
                tangent = rest - into * n
                reached, again = self._advance(reached, tangent)
                if not again:
                    break
        return self._on_floor(reached, start), bool(blocked)

    def _on_floor(self, xz: np.ndarray, fallback: np.ndarray) -> np.ndarray:
        """(3,) position at xz on the floor (fallback's height if the map has none)."""
        p = np.array([xz[0], float(fallback[1]), xz[1]])
        y = float(self.navmesh.floor_height(p))
        if math.isfinite(y):
            p[1] = y
        return p

    def forward(self, position: np.ndarray, heading: float, distance: float | None = None) -> tuple[np.ndarray, bool]:
        """One forward step (default agent.forward_step) along heading; (new position, collided)."""
        d = self.agent.forward_step if distance is None else distance
        p = np.asarray(position, np.float64)
        end = p + d * np.array([-math.sin(heading), 0.0, -math.cos(heading)])
        return self.try_step(p, end)

    def turn(self, heading: float, yaw: float) -> float:
        """Heading after turning by yaw (positive = left), wrapped to [-pi, pi)."""
        return wrap_angle(heading + yaw)

    def apply(self, position: np.ndarray, heading: float, action: Action) -> StepResult:
        """Apply one low-level action (STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT or TurnBy)."""
        p = np.asarray(position, np.float64)
        if isinstance(action, TurnBy):
            return StepResult(p.copy(), self.turn(heading, action.yaw), False)
        a = int(action)
        if a == MOVE_FORWARD:
            q, c = self.forward(p, heading)
            return StepResult(q, heading, c)
        if a == TURN_LEFT:
            return StepResult(p.copy(), self.turn(heading, self.agent.turn_angle), False)
        if a == TURN_RIGHT:
            return StepResult(p.copy(), self.turn(heading, -self.agent.turn_angle), False)
        if a == STOP:
            return StepResult(p.copy(), heading, False)
        raise ValueError(f"unknown action {action!r} (expected 0..3 or TurnBy)")
