"""Inference API: panorama features -> heatmap -> NMS -> candidate waypoints (relative polar + world position)."""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch
from torch import nn

from vlnrepro.io_utils import DataError, atomic_save_torch
from vlnrepro.predictor.geometry import N_VIEWS, cell_to_polar, polar_to_world, view_of_bin
from vlnrepro.predictor.models import PredictorModelConfig, build_model
from vlnrepro.predictor.nms import NMSConfig, Peak, nms

CHECKPOINT_FORMAT = "vlnrepro.predictor/1"
# the exported agents' predictor: Table 3's pipeline (split and seed choices, NMS calibration: experiments.table3) and
# this module's decoding; with predictor.data.DATA_BEHAVIOUR and predictor.train.TRAIN_BEHAVIOUR it keys what the agents use
EXPORT_BEHAVIOUR = 1


@dataclass(frozen=True)
class Candidate:
    """One predicted waypoint."""

    angle: float  # radians, clockwise from the agent's heading, [0, 2pi)
    distance: float  # metres (bin centre)
    angle_bin: int
    dist_bin: int
    score: float
    view: int  # index of the panorama view whose 30-degree sector contains the waypoint
    position: tuple[float, float, float] | None = None  # world position (floor level) if pose was given


def peak_to_candidate(peak: Peak, position: np.ndarray | None = None, heading: float | None = None) -> Candidate:
    """Convert an NMS peak to a Candidate (with world position when position and heading are given)."""
    angle, dist = cell_to_polar(peak.angle_bin, peak.dist_bin)
    world = None
    if position is not None:
        world = tuple(float(v) for v in polar_to_world(position, float(heading), angle, dist))
    return Candidate(angle, dist, peak.angle_bin, peak.dist_bin, peak.score, view_of_bin(peak.angle_bin), world)


def _as_batch(features: Mapping[str, Any], batched: bool) -> tuple[torch.Tensor, torch.Tensor]:
    """Validate panorama features {'rgb','depth'} and return float32 tensors (B, 12, D)."""
    out = []
    for key in ("rgb", "depth"):
        if key not in features:
            raise KeyError(f"panorama features: missing key {key!r} (have {sorted(features)})")
        arr = torch.as_tensor(np.asarray(features[key]), dtype=torch.float32)
        if not batched:
            arr = arr.unsqueeze(0)
        if arr.ndim != 3 or arr.shape[1] != N_VIEWS:
            want = "(B, 12, D)" if batched else "(12, D)"
            raise ValueError(f"panorama features[{key!r}]: expected shape {want}, got {tuple(features[key].shape)}")
        out.append(arr)
    if out[0].shape[0] != out[1].shape[0]:
        raise ValueError(f"panorama features: rgb batch {out[0].shape[0]} != depth batch {out[1].shape[0]}")
    return out[0], out[1]


