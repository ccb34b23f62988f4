"""Everything an agent run needs from a profile, built once and cached: episodes, scenes, environments, graphs,
observations (frozen encoders) and the profile's trained waypoint predictor.

Layout of the caches (as the notebooks lay them out): `<results>/<profile>/cache/{scenes, graphs, encoders,
features, lattices, episodes}`; the predictor exported by notebook 03 at `<cache>/predictor/` (vlnrepro.predictor.api).

Observations come from one of two sources (`profile.training.observations`, or the `observations` argument):
"lattice" (default) looks the pose up in the house's precomputed feature lattice (vlnrepro.encoders.lattice:
nearest point of a 0.25 m grid, nearest 15 deg heading; built once per house and encoder, shared by every run);
"exact" renders and encodes the panorama at the pose (cached per cm / 0.1 deg quantized pose).

The agent is the dataset's (R2R: sliding on; RxR: sliding off); `sliding=True` / `False` switches the motion rule
only (Table A2's RxR agent with sliding): the body's navmesh cells, lattice and features stay the dataset agent's.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Mapping

import networkx as nx
import numpy as np

from vlnrepro.agents.types import Observation
from vlnrepro.config import OBSERVATION_SOURCES, Profile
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


def agent_of(dataset: str, sliding: bool | None = None) -> AgentConfig:
    """The dataset's agent, with its sliding rule switched when `sliding` is given."""
    body = check_dataset(dataset)
    return body if sliding is None or bool(sliding) == body.allow_sliding else replace(body, allow_sliding=bool(sliding))


class World:
    """A profile's benchmark for one dataset style: lazily built envs, graphs, features; episodes per split."""

    def __init__(self, profile: Profile, cache_dir: str | Path, seed: int = 0, dataset: str = "r2r", observations: str | None = None,
                 sliding: bool | None = None, lattice_spacing: float | None = None, pose_cache: bool = True):
        """`observations` and `lattice_spacing` default to the profile's (a run's World takes them from its spec:
        trainer.run_world); `pose_cache=False` renders and encodes at every exact observation (timing)."""
        self.profile, self.cache_dir, self.seed, self.dataset = profile, Path(cache_dir), int(seed), dataset
        self.lattice_spacing = float(profile.training.lattice_spacing if lattice_spacing is None else lattice_spacing)
        self.pose_cache = bool(pose_cache)
        self.body = check_dataset(dataset)  # navigability, camera, lattice: the dataset agent's
        self.agent = agent_of(dataset, sliding)  # the motion rule of the envs
        self.observations = observations or profile.training.observations
        if self.observations not in OBSERVATION_SOURCES:
            raise ValueError(f"observations {self.observations!r}: expected one of {OBSERVATION_SOURCES}")
        self._lattices: Any = None
        self._predictor: Any = None
        self._envs: dict[tuple[str, int], Env] = {}
        self._navmeshes: dict[str, Any] = {}
        self._navmesh_cache: Any = None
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

    def navmesh(self, scene_id: str, agent: AgentConfig | None = None) -> Any:
        """The scene's NavMesh for the world's agent (or `agent`): one per scene, shared by its envs; built once per
        house and agent on disk, in <cache>/navmeshes/, by vlnrepro.environment.navmesh_cache."""
        agent = agent or self.agent
        key = scene_id if agent == self.agent else f"{scene_id}|{agent}"
        if key not in self._navmeshes:
            from vlnrepro.environment.navmesh_cache import NavMeshCache

            if self._navmesh_cache is None:
                self._navmesh_cache = NavMeshCache(self.cache_dir / "navmeshes")
            self._navmeshes[key] = self._navmesh_cache.get(self.scene(scene_id), agent, self.profile.env.navmesh_cell)
        return self._navmeshes[key]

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
        """Panorama features at the env's pose from the world's observation source (lattice lookup or exact)."""
        if self.observations == "lattice":
            s = env.state
            return self.lattice_source().observe(scene_id, s.position, s.heading)
        return self.observe_exact(scene_id, env)

    def lattice_store(self) -> Any:
        """The LatticeStore of the profile's encoder, render settings, agent and lattice spacing (`<cache>/lattices`)."""
        from vlnrepro.encoders.lattice import LatticeConfig, LatticeSpec, LatticeStore

        spec = LatticeSpec.from_env(self.profile.env, self.body, LatticeConfig(spacing=self.lattice_spacing))
        return LatticeStore(self.cache_dir / "lattices", self.encoder(), spec, progress=True)

    def lattice_source(self) -> Any:
        """LatticeObservations over the world's houses (each house's lattice loaded, or built on first use)."""
        if self._lattices is None:
            from vlnrepro.encoders.lattice import LatticeObservations
            from vlnrepro.io_utils import log_cache_use

            store = self.lattice_store()

            def lattice(scene_id: str) -> Any:
                scene = self.scene(scene_id)
                found = store.load(scene)
                log_cache_use(store.cache_dir, "feature_lattice", f"{scene_id}/{store.key(scene)}", found is not None)
                if found is not None:
                    return found
                return store.build(scene, self.navmesh(scene_id, self.body))

            self._lattices = LatticeObservations(lattice, factory=Observation, max_houses=64)
        return self._lattices

    def build_lattices(self, splits: tuple[str, ...] = SPLITS) -> dict[str, Any]:
        """Make sure every house of the splits' episodes has its lattice; {scene id: lattice folder}."""
        from tqdm.auto import tqdm

        files = self.episode_files()
        scenes = sorted({e.scene_id for sp in splits if sp in files for e in load_episodes(files[sp])})
        source = self.lattice_source()
        return {sid: source.lattice(sid).path for sid in tqdm(scenes, desc="feature lattices", unit="house")}

    def observe_exact(self, scene_id: str, env: Env) -> Observation:
        """Exact panorama features at the env's pose (render + encode, cached per quantized pose)."""
        from vlnrepro.encoders import cached_panorama_features
        from vlnrepro.scenes.benchmark import benchmark_id_of

        enc = self.encoder()
        s = env.state
        sid = benchmark_id_of(scene_id)
        render = self.renderer(scene_id)
        feats = cached_panorama_features(self.pose_feature_cache(), enc, lambda p, h: render.render_panorama(p, h, self.agent.camera_height),
                                         sid, s.position, s.heading)
        return Observation(np.asarray(feats["rgb"], np.float32), np.asarray(feats["depth"], np.float32), s.position, s.heading)

    def pose_feature_cache(self) -> Any:
        """The per-pose cache of exact features (`<cache>/features/agents`; one that always computes with pose_cache=False)."""
        if self._features is None:
            from vlnrepro.encoders import FeatureCache, UncachedFeatureCache

            enc, env_cfg = self.encoder(), self.profile.env
            self._features = (FeatureCache(self.cache_dir / "features" / "agents", enc.version, (env_cfg.rgb_res, env_cfg.depth_res),
                                           self.agent.camera_height) if self.pose_cache else UncachedFeatureCache(enc.version))
        return self._features

    @property
    def feature_dims(self) -> dict[str, int]:
        """{'rgb': Drgb, 'depth': Ddepth} of the encoder."""
        return dict(self.encoder().dims)

    def predictor(self) -> Any:
        """The profile's trained waypoint predictor (frozen, eval mode; outputs memoized): the pinned artifact
        `<cache>/../artifacts/predictor.safetensors` when made for this profile, else the export of notebook 03."""
        if self._predictor is None:
            from vlnrepro.predictor.api import load_agent_predictor, predictor_spec

            self._predictor = MemoizedPredictor(load_agent_predictor(self.cache_dir, predictor_spec(self.profile)))
        return self._predictor


