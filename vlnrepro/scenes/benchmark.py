"""The embedded benchmark's 90 houses (61 train / 11 val_unseen / 18 test, like MP3D) and a scene cache."""

from __future__ import annotations

import hashlib
from pathlib import Path

from vlnrepro.config import ScenesConfig
from vlnrepro.io_utils import DataError
from vlnrepro.scenes.house import GENERATOR_VERSION, HouseConfig, generate_house
from vlnrepro.scenes.io import load_scene, save_scene
from vlnrepro.scenes.scene import Scene

SPLIT_SIZES: dict[str, int] = {"train": 61, "val_unseen": 11, "test": 18}


def scene_seed(scene_id: str) -> int:
    """Seed of a scene id: the first 4 bytes of sha256(id) (little-endian), stable across runs and machines."""
    return int.from_bytes(hashlib.sha256(scene_id.encode("utf-8")).digest()[:4], "little")


def benchmark_scene_ids(scenes_cfg: ScenesConfig | None = None) -> dict[str, list[str]]:
    """{split: [scene_id]}; with a profile's ScenesConfig, the first n_train / n_val_unseen / n_test of each split."""
    sizes = dict(SPLIT_SIZES)
    if scenes_cfg is not None:
        sizes = {"train": scenes_cfg.n_train, "val_unseen": scenes_cfg.n_val_unseen, "test": scenes_cfg.n_test}
        for split, n in sizes.items():
            if not 0 <= n <= SPLIT_SIZES[split]:
                raise ValueError(f"scenes.n_{split} = {n}: the benchmark has {SPLIT_SIZES[split]} {split} houses")
    return {split: [f"bench_{split}_{i:03d}" for i in range(n)] for split, n in sizes.items()}


def get_scene(scene_id: str, cache_dir: str | Path | None = None, config: HouseConfig = HouseConfig()) -> Scene:
    """The house of this id: loaded from cache_dir if cached with the same generator version and config, else generated (and cached)."""
    if cache_dir is not None:
        path = Path(cache_dir) / f"{scene_id}.npz"
        if path.exists() and path.with_suffix(".json").exists():
            try:
                scene = load_scene(path)
            except DataError:
                scene = None  # a broken cache entry is regenerated below
            if scene is not None and scene.metadata.get("generator_version") == GENERATOR_VERSION and scene.metadata.get("config") == config.to_dict():
                return scene
    scene = generate_house(scene_seed(scene_id), config, scene_id=scene_id)
    if cache_dir is not None:
        save_scene(scene, cache_dir)
    return scene