class WaypointPredictor:
    """A trained predictor network (kept in eval mode) plus its NMS decoding."""

    def __init__(self, model: nn.Module, cfg: NMSConfig = NMSConfig(), batch_size: int = 256):
        self.model = model.eval()
        self.cfg = cfg
        self.batch_size = batch_size

    @torch.inference_mode()
    def heatmaps(self, features: Mapping[str, Any]) -> np.ndarray:
        """Batched features {'rgb': (B,12,Drgb), 'depth': (B,12,Dd)} -> (B,120,12) float32 heatmaps."""
        rgb, depth = _as_batch(features, batched=True)
        self.model.eval()
        outs = [
            self.model(rgb[i : i + self.batch_size], depth[i : i + self.batch_size])
            for i in range(0, rgb.shape[0], self.batch_size)
        ]
        return torch.cat(outs).numpy().astype(np.float32) if outs else np.zeros((0, 120, 12), np.float32)

    def decode(self, heatmap: np.ndarray, position: np.ndarray | None = None, heading: float | None = None) -> list[Candidate]:
        """NMS on one (120,12) heatmap -> candidates (decreasing score)."""
        if (position is None) != (heading is None):
            raise ValueError("decode: give both position and heading, or neither")
        return [peak_to_candidate(p, position, heading) for p in nms(heatmap, self.cfg)]

    def predict_waypoints(
        self, panorama_features: Mapping[str, Any], position: np.ndarray | None = None, heading: float | None = None
    ) -> tuple[list[Candidate], np.ndarray]:
        """One panorama {'rgb': (12,Drgb), 'depth': (12,Dd)} -> (candidates, heatmap (120,12))."""
        rgb, depth = _as_batch(panorama_features, batched=False)
        heatmap = self.heatmaps({"rgb": rgb, "depth": depth})[0]
        return self.decode(heatmap, position, heading), heatmap

    def predict_waypoints_batch(
        self,
        panorama_features: Mapping[str, Any],
        positions: np.ndarray | None = None,
        headings: np.ndarray | None = None,
    ) -> tuple[list[list[Candidate]], np.ndarray]:
        """Batched: features (B,12,D) [+ positions (B,3), headings (B,)] -> (candidates per item, heatmaps (B,120,12))."""
        hm = self.heatmaps(panorama_features)
        if (positions is None) != (headings is None):
            raise ValueError("predict_waypoints_batch: give both positions and headings, or neither")
        if positions is not None and (len(positions) != len(hm) or len(headings) != len(hm)):
            raise ValueError(f"predict_waypoints_batch: {len(hm)} panoramas but {len(positions)} positions / {len(headings)} headings")
        cands = [
            self.decode(h, None if positions is None else positions[i], None if headings is None else float(headings[i]))
            for i, h in enumerate(hm)
        ]
        return cands, hm


def model_checkpoint(model: nn.Module, kind: str, model_cfg: PredictorModelConfig, **extra: Any) -> dict[str, Any]:
    """Self-describing checkpoint dict of a predictor network."""
    return {"format": CHECKPOINT_FORMAT, "kind": kind, "model_cfg": model_cfg.to_dict(), "state_dict": model.state_dict(), **extra}


def save_predictor(path: str | os.PathLike, model: nn.Module, kind: str, model_cfg: PredictorModelConfig, **extra: Any) -> Path:
    """Atomically save a predictor network checkpoint."""
    return atomic_save_torch(path, model_checkpoint(model, kind, model_cfg, **extra))


def load_model(path: str | os.PathLike) -> tuple[nn.Module, str, PredictorModelConfig]:
    """Load (model in eval mode, kind, config) from a checkpoint written by save_predictor or training."""
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    for field in ("format", "kind", "model_cfg", "state_dict"):
        if not isinstance(ckpt, dict) or field not in ckpt:
            raise DataError(path, field, "missing in predictor checkpoint")
    if ckpt["format"] != CHECKPOINT_FORMAT:
        raise DataError(path, "format", f"expected {CHECKPOINT_FORMAT!r}, got {ckpt['format']!r}")
    cfg = PredictorModelConfig.from_dict(ckpt["model_cfg"])
    model = build_model(ckpt["kind"], cfg)
    model.load_state_dict(ckpt["state_dict"])
    return model.eval(), ckpt["kind"], cfg


def load_predictor(path: str | os.PathLike, cfg: NMSConfig = NMSConfig()) -> WaypointPredictor:
    """Load a WaypointPredictor from a checkpoint."""
    model, _, _ = load_model(path)
    return WaypointPredictor(model, cfg)


EXPORT_MODEL, EXPORT_INFO = "predictor.pt", "predictor.json"


