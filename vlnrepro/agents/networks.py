"""The one policy interface of the navigation agents and the network parts CMA and VLN-BERT share (docs/experiments.md §3).

A `Policy` runs B episodes side by side. Per episode: `encode_instruction` once, `initial_state(B)`, then one
`act` per decision. The two agents (vlnrepro.agents.cma, vlnrepro.agents.vlnbert) differ only in
`_encode_language` and `_step`; instruction blanking (no-language variant), the start state, the previous-action
encoding, the visual feature merge (App. B eq. 5), logit masking and keeping finished episodes unchanged live here.

Select-head candidate layout (what the trainer builds; `pad_candidates` does it):
    candidates (B, Kmax + 1, Dview + 64): row b holds its K_b candidates at 0..K_b-1, padding (any values) at
    K_b..Kmax-1 and STOP (zero features, `Candidates.features[K_b]`) ALWAYS at position Kmax; cand_mask True = valid
    (0..K_b-1 and Kmax). Logits are (B, Kmax + 1), -inf where cand_mask is False, so STOP is the last valid index of
    every row. `logit_to_candidate_index` / `candidate_to_logit_index` map to and from `Candidates` indices (STOP = K_b).
    The networks treat candidate rows alike (no position information), so a valid logit never depends on padded rows.
Low-level head: no candidates (pass None); logits (B, 4) over STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT.

Previous action (`prev_action` of `act`): select head, FloatTensor (B, Dview + 64), the features of the candidate chosen
at the previous step (zeros at t=0); only its direction part (last 64 values, App. B: "represented by the directional
encoding") enters the network. Low-level head: LongTensor (B,), previous low-level action id + 1, 0 at t=0.

Instruction: tokens (B, L) padded at the end with 0, mask (B, L) True = real token. A row without any real token, and
every row when `PolicyConfig.no_language` is set (tokens replaced by 0 = padding, before the network sees them),
attends exactly one padding token (position 0): the defined "empty instruction".
"""

from __future__ import annotations

import importlib
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from vlnrepro.agents.types import DIRECTION_DIM, LOWLEVEL, N_LOWLEVEL, N_VIEWS, SELECT, direction_encoding

AGENTS = {"cma": "vlnrepro.agents.cma:CMAPolicy", "vlnbert": "vlnrepro.agents.vlnbert:VLNBertPolicy"}
HEADS = (SELECT, LOWLEVEL)
PAD_ID = 0


