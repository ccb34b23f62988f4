"""A stand-in for a profile's World: a 6 x 3 m room (one or more copies, "houses"), a 4-node line graph, and
features that encode the agent's pose. Shared by the training, walkthrough and distributed-training tests."""

from __future__ import annotations

import networkx as nx
import numpy as np

from vlnrepro.agents.types import N_VIEWS, Observation
from vlnrepro.data.episodes import Episode
from vlnrepro.environment import R2R_AGENT, Env
from vlnrepro.scenes import box_room
from vlnrepro.training.world import EpisodeTask

RGB, DEPTH, VOCAB = 6, 4, 12
PAIRS = (("0", "3"), ("3", "0"), ("1", "3"), ("2", "0"))


class TinyWorld:
    """Episodes between the graph's nodes, dealt over `houses` identical rooms (scene ids) in turn."""

    dataset = "r2r"

    def __init__(self, houses: tuple[str, ...] = ("tiny",)):
        self.houses = houses
        self.scene = box_room(6.0, 3.0, scene_id="tiny")
        self.envs: dict[tuple[str, int], Env] = {}
        self.g = nx.Graph()
        for i, x in enumerate((0.75, 2.0, 3.5, 5.0)):
            self.g.add_node(str(i), position=np.array([x, 0.0, 1.5]))
        for i in range(3):
            a, b = self.g.nodes[str(i)]["position"], self.g.nodes[str(i + 1)]["position"]
            self.g.add_edge(str(i), str(i + 1), weight=abs(float(b[0] - a[0])))
        self.feature_dims = {"rgb": RGB, "depth": DEPTH}
        self._navmesh = None

    def env(self, scene_id: str, slot: int = 0) -> Env:
        key = (scene_id, slot)
        if key not in self.envs:
            self.envs[key] = Env(self.scene, R2R_AGENT, navmesh=self._navmesh)
            self._navmesh = self.envs[key].navmesh
        return self.envs[key]

    def graph(self, scene_id: str, kind):
        return None if kind is None else self.g

    def observe(self, scene_id: str, env: Env) -> Observation:
        s = env.state
        base = np.concatenate([s.position[[0, 2]], [np.cos(s.heading), np.sin(s.heading)]]).astype(np.float32)
        rgb = np.tile(np.concatenate([base, [1.0, 0.0]]), (N_VIEWS, 1)).astype(np.float32) + np.arange(N_VIEWS)[:, None] * 0.01
        return Observation(rgb, np.tile(base, (N_VIEWS, 1)), s.position, s.heading)

    def task(self, i: int, a: str, b: str, reference: bool = False, midpoint: bool = False) -> EpisodeTask:
        """Episode i+1 from node a to node b in house i mod len(houses)."""
        start, goal = self.g.nodes[a]["position"], self.g.nodes[b]["position"]
        heading = 0.5 * np.pi if b > a else -0.5 * np.pi  # facing +x / -x: yaw left of -z
        rot = np.array([0.0, np.sin(heading / 2), 0.0, np.cos(heading / 2)])
        ep = Episode(i + 1, i + 1, self.houses[i % len(self.houses)], start, rot, "walk", np.zeros(5, np.int64), ((goal, 3.0),),
                     float(abs(goal[0] - start[0])) if reference else None, np.stack([start, goal]))
        path = np.stack([start, (start + goal) / 2, goal]) if midpoint else np.stack([start, goal])
        return EpisodeTask(ep, goal, path, np.array([1 + (i % 3), 2, 3, 0, 0], np.int64))

    def tasks(self, split: str = "train", tokens: str = "words", limit: int = 0) -> list[EpisodeTask]:
        out = [self.task(i, a, b) for i, (a, b) in enumerate(PAIRS * 2)]
        return out[: limit or None]

    def episode_files(self):
        return {}

    def predictor(self):
        raise AssertionError("not used")
