"""Cross-Modal Matching agent (App. B eq. 6-7), word embeddings and everything else learned from scratch.

Instruction: word embeddings (padding id 0 -> zero vector) -> Bi-LSTM (2 x hidden/2) = X (B, L, hidden); the start
state is zeros (paper). One step, s = state, f = merged visual features (eq. 5) of the attended set:
    c_vis0 = SoftATTN(f, s_{t-1});  s_t = GRU([c_vis0; tanh(a_{t-1} W_act)], s_{t-1})            (eq. 6)
    c_lang = SoftATTN(X, s_t);      c_vis1 = SoftATTN(f, s_t);  z = [s_t; c_vis1; c_lang]
    select:   logit_i = (z W_a) . (f_i W_b)  over the candidates' merged features                      (eq. 7)
    lowlevel: logits = z W_c  (4 actions, as VLN-CE's low-level CMA, here from the 12-view panorama)
The attended set f is the 12 panorama views (each with its direction encoding) by default, so both heads share it;
`PolicyConfig.cma_visual_context="candidates"` attends the (masked) candidates instead, as eq. 6 literally reads.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn.utils.rnn import pack_padded_sequence, pad_packed_sequence

from vlnrepro.agents.networks import InstructionContext, Policy, PolicyConfig, SoftAttention, VisualEncoder
from vlnrepro.agents.types import DIRECTION_DIM, N_LOWLEVEL, SELECT


class InstructionBiLSTM(nn.Module):
    """Word embeddings + Bi-LSTM over the real (non-pad) prefix of each instruction."""

    def __init__(self, cfg: PolicyConfig):
        super().__init__()
        if cfg.vocab_size <= 1:
            raise ValueError(f"CMA needs PolicyConfig.vocab_size (word vocabulary size), got {cfg.vocab_size}")
        self.embedding = nn.Embedding(cfg.vocab_size, cfg.word_embedding_dim, padding_idx=0)
        self.lstm = nn.LSTM(cfg.word_embedding_dim, cfg.hidden_dim // 2, batch_first=True, bidirectional=True)
        self.drop = nn.Dropout(cfg.dropout)

    def forward(self, tokens: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """tokens (B, L), mask (B, L) (a True prefix per row) -> X (B, L, hidden), zeros past each length."""
        lengths = mask.sum(dim=1).clamp(min=1).cpu()
        packed = pack_padded_sequence(self.drop(self.embedding(tokens)), lengths, batch_first=True, enforce_sorted=False)
        out, _ = self.lstm(packed)
        return pad_packed_sequence(out, batch_first=True, total_length=tokens.shape[1])[0]


class CMAPolicy(Policy):
    """CMA with a candidate-selection (bilinear) or low-level (4-way) head."""

    def __init__(self, head: str, cfg: PolicyConfig):
        super().__init__(head, cfg, state_dim=cfg.hidden_dim)
        h = cfg.hidden_dim
        self.language = InstructionBiLSTM(cfg)
        self.visual = VisualEncoder(cfg, h)
        self.action = nn.Sequential(nn.Linear(DIRECTION_DIM, cfg.action_dim), nn.Tanh())
        self.gru = nn.GRUCell(h + cfg.action_dim, h)
        self.attn_vis0, self.attn_vis1, self.attn_lang = SoftAttention(h, h), SoftAttention(h, h), SoftAttention(h, h)
        self.drop = nn.Dropout(cfg.dropout)
        if head == SELECT:
            self.query, self.key = nn.Linear(3 * h, h), nn.Linear(h, h)
        else:
            self.out = nn.Linear(3 * h, N_LOWLEVEL)

    def _encode_language(self, tokens: torch.Tensor, mask: torch.Tensor) -> InstructionContext:
        """Bi-LSTM words; zero start state."""
        words = self.language(tokens, mask)
        return InstructionContext(words, mask, words.new_zeros(words.shape[0], self.state_dim))

    def _step(
        self,
        ctx: InstructionContext,
        prev: torch.Tensor,
        view_feats: torch.Tensor,
        candidates: torch.Tensor | None,
        cand_mask: torch.Tensor | None,
        prev_action: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
        """Eq. 6-7 (module docstring)."""
        views = self.visual(view_feats)
        cands = self.visual(candidates) if self.head == SELECT else None
        if self.cfg.cma_visual_context == "candidates" and cands is not None:
            context, context_mask = cands, cand_mask
        else:
            context, context_mask = views, torch.ones(views.shape[:2], dtype=torch.bool, device=views.device)
        c_vis0, _ = self.attn_vis0(prev, context, context_mask)
        hidden = self.gru(torch.cat([c_vis0, self.action(prev_action)], dim=-1), prev)
        c_lang, w_lang = self.attn_lang(hidden, ctx.words, ctx.mask)
        c_vis1, w_vis = self.attn_vis1(hidden, context, context_mask)
        z = self.drop(torch.cat([hidden, c_vis1, c_lang], dim=-1))
        extras = {"lang_attn": w_lang, ("cand_attn" if context is cands else "view_attn"): w_vis}
        if self.head != SELECT:
            return self.out(z), hidden, extras
        logits = torch.einsum("bd,bkd->bk", self.query(z), self.key(self.drop(cands)))
        return logits, hidden, extras