@dataclass(frozen=True)
class PolicyConfig:
    """Sizes and switches of an agent network (defaults: the paper's CMA sizes, `full`-profile features)."""

    vocab_size: int = 0  # CMA word vocabulary (with <pad>=0, <unk>=1); VLN-BERT uses the BERT vocabulary
    rgb_dim: int = 1280  # Drgb (EfficientNet-Lite0)
    depth_dim: int = 128  # Ddepth
    modality_dim: int = 256  # output of W_rgb and W_depth (App. B eq. 5) before the merge
    word_embedding_dim: int = 256  # CMA word embeddings (learned from scratch)
    hidden_dim: int = 512  # CMA: state, instruction (2 x 256 Bi-LSTM) and merged visual feature size
    action_dim: int = 64  # previous-action encoding projected by W_act (CMA)
    dropout: float = 0.1
    no_language: bool = False  # the instruction-blind variant: the instruction is replaced by padding
    cma_visual_context: str = "views"  # what CMA's SoftATTN attends: "views" (12) or "candidates" (select head)
    bert_dir: str = ""  # folder with config.json + model.safetensors; "" = the offline MiniLM package
    bert_cross_layers: int = 4  # last BERT layers reused for the state/candidate cross-modal step
    freeze_word_embeddings: bool = True  # VLN-BERT: keep the 30522 x 384 word embeddings fixed
    language_no_grad: bool = False  # VLN-BERT: encode the instruction without gradients (cheaper training)

    def __post_init__(self) -> None:
        """Reject impossible sizes."""
        for name in ("rgb_dim", "depth_dim", "modality_dim", "word_embedding_dim", "hidden_dim", "action_dim"):
            if getattr(self, name) <= 0:
                raise ValueError(f"PolicyConfig.{name} must be positive, got {getattr(self, name)}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"PolicyConfig.dropout must be in [0, 1), got {self.dropout}")
        if self.cma_visual_context not in ("views", "candidates"):
            raise ValueError(f"PolicyConfig.cma_visual_context must be 'views' or 'candidates', got {self.cma_visual_context!r}")
        if self.hidden_dim % 2:
            raise ValueError(f"PolicyConfig.hidden_dim must be even (Bi-LSTM halves), got {self.hidden_dim}")

    @property
    def view_dim(self) -> int:
        """Dview = Drgb + Ddepth."""
        return self.rgb_dim + self.depth_dim

    @property
    def feature_dim(self) -> int:
        """Candidate feature size Dview + 64."""
        return self.view_dim + DIRECTION_DIM


@dataclass
class InstructionContext:
    """The encoded instruction: words (B, L, H), mask (B, L) True = attendable, init_state (B, Hs) the start state."""

    words: torch.Tensor
    mask: torch.Tensor
    init_state: torch.Tensor


@dataclass
class State:
    """Recurrent state: hidden (B, Hs); started (B,) False until the episode's first active step."""

    hidden: torch.Tensor
    started: torch.Tensor


def build_policy(agent: str, head: str, cfg: PolicyConfig) -> "Policy":
    """The network of `agent` ('cma' | 'vlnbert') with a `head` ('select' | 'lowlevel')."""
    if agent not in AGENTS:
        raise ValueError(f"unknown agent {agent!r}; valid: {', '.join(AGENTS)}")
    if head not in HEADS:
        raise ValueError(f"unknown head {head!r}; valid: {', '.join(HEADS)}")
    module, cls = AGENTS[agent].split(":")
    return getattr(importlib.import_module(module), cls)(head, cfg)


def count_parameters(module: nn.Module, trainable_only: bool = True) -> int:
    """Number of (trainable) parameters."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad or not trainable_only)


def masked_softmax(scores: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Softmax over the last axis where mask is True (zero elsewhere); every row needs one True."""
    return torch.softmax(scores.masked_fill(~mask, torch.finfo(scores.dtype).min), dim=-1) * mask


class SoftAttention(nn.Module):
    """Scaled dot-product attention of one query vector over a key set: SoftATTN(keys, query)."""

    def __init__(self, query_dim: int, key_dim: int):
        super().__init__()
        self.proj = nn.Linear(query_dim, key_dim, bias=False)

    def forward(self, query: torch.Tensor, keys: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """query (B, Dq), keys (B, N, Dk), mask (B, N) -> (context (B, Dk), weights (B, N))."""
        scores = torch.einsum("bnd,bd->bn", keys, self.proj(query)) / math.sqrt(keys.shape[-1])
        weights = masked_softmax(scores, mask)
        return torch.einsum("bn,bnd->bd", weights, keys), weights


class VisualEncoder(nn.Module):
    """App. B eq. 5: f = ReLU([ReLU(v_rgb W_rgb); ReLU(v_d W_depth); d] W_merge) for (..., Drgb + Ddepth + 64) inputs."""

    def __init__(self, cfg: PolicyConfig, out_dim: int):
        super().__init__()
        self.rgb_dim, self.depth_dim = cfg.rgb_dim, cfg.depth_dim
        self.rgb = nn.Linear(cfg.rgb_dim, cfg.modality_dim)
        self.depth = nn.Linear(cfg.depth_dim, cfg.modality_dim)
        self.merge = nn.Linear(2 * cfg.modality_dim + DIRECTION_DIM, out_dim)
        self.drop = nn.Dropout(cfg.dropout)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        """(..., Dview + 64) -> (..., out_dim)."""
        rgb, depth, direction = features.split([self.rgb_dim, self.depth_dim, DIRECTION_DIM], dim=-1)
        parts = [F.relu(self.rgb(self.drop(rgb))), F.relu(self.depth(self.drop(depth))), direction]
        return F.relu(self.merge(torch.cat(parts, dim=-1)))


class PrevActionEncoder(nn.Module):
    """Previous decision as a 64-d vector: the chosen candidate's direction encoding, or a low-level action embedding."""

    def __init__(self, head: str):
        super().__init__()
        self.head = head
        self.embedding = nn.Embedding(N_LOWLEVEL + 1, DIRECTION_DIM) if head == LOWLEVEL else None

    def forward(self, prev_action: torch.Tensor) -> torch.Tensor:
        """Select: (B, Dview + 64) float -> (B, 64); low-level: (B,) long ids + 1 (0 = none) -> (B, 64)."""
        if self.embedding is None:
            if not prev_action.is_floating_point() or prev_action.dim() != 2:
                raise ValueError(f"select head: prev_action must be float (B, Dview+64), got {tuple(prev_action.shape)} {prev_action.dtype}")
            return prev_action[:, -DIRECTION_DIM:]
        if prev_action.is_floating_point() or prev_action.dim() != 1:
            raise ValueError(f"lowlevel head: prev_action must be long (B,) action id + 1, got {tuple(prev_action.shape)} {prev_action.dtype}")
        return self.embedding(prev_action)


def view_direction_features() -> torch.Tensor:
    """(12, 64) direction encodings of the panorama views (view i at 30i degrees clockwise)."""
    return torch.from_numpy(direction_encoding(np.arange(N_VIEWS) * 2 * np.pi / N_VIEWS))


def blank_instruction(tokens: torch.Tensor, mask: torch.Tensor, no_language: bool) -> tuple[torch.Tensor, torch.Tensor]:
    """Tokens and mask the network may see: all padding if no_language; empty rows attend one pad token (position 0)."""
    if no_language:
        tokens, mask = torch.full_like(tokens, PAD_ID), torch.zeros_like(mask)
    empty = ~mask.any(dim=1)
    first = torch.zeros_like(mask)
    first[:, 0] = True
    return tokens, mask | (first & empty[:, None])


class Policy(nn.Module):
    """An agent network: instruction encoding, recurrent state, one decision per `act` (module docstring: shapes)."""

    def __init__(self, head: str, cfg: PolicyConfig, state_dim: int):
        super().__init__()
        if head not in HEADS:
            raise ValueError(f"unknown head {head!r}; valid: {', '.join(HEADS)}")
        self.head, self.cfg, self.state_dim = head, cfg, state_dim
        self.prev_action_encoder = PrevActionEncoder(head)
        self.register_buffer("view_directions", view_direction_features(), persistent=False)

    def encode_instruction(self, tokens: torch.Tensor, mask: torch.Tensor) -> InstructionContext:
        """tokens (B, L) long, mask (B, L) bool -> the encoded instruction (blanked first in the no-language variant)."""
        if tokens.dim() != 2 or tokens.shape != mask.shape:
            raise ValueError(f"tokens {tuple(tokens.shape)} and mask {tuple(mask.shape)} must both be (B, L)")
        tokens, mask = blank_instruction(tokens, mask.bool(), self.cfg.no_language)
        return self._encode_language(tokens, mask)

    def initial_state(self, batch_size: int) -> State:
        """Start state of B episodes (replaced by the context's init_state at each episode's first active step)."""
        device = self.view_directions.device
        return State(torch.zeros(batch_size, self.state_dim, device=device), torch.zeros(batch_size, dtype=torch.bool, device=device))

    def act(
        self,
        ctx: InstructionContext,
        state: State,
        views: torch.Tensor,
        candidates: torch.Tensor | None,
        cand_mask: torch.Tensor | None,
        prev_action: torch.Tensor,
        active: torch.Tensor,
    ) -> tuple[torch.Tensor, State, dict[str, torch.Tensor]]:
        """One decision: (logits (B, Kmax+1) or (B, 4), new state (inactive rows unchanged), attention extras)."""
        self._check_inputs(views, candidates, cand_mask)
        prev = torch.where(state.started[:, None], state.hidden, ctx.init_state)
        view_feats = torch.cat([views, self.view_directions.expand(views.shape[0], -1, -1)], dim=-1)
        if cand_mask is not None:
            cand_mask = cand_mask.bool()
        logits, hidden, extras = self._step(ctx, prev, view_feats, candidates, cand_mask, self.prev_action_encoder(prev_action))
        if self.head == SELECT:
            logits = logits.masked_fill(~cand_mask, float("-inf"))
        extras["probs"] = torch.softmax(logits, dim=-1)
        active = active.bool()
        new_state = State(torch.where(active[:, None], hidden, state.hidden), state.started | active)
        return logits, new_state, extras

    def _check_inputs(self, views: torch.Tensor, candidates: torch.Tensor | None, cand_mask: torch.Tensor | None) -> None:
        """Shapes of one decision's inputs (ValueError naming the argument)."""
        if views.dim() != 3 or views.shape[1:] != (N_VIEWS, self.cfg.view_dim):
            raise ValueError(f"views must be (B, {N_VIEWS}, {self.cfg.view_dim}), got {tuple(views.shape)}")
        if self.head == LOWLEVEL:
            return
        if candidates is None or cand_mask is None:
            raise ValueError("select head: candidates and cand_mask are required")
        if candidates.dim() != 3 or candidates.shape[0] != views.shape[0] or candidates.shape[2] != self.cfg.feature_dim:
            raise ValueError(f"candidates must be (B, Kmax+1, {self.cfg.feature_dim}), got {tuple(candidates.shape)}")
        if cand_mask.shape != candidates.shape[:2]:
            raise ValueError(f"cand_mask must be {tuple(candidates.shape[:2])}, got {tuple(cand_mask.shape)}")
        if not bool(cand_mask.bool().any(dim=1).all()):
            raise ValueError("cand_mask: every row needs at least one valid entry (STOP at Kmax)")

    def _encode_language(self, tokens: torch.Tensor, mask: torch.Tensor) -> InstructionContext:
        """Agent-specific instruction encoder."""
        raise NotImplementedError

    def _step(
        self,
        ctx: InstructionContext,
        prev: torch.Tensor,
        view_feats: torch.Tensor,
        candidates: torch.Tensor | None,
        cand_mask: torch.Tensor | None,
        prev_action: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
        """Agent-specific decision: view_feats (B, 12, Dview+64), prev_action (B, 64) -> (raw logits, new hidden, extras)."""
        raise NotImplementedError


def pad_candidates(features: Sequence[np.ndarray | torch.Tensor], kmax: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-episode `Candidates.features` (K_b + 1, D) -> (B, Kmax + 1, D) float32 with STOP at Kmax, mask True = valid."""
    rows = [torch.as_tensor(np.asarray(f), dtype=torch.float32) for f in features]
    ks = [len(r) - 1 for r in rows]
    if min(ks, default=0) < 0:
        raise ValueError("pad_candidates: every row needs its STOP row (K + 1 >= 1 rows)")
    kmax = max(ks, default=0) if kmax is None else kmax
    if max(ks, default=0) > kmax:
        raise ValueError(f"pad_candidates: {max(ks)} candidates exceed kmax={kmax}")
    out = torch.zeros(len(rows), kmax + 1, rows[0].shape[1] if rows else 0)
    mask = torch.zeros(len(rows), kmax + 1, dtype=torch.bool)
    for b, (row, k) in enumerate(zip(rows, ks)):
        out[b, :k], out[b, kmax] = row[:k], row[k]
        mask[b, :k], mask[b, kmax] = True, True
    return out, mask


def logit_to_candidate_index(index: torch.Tensor, k: torch.Tensor, kmax: int) -> torch.Tensor:
    """Column of the (B, Kmax + 1) logits -> index into each row's Candidates (STOP = K_b)."""
    return torch.where(index == kmax, k, index)


def candidate_to_logit_index(index: torch.Tensor, k: torch.Tensor, kmax: int) -> torch.Tensor:
    """Index into each row's Candidates (STOP = K_b) -> column of the (B, Kmax + 1) logits (STOP = Kmax)."""
    return torch.where(index == k, torch.full_like(index, kmax), index)