def export_predictor(folder: str | os.PathLike, model: nn.Module, kind: str, model_cfg: PredictorModelConfig,
                     nms_cfg: NMSConfig, provenance: dict[str, Any]) -> Path:
    """Write the predictor the agents use (network + calibrated NMS + where it came from) to folder, atomically."""
    from dataclasses import asdict

    from vlnrepro.io_utils import atomic_write_json

    folder = Path(folder)
    save_predictor(folder / EXPORT_MODEL, model, kind, model_cfg)
    digest = hashlib.sha256((folder / EXPORT_MODEL).read_bytes()).hexdigest()[:16]
    atomic_write_json(folder / EXPORT_INFO, {"kind": kind, "nms": asdict(nms_cfg), "model_sha256": digest, **provenance})
    return folder


def load_exported_predictor(folder: str | os.PathLike) -> WaypointPredictor:
    """The predictor written by export_predictor (its calibrated NMS); a clear error when it was not exported."""
    from vlnrepro.io_utils import read_json

    folder = Path(folder)
    info_path = folder / EXPORT_INFO
    if not info_path.exists() or not (folder / EXPORT_MODEL).exists():
        raise FileNotFoundError(f"{folder}: no exported waypoint predictor; run notebook 03 first "
                                f"(python -m vlnrepro reproduce --only 03_table3_waypoint_predictors)")
    info = read_json(info_path)
    if "nms" not in info or not isinstance(info["nms"], dict):
        raise DataError(info_path, "nms", "missing or not an object")
    try:
        nms_cfg = NMSConfig(**info["nms"])
    except TypeError as exc:
        raise DataError(info_path, "nms", str(exc)) from exc
    return load_predictor(folder / EXPORT_MODEL, nms_cfg)


def exported_predictor_id(folder: str | os.PathLike) -> str:
    """Identity of the exported predictor for cache keys: its checkpoint digest and NMS settings."""
    from vlnrepro.io_utils import read_json

    info = read_json(Path(folder) / EXPORT_INFO)
    return f"{info.get('model_sha256')}|{sorted(info.get('nms', {}).items())}"


# ------------------------------------------------------------------------- the pinned predictor (vlnrepro.artifacts)
PINNED_PREDICTOR = "predictor.safetensors"
PIN_CODE = ("vlnrepro.predictor.api", "vlnrepro.predictor.train", "vlnrepro.predictor.data")


def pinned_predictor_path(cache_dir: str | os.PathLike) -> Path:
    """The profile's pinned predictor: `<cache_dir>/../artifacts/predictor.safetensors`."""
    from vlnrepro.artifacts import artifacts_dir

    return artifacts_dir(cache_dir) / PINNED_PREDICTOR


def predictor_spec(profile: Any) -> dict[str, Any]:
    """What the agents' predictor depends on: the profile's values (predictor settings but `workers`) and the behaviour
    versions of the code that builds its houses, graphs, features, depth encoder, data, training and export."""
    from dataclasses import asdict

    from vlnrepro.data.benchmark_episodes import VERSION as EPISODES_VERSION
    from vlnrepro.encoders.depth_pretrain import BEHAVIOUR as DEPTH_BEHAVIOUR
    from vlnrepro.encoders.features import FEATURES_BEHAVIOUR
    from vlnrepro.graphs.benchmark import GRAPHS_BEHAVIOUR
    from vlnrepro.predictor.data import DATA_BEHAVIOUR
    from vlnrepro.predictor.train import TRAIN_BEHAVIOUR
    from vlnrepro.scenes.house import GENERATOR_VERSION

    versions = {"houses": GENERATOR_VERSION, "graphs": GRAPHS_BEHAVIOUR, "episodes": EPISODES_VERSION, "features": FEATURES_BEHAVIOUR,
                "depth_encoder": DEPTH_BEHAVIOUR, "data": DATA_BEHAVIOUR, "train": TRAIN_BEHAVIOUR, "export": EXPORT_BEHAVIOUR}
    return {"scenes": asdict(profile.scenes), "env": asdict(profile.env), "episodes": asdict(profile.episodes),
            "encoders": asdict(profile.encoders), "predictor": {k: v for k, v in asdict(profile.predictor).items() if k != "workers"},
            "versions": versions}


