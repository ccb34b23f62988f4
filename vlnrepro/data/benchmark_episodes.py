"""Benchmark episodes: R2R-style and RxR-style paths on the constructed (Habitat-style) graphs of the procedural houses.

Splits by house (docs/design.md §4): train houses -> train and val_seen (val_seen paths never share a start/goal pair with
train paths), val_unseen houses -> val_unseen, test houses -> test. Sizes are episodes, from the profile
(`r2r_train`, `r2r_val_seen`, `r2r_val_unseen`, `r2r_test`, `rxr_train`, `rxr_val_unseen`; RxR val_seen and test
get `rxr_val_unseen`'s size); every path gives
`instructions_per_path` episodes sharing its trajectory_id (the last path of a split may give fewer).

- R2R-style: a shortest path on the habitat graph with 4-7 nodes whose graph length AND start-goal geodesic
  distance are 5-20 m, drawn with weight length**2 (our houses are small; R2R paths average ~10 m); dense ground
  truth by the R2R agent.
- RxR-style: 2-3 shortest sub-paths chained through intermediate nodes in other rooms, 10-25 m, visiting at least
  two rooms, at least `rxr_min_detour` longer than the graph shortest path (so not a shortest path), ends at least
  `rxr_min_geodesic` (5 m) apart (graph and geodesic, beyond the 3 m success radius), at least 60%
  distinct nodes (a dead-end room may be entered and left again); dense ground truth by the RxR agent.
The start heading is uniform; the instruction generator is told it, so the first turn is named correctly.

Files (R2R-CE schema, read back with `vlnrepro.data.load_episodes` / `load_gt`), under `out_dir/<style>/`:
`<split>/<split>.json.gz` (word tokens padded to 200, vocabulary built on train instructions, stored in every
split like R2R-CE), `<split>/<split>_gt.json.gz` (follower locations through every reference-path node, goal radius
0.5 m), `<split>/<split>_bertidx.json.gz` (WordPiece ids, 80 for r2r, 200 for rxr) and `spec.json` (spec hash:
equal hash + existing files -> reused, not rebuilt). Deviations from R2R-CE: `scene_id` is "bench/<scene_id>"
(`Episode.scan` gives the house id for `vlnrepro.scenes.get_scene`), and the test split keeps goals and
reference paths so the benchmark can be scored locally. Episode and trajectory ids are unique across the splits
of one style (train, val_seen, val_unseen, test in that order, from 1).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import networkx as nx
import numpy as np
from tqdm import tqdm

from vlnrepro.config import Profile
from vlnrepro.data.episodes import Episode, load_episodes, save_episodes, save_gt
from vlnrepro.data.instructions import InstructionConfig, generate_instructions, room_index
from vlnrepro.data.tokenize import build_word_vocab, bert_token_ids, encode_words, load_bert_tokenizer
from vlnrepro.environment.agent import R2R_AGENT, RXR_AGENT, STOP, AgentConfig
from vlnrepro.environment.env import Env
from vlnrepro.environment.follower import FollowerConfig, ShortestPathFollower
from vlnrepro.environment.rotation import heading_to_quaternion
from vlnrepro.graphs.construction import ConstructionConfig
from vlnrepro.graphs.synthesis import RawGraphConfig
from vlnrepro.io_utils import atomic_write_json, read_json

VERSION = "bench-episodes-2"  # bump when the grammar or sampling code changes (part of the spec hash)
SPLITS = ("train", "val_seen", "val_unseen", "test")
HOUSE_SPLIT = {"train": "train", "val_seen": "train", "val_unseen": "val_unseen", "test": "test"}
BERT_LEN = {"r2r": 80, "rxr": 200}
SCENE_PREFIX = "bench/"


@dataclass(frozen=True)
class PathConfig:
    """Path sampling constraints (nodes, metres)."""

    r2r_nodes: tuple[int, int] = (4, 7)
    r2r_length: tuple[float, float] = (5.0, 20.0)
    rxr_subpaths: tuple[int, int] = (2, 3)
    rxr_length: tuple[float, float] = (10.0, 25.0)
    rxr_min_detour: float = 1.0  # metres longer than the graph shortest path between the ends
    rxr_min_rooms: int = 2
    rxr_min_geodesic: float = 5.0  # start-goal distance (graph and geodesic): stopping at the start must fail
    rxr_min_unique: float = 0.6  # share of distinct nodes (a dead-end room may be entered and left again)
    r2r_length_bias: float = 2.0  # candidates drawn with weight length**bias (R2R paths average ~10 m)
    goal_radius: float = 3.0  # success radius written into goals (R2R-CE)
    gt_goal_radius: float = 0.5  # follower stop radius per reference node (R2R-CE _gt)
    max_gt_error: float = 1.0  # a path is dropped when the follower ends farther than this from the goal
    tries_per_path: int = 200


@dataclass
class House:
    """One house ready for sampling: scene, habitat graph, an Env of the style's agent, room of every node."""

    scene_id: str
    scene: Any
    graph: nx.Graph
    env: Env
    node_room: dict[Any, int]


