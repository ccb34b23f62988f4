"""The frozen panorama encoder of a profile: ImageNet RGB + the depth ResNet pretrained on its train houses (cached)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

from vlnrepro.config import Profile


def depth_encoder_path(cache_dir: str | Path, seed: int) -> Path:
    """Where the profile's pretrained depth encoder is kept under a cache folder."""
    return Path(cache_dir) / "encoders" / f"depth_encoder_seed{seed}.pt"


def profile_encoder(profile: Profile, cache_dir: str | Path, seed: int, scene_loader: Callable[[str], Any] | None = None) -> Any:
    """The frozen PanoramaEncoder of a profile: ImageNet RGB + depth ResNet pretrained on its train houses (cached)."""
    from vlnrepro.encoders import PanoramaEncoder, RGBEncoder, load_depth_encoder, pretrain_depth_encoder
    from vlnrepro.scenes import benchmark_scene_ids

    path = depth_encoder_path(cache_dir, seed)
    train_ids = benchmark_scene_ids(profile.scenes)["train"]
    record = pretrain_depth_encoder(profile, train_ids, path, seed, scene_loader=scene_loader,
                                    scene_cache_dir=Path(cache_dir) / "scenes")
    if not record.get("complete"):
        raise RuntimeError(f"{path}: depth-encoder pretraining did not complete ({record.get('steps')} steps)")
    return PanoramaEncoder(RGBEncoder(), load_depth_encoder(path))
