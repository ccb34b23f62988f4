"""Everything an agent run needs from a profile, built once and cached: episodes, scenes, environments, graphs,
observations (frozen encoders) and the profile's trained waypoint predictor.

Layout of the caches (as the notebooks lay them out): `<results>/<profile>/cache/{scenes, graphs, encoders,
features, episodes}`; the predictor exported by notebook 03 at `<cache>/predictor/` (vlnrepro.predictor.api).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import networkx as nx
import numpy as np

from vlnrepro.agents.types import Observation
from vlnrepro.config import Profile
from vlnrepro.data.episodes import Episode, EpisodeId, load_episodes, load_gt
from vlnrepro.environment import R2R_AGENT, RXR_AGENT, AgentConfig, Env

DATASETS: dict[str, AgentConfig] = {"r2r": R2R_AGENT, "rxr": RXR_AGENT}
SPLITS = ("train", "val_seen", "val_unseen", "test")


@dataclass(frozen=True)
class EpisodeTask:
    """One episode with what the rollout needs: goal, dense reference for nDTW, start-goal geodesic."""

    episode: Episode
    goal: np.ndarray
    reference: np.ndarray  # (N, 3) dense ground-truth locations (or the reference path)
    tokens: np.ndarray  # instruction token ids of the agent's tokenizer (word ids for CMA, WordPiece for VLN-BERT)


def check_dataset(dataset: str) -> AgentConfig:
    """The agent body of a dataset; ValueError for an unknown one."""
    if dataset not in DATASETS:
        raise ValueError(f"dataset {dataset!r}: expected one of {sorted(DATASETS)}")
    return DATASETS[dataset]


class World:
    """A profile's benchmark for one dataset style: lazily built envs, graphs, features; episodes per split."""

    def __init__(self, profile: Profile, cache_dir: str | Path, seed: int = 0, dataset: str = "r2r"):
        self.profile, self.cache_dir, self.seed, self.dataset = profile, Path(cache_dir), int(seed), dataset
        self.agent = check_dataset(dataset)
        self._envs: dict[tuple[str, int], Env] = {}
        self._navmeshes: dict[str, Any] = {}
        self._renderers: dict[str, Any] = {}
        self._graphs: dict[str, Mapping[str, Any]] | None = None
        self._encoder: Any = None
        self._features: Any = None
        self._files: dict[str, Path] | None = None

    # ------------------------------------------------------------------ scenes, envs, graphs
    def scene(self, scene_id: str) -> Any:
        """The benchmark house of an id (declared ids only; vlnrepro.scenes.get_scene)."""
        from vlnrepro.scenes import HouseConfig, get_scene
        from vlnrepro.scenes.benchmark import benchmark_id_of

        return get_scene(benchmark_id_of(scene_id), self.cache_dir / "scenes", HouseConfig.from_profile(self.profile.scenes))

    def navmesh(self, scene_id: str) -> Any:
        """The scene's NavMesh for the dataset's agent (one per scene, shared by its envs)."""
        if scene_id not in self._navmeshes:
            from vlnrepro.environment.navmesh import NavMesh

            self._navmeshes[scene_id] = NavMesh(self.scene(scene_id), self.agent, self.profile.env.navmesh_cell)
        return self._navmeshes[scene_id]

    def env(self, scene_id: str, slot: int = 0) -> Env:
        """Env number `slot` of a scene (episodes of one house run side by side in separate envs; reused)."""
        key = (scene_id, int(slot))
        if key not in self._envs:
            self._envs[key] = Env(self.scene(scene_id), self.agent, self.profile.env, seed=self.seed, navmesh=self.navmesh(scene_id))
        return self._envs[key]

    def renderer(self, scene_id: str) -> Any:
        """The scene's panorama renderer at the profile's resolution (one per scene)."""
        if scene_id not in self._renderers:
            from vlnrepro.environment.renderer import RenderConfig, Renderer

            self._renderers[scene_id] = Renderer(self.scene(scene_id), RenderConfig.from_env(self.profile.env))
        return self._renderers[scene_id]

    def graphs(self) -> Mapping[str, Mapping[str, Any]]:
        """{house id: {"raw", "habitat", ...}} of the profile's benchmark houses (cached)."""
        if self._graphs is None:
            from vlnrepro.graphs.benchmark import benchmark_graphs

            self._graphs = benchmark_graphs(self.profile, self.cache_dir, self.seed)
        return self._graphs

    def graph(self, scene_id: str, kind: str | None) -> nx.Graph | None:
        """The constructed ('habitat') or raw MP3D-like ('mp3d') graph of a house; None when kind is None."""
        if kind is None:
            return None
        from vlnrepro.scenes.benchmark import benchmark_id_of

        entry = self.graphs()[benchmark_id_of(scene_id)]
        return entry["habitat" if kind == "habitat" else "raw"]

    # ------------------------------------------------------------------ episodes
    def episode_files(self) -> dict[str, Path]:
        """{split: episodes .json.gz} of the dataset style (built once, cached)."""
        if self._files is None:
            from vlnrepro.data.benchmark_episodes import build_benchmark_episodes

            self._files = build_benchmark_episodes(self.profile, self.cache_dir / "episodes", self.seed, style=self.dataset,
                                                   cache_dir=self.cache_dir)
        return self._files

    def tasks(self, split: str, tokens: str = "words", limit: int = 0) -> list[EpisodeTask]:
        """The split's episodes as EpisodeTasks; tokens 'words' (CMA) or 'bert' (VLN-BERT); limit > 0 keeps the first n."""
        files = self.episode_files()
        if split not in files:
            raise ValueError(f"split {split!r}: the {self.dataset} benchmark has {sorted(files)}")
        path = files[split]
        episodes = load_episodes(path)
        bert_path = path.with_name(path.name.replace(".json.gz", "_bertidx.json.gz"))
        bert = {e.episode_id: e.instruction_tokens for e in load_episodes(bert_path)} if tokens == "bert" else {}
        gt_path = path.with_name(path.name.replace(".json.gz", "_gt.json.gz"))
        gt = load_gt(gt_path) if gt_path.exists() else {}
        out = []
        for ep in episodes[: limit or None]:
            ref = _reference(ep, gt)
            toks = bert.get(ep.episode_id, ep.instruction_tokens) if tokens == "bert" else ep.instruction_tokens
            out.append(EpisodeTask(ep, np.asarray(ep.goal_position, float), ref, np.asarray(toks, np.int64)))
        return out

    # ------------------------------------------------------------------ observations
    def encoder(self) -> Any:
        """The profile's frozen PanoramaEncoder (its networks in eval mode)."""
        if self._encoder is None:
            from vlnrepro.encoders.profile import profile_encoder

            self._encoder = profile_encoder(self.profile, self.cache_dir, self.seed)
        return self._encoder

    def observe(self, scene_id: str, env: Env) -> Observation:
        """Exact panorama features at the env's pose (render + encode, cached per quantized pose)."""
        from vlnrepro.encoders import FeatureCache, cached_panorama_features
        from vlnrepro.scenes.benchmark import benchmark_id_of

        enc = self.encoder()
        if self._features is None:
            env_cfg = self.profile.env
            self._features = FeatureCache(self.cache_dir / "features" / "agents", enc.version, (env_cfg.rgb_res, env_cfg.depth_res),
                                          self.agent.camera_height)
        s = env.state
        sid = benchmark_id_of(scene_id)
        render = self.renderer(scene_id)
        feats = cached_panorama_features(self._features, enc, lambda p, h: render.render_panorama(p, h, self.agent.camera_height),
                                         sid, s.position, s.heading)
        return Observation(np.asarray(feats["rgb"], np.float32), np.asarray(feats["depth"], np.float32), s.position, s.heading)

    @property
    def feature_dims(self) -> dict[str, int]:
        """{'rgb': Drgb, 'depth': Ddepth} of the encoder."""
        return dict(self.encoder().dims)

    def predictor(self) -> Any:
        """The profile's trained waypoint predictor exported by notebook 03 (frozen, eval mode)."""
        from vlnrepro.predictor.api import load_exported_predictor

        return load_exported_predictor(self.cache_dir / "predictor")