def split_sizes(profile: Profile, style: str) -> dict[str, int]:
    """Episodes per split for a style. RxR-style: the profile sizes train and val_unseen; val_seen (model selection,
    in the train houses) and test get val_unseen's size."""
    e = profile.episodes
    if style == "r2r":
        return {"train": e.r2r_train, "val_seen": e.r2r_val_seen, "val_unseen": e.r2r_val_unseen, "test": e.r2r_test}
    if style == "rxr":
        return {"train": e.rxr_train, "val_seen": e.rxr_val_unseen, "val_unseen": e.rxr_val_unseen, "test": e.rxr_val_unseen}
    raise ValueError(f"unknown episode style {style!r} (known: r2r, rxr)")


def agent_for(style: str) -> AgentConfig:
    """The agent of a style: R2R-CE for r2r, RxR-CE for rxr."""
    return RXR_AGENT if style == "rxr" else R2R_AGENT


# ---------------------------------------------------------------- paths


def _positions(graph: nx.Graph, nodes: Sequence[Any]) -> np.ndarray:
    """(N, 3) node positions."""
    return np.array([np.asarray(graph.nodes[n]["position"], float) for n in nodes])


def _length(graph: nx.Graph, nodes: Sequence[Any]) -> float:
    """Sum of edge weights along a node path."""
    return float(sum(graph.edges[a, b]["weight"] for a, b in zip(nodes[:-1], nodes[1:])))


def r2r_candidates(graph: nx.Graph, cfg: PathConfig = PathConfig()) -> list[list[Any]]:
    """All graph shortest paths with r2r_nodes nodes and graph length in r2r_length (sorted, deterministic)."""
    lo_n, hi_n = cfg.r2r_nodes
    lo_l, hi_l = cfg.r2r_length
    out = []
    for src in sorted(graph.nodes):
        dist, paths = nx.single_source_dijkstra(graph, src, cutoff=hi_l, weight="weight")
        for dst in sorted(paths):
            p = paths[dst]
            if dst != src and lo_n <= len(p) <= hi_n and lo_l <= dist[dst] <= hi_l:
                out.append(list(p))
    return out


def _length_weights(lengths: Sequence[float], bias: float) -> np.ndarray:
    """Sampling probabilities proportional to length**bias."""
    w = np.asarray(lengths, float) ** bias
    return w / w.sum() if len(w) else w


def sample_rxr_path(graph: nx.Graph, node_room: Mapping[Any, int], rng: np.random.Generator, cfg: PathConfig = PathConfig()) -> list[Any] | None:
    """A non-shortest multi-room path: shortest sub-paths chained through nodes of other rooms (None if this try fails)."""
    nodes = sorted(graph.nodes)
    k = int(rng.integers(cfg.rxr_subpaths[0], cfg.rxr_subpaths[1] + 1))
    stops = [nodes[int(rng.integers(len(nodes)))]]
    for _ in range(k):
        others = [n for n in nodes if node_room.get(n, -1) != node_room.get(stops[-1], -1) and n not in stops]
        if not others:
            return None
        stops.append(others[int(rng.integers(len(others)))])
    path: list[Any] = [stops[0]]
    try:
        for a, b in zip(stops[:-1], stops[1:]):
            path += nx.shortest_path(graph, a, b, weight="weight")[1:]
        direct = nx.shortest_path_length(graph, stops[0], stops[-1], weight="weight")
    except nx.NetworkXNoPath:
        return None
    length = _length(graph, path)
    if len(set(path)) < cfg.rxr_min_unique * len(path) or not cfg.rxr_length[0] <= length <= cfg.rxr_length[1]:
        return None
    if direct < cfg.rxr_min_geodesic or length < direct + cfg.rxr_min_detour:
        return None
    if len({node_room.get(n, -1) for n in path} - {-1}) < cfg.rxr_min_rooms:
        return None
    return path


