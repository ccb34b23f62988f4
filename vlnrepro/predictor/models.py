"""Waypoint predictor networks: Transformer (paper), no-Transformer baseline, U-Net; all map panorama
features {rgb (B,12,Drgb), depth (B,12,Ddepth)} to a (B, 120, 12) heatmap of regression scores.

Heatmap ordering (see geometry.py): angle bin k is centred on 3 deg * k clockwise from the heading and
view i's sector is bins 10i-5 .. 10i+4 (mod 120). Each view token emits a 10 x 12 block for its own
sector in increasing clockwise order; the 12 blocks concatenated start at bin -5, so the heatmap is the
concatenation rolled by -5 bins (``blocks_to_heatmap``).

Position information: the paper does not mention positional embeddings, and with the circular
attention mask the Transformer treats every view alike (rotating the panorama by 30 deg rotates the
heatmap by 10 bins). ``position="none"`` (default) keeps that. ``"relative"`` adds a learned
per-layer, per-head bias for the three offsets (left / self / right), which keeps rotation
equivariance but lets a token tell its left neighbour from its right one (plain attention over a set
cannot). ``"absolute"`` adds a learned per-view embedding (breaks equivariance; for ablations).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

import torch
from torch import nn

from vlnrepro.predictor.geometry import BINS_PER_VIEW, N_ANGLES, N_DISTS, N_VIEWS, SECTOR_OFFSET

KINDS = ("transformer", "baseline", "unet")


@dataclass(frozen=True)
class PredictorModelConfig:
    """Sizes of the predictor networks (defaults = the paper's / released code's sizes)."""

    rgb_dim: int = 1280
    depth_dim: int = 128
    proj_dim: int = 768  # per-modality projection (Linear + ReLU)
    hidden: int = 768  # merged per-view feature / Transformer width
    n_layers: int = 2
    n_heads: int = 12
    ff_dim: int = 3072
    dropout: float = 0.1
    neighbours: int = 1  # each token attends to itself and this many views on each side (circular)
    position: str = "none"  # "none" | "relative" | "absolute"
    mlp_hidden: int = 768
    unet_in: int = 32  # channels of the per-view feature broadcast onto the map
    unet_channels: tuple[int, ...] = (32, 64, 128)

    def __post_init__(self) -> None:
        """Validate sizes."""
        if self.hidden % self.n_heads:
            raise ValueError(f"PredictorModelConfig: hidden {self.hidden} not divisible by n_heads {self.n_heads}")
        if self.position not in ("none", "relative", "absolute"):
            raise ValueError(f"PredictorModelConfig.position: {self.position!r} not in none/relative/absolute")
        if not 0 <= self.neighbours < N_VIEWS // 2:
            raise ValueError(f"PredictorModelConfig.neighbours: {self.neighbours} out of range")
        down = 2 ** (len(self.unet_channels) - 1)
        if N_ANGLES % down or N_DISTS % down:
            raise ValueError(f"PredictorModelConfig.unet_channels: {len(self.unet_channels)} levels do not divide 120 x 12")

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (for checkpoints)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "PredictorModelConfig":
        """Inverse of to_dict."""
        d = dict(d)
        d["unet_channels"] = tuple(d.get("unet_channels", cls.unet_channels))
        return cls(**d)


def model_config_for_profile(profile_name: str, rgb_dim: int, depth_dim: int) -> PredictorModelConfig:
    """Model sizes per profile: smoke tiny (seconds), full 384 wide (minutes on 2 cores), paper 768 (as released)."""
    base = PredictorModelConfig(rgb_dim=rgb_dim, depth_dim=depth_dim)
    if profile_name == "smoke":
        return replace(base, proj_dim=48, hidden=48, ff_dim=96, mlp_hidden=48, unet_in=8, unet_channels=(8, 16, 32))
    if profile_name == "full":
        return replace(base, proj_dim=384, hidden=384, ff_dim=1536, mlp_hidden=384, unet_in=16, unet_channels=(16, 32, 64))
    return base


def blocks_to_heatmap(blocks: torch.Tensor) -> torch.Tensor:
    """(B, 12, 10, 12) per-view sector blocks -> (B, 120, 12) heatmap with bin k centred on 3k deg."""
    b = blocks.shape[0]
    return torch.roll(blocks.reshape(b, N_ANGLES, N_DISTS), shifts=-SECTOR_OFFSET, dims=1)


def views_to_columns(feats: torch.Tensor) -> torch.Tensor:
    """(B, 12, C) per-view features -> (B, C, 120) with each view's feature on its sector's 10 angle bins."""
    cols = feats.repeat_interleave(BINS_PER_VIEW, dim=1)  # concatenation order: column c is bin c - 5
    return torch.roll(cols, shifts=-SECTOR_OFFSET, dims=1).transpose(1, 2)


class ViewEncoder(nn.Module):
    """Per view: RGB and depth features each projected (Linear + ReLU), concatenated, merged (Linear + ReLU)."""

    def __init__(self, cfg: PredictorModelConfig):
        super().__init__()
        self.rgb = nn.Sequential(nn.Linear(cfg.rgb_dim, cfg.proj_dim), nn.ReLU())
        self.depth = nn.Sequential(nn.Linear(cfg.depth_dim, cfg.proj_dim), nn.ReLU())
        self.merge = nn.Sequential(nn.Linear(2 * cfg.proj_dim, cfg.hidden), nn.ReLU())

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """(B,12,Drgb), (B,12,Dd) -> (B,12,hidden)."""
        return self.merge(torch.cat([self.rgb(rgb), self.depth(depth)], dim=-1))


class SectorHead(nn.Module):
    """MLP mapping each view token to its sector's 10 angle x 12 distance scores."""

    def __init__(self, cfg: PredictorModelConfig):
        super().__init__()
        self.mlp = nn.Sequential(
            nn.Linear(cfg.hidden, cfg.mlp_hidden), nn.ReLU(), nn.Linear(cfg.mlp_hidden, BINS_PER_VIEW * N_DISTS)
        )

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        """(B,12,hidden) -> (B,120,12)."""
        b = tokens.shape[0]
        return blocks_to_heatmap(self.mlp(tokens).reshape(b, N_VIEWS, BINS_PER_VIEW, N_DISTS))


