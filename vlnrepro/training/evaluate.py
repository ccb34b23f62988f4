"""Episode-rollout evaluation: run an agent on R2R-CE-format episodes in their scenes and write the result files.

This module is the `lowlevel` path of `evaluate --dataset-file` (STOP, MOVE_FORWARD 0.25 m, TURN_LEFT / TURN_RIGHT)
with the two agents that need no training; other action spaces and trained runs (`--run`) on episode files go
through the training engine (vlnrepro.training.cli.evaluate_episode_file): `oracle` (the shortest-path follower of `vlnrepro.environment.follower`, goal
radius 0.5 m as the R2R-CE `_gt` files; STOP when it says so) and `random` (seeded uniform over the four
actions, STOP included). An episode ends on STOP or after `max_steps` actions (default LOWLEVEL_MAX_STEPS =
500, VLN-CE's episode limit; an oracle R2R-CE path of 20 m needs ~80 forward steps plus turns, far below it);
an episode cut off by the limit did not call STOP, so it does not succeed. Trained agents (`cma`, `vlnbert`),
`--run` checkpoints and the other action spaces of docs/experiments.md §1 are the engine's (see above).

Metrics (all through `vlnrepro.metrics`): distance_to_goal and oracle_success use the geodesic distance on the
scene's navigability grid; success = STOP called and distance_to_goal <= 3 m (`metrics.is_within`, the
released code's convention); path_length and nDTW use 3-D Euclidean distances over every 0.25 m sub-step
(start included); nDTW's reference is the dense `_gt` locations when given, else the episode's reference_path;
spl's shortest distance is the geodesic start-goal distance on the same grid.
"""

from __future__ import annotations

import re
import zlib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, Protocol

import numpy as np

from vlnrepro import metrics
from vlnrepro.config import EnvConfig
from vlnrepro.data.episodes import Episode, EpisodeId, episode_record, load_episodes, load_gt
from vlnrepro.environment import MOVE_FORWARD, R2R_AGENT, RXR_AGENT, STOP, TURN_LEFT, TURN_RIGHT, AgentConfig, Env
from vlnrepro.environment.follower import FollowerConfig, ShortestPathFollower
from vlnrepro.io_utils import DataError
from vlnrepro.scenes import SceneResolver
from vlnrepro.training import result_files

LOWLEVEL_MAX_STEPS = 500
AGENTS_NOW = ("oracle", "random")
AGENTS_LATER = ("cma", "vlnbert")
ACTIONS_NOW = ("lowlevel",)
ACTIONS_LATER = ("graph", "graph-select", "graph-teleport", "predictor", "predictor-aug", "mp3d-graph")
_FIXED = re.compile(r"fixed(-select)?:(\d+(\.\d+)?)")
DATASET_AGENTS: dict[str, AgentConfig] = {"r2r": R2R_AGENT, "rxr": RXR_AGENT}


class NotAvailableYet(NotImplementedError):
    """A requested agent, run or action space is specified (docs/experiments.md) but not built yet."""


@dataclass(frozen=True)
class EvalSpec:
    """What to evaluate: agent, action space, dataset (its agent body), seed, step limit, navigability grid cell."""

    agent: str = "oracle"
    actions: str = "lowlevel"
    dataset: str = "r2r"
    seed: int = 0
    max_steps: int = LOWLEVEL_MAX_STEPS
    navmesh_cell: float = 0.05

    def __post_init__(self) -> None:
        check_supported(self.agent, self.actions)
        if self.dataset not in DATASET_AGENTS:
            raise ValueError(f"dataset {self.dataset!r}: expected one of {sorted(DATASET_AGENTS)}")
        if self.max_steps < 1 or not self.navmesh_cell > 0:
            raise ValueError(f"EvalSpec: max_steps {self.max_steps} must be >= 1 and navmesh_cell {self.navmesh_cell} > 0")


def check_supported(agent: str, actions: str, run: str | None = None) -> None:
    """Raise NotAvailableYet for what the agents/training issue builds, ValueError for unknown names."""
    if run is not None:
        raise NotAvailableYet(f"--run {run}: evaluating a trained run's checkpoint needs the trained agents and the trainer "
                              "(vlnrepro/agents/, vlnrepro/training/ of the agents issue); not built yet")
    if agent in AGENTS_LATER:
        raise ValueError(f"--agent {agent}: without --run only the controls {', '.join(AGENTS_NOW)} are evaluated; "
                         "a trained agent is --run RUN_ID (python -m vlnrepro train)")
    if agent not in AGENTS_NOW:
        raise ValueError(f"unknown agent {agent!r}: expected one of {', '.join(AGENTS_NOW + AGENTS_LATER)}")
    if actions in ACTIONS_LATER or _FIXED.fullmatch(actions):
        raise NotAvailableYet(f"--actions {actions}: candidate and fixed-distance action spaces need the agents issue "
                              f"(vlnrepro/agents/); available now: {', '.join(ACTIONS_NOW)}")
    if actions not in ACTIONS_NOW:
        raise ValueError(f"unknown action space {actions!r} (docs/experiments.md §1)")