def pin_predictor(export_folder: str | os.PathLike, out_path: str | os.PathLike, spec: Mapping[str, Any],
                  machine: Mapping[str, Any] | None = None, replace: bool = False) -> Path:
    """Write the export in `export_folder` as a pinned artifact (fp32 tensors; kind, model config, calibrated NMS, spec
    and provenance in the sidecar) and its manifest entry; never overwrites a pinned file unless `replace`."""
    from vlnrepro.artifacts import refuse_overwrite, save_artifact, update_manifest
    from vlnrepro.code_version import code_version
    from vlnrepro.encoders.rgb import state_dict_digest
    from vlnrepro.io_utils import read_json

    export_folder, out = Path(export_folder), Path(out_path)
    refuse_overwrite(out, replace)
    load_exported_predictor(export_folder)  # the export is complete and its NMS settings valid
    model, kind, model_cfg = load_model(export_folder / EXPORT_MODEL)
    info = read_json(export_folder / EXPORT_INFO)
    meta = {"kind": "predictor", "model_kind": kind, "model_cfg": model_cfg.to_dict(), "nms": info["nms"], "spec": dict(spec),
            "weights_digest": state_dict_digest(model)[:16], "provenance": {k: v for k, v in info.items() if k not in ("kind", "nms")},
            "code": code_version(*PIN_CODE), "machine": dict(machine or {})}
    save_artifact(out, model.state_dict(), meta, replace=replace)
    update_manifest(out.parent, out, "predictor")
    return out


def load_pinned_predictor(path: str | os.PathLike) -> tuple[WaypointPredictor, dict[str, Any]]:
    """(WaypointPredictor with the calibrated NMS, sidecar) of a pinned predictor, its manifest entry and digests checked."""
    from vlnrepro.artifacts import load_listed, sidecar_path

    path = Path(path)
    tensors, meta = load_listed(path.parent, path)
    side = sidecar_path(path)
    for field in ("model_kind", "model_cfg", "nms"):
        if field not in meta:
            raise DataError(side, field, "missing")
    try:
        model = build_model(meta["model_kind"], PredictorModelConfig.from_dict(meta["model_cfg"]))
        nms_cfg = NMSConfig(**meta["nms"])
    except (TypeError, ValueError, KeyError) as exc:
        raise DataError(side, "model_cfg / nms", str(exc)) from exc
    try:
        model.load_state_dict(tensors, strict=True)
    except RuntimeError as exc:
        raise DataError(path, "<tensors>", f"do not fit the sidecar's model: {exc}") from exc
    return WaypointPredictor(model.eval(), nms_cfg), meta


def pinned_predictor_usable(cache_dir: str | os.PathLike, spec: Mapping[str, Any] | None = None) -> bool:
    """Whether the profile's pinned predictor exists and was made for `spec` (any spec when None)."""
    from vlnrepro.artifacts import read_sidecar, same_spec

    path = pinned_predictor_path(cache_dir)
    return path.exists() and (spec is None or same_spec(read_sidecar(path).get("spec"), spec))


def agent_predictor_exists(cache_dir: str | os.PathLike, spec: Mapping[str, Any] | None = None) -> bool:
    """Whether load_agent_predictor finds a predictor: the pinned one (for `spec`) or the cache's export."""
    folder = Path(cache_dir) / "predictor"
    return pinned_predictor_usable(cache_dir, spec) or ((folder / EXPORT_INFO).exists() and (folder / EXPORT_MODEL).exists())


def load_agent_predictor(cache_dir: str | os.PathLike, spec: Mapping[str, Any] | None = None) -> WaypointPredictor:
    """The agents' predictor: the pinned artifact when present (and made for `spec`), else `<cache_dir>/predictor/`."""
    if pinned_predictor_usable(cache_dir, spec):
        return load_pinned_predictor(pinned_predictor_path(cache_dir))[0]
    return load_exported_predictor(Path(cache_dir) / "predictor")
