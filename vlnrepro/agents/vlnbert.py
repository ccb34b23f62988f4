"""Recurrent VLN-BERT (Hong et al. 2021, PREVALENT-style state token, App. B eq. 8), initialized from MiniLM.

The BERT is the offline all-MiniLM-L6-v2 checkpoint (6 layers, hidden 384, 12 heads, bert-base-uncased WordPiece ids),
implemented here and loaded from its `model.safetensors` (parameter names as the checkpoint; no `transformers`
import, nothing downloaded). Language: `[CLS] U [SEP]` through all layers once per episode -> X (B, L, 384); the
[CLS] output is the start state s_0 (eq. 8 of the paper's App. B: s_0, X = VLN-BERT([CLS], U, [SEP])).
One step:
    s^d = LayerNorm(tanh([s_{t-1}; a_{t-1}] W_act))                      (a = direction encoding / action embedding)
    tokens = [s^d; f_1 .. f_N], f = LayerNorm(eq.-5 merged features) of the candidates (select) or the 12 views
    (low-level); the last `bert_cross_layers` BERT layers (the same weights as the language pass) update the tokens,
    keys/values = [X; tokens] (language is context only, padded candidates are masked out of every key set)
    select logits = state query's pre-softmax attention scores over the candidate keys in the last layer, mean over
    heads (their softmax is the paper's p_t); s_t = LayerNorm([state output; sum_i p_i f_i] W_s) (state refinement
    without the cross-modal matching term, as the paper); low-level logits = s_t W_c (4 actions).
`freeze_word_embeddings` fixes the 30522 x 384 word embeddings; `language_no_grad` encodes the instruction without
gradients and freezes the embeddings and the layers only the language pass uses (the cross-modal layers still train
through the step). No-language variant: the instruction is one [PAD] token, whose output is then the start state.
"""

from __future__ import annotations

import contextlib
import json
import math
from pathlib import Path

import torch
import torch.nn.functional as F
from safetensors.torch import load_file
from torch import nn

from vlnrepro.agents.networks import InstructionContext, Policy, PolicyConfig, VisualEncoder, masked_softmax
from vlnrepro.agents.types import DIRECTION_DIM, N_LOWLEVEL, SELECT
from vlnrepro.data.tokenize import minilm_model_dir

Modules = nn.ModuleDict


