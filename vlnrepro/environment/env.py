"""Env: one agent in one scene (docs/design.md §3): reset to an R2R-CE episode, low-level steps, waypoints, panoramas."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from vlnrepro.config import EnvConfig
from vlnrepro.environment.agent import MOVE_FORWARD, R2R_AGENT, Action, AgentConfig, TurnBy
from vlnrepro.environment.follower import FollowerConfig, ShortestPathFollower
from vlnrepro.environment.geodesic import Geodesic, GeodesicConfig
from vlnrepro.environment.motion import MotionModel
from vlnrepro.environment.navmesh import NavMesh
from vlnrepro.environment.rotation import heading_to_quaternion, quaternion_to_heading
from vlnrepro.io_utils import DataError
from vlnrepro.scenes.scene import Scene


@dataclass
class AgentState:
    """Where the agent stands (floor position (3,)) and faces (heading, radians)."""

    position: np.ndarray
    heading: float

    @property
    def rotation(self) -> np.ndarray:
        """Quaternion [x, y, z, w] of the heading."""
        return heading_to_quaternion(self.heading)


def _vec3(episode: Mapping[str, Any], key: str, size: int) -> np.ndarray:
    """Read a finite float vector field of an episode, or raise DataError naming it."""
    where = f"episode {episode.get('episode_id', '?')}"
    if key not in episode:
        raise DataError(where, key, "missing")
    v = np.asarray(episode[key], dtype=np.float64).reshape(-1)
    if v.shape != (size,) or not np.all(np.isfinite(v)):
        raise DataError(where, key, f"expected {size} finite numbers, got {episode[key]!r}")
    return v


class Env:
    """A continuous navigation environment over a Scene (navigability, motion, geodesics, lazy rendering)."""

    def __init__(self, scene: Scene, agent: AgentConfig = R2R_AGENT, env_cfg: EnvConfig = EnvConfig(), seed: int = 0,
                 navmesh: NavMesh | None = None, geodesic_cfg: GeodesicConfig = GeodesicConfig()):
        self.scene, self.agent, self.env_cfg = scene, agent, env_cfg
        self.rng = np.random.default_rng(seed)
        self.navmesh = navmesh if navmesh is not None else NavMesh(scene, agent, env_cfg.navmesh_cell)
        if self.navmesh.agent != agent:
            raise ValueError("Env: the given NavMesh was built for a different agent")
        self.motion = MotionModel(self.navmesh, agent)
        self.geo = Geodesic(self.navmesh, geodesic_cfg)
        self._renderer = None
        self._state: AgentState | None = None
        self._path: list[np.ndarray] = []
        self.previous_step_collided = False
        self.episode: Mapping[str, Any] | None = None

    # ---------------------------------------------------------------- state
    @property
    def state(self) -> AgentState:
        """Current agent state (a copy)."""
        if self._state is None:
            raise RuntimeError("Env: call reset(episode) or teleport(position, heading) first")
        return AgentState(self._state.position.copy(), self._state.heading)

    @property
    def path_so_far(self) -> list[np.ndarray]:
        """Every position visited since reset (start, each forward sub-step, each teleport), for TL / nDTW."""
        return [p.copy() for p in self._path]

    def _place(self, position: np.ndarray, heading: float) -> np.ndarray:
        """Set the state at position (snapped onto the map if off it) and heading; returns the position used."""
        p = np.asarray(position, np.float64).reshape(3)
        if not self.navmesh.is_navigable(p):
            p = self.navmesh.snap(p)
        else:
            p = np.array([p[0], float(self.navmesh.floor_height(p)), p[2]])
        self._state = AgentState(p, float(math.remainder(heading, 2 * math.pi)))
        return p

    def reset(self, episode: Mapping[str, Any], render: bool = True) -> dict[str, Any]:
        """Start an episode ({start_position [x,y,z], start_rotation [x,y,z,w], ...}); returns the observation."""
        pos = _vec3(episode, "start_position", 3)
        heading = quaternion_to_heading(_vec3(episode, "start_rotation", 4))
        self.episode = episode
        self._path = [self._place(pos, heading).copy()]
        self.previous_step_collided = False
        return self._observation(render)

    def teleport(self, position: np.ndarray, heading: float) -> None:
        """Move the agent to a pose (snapped onto the map if needed); recorded in path_so_far."""
        self._path.append(self._place(position, heading).copy())
        self.previous_step_collided = False

    # ---------------------------------------------------------------- acting
    def step(self, action: Action, render: bool = True) -> dict[str, Any]:
        """Apply one low-level action (STOP / MOVE_FORWARD / TURN_LEFT / TURN_RIGHT / TurnBy); returns the observation."""
        s = self.state
        res = self.motion.apply(s.position, s.heading, action)
        self._state = AgentState(res.position, res.heading)
        self.previous_step_collided = res.collided
        if not isinstance(action, TurnBy) and int(action) == MOVE_FORWARD:
            self._path.append(res.position.copy())
        return self._observation(render)

    def execute_waypoint(self, angle: float, distance: float) -> dict[str, Any]:
        """Turn RIGHT by `angle` (radians), then int(distance / forward_step) forward steps (agent's sliding rule)."""
        self.step(TurnBy.clockwise(angle), render=False)
        n = int(distance / self.agent.forward_step + 1e-9)
        positions, collisions = [], []
        for _ in range(n):
            self.step(MOVE_FORWARD, render=False)
            positions.append(self._state.position.copy())
            collisions.append(self.previous_step_collided)
        s = self.state
        return {"positions": positions, "collisions": collisions, "position": s.position, "heading": s.heading}

    # ---------------------------------------------------------------- observing
    @property
    def renderer(self):
        """The panorama renderer (built on first use)."""
        if self._renderer is None:
            try:
                from vlnrepro.environment.renderer import RenderConfig, Renderer
            except ImportError as exc:
                raise RuntimeError(f"Env.observe: the renderer (vlnrepro.environment.renderer) is not available: {exc}") from exc
            self._renderer = Renderer(self.scene, RenderConfig.from_env(self.env_cfg))
        return self._renderer

    def observe(self) -> dict[str, Any]:
        """{"rgb": (12,H,W,3) uint8, "depth": (12,H,W) f32, "position": (3,), "heading": float} at the current pose."""
        s = self.state
        pano = self.renderer.render_panorama(s.position, s.heading, self.agent.camera_height)
        return {"rgb": pano["rgb"], "depth": pano["depth"], "position": s.position, "heading": s.heading}

    def _observation(self, render: bool) -> dict[str, Any]:
        """observe() (or just the pose when render=False) plus the collision flag."""
        s = self.state
        obs = self.observe() if render else {"position": s.position, "heading": s.heading}
        obs["collided"] = self.previous_step_collided
        return obs

    # ---------------------------------------------------------------- geometry
    def geodesic(self, a: np.ndarray, b: np.ndarray) -> float:
        """Geodesic distance a -> b (inf when unreachable)."""
        return self.geo.distance(a, b)

    def shortest_path(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Shortest path polyline (N, 3) a -> b; empty when unreachable."""
        return self.geo.shortest_path(a, b)

    def distance_to_goal(self, goal: np.ndarray) -> float:
        """Geodesic distance from the agent to goal."""
        return self.geo.distance(self.state.position, goal)

    def follow(self, goal: np.ndarray, config: FollowerConfig = FollowerConfig()) -> tuple[list[int], list[np.ndarray]]:
        """Shortest-path follower actions and forward locations from the current state (state unchanged)."""
        return ShortestPathFollower(self.motion, self.geo, config).follow(self, goal)

    def sample_navigable(self, n: int) -> np.ndarray:
        """n navigable points on the largest island, from the env's own seeded generator."""
        return self.navmesh.sample_navigable(self.rng, n)
