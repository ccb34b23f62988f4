"""Depth encoder: a small ResNet over depth views, pretrained on train houses to predict free space, then frozen.

The paper uses the DD-PPO ResNet-50 depth encoder (pretrained for PointGoal navigation); no such weights
exist offline. Our stand-in is a 4-stage residual network (~1.7 M parameters, 256-d output per view)
pretrained with a navigation-relevant objective: for each view predict the free-space distance to the
first obstacle (for the agent's body, from the navigability grid) along `n_directions` horizontal rays
spanning the view's field of view, clipped at `max_free` metres. After pretraining it is frozen.
GroupNorm (not BatchNorm) keeps training-time and frozen behaviour identical and batch-independent.
Architecture: stride-2 stem + 2x2 max-pool, 4 stages of BasicBlocks (stride 1, 2, 2, 2), spatial pooling to
(2 rows x 4 columns) so the left-to-right layout survives, then Linear + ReLU to feature_dim.

Input depth views of any size are resized to `input_size` (area-averaged when larger, bilinear when
smaller) and divided by `max_depth`, so the same weights serve every profile resolution.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from vlnrepro.io_utils import DataError

WEIGHTS_FORMAT = "vlnrepro.depth_encoder/1"


@dataclass(frozen=True)
class DepthEncoderConfig:
    """Architecture and input/target conventions of the depth encoder."""

    input_size: int = 64  # views are resized to input_size x input_size
    max_depth: float = 10.0  # metres; input depth is divided by this
    widths: tuple[int, ...] = (32, 64, 128, 256)  # channels of the 4 residual stages
    blocks_per_stage: int = 1
    stem_pool: bool = True  # 2x2 max-pool after the stride-2 stem (total stride 4 before the stages)
    pool: tuple[int, int] = (2, 4)  # (rows, cols) of the spatial pooling before the projection
    feature_dim: int = 256  # output feature size per view
    n_directions: int = 16  # free-space rays per view (pretraining head)
    hfov_deg: float = 90.0
    max_free: float = 5.0  # metres; free-space targets are clipped here


def direction_offsets(config: DepthEncoderConfig) -> np.ndarray:
    """(K,) relative angles (radians, clockwise from the view's axis) of the free-space rays: bin centres across the HFOV."""
    k = config.n_directions
    half = np.deg2rad(config.hfov_deg) / 2
    return -half + (np.arange(k) + 0.5) * (2 * half / k)


def _norm(channels: int) -> nn.GroupNorm:
    """GroupNorm (no batch statistics: identical behaviour in training and frozen use)."""
    return nn.GroupNorm(min(8, channels), channels)


class BasicBlock(nn.Module):
    """Two 3x3 convolutions with GroupNorm and an identity (or 1x1 projection) shortcut."""

    def __init__(self, c_in: int, c_out: int, stride: int):
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False)
        self.bn1 = _norm(c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False)
        self.bn2 = _norm(c_out)
        self.short = (
            nn.Identity()
            if stride == 1 and c_in == c_out
            else nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, bias=False), _norm(c_out))
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Residual block forward."""
        y = F.relu(self.bn1(self.conv1(x)))
        return F.relu(self.bn2(self.conv2(y)) + self.short(x))


class DepthEncoder(nn.Module):
    """Depth views (B, H, W) metres -> features (B, feature_dim); `predict_free_space` adds the pretraining head."""

    def __init__(self, config: DepthEncoderConfig = DepthEncoderConfig()):
        super().__init__()
        self.config = config
        w = config.widths
        self.stem = nn.Sequential(
            nn.Conv2d(1, w[0], 3, 2, 1, bias=False), _norm(w[0]), nn.ReLU(), nn.MaxPool2d(2) if config.stem_pool else nn.Identity()
        )
        blocks: list[nn.Module] = []
        c_in = w[0]
        for i, c in enumerate(w):
            for b in range(config.blocks_per_stage):
                blocks.append(BasicBlock(c_in, c, 2 if (b == 0 and i > 0) else 1))
                c_in = c
        self.blocks = nn.Sequential(*blocks)
        self.proj = nn.Sequential(nn.Linear(w[-1] * config.pool[0] * config.pool[1], config.feature_dim), nn.ReLU())
        self.head = nn.Linear(config.feature_dim, config.n_directions)

    @property
    def feature_dim(self) -> int:
        """Size of the per-view feature."""
        return self.config.feature_dim

    def preprocess(self, depth: np.ndarray | torch.Tensor) -> torch.Tensor:
        """(B, H, W) metres -> (B, 1, S, S) in [0, 1]."""
        x = torch.as_tensor(np.ascontiguousarray(depth)) if isinstance(depth, np.ndarray) else depth
        if x.ndim != 3:
            raise ValueError(f"DepthEncoder: expected depth of shape (B, H, W), got {tuple(x.shape)}")
        x = (x.float().clamp(0.0, self.config.max_depth) / self.config.max_depth).unsqueeze(1)
        s = self.config.input_size
        if x.shape[-2:] != (s, s):
            if min(x.shape[-2:]) > s:
                x = F.adaptive_avg_pool2d(x, (s, s))
            else:
                x = F.interpolate(x, size=(s, s), mode="bilinear", align_corners=False)
        return x

    def forward(self, depth: np.ndarray | torch.Tensor) -> torch.Tensor:
        """Per-view features (B, feature_dim)."""
        x = self.blocks(self.stem(self.preprocess(depth)))
        x = F.adaptive_avg_pool2d(x, self.config.pool).flatten(1)
        return self.proj(x)

    def predict_free_space(self, depth: np.ndarray | torch.Tensor) -> torch.Tensor:
        """Predicted free distance / max_free along the view's K rays (B, K) (left to right)."""
        return self.head(self(depth))


