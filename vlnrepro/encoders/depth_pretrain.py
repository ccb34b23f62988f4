"""Pretraining of the depth encoder on benchmark train houses: predict free space along rays across each view.

Data: navigable points (explicit rng) in each house, a random heading, the 12-view depth panorama from
the Renderer at the agent's camera height; targets from `NavMesh.ray_free_distances` from the agent's
floor position along K headings spanning each view's HFOV, clipped at `max_free`. Training: AdamW with a
cosine schedule, MSE on targets / max_free, horizontal-flip augmentation (columns and rays reversed),
data order and flips drawn from (seed, epoch) so a resumed run reproduces an uninterrupted one exactly.
Atomic checkpoints every `checkpoint_every` steps and at each epoch end; the weights file and a JSON
training record (data size, epochs, losses, mean-prediction baseline, seconds) are written beside it.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from tqdm.auto import tqdm

from vlnrepro.encoders.depth import (
    DepthEncoder,
    DepthEncoderConfig,
    config_to_dict,
    direction_offsets,
    make_depth_encoder,
    weights_payload,
)
from vlnrepro.io_utils import atomic_save_npz, atomic_save_torch, atomic_write_json, log_cache_use, read_json

BEHAVIOUR = 1  # depth pretraining (views, targets, optimisation): bump when the pretrained encoder changes
N_VIEWS = 12
VIEW_SPACING = 2 * math.pi / N_VIEWS


@dataclass(frozen=True)
class DepthPretrainConfig:
    """Budget and optimiser settings of the free-space pretraining."""

    n_views: int = 6000  # depth views in the data set (rounded up to whole 12-view panoramas)
    epochs: int = 4
    batch_size: int = 64
    lr: float = 2e-3
    weight_decay: float = 1e-4
    min_lr_fraction: float = 0.05  # cosine schedule ends at lr * this
    warmup_fraction: float = 0.05
    val_fraction: float = 0.15
    min_val_scenes: int = 5  # hold out whole houses when at least this many scenes, else panoramas
    ray_step: float = 0.0  # NavMesh.ray_free_distances step (0 = continuous, resolution cell / 2)
    flip: bool = True  # horizontal-flip augmentation
    checkpoint_every: int = 50  # steps

    @staticmethod
    def from_profile(profile: Any) -> "DepthPretrainConfig":
        """Budget fields from profile.encoders."""
        enc = profile.encoders
        return DepthPretrainConfig(n_views=enc.depth_pretrain_views, epochs=enc.depth_pretrain_epochs, batch_size=enc.batch_size)


@dataclass
class DepthDataset:
    """Depth views (N, H, W) float32 metres, free-space targets (N, K) float32 metres, panorama/scene ids per view."""

    depth: np.ndarray
    free: np.ndarray
    panorama: np.ndarray
    scene: np.ndarray

    def subset(self, mask: np.ndarray) -> "DepthDataset":
        """Views where mask is true."""
        return DepthDataset(self.depth[mask], self.free[mask], self.panorama[mask], self.scene[mask])

    def __len__(self) -> int:
        return len(self.depth)


def _digest(obj: Any) -> str:
    """Short stable hash of a JSON-serialisable object."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


def ray_headings(heading: float, config: DepthEncoderConfig) -> np.ndarray:
    """(12, K) world headings of the free-space rays of each panorama view (view i faces heading - i*30 deg)."""
    view_h = heading - np.arange(N_VIEWS) * VIEW_SPACING
    return view_h[:, None] - direction_offsets(config)[None, :]


def collect_scene_views(
    scene: Any, n_panoramas: int, rng: np.random.Generator, env: Any, agent: Any, config: DepthEncoderConfig, ray_step: float
) -> tuple[np.ndarray, np.ndarray]:
    """Render n_panoramas depth panoramas at random navigable poses of scene -> depth (12n, H, W), free (12n, K)."""
    from vlnrepro.environment import NavMesh, RenderConfig, Renderer

    navmesh = NavMesh(scene, agent)
    renderer = Renderer(scene, RenderConfig.from_env(env))
    points = np.asarray(navmesh.sample_navigable(rng, n_panoramas), dtype=np.float64).reshape(-1, 3)
    depth, free = [], []
    for p in points:
        heading = float(rng.uniform(0.0, 2 * math.pi))
        pano = renderer.render_panorama(p, heading, agent.camera_height)
        heads = ray_headings(heading, config)
        dist = np.asarray(navmesh.ray_free_distances(p, heads.ravel(), config.max_free, ray_step), dtype=np.float32)
        depth.append(np.asarray(pano["depth"], dtype=np.float32))
        free.append(np.minimum(dist.reshape(heads.shape), config.max_free))
    return np.concatenate(depth), np.concatenate(free)