def dense_reference(env: Env, waypoints: np.ndarray, heading: float, goal_radius: float = 0.5) -> tuple[list[int], list[np.ndarray]]:
    """Follower actions and forward locations from waypoints[0] through every later waypoint (R2R-CE _gt)."""
    follower = ShortestPathFollower(env.motion, env.geo, FollowerConfig(goal_radius=goal_radius))
    env.teleport(waypoints[0], heading)
    p, h = env.state.position, env.state.heading
    actions: list[int] = []
    locations = [p.copy()]
    for target in waypoints[1:]:
        fld = env.geo.field(np.asarray(target, float))
        if fld is None:
            continue
        commit = None
        for _ in range(follower.config.max_actions):
            a, commit = follower.next_action(p, h, fld, commit)
            if a == STOP:
                break
            res = env.motion.apply(p, h, a)
            actions.append(int(a))
            p, h = res.position, res.heading
            if a == 1:  # MOVE_FORWARD
                locations.append(p.copy())
    actions.append(STOP)
    return actions, locations


# ---------------------------------------------------------------- houses


def _load_graphs(profile: Profile, cache_dir: Path, seed: int) -> dict[str, nx.Graph]:
    """Habitat-style benchmark graphs of every house (vlnrepro.graphs.benchmark, cached under cache_dir/graphs)."""
    from vlnrepro.graphs.benchmark import benchmark_graphs

    return {sid: g["habitat"] for sid, g in benchmark_graphs(profile, cache_dir, seed).items()}


def make_house(scene_id: str, scene: Any, graph: nx.Graph, agent: AgentConfig, env_cfg: Any) -> House:
    """Wrap a scene and its graph with an Env of the agent and the room of every node."""
    env = Env(scene, agent, env_cfg)
    nodes = sorted(graph.nodes)
    rooms = room_index(_positions(graph, nodes)[:, [0, 2]], scene.metadata.get("rooms", [])) if nodes else []
    ids = [int(r["id"]) for r in scene.metadata.get("rooms", [])]
    return House(scene_id, scene, graph, env, {n: (ids[r] if r >= 0 else -1) for n, r in zip(nodes, rooms)})


# ---------------------------------------------------------------- episodes of one split


@dataclass
class _Draft:
    """A sampled path with its instructions and dense ground truth (before token ids)."""

    house: str
    nodes: list[Any]
    positions: np.ndarray
    heading: float
    geodesic: float
    texts: list[str]
    actions: list[int]
    locations: list[np.ndarray]


def _try_path(house: House, nodes: list[Any], style: str, rng: np.random.Generator, n_instr: int, cfg: PathConfig,
              icfg: InstructionConfig) -> _Draft | None:
    """Check a candidate path in the env (geodesic range for r2r, follower reaches the goal); draft it or None."""
    pos = _positions(house.graph, nodes)
    geo = house.env.geodesic(pos[0], pos[-1])
    if not math.isfinite(geo) or (style == "r2r" and not cfg.r2r_length[0] <= geo <= cfg.r2r_length[1]):
        return None
    if style == "rxr" and geo < cfg.rxr_min_geodesic:
        return None
    heading = float(rng.uniform(-math.pi, math.pi))
    actions, locations = dense_reference(house.env, pos, heading, cfg.gt_goal_radius)
    if np.linalg.norm(locations[-1][[0, 2]] - pos[-1][[0, 2]]) > cfg.max_gt_error:
        return None
    texts = generate_instructions(pos, house.scene.metadata, int(rng.integers(2**31)), n_instr, style, heading, icfg)
    return _Draft(house.scene_id, list(nodes), pos, heading, float(geo), texts, actions, locations)


