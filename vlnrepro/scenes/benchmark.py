"""The embedded benchmark's 90 houses (61 train / 11 val_unseen / 18 test, like MP3D), their ids and a scene cache.

A benchmark id is `bench_{pool}_{i:03d}` (pool = a split name). Only ids the benchmark declares are houses:
`is_benchmark_id` checks an id against an explicit set of declared ids, a pattern, or (default) every id of
`SPLIT_SIZES`. Episode files name a house as `bench/<id>` (`BENCHMARK_PREFIX`). Cache files are
`<cache_dir>/<slug>.{npz,json,glb}`; the slug is the id itself only when it matches the strict
`BENCHMARK_ID_RE`, else a sha256 digest, so a cache path is never joined from an unchecked id.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path
from typing import Collection, Mapping

from vlnrepro.code_version import code_version
from vlnrepro.config import ScenesConfig
from vlnrepro.io_utils import DataError
from vlnrepro.scenes.house import GENERATOR_VERSION, HouseConfig, generate_house
from vlnrepro.scenes.io import load_scene, save_scene
from vlnrepro.scenes.scene import Scene

SPLIT_SIZES: dict[str, int] = {"train": 61, "val_unseen": 11, "test": 18}
PREDICTOR_POOL: dict[str, int] = {"predtrain": 999}  # procedural houses only the waypoint predictor trains on
BENCHMARK_ID_RE = re.compile(r"bench_[a-z][a-z0-9]*(?:_[a-z][a-z0-9]*)*_\d{3}")
BENCHMARK_PREFIX = "bench/"
Declared = Collection[str] | re.Pattern[str] | None


def scene_seed(scene_id: str) -> int:
    """Seed of a scene id: the first 4 bytes of sha256(id) (little-endian), stable across runs and machines."""
    return int.from_bytes(hashlib.sha256(scene_id.encode("utf-8")).digest()[:4], "little")


def pool_scene_ids(pool: str, n: int) -> list[str]:
    """The first n ids of a house pool: bench_{pool}_{i:03d}."""
    ids = [f"bench_{pool}_{i:03d}" for i in range(n)]
    if n and not BENCHMARK_ID_RE.fullmatch(ids[0]):
        raise ValueError(f"house pool name {pool!r} does not give ids of the form bench_<pool>_<iii>")
    return ids


def benchmark_scene_ids(scenes_cfg: ScenesConfig | None = None) -> dict[str, list[str]]:
    """{split: [scene_id]}; with a profile's ScenesConfig, the first n_train / n_val_unseen / n_test of each split."""
    sizes = dict(SPLIT_SIZES)
    if scenes_cfg is not None:
        sizes = {"train": scenes_cfg.n_train, "val_unseen": scenes_cfg.n_val_unseen, "test": scenes_cfg.n_test}
        for split, n in sizes.items():
            if not 0 <= n <= SPLIT_SIZES[split]:
                raise ValueError(f"scenes.n_{split} = {n}: the benchmark has {SPLIT_SIZES[split]} {split} houses")
    return {split: pool_scene_ids(split, n) for split, n in sizes.items()}


def declared_scene_ids(sizes: Mapping[str, int] | None = None) -> frozenset[str]:
    """Every id of the given house pools ({pool: n}); default: the benchmark's 90 houses and the predictor-only pool."""
    sizes = {**SPLIT_SIZES, **PREDICTOR_POOL} if sizes is None else sizes
    return frozenset(sid for pool, n in sizes.items() for sid in pool_scene_ids(pool, n))


def benchmark_id_of(scene_id: str) -> str:
    """The house id of a scene id: 'bench/<id>' (episode files) -> '<id>'; other ids unchanged."""
    return scene_id[len(BENCHMARK_PREFIX):] if scene_id.startswith(BENCHMARK_PREFIX) else scene_id


def is_benchmark_id(scene_id: str, declared: Declared = None) -> bool:
    """True when scene_id ('<id>' or 'bench/<id>') is a declared house: in `declared` (ids) or matching it (pattern).

    declared None = every id the benchmark declares (`declared_scene_ids()`).
    """
    sid = benchmark_id_of(scene_id)
    if declared is None:
        return sid in declared_scene_ids()
    if isinstance(declared, re.Pattern):
        return declared.fullmatch(sid) is not None
    return sid in declared


def cache_stem(scene_id: str) -> str:
    """File stem of a house in a scene cache: the id if it matches BENCHMARK_ID_RE, else 'bench-<sha256[:20]>'."""
    if BENCHMARK_ID_RE.fullmatch(scene_id):
        return scene_id
    return "bench-" + hashlib.sha256(scene_id.encode("utf-8")).hexdigest()[:20]


def house_code_version() -> str:
    """Version of the house generator's code (vlnrepro.code_version of vlnrepro.scenes.house)."""
    return code_version("vlnrepro.scenes.house")


def _cached_house(path: Path, scene_id: str, config: HouseConfig) -> Scene | None:
    """The cached house at path if it was made for this id, generator version and config, else None."""
    if not (path.exists() and path.with_suffix(".json").exists()):
        return None
    try:
        scene = load_scene(path)
    except DataError:
        return None  # a broken cache entry is regenerated
    meta = scene.metadata
    ok = scene.scene_id == scene_id and meta.get("generator_version") == GENERATOR_VERSION and meta.get("config") == config.to_dict()
    return scene if ok else None


def benchmark_house(scene_id: str, cache_dir: str | Path | None = None, config: HouseConfig = HouseConfig(),
                    declared: Declared = None, source: str | Path = "<scene_id>") -> Scene:
    """The declared house of this id: from cache_dir if cached with the same generator version and config, else generated (and cached)."""
    sid = benchmark_id_of(scene_id)
    if not is_benchmark_id(sid, declared):
        raise DataError(source, "scene_id", f"{scene_id!r} is not a house the benchmark declares")
    path = None if cache_dir is None else Path(cache_dir) / f"{cache_stem(sid)}.npz"
    scene = None if path is None else _cached_house(path, sid, config)
    if scene is None:
        scene = generate_house(scene_seed(sid), config, scene_id=sid)
        scene.metadata["code_version"] = house_code_version()  # provenance: the key is GENERATOR_VERSION and the config
        if path is not None:
            save_scene(scene, path.parent, stem=path.stem)
    return scene




def predictor_train_ids(scenes_cfg: ScenesConfig, train_houses: int = 0) -> list[str]:
    """The waypoint predictor's training houses: the profile's train houses, then predictor-only houses
    `bench_predtrain_{i:03d}` up to `train_houses` in all (0 or fewer than the train houses: the train houses only).

    Predictor-only houses come from the same generator and config as the benchmark's and are disjoint from its
    val_unseen / test houses (distinct ids, hence distinct seeds)."""
    train = benchmark_scene_ids(scenes_cfg)["train"]
    extra = max(0, int(train_houses) - len(train))
    (pool, size), = PREDICTOR_POOL.items()
    if extra > size:
        raise ValueError(f"predictor.train_houses = {train_houses}: at most {len(train) + size} houses")
    return train + pool_scene_ids(pool, extra)
