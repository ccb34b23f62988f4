"""Houses: the Scene, NavMesh and Renderer of each scene id, built on first use (shared by every table and run)."""

from __future__ import annotations

from collections import OrderedDict
from typing import Any, Callable

import numpy as np

from vlnrepro.config import EnvConfig
from vlnrepro.environment.agent import R2R_AGENT, AgentConfig
from vlnrepro.environment.navmesh import NavMesh


class Houses:
    """Scene, NavMesh and Renderer of each scene id, built on first use (renderers: only the latest few kept)."""

    def __init__(self, loader: Callable[[str], Any], agent: AgentConfig = R2R_AGENT, env_cfg: EnvConfig = EnvConfig(),
                 max_renderers: int = 1):
        self.loader, self.agent, self.env_cfg, self.max_renderers = loader, agent, env_cfg, max_renderers
        self._scenes: dict[str, Any] = {}
        self._navmeshes: dict[str, NavMesh] = {}
        self._renderers: OrderedDict[str, Any] = OrderedDict()

    def scene(self, scene_id: str) -> Any:
        """The Scene of an id."""
        if scene_id not in self._scenes:
            self._scenes[scene_id] = self.loader(scene_id)
        return self._scenes[scene_id]

    def navmesh(self, scene_id: str) -> NavMesh:
        """The NavMesh of a scene for the agent."""
        if scene_id not in self._navmeshes:
            self._navmeshes[scene_id] = NavMesh(self.scene(scene_id), self.agent, self.env_cfg.navmesh_cell)
        return self._navmeshes[scene_id]

    def renderer(self, scene_id: str) -> Any:
        """The panorama Renderer of a scene at the profile's resolution."""
        from vlnrepro.environment.renderer import Renderer, RenderConfig

        if scene_id not in self._renderers:
            self._renderers[scene_id] = Renderer(self.scene(scene_id), RenderConfig.from_env(self.env_cfg))
            while len(self._renderers) > max(self.max_renderers, 1):
                self._renderers.popitem(last=False)
        self._renderers.move_to_end(scene_id)
        return self._renderers[scene_id]

    def render_panorama(self, scene_id: str, position: np.ndarray, heading: float) -> dict[str, np.ndarray]:
        """RGB-D panorama at the agent's camera height."""
        return self.renderer(scene_id).render_panorama(position, heading, self.agent.camera_height)
