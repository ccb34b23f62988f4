"""A few decisions of a tiny VLN-BERT low-level policy with dropout on: the loss of the memory-strategy tests."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from vlnrepro.agents.networks import PolicyConfig
from vlnrepro.agents.types import N_VIEWS

CFG = PolicyConfig(vocab_size=30, rgb_dim=6, depth_dim=4, modality_dim=8, word_embedding_dim=8, hidden_dim=16,
                   action_dim=8, dropout=0.3)  # dropout on: a recomputation or a reload must replay the same masks
B, L, T = 3, 7, 4


def unroll_loss(policy, seed: int) -> torch.Tensor:
    """T decisions of a fixed random batch, state carried, cross-entropy summed (dropout draws from `seed`)."""
    g = torch.Generator().manual_seed(1)
    tokens = torch.randint(1000, 2000, (B, L), generator=g)
    mask = torch.ones(B, L, dtype=torch.bool)
    torch.manual_seed(seed)
    ctx = policy.encode_instruction(tokens, mask)
    state, prev = policy.initial_state(B), torch.zeros(B, dtype=torch.long)
    loss = torch.zeros(())
    for _ in range(T):
        views = torch.rand(B, N_VIEWS, CFG.view_dim, generator=g)
        logits, state = policy.act(ctx, state, views, None, None, prev, torch.ones(B, dtype=torch.bool))[:2]
        target = torch.randint(0, logits.shape[1], (B,), generator=g)
        loss = loss + F.cross_entropy(logits, target)
        prev = target
    return loss


def grads(policy) -> dict[str, torch.Tensor]:
    """Copies of the parameters' gradients (those that have one)."""
    return {n: p.grad.clone() for n, p in policy.named_parameters() if p.grad is not None}