def circular_offsets(n: int = N_VIEWS) -> torch.Tensor:
    """(n, n) signed circular offset j - i in [-n/2, n/2)."""
    i = torch.arange(n)
    return (i[None, :] - i[:, None] + n // 2) % n - n // 2


def neighbour_mask(neighbours: int, n: int = N_VIEWS) -> torch.Tensor:
    """(n, n) additive attention mask: 0 where |circular offset| <= neighbours, -inf elsewhere."""
    allowed = circular_offsets(n).abs() <= neighbours
    return torch.zeros(n, n).masked_fill(~allowed, float("-inf"))


class EncoderLayer(nn.Module):
    """Post-LayerNorm Transformer encoder layer (as BERT) taking an additive attention mask."""

    def __init__(self, cfg: PredictorModelConfig):
        super().__init__()
        self.attn = nn.MultiheadAttention(cfg.hidden, cfg.n_heads, dropout=cfg.dropout, batch_first=True)
        self.ff = nn.Sequential(
            nn.Linear(cfg.hidden, cfg.ff_dim), nn.GELU(), nn.Dropout(cfg.dropout), nn.Linear(cfg.ff_dim, cfg.hidden)
        )
        self.norm1, self.norm2 = nn.LayerNorm(cfg.hidden), nn.LayerNorm(cfg.hidden)
        self.drop = nn.Dropout(cfg.dropout)

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """x (B, L, H), mask (L, L) or (B*heads, L, L) additive."""
        a, _ = self.attn(x, x, x, attn_mask=mask, need_weights=False)
        x = self.norm1(x + self.drop(a))
        return self.norm2(x + self.drop(self.ff(x)))


class TransformerPredictor(nn.Module):
    """The paper's predictor: view encoder -> Transformer with circular-neighbour attention -> sector MLP."""

    def __init__(self, cfg: PredictorModelConfig):
        super().__init__()
        self.cfg = cfg
        self.encoder = ViewEncoder(cfg)
        self.layers = nn.ModuleList(EncoderLayer(cfg) for _ in range(cfg.n_layers))
        self.head = SectorHead(cfg)
        self.register_buffer("mask", neighbour_mask(cfg.neighbours), persistent=False)
        offs = circular_offsets()
        self.register_buffer("offset_index", (offs + cfg.neighbours).clamp(0, 2 * cfg.neighbours), persistent=False)
        if cfg.position == "relative":
            self.rel_bias = nn.Parameter(torch.zeros(cfg.n_layers, cfg.n_heads, 2 * cfg.neighbours + 1))
        if cfg.position == "absolute":
            self.view_embedding = nn.Parameter(torch.zeros(N_VIEWS, cfg.hidden))
            nn.init.normal_(self.view_embedding, std=0.02)

    def _layer_mask(self, layer: int, batch: int) -> torch.Tensor:
        """Additive mask for one layer: (12,12), or (B*heads,12,12) with the relative bias."""
        if self.cfg.position != "relative":
            return self.mask
        bias = self.rel_bias[layer][:, self.offset_index] + self.mask  # (heads, 12, 12)
        return bias.unsqueeze(0).expand(batch, -1, -1, -1).reshape(-1, N_VIEWS, N_VIEWS)

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """(B,12,Drgb), (B,12,Dd) -> (B,120,12) heatmap."""
        x = self.encoder(rgb, depth)
        if self.cfg.position == "absolute":
            x = x + self.view_embedding
        for i, layer in enumerate(self.layers):
            x = layer(x, self._layer_mask(i, x.shape[0]))
        return self.head(x)


class BaselinePredictor(nn.Module):
    """No Transformer: each view's merged feature is mapped by the MLP to its own sector independently."""

    def __init__(self, cfg: PredictorModelConfig):
        super().__init__()
        self.cfg = cfg
        self.encoder = ViewEncoder(cfg)
        self.head = SectorHead(cfg)

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """(B,12,Drgb), (B,12,Dd) -> (B,120,12) heatmap."""
        return self.head(self.encoder(rgb, depth))


def _pad(x: torch.Tensor) -> torch.Tensor:
    """Pad (B,C,A,D) by 1: circular on angle (A), zeros on distance (D)."""
    x = torch.cat([x[:, :, -1:], x, x[:, :, :1]], dim=2)
    return nn.functional.pad(x, (1, 1, 0, 0))


class ConvBlock(nn.Module):
    """Two (pad, 3x3 conv, BatchNorm, ReLU) with circular angle padding."""

    def __init__(self, c_in: int, c_out: int):
        super().__init__()
        self.c1, self.c2 = nn.Conv2d(c_in, c_out, 3), nn.Conv2d(c_out, c_out, 3)
        self.b1, self.b2 = nn.BatchNorm2d(c_out), nn.BatchNorm2d(c_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B,c_in,A,D) -> (B,c_out,A,D)."""
        x = torch.relu(self.b1(self.c1(_pad(x))))
        return torch.relu(self.b2(self.c2(_pad(x))))


class UNetPredictor(nn.Module):
    """U-Net on the 120 x 12 map; input = merged per-view features broadcast to their sector's angle columns.

    A distance-coordinate channel (j / 11) is appended: the broadcast input is constant along distance,
    so without it only the zero padding could make the output depend on distance.
    """

    def __init__(self, cfg: PredictorModelConfig):
        super().__init__()
        self.cfg = cfg
        self.encoder = ViewEncoder(cfg)
        self.reduce = nn.Sequential(nn.Linear(cfg.hidden, cfg.unet_in), nn.ReLU())
        ch = cfg.unet_channels
        self.down = nn.ModuleList([ConvBlock(cfg.unet_in + 1, ch[0])] + [ConvBlock(ch[i - 1], ch[i]) for i in range(1, len(ch))])
        self.up = nn.ModuleList(nn.ConvTranspose2d(ch[i], ch[i - 1], 2, stride=2) for i in range(len(ch) - 1, 0, -1))
        self.up_blocks = nn.ModuleList(ConvBlock(2 * ch[i - 1], ch[i - 1]) for i in range(len(ch) - 1, 0, -1))
        self.out = nn.Conv2d(ch[0], 1, 1)
        self.register_buffer("dist_coord", torch.linspace(0.0, 1.0, N_DISTS), persistent=False)

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """(B,12,Drgb), (B,12,Dd) -> (B,120,12) heatmap."""
        cols = views_to_columns(self.reduce(self.encoder(rgb, depth)))  # (B, C, 120)
        b = cols.shape[0]
        x = cols.unsqueeze(-1).expand(-1, -1, -1, N_DISTS)
        x = torch.cat([x, self.dist_coord.view(1, 1, 1, N_DISTS).expand(b, 1, N_ANGLES, N_DISTS)], dim=1)
        skips = []
        for i, block in enumerate(self.down):
            if i:
                x = nn.functional.max_pool2d(x, 2)
            x = block(x)
            skips.append(x)
        for up, block, skip in zip(self.up, self.up_blocks, reversed(skips[:-1])):
            x = block(torch.cat([up(x), skip], dim=1))
        return self.out(x).squeeze(1)


def build_model(kind: str, cfg: PredictorModelConfig) -> nn.Module:
    """Instantiate 'transformer' | 'baseline' | 'unet'."""
    if kind == "transformer":
        return TransformerPredictor(cfg)
    if kind == "baseline":
        return BaselinePredictor(cfg)
    if kind == "unet":
        return UNetPredictor(cfg)
    raise ValueError(f"unknown predictor kind {kind!r}; expected one of {KINDS}")


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
