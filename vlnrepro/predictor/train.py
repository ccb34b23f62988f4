"""Training of the waypoint predictors: MSE to the target heatmaps, AdamW, seeded, resumable, model selection on val.

Checkpoints in out_dir: ``last.pt`` (model, optimizer, torch RNG, epoch, history; written atomically
after every epoch) and ``best.pt`` (the model with the best validation metric; a predictor
checkpoint readable by ``vlnrepro.predictor.api.load_predictor``). A call finds ``last.pt`` and
continues from it; because the batch order of epoch e comes from ``np.random.default_rng([seed, e])``
and the torch RNG state is checkpointed, an interrupted and resumed run gives the same numbers as an
uninterrupted one. ``record.json`` summarises the run.

Model selection (lower is better): ``val_loss`` (default, MSE on val), ``val_chamfer`` (mean Chamfer
after NMS; nodes with no prediction are skipped, an epoch with no prediction at all never wins) or
``val_abs_delta``.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import torch
from tqdm.auto import tqdm

from vlnrepro.io_utils import DataError, atomic_save_torch, atomic_write_json
from vlnrepro.predictor.api import WaypointPredictor, model_checkpoint
from vlnrepro.predictor.data import PredictorData, rotate_views
from vlnrepro.predictor.models import KINDS, PredictorModelConfig, build_model, count_parameters, model_config_for_profile
from vlnrepro.predictor.nms import NMSConfig

TRAIN_BEHAVIOUR = 1  # predictor training and model selection: bump when a trained predictor changes
SELECT_METRICS = ("val_loss", "val_chamfer", "val_abs_delta")


@dataclass(frozen=True)
class PredictorTrainConfig:
    """Training hyper-parameters (paper: lr 1e-6, batch 64, AdamW)."""

    epochs: int = 300
    batch_size: int = 64
    lr: float = 1e-6
    weight_decay: float = 0.01
    max_train_nodes: int = 0  # 0 = all
    rotation_augment: bool = False  # roll views / heatmap by a random multiple of 30 deg (the released training code does)
    select_metric: str = "val_loss"  # one of SELECT_METRICS (lower is better)
    num_threads: int = 0  # torch intra-op threads while training (0 = leave torch's setting)
    model: PredictorModelConfig = field(default_factory=PredictorModelConfig)
    nms: NMSConfig = field(default_factory=NMSConfig)  # used by the decode-based selection metrics

    def __post_init__(self) -> None:
        """Validate the selection metric and sizes."""
        if self.select_metric not in SELECT_METRICS:
            raise ValueError(f"PredictorTrainConfig.select_metric: {self.select_metric!r} not in {SELECT_METRICS}")
        if self.epochs < 0 or self.batch_size < 1:
            raise ValueError("PredictorTrainConfig: epochs >= 0 and batch_size >= 1 required")

    @classmethod
    def from_profile(cls, profile: Any, rgb_dim: int, depth_dim: int, **overrides: Any) -> "PredictorTrainConfig":
        """Build from a vlnrepro.config.Profile (its .predictor section + model sizes for the profile name)."""
        p = profile.predictor
        base = cls(
            epochs=p.epochs,
            batch_size=p.batch_size,
            lr=p.lr,
            max_train_nodes=p.max_train_nodes,
            rotation_augment=getattr(p, "rotation_augment", False),
            model=model_config_for_profile(profile.name, rgb_dim, depth_dim),
        )
        return cls(**{**{f: getattr(base, f) for f in base.__dataclass_fields__}, **overrides})


def _spec(kind: str, cfg: PredictorTrainConfig, seed: int, train: PredictorData, val: PredictorData | None) -> dict[str, Any]:
    """Everything that determines the run's numbers (checked on resume)."""
    return {
        "kind": kind,
        "seed": seed,
        "cfg": json.loads(json.dumps(asdict(cfg))),
        "train": train.fingerprint(),
        "val": val.fingerprint() if val is not None else None,
    }