class TransformerLayer(nn.Module):
    """One post-LayerNorm BERT layer (checkpoint names) whose queries may attend an extra memory of keys/values."""

    def __init__(self, bert: dict):
        super().__init__()
        h, eps = bert["hidden_size"], bert["layer_norm_eps"]
        self.heads = bert["num_attention_heads"]
        self.attention = Modules({
            "self": Modules({name: nn.Linear(h, h) for name in ("query", "key", "value")}),
            "output": Modules({"dense": nn.Linear(h, h), "LayerNorm": nn.LayerNorm(h, eps=eps)}),
        })
        self.intermediate = Modules({"dense": nn.Linear(h, bert["intermediate_size"])})
        self.output = Modules({"dense": nn.Linear(bert["intermediate_size"], h), "LayerNorm": nn.LayerNorm(h, eps=eps)})
        self.attn_drop, self.drop = nn.Dropout(bert["attention_probs_dropout_prob"]), nn.Dropout(bert["hidden_dropout_prob"])

    def _split(self, x: torch.Tensor) -> torch.Tensor:
        """(B, N, H) -> (B, heads, N, H / heads)."""
        return x.view(x.shape[0], x.shape[1], self.heads, -1).transpose(1, 2)

    def forward(self, x: torch.Tensor, key_mask: torch.Tensor, memory: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """x (B, Nq, H), memory (B, M, H) | None, key_mask (B, M + Nq) -> (new x, attention scores (B, heads, Nq, M + Nq))."""
        att = self.attention["self"]
        kv = x if memory is None else torch.cat([memory, x], dim=1)
        q, k, v = self._split(att["query"](x)), self._split(att["key"](kv)), self._split(att["value"](kv))
        scores = q @ k.transpose(-1, -2) / math.sqrt(q.shape[-1])
        probs = self.attn_drop(masked_softmax(scores, key_mask[:, None, None, :]))
        mixed = (probs @ v).transpose(1, 2).reshape(x.shape)
        out = self.attention["output"]
        x = out["LayerNorm"](x + self.drop(out["dense"](mixed)))
        ffn = self.output["dense"](F.gelu(self.intermediate["dense"](x)))
        return self.output["LayerNorm"](x + self.drop(ffn)), scores


class MiniBert(nn.Module):
    """BERT embeddings + encoder layers, parameter names as the MiniLM checkpoint."""

    def __init__(self, bert: dict):
        super().__init__()
        h = bert["hidden_size"]
        self.embeddings = Modules({
            "word_embeddings": nn.Embedding(bert["vocab_size"], h, padding_idx=bert.get("pad_token_id", 0)),
            "position_embeddings": nn.Embedding(bert["max_position_embeddings"], h),
            "token_type_embeddings": nn.Embedding(bert["type_vocab_size"], h),
            "LayerNorm": nn.LayerNorm(h, eps=bert["layer_norm_eps"]),
        })
        self.encoder = Modules({"layer": nn.ModuleList(TransformerLayer(bert) for _ in range(bert["num_hidden_layers"]))})
        self.drop = nn.Dropout(bert["hidden_dropout_prob"])

    def forward(self, tokens: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """WordPiece ids (B, L), mask (B, L) -> last-layer token outputs (B, L, H)."""
        emb = self.embeddings
        positions = torch.arange(tokens.shape[1], device=tokens.device)
        x = emb["word_embeddings"](tokens) + emb["position_embeddings"](positions) + emb["token_type_embeddings"](torch.zeros_like(tokens))
        x = self.drop(emb["LayerNorm"](x))
        for layer in self.encoder["layer"]:
            x, _ = layer(x, mask)
        return x


def bert_dir(cfg: PolicyConfig) -> Path:
    """Checkpoint folder: cfg.bert_dir, else the offline MiniLM package."""
    return Path(cfg.bert_dir) if cfg.bert_dir else minilm_model_dir()


def load_bert(folder: Path) -> MiniBert:
    """MiniBert with the checkpoint's config.json sizes and model.safetensors weights (every parameter loaded)."""
    bert = json.loads((folder / "config.json").read_text())
    if bert.get("hidden_act", "gelu") != "gelu" or bert.get("position_embedding_type", "absolute") != "absolute":
        raise ValueError(f"{folder / 'config.json'}: only gelu / absolute-position BERTs are supported")
    model = MiniBert(bert)
    weights = load_file(str(folder / "model.safetensors"))
    weights = {k.removeprefix("bert."): v for k, v in weights.items()}
    missing = set(model.state_dict()) - set(weights)
    if missing:
        raise ValueError(f"{folder / 'model.safetensors'}: missing weights {sorted(missing)[:5]}")
    model.load_state_dict({k: weights[k] for k in model.state_dict()})
    return model


class VLNBertPolicy(Policy):
    """Recurrent VLN-BERT with a candidate-selection (state attention) or low-level (4-way) head."""

    def __init__(self, head: str, cfg: PolicyConfig):
        bert = load_bert(bert_dir(cfg))
        h = bert.embeddings["word_embeddings"].embedding_dim
        super().__init__(head, cfg, state_dim=h)
        self.bert = bert
        n_layers = len(self.bert.encoder["layer"])
        if not 1 <= cfg.bert_cross_layers <= n_layers:
            raise ValueError(f"PolicyConfig.bert_cross_layers must be in 1..{n_layers}, got {cfg.bert_cross_layers}")
        self._freeze_language(cfg)
        self.visual = VisualEncoder(cfg, h)
        self.token_norm = nn.LayerNorm(h)
        self.action = nn.Sequential(nn.Linear(h + DIRECTION_DIM, h), nn.Tanh(), nn.LayerNorm(h))
        self.refine = nn.Sequential(nn.Linear(2 * h, h), nn.LayerNorm(h))
        self.out = nn.Linear(h, N_LOWLEVEL) if head != SELECT else None

    def _freeze_language(self, cfg: PolicyConfig) -> None:
        """Fix the word embeddings (freeze_word_embeddings) and, with language_no_grad, every part only the language pass uses."""
        self.bert.embeddings["word_embeddings"].weight.requires_grad_(not cfg.freeze_word_embeddings)
        if cfg.language_no_grad:
            self.bert.embeddings.requires_grad_(False)
            for layer in list(self.bert.encoder["layer"])[: -cfg.bert_cross_layers]:
                layer.requires_grad_(False)

    @property
    def cross_layers(self) -> list[TransformerLayer]:
        """The last bert_cross_layers layers (shared with the language pass)."""
        return list(self.bert.encoder["layer"])[-self.cfg.bert_cross_layers:]

    def _encode_language(self, tokens: torch.Tensor, mask: torch.Tensor) -> InstructionContext:
        """BERT over [CLS] U [SEP]; start state = the [CLS] (position 0) output."""
        with torch.no_grad() if self.cfg.language_no_grad else contextlib.nullcontext():
            words = self.bert(tokens, mask)
        return InstructionContext(words, mask, words[:, 0])

    def _step(
        self,
        ctx: InstructionContext,
        prev: torch.Tensor,
        view_feats: torch.Tensor,
        candidates: torch.Tensor | None,
        cand_mask: torch.Tensor | None,
        prev_action: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
        """State token + visual tokens through the cross-modal layers (module docstring)."""
        feats = candidates if self.head == SELECT else view_feats
        tok_mask = cand_mask if self.head == SELECT else torch.ones(feats.shape[:2], dtype=torch.bool, device=feats.device)
        tokens = self.token_norm(self.visual(feats))
        x = torch.cat([self.action(torch.cat([prev, prev_action], dim=-1))[:, None], tokens], dim=1)
        ones = tok_mask.new_ones(tok_mask.shape[0], 1)
        key_mask = torch.cat([ctx.mask, ones, tok_mask], dim=1)
        for layer in self.cross_layers:
            x, scores = layer(x, key_mask, memory=ctx.words)
        n_lang = ctx.words.shape[1]
        state_scores = scores[:, :, 0]  # (B, heads, L + 1 + N)
        logits = state_scores[..., n_lang + 1:].mean(dim=1)
        probs = masked_softmax(state_scores, key_mask[:, None]).mean(dim=1)
        p = masked_softmax(logits, tok_mask)
        hidden = self.refine(torch.cat([x[:, 0], torch.einsum("bn,bnd->bd", p, tokens)], dim=-1))
        extras = {"lang_attn": probs[:, :n_lang], ("cand_attn" if self.head == SELECT else "view_attn"): probs[:, n_lang + 1:]}
        return (logits if self.out is None else self.out(hidden)), hidden, extras