# ---------------------------------------------------------------------------------------------- policies
class LowLevelPolicy(Protocol):
    """A low-level agent: reset per episode, then one action (STOP / MOVE_FORWARD / TURN_LEFT / TURN_RIGHT) per call."""

    def reset(self, env: Env, episode: Episode, goal: np.ndarray) -> None: ...

    def act(self, env: Env) -> int: ...


class OraclePolicy:
    """The shortest-path follower's next action toward the goal (STOP when it says so)."""

    def __init__(self, config: FollowerConfig = FollowerConfig()):
        self.config = config
        self._follower: ShortestPathFollower | None = None
        self._field: Any = None
        self._commit: float | None = None

    def reset(self, env: Env, episode: Episode, goal: np.ndarray) -> None:
        """Build the follower on the env's motion model and the goal's distance field."""
        self._follower = ShortestPathFollower(env.motion, env.geo, self.config)
        self._field, self._commit = env.geo.field(goal), None

    def act(self, env: Env) -> int:
        """Next follower action (STOP when the goal is unreachable)."""
        if self._field is None or self._follower is None:
            return STOP
        s = env.state
        action, self._commit = self._follower.next_action(s.position, s.heading, self._field, self._commit)
        return int(action)


class RandomPolicy:
    """Uniform over STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT; seeded by (seed, episode id), so order-independent."""

    ACTIONS = (STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT)

    def __init__(self, seed: int):
        self.seed = int(seed)
        self._rng = np.random.default_rng(self.seed)

    def reset(self, env: Env, episode: Episode, goal: np.ndarray) -> None:
        """A fresh generator for this episode."""
        self._rng = np.random.default_rng([self.seed, zlib.crc32(str(episode.episode_id).encode("utf-8"))])

    def act(self, env: Env) -> int:
        """A uniformly random low-level action."""
        return int(self.ACTIONS[int(self._rng.integers(len(self.ACTIONS)))])


def make_policy(spec: EvalSpec) -> LowLevelPolicy:
    """The policy of an EvalSpec's agent."""
    return OraclePolicy() if spec.agent == "oracle" else RandomPolicy(spec.seed)


# ---------------------------------------------------------------------------------------------- rollouts
@dataclass(frozen=True)
class Rollout:
    """What an episode left: every 0.25 m sub-step (start included) with headings, STOP, actions, collisions."""

    positions: np.ndarray  # (N, 3)
    headings: np.ndarray  # (N,)
    stopped: bool
    steps_taken: int  # actions executed, STOP included
    collisions: int  # forward steps that collided


def rollout(env: Env, policy: LowLevelPolicy, episode: Episode, goal: np.ndarray, max_steps: int) -> Rollout:
    """Run one episode with low-level actions until STOP or max_steps actions."""
    env.reset(episode_record(episode), render=False)
    policy.reset(env, episode, goal)
    s = env.state
    positions, headings = [s.position], [s.heading]
    stopped, steps, collisions = False, 0, 0
    while steps < max_steps:
        action = policy.act(env)
        steps += 1
        if action == STOP:
            stopped = True
            break
        env.step(action, render=False)
        if action == MOVE_FORWARD:
            s = env.state
            positions.append(s.position)
            headings.append(s.heading)
            collisions += int(env.previous_step_collided)
    return Rollout(np.array(positions), np.array(headings), stopped, steps, collisions)


def episode_stats(env: Env, run: Rollout, goal: np.ndarray, reference: np.ndarray) -> dict[str, float]:
    """The result-file keys of one episode (vlnrepro.metrics; geodesic NE / OSR, Euclidean TL / nDTW)."""
    start = run.positions[0]
    m = metrics.episode_metrics(run.positions, reference, goal, env.geodesic(start, goal), called_stop=run.stopped,
                                dist=env.geodesic, dtw_dist=None)
    return {"steps_taken": run.steps_taken, "distance_to_goal": m["NE"], "success": m["SR"], "oracle_success": m["OSR"],
            "path_length": m["TL"], "collisions": run.collisions, "spl": m["SPL"], "ndtw": m["nDTW"], "sdtw": m["SDTW"]}


def predictions_of(run: Rollout) -> list[dict[str, Any]]:
    """VLN-CE R2R inference entries of a rollout; the last one carries stop = whether STOP was called."""
    n = len(run.positions)
    return [result_files.prediction_entry(p, h, run.stopped and k == n - 1) for k, (p, h) in enumerate(zip(run.positions, run.headings))]


@dataclass(frozen=True)
class EvalResult:
    """Per-episode stats and predictions, keyed by episode id in the episode file's order."""

    stats: dict[EpisodeId, dict[str, float]]
    predictions: dict[EpisodeId, list[dict[str, Any]]]


def _goal(source: Path, ep: Episode) -> np.ndarray:
    """The episode's goal position, or DataError (test-split episodes have none)."""
    if ep.goal_position is None:
        raise DataError(source, f"episode {ep.episode_id}.goals", "missing: evaluation needs a goal (test-split files have none)")
    return np.asarray(ep.goal_position, np.float64)