def _reference(ep: Episode, gt: Mapping[EpisodeId, Mapping[str, Any]]) -> np.ndarray:
    """Dense ground-truth locations of an episode (its _gt entry), else its reference path, else start and goal."""
    entry = gt.get(ep.episode_id) or gt.get(str(ep.episode_id))
    locations = entry.get("locations") if entry else None
    if locations is not None and len(locations):
        return np.asarray(locations, float)
    if ep.reference_path is not None and len(ep.reference_path):
        return np.asarray(ep.reference_path, float)
    return np.stack([ep.start_position, np.asarray(ep.goal_position, float)])


class EpisodeFileWorld(World):
    """A World over an R2R-CE-format episode file whose scene ids resolve to mesh files (vlnrepro.scenes.SceneResolver).

    Graph action spaces are refused (real scenes come without our constructed graphs); observations, encoder and
    predictor are the given profile's (its cache folder), needed only by trained agents and predictor spaces."""

    def __init__(self, profile: Profile, cache_dir: str | Path, episodes: list[Episode], gt: Mapping[EpisodeId, Any] | None,
                 resolver: Any, source: str | Path, seed: int = 0, dataset: str = "r2r"):
        super().__init__(profile, cache_dir, seed, dataset)
        self.episodes, self.gt, self.resolver, self.source = episodes, dict(gt or {}), resolver, Path(source)
        self._scenes: dict[str, Any] = {}

    def scene(self, scene_id: str) -> Any:
        """The mesh of a scene id (loaded once; unsafe / unknown ids are DataErrors naming the episode file)."""
        if scene_id not in self._scenes:
            first = next((e.episode_id for e in self.episodes if e.scene_id == scene_id), "?")
            self._scenes[scene_id] = self.resolver.load(scene_id, self.source, f"episode {first}.scene_id")
        return self._scenes[scene_id]

    def graph(self, scene_id: str, kind: str | None) -> nx.Graph | None:
        """None; graph action spaces are not available on episode files."""
        if kind is not None:
            raise ValueError(f"{self.source}: graph action spaces need the benchmark's graphs; episode files have none")
        return None

    def tasks(self, split: str = "", tokens: str = "words", limit: int = 0) -> list[EpisodeTask]:
        """The file's episodes (their own instruction tokens)."""
        out = []
        for ep in self.episodes[: limit or None]:
            if ep.goal_position is None:
                from vlnrepro.io_utils import DataError

                raise DataError(self.source, f"episode {ep.episode_id}.goals", "missing: cannot evaluate without a goal")
            toks = ep.instruction_tokens if ep.instruction_tokens is not None else np.zeros(1, np.int64)
            out.append(EpisodeTask(ep, np.asarray(ep.goal_position, float), _reference(ep, self.gt), np.asarray(toks, np.int64)))
        return out

    def observe(self, scene_id: str, env: Env) -> Observation:
        """Exact features at the env's pose (render + encode; uncached: ids of real scenes are not cache keys)."""
        enc = self.encoder()
        s = env.state
        pano = self.renderer(scene_id).render_panorama(s.position, s.heading, self.agent.camera_height)
        feats = enc.encode(pano)
        return Observation(np.asarray(feats["rgb"], np.float32), np.asarray(feats["depth"], np.float32), s.position, s.heading)
