"""Raw and Habitat-style graphs of every benchmark house of a profile, built once and cached as JSON.

Cache layout: `<cache_dir>/graphs/<key>/<scene_id>_connectivity.json` (raw graph, MP3D connectivity format),
`<scene_id>.json` (constructed graph, Habitat-MP3D format) and `<scene_id>_report.json`, where `key` hashes
everything the graphs depend on (graph configs, seed, house config and generator version, navmesh cell,
agent). Results are always read back from these files, so a fresh build and a cache hit return equal graphs.
"""

from __future__ import annotations

import hashlib
import json
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from functools import partial
from multiprocessing import get_context
from pathlib import Path
from typing import Any, Mapping, Sequence

import networkx as nx
import pandas as pd
from tqdm.auto import tqdm

from vlnrepro.config import Profile
from vlnrepro.environment.agent import R2R_AGENT, AgentConfig
from vlnrepro.environment.navmesh import NavMesh
from vlnrepro.graphs.construction import ConstructionConfig, construct_habitat_graph
from vlnrepro.graphs.io import read_habitat_graph, read_mp3d_connectivity, save_habitat_graph, save_mp3d_connectivity
from vlnrepro.graphs.stats import graph_stats, stats_table
from vlnrepro.graphs.synthesis import RawGraphConfig, synthesize_raw_graph
from vlnrepro.io_utils import atomic_write_json, log_cache_use, read_json
from vlnrepro.scenes import GENERATOR_VERSION, HouseConfig, benchmark_scene_ids, get_scene


GRAPHS_BEHAVIOUR = 1  # raw synthesis + Habitat-graph construction of the benchmark houses: bump when their graphs change


def cache_key(profile: Profile, seed: int, raw_cfg: RawGraphConfig, cons_cfg: ConstructionConfig, agent: AgentConfig) -> str:
    """12-hex-digit hash of everything the benchmark graphs depend on."""
    spec = {"raw": raw_cfg.to_dict(), "construction": cons_cfg.to_dict(), "seed": int(seed), "agent": asdict(agent),
            "house": HouseConfig.from_profile(profile.scenes).to_dict(), "generator": GENERATOR_VERSION,
            "navmesh_cell": profile.env.navmesh_cell, "behaviour": GRAPHS_BEHAVIOUR}
    return hashlib.sha256(json.dumps(spec, sort_keys=True, default=list).encode()).hexdigest()[:12]


def _paths(folder: Path, scene_id: str) -> dict[str, Path]:
    """The three cache files of one house."""
    return {"raw": folder / f"{scene_id}_connectivity.json", "habitat": folder / f"{scene_id}.json",
            "report": folder / f"{scene_id}_report.json"}


def build_house_graphs(scene_id: str, profile: Profile, seed: int, raw_cfg: RawGraphConfig = RawGraphConfig(),
                       cons_cfg: ConstructionConfig = ConstructionConfig(), agent: AgentConfig = R2R_AGENT,
                       scene_cache: str | Path | None = None) -> tuple[nx.Graph, nx.Graph, dict[str, Any]]:
    """(raw graph, constructed graph, report) of one benchmark house, built from scratch (no graph cache)."""
    t0 = time.perf_counter()
    scene = get_scene(scene_id, scene_cache, HouseConfig.from_profile(profile.scenes))
    navmesh = NavMesh(scene, agent, profile.env.navmesh_cell)
    t1 = time.perf_counter()
    raw = synthesize_raw_graph(scene, raw_cfg, seed)
    t2 = time.perf_counter()
    graph, report = construct_habitat_graph(raw, navmesh, cons_cfg)
    t3 = time.perf_counter()
    report.update(scene_s=round(t1 - t0, 3), raw_s=round(t2 - t1, 3), construct_s=round(t3 - t2, 3),
                  raw_dropped_nodes=int(raw.graph.get("n_dropped_nodes", 0)))
    return raw, graph, report