def config_to_dict(config: DepthEncoderConfig) -> dict:
    """JSON/torch-safe dict of a DepthEncoderConfig (tuples as lists)."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(config).items()}


def config_from_dict(data: dict, path: str | Path = "<dict>") -> DepthEncoderConfig:
    """Rebuild a DepthEncoderConfig, naming the file on an unknown or missing field."""
    names = set(DepthEncoderConfig.__dataclass_fields__)
    unknown = sorted(set(data) - names)
    if unknown:
        raise DataError(path, "config", f"unknown key(s) {unknown}")
    return DepthEncoderConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})


def make_depth_encoder(config: DepthEncoderConfig, seed: int) -> DepthEncoder:
    """A freshly initialised DepthEncoder whose initial weights depend only on seed (global RNG untouched)."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return DepthEncoder(config)


def freeze(model: DepthEncoder) -> DepthEncoder:
    """Eval mode, no gradients."""
    for p in model.parameters():
        p.requires_grad_(False)
    return model.eval()


def weights_payload(model: DepthEncoder, record: dict | None = None) -> dict:
    """What a weights file holds: format tag, config, state dict, optional training record."""
    return {
        "format": WEIGHTS_FORMAT,
        "config": config_to_dict(model.config),
        "state_dict": {k: v.detach().clone() for k, v in model.state_dict().items()},
        "record": record or {},
    }


def load_depth_encoder(path: str | Path) -> DepthEncoder:
    """Load pretrained weights written by pretrain_depth_encoder -> frozen eval-mode DepthEncoder."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no depth-encoder weights (run vlnrepro.encoders.pretrain_depth_encoder)")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise DataError(path, "<file>", f"not a readable torch file: {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format") != WEIGHTS_FORMAT:
        raise DataError(path, "format", f"expected {WEIGHTS_FORMAT!r}")
    for key in ("config", "state_dict"):
        if key not in payload:
            raise DataError(path, key, "missing")
    model = DepthEncoder(config_from_dict(payload["config"], path))
    try:
        model.load_state_dict(payload["state_dict"], strict=True)
    except RuntimeError as exc:
        raise DataError(path, "state_dict", str(exc)) from exc
    return freeze(model)