def _spec_hash(spec: dict[str, Any]) -> str:
    """Stable hash of a spec."""
    return hashlib.sha1(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:16]


def _tensors(data: PredictorData, idx: np.ndarray, rotations: np.ndarray | None) -> tuple[torch.Tensor, ...]:
    """Batch tensors (rgb, depth, heatmap) for rows idx, optionally rotated per row."""
    rgb, depth, hm = data.rgb[idx], data.depth[idx], data.heatmap[idx]
    if rotations is not None:
        parts = [rotate_views(rgb[b], depth[b], hm[b], int(r)) for b, r in enumerate(rotations)]
        rgb, depth, hm = (np.stack(x) for x in zip(*parts))
    return torch.from_numpy(np.ascontiguousarray(rgb)), torch.from_numpy(np.ascontiguousarray(depth)), torch.from_numpy(np.ascontiguousarray(hm))


@torch.no_grad()
def val_loss(model: torch.nn.Module, data: PredictorData, batch_size: int = 256) -> float:
    """Mean MSE over all cells of a dataset (model in eval mode)."""
    model.eval()
    total, n = 0.0, 0
    for s in range(0, len(data), batch_size):
        idx = np.arange(s, min(s + batch_size, len(data)))
        rgb, depth, hm = _tensors(data, idx, None)
        total += float(torch.nn.functional.mse_loss(model(rgb, depth), hm, reduction="sum"))
        n += hm.numel()
    return total / max(n, 1)


def _validate(model: torch.nn.Module, data: PredictorData, cfg: PredictorTrainConfig) -> dict[str, float]:
    """Validation metrics: loss, and the decode-based ones when selection needs them."""
    out = {"val_loss": val_loss(model, data)}
    if cfg.select_metric != "val_loss":
        from vlnrepro.predictor.evaluate import evaluate_predictor

        _, s = evaluate_predictor(WaypointPredictor(model, cfg.nms), data)
        out["val_chamfer"], out["val_abs_delta"] = s["chamfer"], s["abs_delta"]
    return out


def _train_epoch(model, opt, data: PredictorData, cfg: PredictorTrainConfig, seed: int, epoch: int, progress: bool) -> float:
    """One epoch over the (seeded, per-epoch) shuffled training nodes; returns the mean batch loss."""
    model.train()
    rng = np.random.default_rng([seed, epoch])
    perm = rng.permutation(len(data))
    rots = rng.integers(0, 12, size=len(data)) if cfg.rotation_augment else None
    losses = []
    batches = range(0, len(perm), cfg.batch_size)
    for s in tqdm(batches, desc=f"epoch {epoch}", leave=False, disable=not progress):
        idx = perm[s : s + cfg.batch_size]
        rgb, depth, hm = _tensors(data, idx, None if rots is None else rots[s : s + cfg.batch_size])
        loss = torch.nn.functional.mse_loss(model(rgb, depth), hm)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        losses.append(loss.item())
    return float(np.mean(losses)) if losses else float("nan")


def _load_last(path: Path, spec_hash: str) -> dict[str, Any]:
    """Read last.pt and check it belongs to the same run."""
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    if not isinstance(ckpt, dict) or "spec_hash" not in ckpt:
        raise DataError(path, "spec_hash", "missing: not a predictor training checkpoint")
    if ckpt["spec_hash"] != spec_hash:
        raise DataError(path, "spec_hash", f"checkpoint is for run {ckpt['spec_hash']}, not {spec_hash}; use another out_dir")
    return ckpt


@contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Temporarily set torch's intra-op thread count (n <= 0: unchanged)."""
    old = torch.get_num_threads()
    if n > 0:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


