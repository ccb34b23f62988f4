"""The frozen panorama encoder of a profile: ImageNet RGB + the depth ResNet pretrained on its train houses.

The depth encoder comes from the profile's pinned artifact `results/<profile>/artifacts/depth_encoder.safetensors`
(vlnrepro.artifacts; written by `python -m vlnrepro pin-depth-encoder`) when it exists and was pretrained for the
spec this profile asks for (depth_pretrain.pretrain_spec), else it is pretrained into (or reused from) the cache as
`<cache>/encoders/depth_encoder_seed<seed>.pt`. The pinned file holds the exact fp32 state dict, so equal weights give
the equal encoder `version` (features, lattices) whichever of the two it was loaded from.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Mapping

from vlnrepro.config import Profile

PINNED_DEPTH_ENCODER = "depth_encoder.safetensors"
RECORD_KEYS = ("spec_hash", "n_views", "steps", "epochs", "val_loss", "baseline_loss", "val_mae_m", "baseline_mae_m", "seconds")


def depth_encoder_path(cache_dir: str | Path, seed: int) -> Path:
    """Where the profile's pretrained depth encoder is kept under a cache folder."""
    return Path(cache_dir) / "encoders" / f"depth_encoder_seed{seed}.pt"


def pinned_depth_encoder_path(cache_dir: str | Path) -> Path:
    """The profile's pinned depth encoder: `<cache_dir>/../artifacts/depth_encoder.safetensors`."""
    from vlnrepro.artifacts import artifacts_dir

    return artifacts_dir(cache_dir) / PINNED_DEPTH_ENCODER


def profile_depth_spec(profile: Profile, seed: int) -> dict[str, Any]:
    """The pretraining spec the profile's depth encoder of `seed` is made for (no training)."""
    from vlnrepro.encoders.depth_pretrain import pretrain_spec
    from vlnrepro.scenes import benchmark_scene_ids

    return pretrain_spec(profile, benchmark_scene_ids(profile.scenes)["train"], seed)


def load_pinned_depth_encoder(path: str | Path) -> tuple[Any, dict[str, Any]]:
    """(frozen DepthEncoder, sidecar) of a pinned depth-encoder artifact, its manifest entry and digests checked."""
    from vlnrepro.artifacts import load_listed, sidecar_path
    from vlnrepro.encoders.depth import DepthEncoder, config_from_dict, freeze
    from vlnrepro.io_utils import DataError

    path = Path(path)
    tensors, meta = load_listed(path.parent, path)
    if not isinstance(meta.get("config"), dict):
        raise DataError(sidecar_path(path), "config", "missing or not an object")
    model = DepthEncoder(config_from_dict(meta["config"], sidecar_path(path)))
    try:
        model.load_state_dict(tensors, strict=True)
    except RuntimeError as exc:
        raise DataError(path, "<tensors>", f"do not fit the sidecar's config: {exc}") from exc
    return freeze(model), meta


def pinned_depth_encoder(profile: Profile, cache_dir: str | Path, seed: int) -> Any | None:
    """The pinned depth encoder when it exists and its spec is the profile's; None otherwise (pretrain instead)."""
    from vlnrepro.artifacts import read_sidecar, same_spec
    from vlnrepro.io_utils import log_cache_use

    path = pinned_depth_encoder_path(cache_dir)
    if not path.exists() or not same_spec(read_sidecar(path).get("spec"), profile_depth_spec(profile, seed)):
        return None
    model, meta = load_pinned_depth_encoder(path)
    log_cache_use(Path(cache_dir) / "encoders", "depth_encoder/pinned", str(meta.get("spec_hash", "")), reused=True)
    return model


def pretrained_depth_record(profile: Profile, cache_dir: str | Path, seed: int,
                            scene_loader: Callable[[str], Any] | None = None) -> dict[str, Any]:
    """Pretrain (or reuse) the profile's depth encoder in the cache; its training record (RuntimeError if incomplete)."""
    from vlnrepro.encoders import pretrain_depth_encoder
    from vlnrepro.scenes import benchmark_scene_ids

    path = depth_encoder_path(cache_dir, seed)
    train_ids = benchmark_scene_ids(profile.scenes)["train"]
    record = pretrain_depth_encoder(profile, train_ids, path, seed, scene_loader=scene_loader,
                                    scene_cache_dir=Path(cache_dir) / "scenes")
    if not record.get("complete"):
        raise RuntimeError(f"{path}: depth-encoder pretraining did not complete ({record.get('steps')} steps)")
    return record


def profile_encoder(profile: Profile, cache_dir: str | Path, seed: int, scene_loader: Callable[[str], Any] | None = None) -> Any:
    """The frozen PanoramaEncoder of a profile: ImageNet RGB + depth ResNet (pinned artifact, else pretrained, cached)."""
    from vlnrepro.encoders import PanoramaEncoder, RGBEncoder, load_depth_encoder

    depth = pinned_depth_encoder(profile, cache_dir, seed)
    if depth is None:
        pretrained_depth_record(profile, cache_dir, seed, scene_loader)
        depth = load_depth_encoder(depth_encoder_path(cache_dir, seed))
    return PanoramaEncoder(RGBEncoder(), depth)


def pin_depth_encoder(profile: Profile, cache_dir: str | Path, seed: int, machine: Mapping[str, Any] | None = None,
                      replace: bool = False, scene_loader: Callable[[str], Any] | None = None) -> Path:
    """Pretrain (or take the cached) depth encoder and write it as the profile's pinned artifact + manifest entry.

    Never overwrites a pinned file unless `replace` (ArtifactExists, before any training); `machine` describes the
    machine that trained it (training.provenance.machine_info), kept in the sidecar as provenance."""
    from vlnrepro.artifacts import refuse_overwrite, save_artifact, update_manifest
    from vlnrepro.code_version import code_version
    from vlnrepro.encoders.depth import config_to_dict, load_depth_encoder

    out = pinned_depth_encoder_path(cache_dir)
    refuse_overwrite(out, replace)
    record = pretrained_depth_record(profile, cache_dir, seed, scene_loader)
    model = load_depth_encoder(depth_encoder_path(cache_dir, seed))
    meta = {"kind": "depth-encoder", "profile": profile.name, "spec": record["spec"], "spec_hash": record["spec_hash"],
            "config": config_to_dict(model.config), "record": {k: record.get(k) for k in RECORD_KEYS},
            "code": code_version("vlnrepro.encoders.depth_pretrain"), "machine": dict(machine or {})}
    save_artifact(out, model.state_dict(), meta, replace=replace)
    update_manifest(out.parent, out, "depth-encoder")
    return out