class MemoizedPredictor:
    """A frozen WaypointPredictor whose `predict_waypoints` answers repeated inputs from memory.

    The key is a digest of the exact feature bytes, so the answer is the one the network gives (eval mode is
    deterministic); with lattice observations every visit of a lattice pose repeats its input. Bounded FIFO."""

    def __init__(self, predictor: Any, max_entries: int = 50_000):
        self.predictor, self.max_entries = predictor, int(max_entries)
        self._memo: dict[bytes, tuple[list[Any], np.ndarray]] = {}
        self.hits = self.misses = 0

    def predict_waypoints(self, panorama_features: Mapping[str, Any], position: Any = None, heading: Any = None) -> Any:
        """(candidates, heatmap) of one panorama's features (relative waypoints memoized; absolute ones computed)."""
        if position is not None or heading is not None:
            return self.predictor.predict_waypoints(panorama_features, position, heading)
        rgb = np.ascontiguousarray(panorama_features["rgb"], np.float32)
        depth = np.ascontiguousarray(panorama_features["depth"], np.float32)
        key = self._key(rgb, depth)
        found = self._memo.get(key)
        if found is not None:
            self.hits += 1
            return list(found[0]), found[1].copy()
        self.misses += 1
        cands, heatmap = self.predictor.predict_waypoints({"rgb": rgb, "depth": depth})
        if len(self._memo) >= self.max_entries:
            self._memo.pop(next(iter(self._memo)))
        self._memo[key] = (list(cands), np.asarray(heatmap).copy())
        return cands, heatmap

    @staticmethod
    def _key(rgb: np.ndarray, depth: np.ndarray) -> bytes:
        """Digest of the exact input."""
        import hashlib

        return hashlib.sha1(rgb.tobytes() + depth.tobytes()).digest() + bytes(str(rgb.shape + depth.shape), "ascii")

    def heatmaps_of(self, features: list[Mapping[str, Any]]) -> list[np.ndarray]:
        """(120, 12) heatmaps of several panoramas' features: memoized ones from memory, the rest in one batch."""
        arrays = [(np.ascontiguousarray(f["rgb"], np.float32), np.ascontiguousarray(f["depth"], np.float32)) for f in features]
        keys = [self._key(r, d) for r, d in arrays]
        out: list[np.ndarray | None] = [self._memo[k][1] if k in self._memo else None for k in keys]
        todo = [i for i, h in enumerate(out) if h is None]
        self.hits += len(out) - len(todo)
        self.misses += len(todo)
        if todo:
            hms = self.predictor.heatmaps({"rgb": np.stack([arrays[i][0] for i in todo]), "depth": np.stack([arrays[i][1] for i in todo])})
            for i, hm in zip(todo, hms):
                cands = self.predictor.decode(hm)
                if len(self._memo) >= self.max_entries:
                    self._memo.pop(next(iter(self._memo)))
                self._memo[keys[i]] = (list(cands), np.asarray(hm).copy())
                out[i] = self._memo[keys[i]][1]
        return [np.asarray(h).copy() for h in out]  # type: ignore[arg-type]

    def decode(self, heatmap: np.ndarray, position: Any = None, heading: Any = None) -> list[Any]:
        """NMS candidates of a heatmap (those of a memoized heatmap from memory)."""
        return self.predictor.decode(heatmap, position, heading)

    def __getattr__(self, name: str) -> Any:
        if name == "predictor":  # not yet set (unpickling)
            raise AttributeError(name)
        return getattr(self.predictor, name)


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