def benchmark_graphs(profile: Profile, cache_dir: str | Path, seed: int = 0, raw_cfg: RawGraphConfig = RawGraphConfig(),
                     cons_cfg: ConstructionConfig = ConstructionConfig(), agent: AgentConfig = R2R_AGENT,
                     scene_cache: str | Path | None = None, scene_ids: Mapping[str, Sequence[str]] | None = None,
                     workers: int = 1) -> dict[str, dict[str, Any]]:
    """{scene_id: {"raw", "habitat", "report", "split"}} for all benchmark houses of the profile (cached).

    scene_cache: where houses are cached (default `<cache_dir>/scenes`); scene_ids: {split: ids} to build instead of
    the profile's benchmark houses; workers > 1 builds missing houses in that many processes (same files).
    """
    cache_dir = Path(cache_dir)
    folder = cache_dir / "graphs" / cache_key(profile, seed, raw_cfg, cons_cfg, agent)
    scene_cache = cache_dir / "scenes" if scene_cache is None else Path(scene_cache)
    by_split = benchmark_scene_ids(profile.scenes) if scene_ids is None else scene_ids
    ids = [(split, sid) for split, sids in by_split.items() for sid in sids]
    missing = [(split, sid) for split, sid in ids if not all(p.exists() for p in _paths(folder, sid).values())]
    log_cache_use(folder.parent, "graphs", folder.name, reused=not missing)
    job = partial(_build_and_save, folder=folder, profile=profile, seed=seed, raw_cfg=raw_cfg, cons_cfg=cons_cfg,
                  agent=agent, scene_cache=scene_cache)
    if workers > 1 and len(missing) > 1:
        with ProcessPoolExecutor(workers, mp_context=get_context("fork")) as pool:
            list(tqdm(pool.map(job, missing), total=len(missing), desc="benchmark graphs", leave=False))
    else:
        for item in tqdm(missing, desc="benchmark graphs", leave=False):
            job(item)
    out: dict[str, dict[str, Any]] = {}
    for split, sid in ids:
        paths = _paths(folder, sid)
        out[sid] = {"raw": read_mp3d_connectivity(paths["raw"]), "habitat": read_habitat_graph(paths["habitat"]),
                    "report": read_json(paths["report"]), "split": split}
    return out


def _build_and_save(item: tuple[str, str], folder: Path, profile: Profile, seed: int, raw_cfg: RawGraphConfig,
                    cons_cfg: ConstructionConfig, agent: AgentConfig, scene_cache: Path) -> None:
    """Build one house's graphs and write its three cache files (the report last: it marks the entry complete)."""
    split, sid = item
    paths = _paths(folder, sid)
    raw, graph, report = build_house_graphs(sid, profile, seed, raw_cfg, cons_cfg, agent, scene_cache)
    save_mp3d_connectivity(raw, paths["raw"], default_height=raw_cfg.camera_height)
    save_habitat_graph(graph, paths["habitat"])
    atomic_write_json(paths["report"], {**report, "split": split})


def construction_report_table(results: dict[str, dict[str, Any]]) -> pd.DataFrame:
    """Per house: raw vs constructed nodes / mean degree / mean edge length, invalid before / after, repair counts.

    The last row ('overall') pools the graph statistics over all houses and sums the counts.
    """
    count_cols = ["invalid_nodes_before", "invalid_edges_before", "invalid_nodes_after", "invalid_edges_after", "moved",
                  "snapped", "nodes_added", "merged", "iterations", "dropped_nodes", "edges_removed_unreachable"]
    rows = {}
    for sid, res in sorted(results.items()):
        rows[sid] = {"split": res.get("split", res["report"].get("split", "")),
                     **_stat_cols(graph_stats(res["raw"]), graph_stats(res["habitat"])),
                     **{c: res["report"].get(c, 0) for c in count_cols},
                     "build_s": sum(res["report"].get(k, 0.0) for k in ("scene_s", "raw_s", "construct_s"))}
    if rows:
        raw_all = stats_table({s: r["raw"] for s, r in results.items()}).loc["overall"]
        hab_all = stats_table({s: r["habitat"] for s, r in results.items()}).loc["overall"]
        rows["overall"] = {"split": "all", **_stat_cols(raw_all, hab_all),
                           **{c: sum(r[c] for r in rows.values()) for c in count_cols + ["build_s"]}}
    df = pd.DataFrame.from_dict(rows, orient="index")
    df.index.name = "scene_id"
    return df


def _stat_cols(raw: Any, hab: Any) -> dict[str, float]:
    """Side-by-side raw / habitat columns of two graph_stats rows."""
    out = {}
    for name, key in (("nodes", "n_connected_nodes"), ("mean_degree", "mean_degree"), ("mean_edge_m", "mean_edge_length_m")):
        out[f"raw_{name}"] = raw[key]
        out[f"habitat_{name}"] = hab[key]
    return out