def train_predictor(
    kind: str,
    train_data: PredictorData | str | os.PathLike,
    val_data: PredictorData | str | os.PathLike | None,
    cfg: PredictorTrainConfig,
    out_dir: str | os.PathLike,
    seed: int = 0,
    stop_after: int | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Train (or resume) one predictor; returns the run record (also written to out_dir/record.json).

    stop_after: stop once this many epochs are done in total (simulates an interruption / time budget).
    Without val_data the last epoch's model is kept as best.pt.
    """
    with torch_threads(cfg.num_threads):
        return _train(kind, train_data, val_data, cfg, Path(out_dir), seed, stop_after, progress)


def _train(kind, train_data, val_data, cfg: PredictorTrainConfig, out: Path, seed: int, stop_after, progress) -> dict[str, Any]:
    """Body of train_predictor (see there)."""
    if kind not in KINDS:
        raise ValueError(f"train_predictor: unknown kind {kind!r}; expected one of {KINDS}")
    train = train_data if isinstance(train_data, PredictorData) else PredictorData.load(train_data)
    val = val_data if (val_data is None or isinstance(val_data, PredictorData)) else PredictorData.load(val_data)
    if train.rgb.shape[2] != cfg.model.rgb_dim or train.depth.shape[2] != cfg.model.depth_dim:
        raise ValueError(
            f"train_predictor: features are rgb {train.rgb.shape[2]} / depth {train.depth.shape[2]} wide, "
            f"model expects {cfg.model.rgb_dim} / {cfg.model.depth_dim}"
        )
    if cfg.max_train_nodes and len(train) > cfg.max_train_nodes:
        train = train.subset(np.sort(np.random.default_rng(seed).choice(len(train), cfg.max_train_nodes, replace=False)))
    out.mkdir(parents=True, exist_ok=True)
    spec = _spec(kind, cfg, seed, train, val)
    spec_hash = _spec_hash(spec)
    torch.manual_seed(seed)
    model = build_model(kind, cfg.model)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    state: dict[str, Any] = {"epoch": 0, "history": [], "best_metric": None, "best_epoch": None, "seconds": 0.0}
    last_path, best_path = out / "last.pt", out / "best.pt"
    if last_path.exists():
        ckpt = _load_last(last_path, spec_hash)
        model.load_state_dict(ckpt["model"])
        opt.load_state_dict(ckpt["optimizer"])
        torch.set_rng_state(ckpt["torch_rng"])
        state = ckpt["state"]
    end = cfg.epochs if stop_after is None else min(cfg.epochs, stop_after)
    for epoch in range(state["epoch"], end):
        t0 = time.perf_counter()
        row: dict[str, Any] = {"epoch": epoch, "train_loss": _train_epoch(model, opt, train, cfg, seed, epoch, progress)}
        if val is not None:
            row.update(_validate(model, val, cfg))
        metric = float(row.get(cfg.select_metric, -float(epoch)))  # no val: the latest epoch is "best"
        metric = math.inf if math.isnan(metric) else metric  # e.g. Chamfer when nothing is predicted
        if state["best_metric"] is None or metric < state["best_metric"]:
            state["best_metric"], state["best_epoch"] = float(metric), epoch
            atomic_save_torch(best_path, model_checkpoint(model, kind, cfg.model, epoch=epoch, spec_hash=spec_hash, metrics=row))
        state["seconds"] += time.perf_counter() - t0
        state["history"].append(row)
        state["epoch"] = epoch + 1
        atomic_save_torch(
            last_path,
            {"spec_hash": spec_hash, "model": model.state_dict(), "optimizer": opt.state_dict(), "torch_rng": torch.get_rng_state(), "state": state},
        )
    record = {
        "kind": kind,
        "seed": seed,
        "spec_hash": spec_hash,
        "spec": spec,
        "epochs_done": state["epoch"],
        "completed": state["epoch"] >= cfg.epochs,
        "history": state["history"],
        "select_metric": cfg.select_metric,
        "best_epoch": state["best_epoch"],
        "best_metric": state["best_metric"],
        "best_checkpoint": str(best_path),
        "last_checkpoint": str(last_path),
        "n_params": count_parameters(model),
        "n_train": len(train),
        "n_val": len(val) if val is not None else 0,
        "train_seconds": state["seconds"],
    }
    atomic_write_json(out / "record.json", record)
    return record