def build_dataset(
    scenes: Sequence[Any], n_views: int, seed: int, env: Any, agent: Any, config: DepthEncoderConfig, ray_step: float
) -> DepthDataset:
    """Depth views and free-space targets from the given scenes (panoramas spread evenly over scenes)."""
    n_pano = max(1, math.ceil(n_views / N_VIEWS))
    per_scene = [n_pano // len(scenes) + (i < n_pano % len(scenes)) for i in range(len(scenes))]
    parts, pano_ids, scene_ids = [], [], []
    offset = 0
    for i, (scene, n) in enumerate(tqdm(list(zip(scenes, per_scene)), desc="depth views", unit="house", leave=False)):
        if n == 0:
            continue
        rng = np.random.default_rng([seed, i])
        d, f = collect_scene_views(scene, n, rng, env, agent, config, ray_step)
        parts.append((d, f))
        k = len(d) // N_VIEWS
        pano_ids.append(np.repeat(np.arange(offset, offset + k), N_VIEWS))
        scene_ids.append(np.full(len(d), i))
        offset += k
    return DepthDataset(
        np.concatenate([p[0] for p in parts]),
        np.concatenate([p[1] for p in parts]),
        np.concatenate(pano_ids),
        np.concatenate(scene_ids),
    )


def split_dataset(data: DepthDataset, cfg: DepthPretrainConfig, seed: int) -> tuple[DepthDataset, DepthDataset, str]:
    """Held-out split: whole scenes if there are enough of them, else whole panoramas."""
    rng = np.random.default_rng([seed, 7])
    scenes = np.unique(data.scene)
    if len(scenes) >= cfg.min_val_scenes:
        n_val = max(1, round(cfg.val_fraction * len(scenes)))
        val = np.isin(data.scene, rng.permutation(scenes)[:n_val])
        how = f"{n_val} of {len(scenes)} houses"
    else:
        panos = np.unique(data.panorama)
        n_val = max(1, round(cfg.val_fraction * len(panos)))
        if n_val >= len(panos):
            raise ValueError(f"depth pretraining: {len(panos)} panorama(s) are too few for a held-out split")
        val = np.isin(data.panorama, rng.permutation(panos)[:n_val])
        how = f"{n_val} of {len(panos)} panoramas"
    return data.subset(~val), data.subset(val), how


def lr_at(step: int, total: int, cfg: DepthPretrainConfig) -> float:
    """Linear warm-up over the first warmup_fraction of steps, then cosine from lr to lr * min_lr_fraction."""
    warm = max(1, int(cfg.warmup_fraction * total))
    if step < warm:
        return cfg.lr * (step + 1) / warm
    t = min(1.0, (step - warm) / max(1, total - warm))
    return cfg.lr * (cfg.min_lr_fraction + (1 - cfg.min_lr_fraction) * 0.5 * (1 + math.cos(math.pi * t)))


def epoch_plan(n: int, batch: int, epoch: int, seed: int, flip: bool) -> tuple[np.ndarray, np.ndarray]:
    """(steps, batch) view indices and flip flags of one epoch, a pure function of (seed, epoch)."""
    rng = np.random.default_rng([seed, 1000 + epoch])
    steps = n // batch
    order = rng.permutation(n)[: steps * batch].reshape(steps, batch)
    flips = rng.random((steps, batch)) < 0.5 if flip else np.zeros((steps, batch), bool)
    return order, flips


def make_batch(data: DepthDataset, idx: np.ndarray, flips: np.ndarray, max_free: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Depth views and normalised targets of a batch, flipped left-right where flips is set."""
    x = data.depth[idx].copy()
    y = data.free[idx] / max_free
    x[flips] = x[flips][:, :, ::-1]
    y[flips] = y[flips][:, ::-1]
    return torch.from_numpy(np.ascontiguousarray(x)), torch.from_numpy(np.ascontiguousarray(y, dtype=np.float32))


@torch.no_grad()
def evaluate(model: DepthEncoder, data: DepthDataset, baseline: np.ndarray, batch: int = 256) -> dict[str, float]:
    """Held-out MSE (normalised targets) and MAE (metres) of the model and of predicting the train mean."""
    was_training = model.training
    model.eval()
    pred = torch.cat([model.predict_free_space(data.depth[i : i + batch]) for i in range(0, len(data), batch)]).numpy()
    model.train(was_training)
    m = model.config.max_free
    y = data.free / m
    base = np.broadcast_to(baseline / m, y.shape)
    return {
        "val_loss": float(np.mean((pred - y) ** 2)),
        "baseline_loss": float(np.mean((base - y) ** 2)),
        "val_mae_m": float(np.mean(np.abs(pred - y)) * m),
        "baseline_mae_m": float(np.mean(np.abs(base - y)) * m),
    }


def train_free_space(
    train: DepthDataset,
    val: DepthDataset,
    config: DepthEncoderConfig,
    cfg: DepthPretrainConfig,
    seed: int,
    checkpoint_path: str | Path,
    max_steps: int | None = None,
) -> tuple[DepthEncoder, dict[str, Any]]:
    """Train (resuming from checkpoint_path if it matches) and return (model, state); stop early after max_steps total."""
    checkpoint_path = Path(checkpoint_path)
    batch = min(cfg.batch_size, len(train))
    if batch < 2:
        raise ValueError(f"depth pretraining: {len(train)} training view(s) are too few")
    steps_per_epoch = len(train) // batch
    total = steps_per_epoch * cfg.epochs
    fingerprint = _digest([config_to_dict(config), asdict(cfg), seed, _array_digest(train.depth), _array_digest(train.free)])
    baseline = train.free.mean(axis=0)
    model = make_depth_encoder(config, seed)
    with torch.no_grad():  # start exactly at the mean-prediction baseline
        model.head.weight.zero_()
        model.head.bias.copy_(torch.from_numpy(baseline / config.max_free))
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    state: dict[str, Any] = {"step": 0, "history": [], "epoch_loss_sum": 0.0, "fingerprint": fingerprint}
    ckpt = _load_checkpoint(checkpoint_path)
    if ckpt is not None and ckpt.get("fingerprint") == fingerprint:
        model.load_state_dict(ckpt["model"])
        opt.load_state_dict(ckpt["opt"])
        state = {k: ckpt[k] for k in ("step", "history", "epoch_loss_sum", "fingerprint")}

    def save() -> None:
        atomic_save_torch(checkpoint_path, {"model": model.state_dict(), "opt": opt.state_dict(), **state})

    model.train()
    bar = tqdm(total=total, initial=state["step"], desc="depth pretrain", unit="step", leave=False)
    while state["step"] < total and (max_steps is None or state["step"] < max_steps):
        epoch, k = divmod(state["step"], steps_per_epoch)
        order, flips = epoch_plan(len(train), batch, epoch, seed, cfg.flip)
        x, y = make_batch(train, order[k], flips[k], config.max_free)
        for group in opt.param_groups:
            group["lr"] = lr_at(state["step"], total, cfg)
        loss = F.mse_loss(model.predict_free_space(x), y)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        state["step"] += 1
        state["epoch_loss_sum"] += loss.item()
        bar.update(1)
        bar.set_postfix(loss=f"{loss.item():.4f}")
        if state["step"] % steps_per_epoch == 0:
            ev = evaluate(model, val, baseline)
            state["history"].append({"epoch": epoch + 1, "train_loss": state["epoch_loss_sum"] / steps_per_epoch, **ev})
            state["epoch_loss_sum"] = 0.0
            save()
        elif state["step"] % cfg.checkpoint_every == 0:
            save()
    bar.close()
    if state["step"] < total:
        save()
    state.update(total_steps=total, steps_per_epoch=steps_per_epoch, batch_size=batch, baseline_free_m=baseline.tolist())
    return model.eval(), state


def _load_checkpoint(path: Path) -> dict[str, Any] | None:
    """A checkpoint dict, or None when absent or unreadable (an unreadable one is ignored and overwritten)."""
    if not path.exists():
        return None
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception:
        return None
    return ckpt if isinstance(ckpt, dict) else None


def _array_digest(a: np.ndarray) -> str:
    """sha256 prefix of an array's bytes and shape."""
    h = hashlib.sha256(str((a.shape, a.dtype.str)).encode())
    h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


def record_path(out_path: str | Path) -> Path:
    """The training-record JSON beside the weights file."""
    return Path(out_path).with_suffix(".json")


def pretrain_spec(profile: Any, scene_ids: Sequence[str], seed: int, agent: Any = None,
                  encoder_config: DepthEncoderConfig | None = None, pretrain_config: DepthPretrainConfig | None = None) -> dict[str, Any]:
    """What a pretrained encoder depends on (its cache key's document), as pretrain_depth_encoder builds it, without training."""
    env = profile.env
    if agent is None:
        from vlnrepro.environment import R2R_AGENT as agent  # noqa: N811
    config = encoder_config or DepthEncoderConfig(input_size=min(64, env.depth_res), max_depth=env.max_depth, hfov_deg=env.hfov_deg)
    cfg = pretrain_config or DepthPretrainConfig.from_profile(profile)
    return {
        "scene_ids": list(scene_ids),
        "seed": seed,
        "rgb_res": env.rgb_res,
        "depth_res": env.depth_res,
        "agent": repr(agent),
        "scenes_config": asdict(profile.scenes),
        "encoder_config": config_to_dict(config),
        "pretrain_config": asdict(cfg),
        "behaviour": BEHAVIOUR,
    }


def pretrain_depth_encoder(
    profile: Any,
    scene_ids: Sequence[str],
    out_path: str | Path,
    seed: int,
    *,
    scene_loader: Callable[[str], Any] | None = None,
    scene_cache_dir: str | Path | None = None,
    agent: Any = None,
    encoder_config: DepthEncoderConfig | None = None,
    pretrain_config: DepthPretrainConfig | None = None,
    max_steps: int | None = None,
) -> dict[str, Any]:
    """Pretrain on scene_ids (train houses), write weights to out_path + record JSON beside it; returns the record.

    Scenes come from scene_loader (default: the profile's benchmark houses via vlnrepro.scenes.get_scene,
    cached in scene_cache_dir). Reuses finished weights whose record matches this exact spec; resumes an
    interrupted run from its checkpoint (`<out_path>.ckpt`); the rendered data set is kept in
    `<out_path>.data.npz`. max_steps stops early (checkpointed, record has complete=False, no weights).
    """
    if not scene_ids:
        raise ValueError("pretrain_depth_encoder: no scene ids given")
    out_path = Path(out_path)
    env = profile.env
    if agent is None:
        from vlnrepro.environment import R2R_AGENT as agent  # noqa: N811
    config = encoder_config or DepthEncoderConfig(input_size=min(64, env.depth_res), max_depth=env.max_depth, hfov_deg=env.hfov_deg)
    cfg = pretrain_config or DepthPretrainConfig.from_profile(profile)
    spec = pretrain_spec(profile, scene_ids, seed, agent, config, cfg)
    spec_hash = _digest(spec)
    rec_file = record_path(out_path)
    if out_path.exists() and rec_file.exists():
        old = read_json(rec_file)
        if old.get("spec_hash") == spec_hash and old.get("complete"):
            log_cache_use(out_path.parent, "depth_encoder", spec_hash, reused=True)
            return old
    log_cache_use(out_path.parent, "depth_encoder", spec_hash, reused=False)

    t0 = time.perf_counter()
    data_file = out_path.with_name(out_path.name + ".data.npz")
    data = _load_dataset(data_file, spec_hash)
    if data is None:
        loader = scene_loader or _benchmark_scene_loader(profile, scene_cache_dir)
        scenes = [loader(s) for s in scene_ids]
        data = build_dataset(scenes, cfg.n_views, seed, env, agent, config, cfg.ray_step)
        atomic_save_npz(data_file, depth=data.depth, free=data.free, panorama=data.panorama, scene=data.scene, spec_hash=np.array(spec_hash))
    t_data = time.perf_counter() - t0
    train, val, split = split_dataset(data, cfg, seed)
    t1 = time.perf_counter()
    model, state = train_free_space(train, val, config, cfg, seed, out_path.with_name(out_path.name + ".ckpt"), max_steps)
    t_train = time.perf_counter() - t1
    complete = state["step"] >= state["total_steps"]
    last = state["history"][-1] if state["history"] else evaluate(model, val, np.asarray(state["baseline_free_m"]))
    record = {
        "spec_hash": spec_hash,
        "complete": complete,
        "spec": spec,
        "n_views": len(data),
        "n_train_views": len(train),
        "n_val_views": len(val),
        "val_split": split,
        "depth_res": int(data.depth.shape[-1]),
        "epochs": cfg.epochs,
        "steps": state["step"],
        "total_steps": state["total_steps"],
        "batch_size": state["batch_size"],
        "train_loss": last.get("train_loss"),
        "val_loss": last["val_loss"],
        "baseline_loss": last["baseline_loss"],
        "val_mae_m": last["val_mae_m"],
        "baseline_mae_m": last["baseline_mae_m"],
        "history": state["history"],
        "seconds_data": round(t_data, 2),
        "seconds_train": round(t_train, 2),
        "seconds": round(t_data + t_train, 2),
        "n_params": sum(p.numel() for p in model.parameters()),
    }
    if complete:
        atomic_save_torch(out_path, weights_payload(model, record))
    atomic_write_json(rec_file, record)
    return record


def _load_dataset(path: Path, spec_hash: str) -> DepthDataset | None:
    """The cached data set if it exists, is readable and was built for this spec."""
    if not path.exists():
        return None
    try:
        with np.load(path) as z:
            if str(z["spec_hash"]) != spec_hash:
                return None
            return DepthDataset(z["depth"], z["free"], z["panorama"], z["scene"])
    except Exception:
        return None


def _benchmark_scene_loader(profile: Any, cache_dir: str | Path | None) -> Callable[[str], Any]:
    """scene_id -> the profile's benchmark house (vlnrepro.scenes.get_scene with the profile's HouseConfig)."""
    from vlnrepro.scenes import HouseConfig, get_scene

    house = HouseConfig.from_profile(profile.scenes)
    return lambda scene_id: get_scene(scene_id, cache_dir, house)