def sample_split(houses: Sequence[House], n_episodes: int, style: str, rng: np.random.Generator, n_instr: int = 3,
                 exclude: set[tuple[str, Any, Any]] | None = None, cfg: PathConfig = PathConfig(),
                 icfg: InstructionConfig = InstructionConfig(), desc: str = "") -> list[_Draft]:
    """Drafts for ceil(n_episodes / n_instr) distinct paths, houses taken round-robin in a shuffled order."""
    n_paths = math.ceil(n_episodes / n_instr) if n_episodes > 0 else 0
    exclude = set() if exclude is None else exclude
    cands = {h.scene_id: r2r_candidates(h.graph, cfg) for h in houses} if style == "r2r" else {}
    weights = {h.scene_id: _length_weights([_length(h.graph, p) for p in cands[h.scene_id]], cfg.r2r_length_bias)
               for h in houses if h.scene_id in cands}
    order = [houses[int(k)] for k in rng.permutation(len(houses))]
    drafts: list[_Draft] = []
    failures = {h.scene_id: 0 for h in houses}
    bar = tqdm(total=n_paths, desc=desc or f"{style} paths", leave=False)
    k = 0
    while len(drafts) < n_paths:
        alive = [h for h in order if failures[h.scene_id] < cfg.tries_per_path * max(1, n_paths // len(order) + 1)]
        if not alive:
            bar.close()
            raise RuntimeError(f"{desc}: only {len(drafts)} of {n_paths} {style} paths could be sampled from {len(houses)} houses")
        house = alive[k % len(alive)]
        k += 1
        if style == "r2r":
            pool = cands[house.scene_id]
            nodes = pool[int(rng.choice(len(pool), p=weights[house.scene_id]))] if pool else None
        else:
            nodes = sample_rxr_path(house.graph, house.node_room, rng, cfg)
        key = None if nodes is None else (house.scene_id, nodes[0], nodes[-1])
        draft = None if nodes is None or key in exclude else _try_path(house, nodes, style, rng, n_instr, cfg, icfg)
        if draft is None:
            failures[house.scene_id] += 1
            continue
        exclude.add(key)
        drafts.append(draft)
        bar.update(1)
    bar.close()
    return drafts


def drafts_to_episodes(drafts: Sequence[_Draft], n_episodes: int, first_episode_id: int, first_trajectory_id: int,
                       cfg: PathConfig = PathConfig()) -> tuple[list[Episode], dict[int, dict[str, Any]]]:
    """Episodes (no token ids yet) and their dense ground truth; exactly n_episodes (fewer from the last path)."""
    episodes: list[Episode] = []
    gt: dict[int, dict[str, Any]] = {}
    eid = first_episode_id
    for t, d in enumerate(drafts):
        for text in d.texts:
            if len(episodes) == n_episodes:
                break
            episodes.append(Episode(
                episode_id=eid, trajectory_id=first_trajectory_id + t, scene_id=SCENE_PREFIX + d.house,
                start_position=d.positions[0], start_rotation=heading_to_quaternion(d.heading), instruction_text=text,
                goals=((d.positions[-1], cfg.goal_radius),), geodesic_distance=d.geodesic, reference_path=d.positions,
            ))  # fmt: skip
            gt[eid] = {"locations": np.array(d.locations), "actions": np.array(d.actions), "forward_steps": len(d.locations) - 1}
            eid += 1
    return episodes, gt


# ---------------------------------------------------------------- whole build


def spec_hash(profile: Profile, seed: int, style: str, cfg: PathConfig, icfg: InstructionConfig) -> str:
    """Hash of everything the episodes depend on."""
    from vlnrepro.graphs.benchmark import cache_key

    spec = {"version": VERSION, "seed": int(seed), "style": style, "scenes": dataclasses.asdict(profile.scenes),
            "graphs": cache_key(profile, seed, RawGraphConfig(), ConstructionConfig(), R2R_AGENT),
            "episodes": dataclasses.asdict(profile.episodes), "navmesh_cell": profile.env.navmesh_cell,
            "paths": dataclasses.asdict(cfg), "instructions": dataclasses.asdict(icfg)}
    return hashlib.sha256(json.dumps(spec, sort_keys=True, default=str).encode()).hexdigest()[:16]


def split_paths(out_dir: str | Path, style: str, splits: Sequence[str]) -> dict[str, dict[str, Path]]:
    """{split: {"episodes", "gt", "bertidx"}} file paths under out_dir/<style>/."""
    root = Path(out_dir) / style
    return {s: {"episodes": root / s / f"{s}.json.gz", "gt": root / s / f"{s}_gt.json.gz",
                "bertidx": root / s / f"{s}_bertidx.json.gz"} for s in splits}


def _cached(out_dir: Path, style: str, splits: Sequence[str], digest: str) -> bool:
    """Whether a complete build with this spec hash is on disk."""
    spec = Path(out_dir) / style / "spec.json"
    if not spec.exists():
        return False
    try:
        ok = read_json(spec).get("hash") == digest
    except ValueError:
        return False
    return ok and all(p.exists() for files in split_paths(out_dir, style, splits).values() for p in files.values())


def _write_split(files: Mapping[str, Path], episodes: list[Episode], gt: Mapping[int, Any], vocab: Mapping[str, Any],
                 tokenizer: Any, bert_len: int) -> None:
    """Write episodes (word ids), ground truth and the BERT-id variant of one split."""
    words = [dataclasses.replace(e, instruction_tokens=encode_words(e.instruction_text, vocab)) for e in episodes]
    bert = [dataclasses.replace(e, instruction_tokens=bert_token_ids(e.instruction_text, tokenizer, bert_len)) for e in episodes]
    save_episodes(words, files["episodes"], vocab)
    save_gt(gt, files["gt"])
    save_episodes(bert, files["bertidx"], vocab)


def build_benchmark_episodes(profile: Profile, out_dir: str | Path, seed: int = 0, style: str = "r2r",
                             cache_dir: str | Path | None = None, graphs: Mapping[str, nx.Graph] | None = None,
                             path_cfg: PathConfig = PathConfig(), instr_cfg: InstructionConfig = InstructionConfig()) -> dict[str, Path]:
    """Build (or reuse) the style's benchmark episodes of every split; returns {split: episodes .json.gz path}.

    cache_dir: where scenes (cache_dir/scenes) and benchmark graphs (cache_dir/graphs/<key>) are cached, as
    vlnrepro.graphs.benchmark lays them out (default out_dir/cache). graphs: habitat graphs by scene id to use instead of vlnrepro.graphs.benchmark's.
    """
    from vlnrepro.scenes import HouseConfig, benchmark_scene_ids, get_scene

    sizes = split_sizes(profile, style)
    splits = [s for s in SPLITS if s in sizes]
    out_dir = Path(out_dir)
    files = split_paths(out_dir, style, splits)
    digest = spec_hash(profile, seed, style, path_cfg, instr_cfg)
    injected = graphs is not None
    if not injected and _cached(out_dir, style, splits, digest):
        return {s: files[s]["episodes"] for s in splits}
    cache = Path(cache_dir) if cache_dir is not None else out_dir / "cache"
    house_ids = benchmark_scene_ids(profile.scenes)
    if graphs is None:
        graphs = _load_graphs(profile, cache, seed)
    house_cfg = HouseConfig.from_profile(profile.scenes)
    agent = agent_for(style)
    houses: dict[str, House] = {}
    needed = sorted({sid for s in splits if sizes[s] > 0 for sid in house_ids[HOUSE_SPLIT[s]]})
    for sid in tqdm(needed, desc=f"{style} houses", leave=False):
        houses[sid] = make_house(sid, get_scene(sid, cache / "scenes", house_cfg), graphs[sid], agent, profile.env)
    n_instr = profile.episodes.instructions_per_path
    used: dict[str, set] = {"train": set(), "val_unseen": set(), "test": set()}
    results: dict[str, tuple[list[Episode], dict]] = {}
    next_eid, next_tid = 1, 1
    for k, split in enumerate(splits):
        rng = np.random.default_rng([int(seed), 0 if style == "r2r" else 1, k])
        pool = [houses[sid] for sid in house_ids[HOUSE_SPLIT[split]]] if sizes[split] > 0 else []
        drafts = sample_split(pool, sizes[split], style, rng, n_instr, used[HOUSE_SPLIT[split]], path_cfg, instr_cfg,
                              desc=f"{style} {split}") if pool else []
        eps, gt = drafts_to_episodes(drafts, sizes[split], next_eid, next_tid, path_cfg)
        next_eid, next_tid = next_eid + len(eps), next_tid + len(drafts)
        results[split] = (eps, gt)
    vocab = build_word_vocab(e.instruction_text for e in results.get("train", ([], {}))[0])
    tokenizer = load_bert_tokenizer()
    for split in splits:
        _write_split(files[split], *results[split], vocab, tokenizer, BERT_LEN[style])
    if not injected:  # injected graphs are not covered by the spec hash: never reused
        atomic_write_json(out_dir / style / "spec.json", {"hash": digest, "version": VERSION, "style": style, "seed": int(seed),
                                                         "sizes": sizes, "profile": profile.name})
    return {s: files[s]["episodes"] for s in splits}


def load_benchmark_split(out_dir: str | Path, style: str, split: str) -> list[Episode]:
    """Episodes of one built split."""
    return load_episodes(split_paths(out_dir, style, [split])[split]["episodes"])
