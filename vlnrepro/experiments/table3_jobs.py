"""The cached, parallelisable units of Table 3: one house's predictor data, one (model, seed) training run.

Each unit is a RunCache entry whose spec holds everything its numbers depend on, the behaviour versions of the code
that produces it included (predictor.data.DATA_BEHAVIOUR, predictor.train.TRAIN_BEHAVIOUR), bumped on purpose when that
code changes numbers; DATA_CODE / TRAIN_CODE name the modules they cover. A unit is
computed the same way in the notebook's process or in a worker process (`run_parallel`, spawned, one torch
thread each): workers only fill the cache, and the caller then reads every unit back from it, so the numbers do
not depend on the number of workers.
"""

from __future__ import annotations

import hashlib
import zlib
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from multiprocessing import get_context
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
from tqdm.auto import tqdm

from vlnrepro.experiments.cache import RunCache
from vlnrepro.predictor.data import DATA_BEHAVIOUR, FeatureFn, PredictorData, build_predictor_data, concat_data
from vlnrepro.predictor.targets import TargetConfig, navmesh_ray_fn
from vlnrepro.predictor.train import TRAIN_BEHAVIOUR, PredictorTrainConfig, torch_threads, train_predictor

DATA_FILE = "data.npz"
DATA_CODE = ("vlnrepro.predictor.data", "vlnrepro.predictor.targets", "vlnrepro.environment.navmesh")
TRAIN_CODE = ("vlnrepro.predictor.train",)


def graph_fingerprint(graph: Any) -> str:
    """Content hash of one graph: node ids, positions (mm) and edges."""
    h = hashlib.sha256()
    for n in sorted(graph.nodes, key=str):
        h.update(f"|{n}:{np.round(np.asarray(graph.nodes[n]['position'], float) * 1000).astype(int).tolist()}".encode())
    for a, b in sorted(tuple(sorted((str(a), str(b)))) for a, b in graph.edges):
        h.update(f"|{a}-{b}".encode())
    return h.hexdigest()[:16]


def house_seed(seed: int, scene_id: str) -> int:
    """Seed of a house's reference headings (distinct per house, stable across runs)."""
    return int(np.random.SeedSequence([seed, zlib.crc32(scene_id.encode())]).generate_state(1)[0])


def house_data_spec(scene_id: str, graph: Any, feature_id: str, target: TargetConfig, random_heading: bool, seed: int) -> dict[str, Any]:
    """RunCache spec of one house's predictor data."""
    return {"what": "table3/house_data", "scene": scene_id, "graph": graph_fingerprint(graph), "features": feature_id,
            "target": asdict(target), "random_heading": random_heading, "seed": house_seed(seed, scene_id),
            "behaviour": DATA_BEHAVIOUR}


def build_house_data(scene_id: str, graph: Any, feature_fn: FeatureFn, navmesh: Any, target: TargetConfig,
                     random_heading: bool, seed: int, runs: RunCache, feature_id: str) -> PredictorData | None:
    """One house's predictor data through the run cache (None when no node has a target in range)."""
    spec = house_data_spec(scene_id, graph, feature_id, target, random_heading, seed)

    def run(run_dir: Path) -> dict[str, Any]:
        try:
            data = build_predictor_data({scene_id: graph}, feature_fn, {scene_id: navmesh_ray_fn(navmesh, target)}, target,
                                        seed=spec["seed"], random_heading=random_heading, progress=False)
        except ValueError:  # no usable node
            return {"n_nodes": 0}
        data.save(run_dir / DATA_FILE)
        return {"n_nodes": len(data), "fingerprint": data.fingerprint()}

    result = runs.get_or_run(spec, run)
    return PredictorData.load(runs.run_dir(spec) / DATA_FILE) if result["n_nodes"] else None


def split_data_spec(house_specs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """RunCache spec of a split's data: the concatenation of its houses' data (in the given order)."""
    return {"what": "table3/split_data", "houses": [RunCache.key(s) for s in house_specs]}


def concat_split(parts: Sequence[PredictorData | None], house_specs: Sequence[Mapping[str, Any]], runs: RunCache) -> PredictorData | None:
    """A split's data = its houses' data concatenated, stored as one cache entry (loadable by training workers)."""
    kept = [p for p in parts if p is not None]
    if not kept:
        return None
    spec = split_data_spec(house_specs)

    def run(run_dir: Path) -> dict[str, Any]:
        data = concat_data(kept)
        data.save(run_dir / DATA_FILE)
        return {"n_nodes": len(data), "fingerprint": data.fingerprint()}

    runs.get_or_run(spec, run)
    return PredictorData.load(runs.run_dir(spec) / DATA_FILE)


def split_data_path(runs: RunCache, house_specs: Sequence[Mapping[str, Any]]) -> Path:
    """Where concat_split keeps a split's data."""
    return runs.run_dir(split_data_spec(house_specs)) / DATA_FILE


def train_spec(kind: str, train_cfg: PredictorTrainConfig, seed: int, fit: PredictorData, calib: PredictorData | None) -> dict[str, Any]:
    """RunCache spec of one training run."""
    return {"what": "table3/predictor_run", "kind": kind, "train_cfg": asdict(train_cfg), "seed": seed,
            "train": fit.fingerprint(), "val": calib.fingerprint() if calib is not None else None,
            "behaviour": TRAIN_BEHAVIOUR}


def train_job(kind: str, train_cfg: PredictorTrainConfig, seed: int, spec: Mapping[str, Any], runs_root: str,
              fit_path: str, calib_path: str | None) -> dict[str, Any]:
    """Train one (kind, seed) into the run cache in a worker (data read from the split caches)."""
    fit = PredictorData.load(fit_path)
    calib = PredictorData.load(calib_path) if calib_path else None
    with torch_threads(1):
        return RunCache(runs_root).get_or_run(dict(spec), lambda d: train_predictor(kind, fit, calib, train_cfg, d, seed, progress=False))


def run_parallel(jobs: Sequence[tuple[Callable[..., Any], tuple[Any, ...]]], workers: int, desc: str,
                 initializer: Callable[..., None] | None = None, initargs: tuple[Any, ...] = ()) -> None:
    """Run (function, args) jobs in `workers` spawned processes (results are discarded: jobs fill caches)."""
    if not jobs:
        return
    with ProcessPoolExecutor(min(workers, len(jobs)), mp_context=get_context("spawn"), initializer=initializer,
                             initargs=initargs) as pool:
        futures = [pool.submit(fn, *args) for fn, args in jobs]
        for f in tqdm(futures, desc=desc, leave=False):
            f.result()