def _reference(source: Path, ep: Episode, gt: Mapping[EpisodeId, Mapping[str, Any]] | None) -> np.ndarray:
    """nDTW reference: the dense _gt locations when given, else reference_path; DataError when neither exists."""
    if gt is not None:
        if ep.episode_id not in gt:
            raise DataError(source, f"episode {ep.episode_id}", "has no entry in the ground-truth file")
        return np.asarray(gt[ep.episode_id]["locations"], np.float64)
    if ep.reference_path is None:
        raise DataError(source, f"episode {ep.episode_id}.reference_path", "missing: nDTW needs it or a --gt-file")
    return np.asarray(ep.reference_path, np.float64)


def _by_scene(episodes: Iterable[Episode]) -> dict[str, list[Episode]]:
    """Episodes grouped by scene id (first-seen order), so each scene is loaded once."""
    groups: dict[str, list[Episode]] = {}
    for ep in episodes:
        groups.setdefault(ep.scene_id, []).append(ep)
    return groups


def evaluate_episodes(episodes: list[Episode], resolver: SceneResolver, spec: EvalSpec, source: str | Path,
                      gt: Mapping[EpisodeId, Mapping[str, Any]] | None = None) -> EvalResult:
    """Roll out spec's agent on every episode (one scene in memory at a time) and compute its stats."""
    source = Path(source)
    agent = DATASET_AGENTS[spec.dataset]
    policy = make_policy(spec)
    stats: dict[EpisodeId, dict[str, float]] = {}
    preds: dict[EpisodeId, list[dict[str, Any]]] = {}
    for scene_id, group in _by_scene(episodes).items():
        scene = resolver.load(scene_id, source, f"episode {group[0].episode_id}.scene_id")
        env = Env(scene, agent, EnvConfig(navmesh_cell=spec.navmesh_cell), seed=spec.seed)
        for ep in group:
            goal = _goal(source, ep)
            run = rollout(env, policy, ep, goal, spec.max_steps)
            stats[ep.episode_id] = episode_stats(env, run, goal, _reference(source, ep, gt))
            preds[ep.episode_id] = predictions_of(run)
    order = [ep.episode_id for ep in episodes]
    return EvalResult({e: stats[e] for e in order}, {e: preds[e] for e in order})


def default_gt_file(dataset_file: str | Path) -> Path | None:
    """`<stem>_gt.json.gz` beside an R2R-CE episode file, if it exists."""
    path = Path(dataset_file)
    stem = result_files.split_name(path)
    gt = path.with_name(f"{stem}_gt.json.gz")
    return gt if gt.exists() else None


def run_evaluation(dataset_file: str | Path, out_dir: str | Path, resolver: SceneResolver, spec: EvalSpec,
                   gt_file: str | Path | None = None, split: str | None = None) -> dict[str, Path]:
    """Evaluate a dataset file and write spec.json, stats_ckpt_{S}.json, stats_ep_ckpt_{S}.json, predictions_{S}.json.gz."""
    dataset_file = Path(dataset_file)
    s = result_files.split_name(dataset_file, split)
    gt_path = Path(gt_file) if gt_file is not None else default_gt_file(dataset_file)
    gt = load_gt(gt_path) if gt_path is not None else None
    episodes = load_episodes(dataset_file)
    result = evaluate_episodes(episodes, resolver, spec, dataset_file, gt)
    paths = result_files.write_stats(out_dir, s, result.stats)
    paths["predictions"] = result_files.write_predictions(out_dir, s, result.predictions)
    paths["spec"] = result_files.write_spec(out_dir, {
        **asdict(spec), "split": s, "dataset_file": str(dataset_file), "gt_file": None if gt_path is None else str(gt_path),
        "ndtw_reference": "gt locations" if gt is not None else "reference_path",
        "scenes_dirs": [str(r) for r in resolver.roots], "num_episodes": len(episodes),
    })
    return paths


def make_resolver(scenes_dirs: Iterable[str | Path] = (), profile: str | None = None,
                  cache_dir: str | Path | None = None) -> SceneResolver:
    """The CLI's resolver: mesh files under scenes_dirs; benchmark houses only with a profile (its ids and house settings).

    Without a profile no id is taken as a benchmark house: a house generated with other settings than the
    profile's that made the episodes would be a silent stand-in.
    """
    if profile is None:
        return SceneResolver.make(list(scenes_dirs), None, declared=frozenset())
    from vlnrepro.config import load_profile
    from vlnrepro.scenes import HouseConfig, benchmark_scene_ids

    prof = load_profile(profile)
    declared = frozenset(sid for ids in benchmark_scene_ids(prof.scenes).values() for sid in ids)
    cache = Path(cache_dir) if cache_dir is not None else Path("results") / profile / "cache" / "scenes"
    return SceneResolver.make(list(scenes_dirs), cache, HouseConfig.from_profile(prof.scenes), declared)
