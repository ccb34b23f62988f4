"""Agent networks (vlnrepro.agents.networks / cma / vlnbert): shapes, masks, learning, state, no-language, MiniLM init."""

import copy
import dataclasses

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from vlnrepro.agents.networks import (
    PolicyConfig,
    State,
    build_policy,
    candidate_to_logit_index,
    count_parameters,
    logit_to_candidate_index,
    pad_candidates,
)
from vlnrepro.agents.types import LOWLEVEL, N_LOWLEVEL, N_VIEWS, SELECT

CFG = PolicyConfig(vocab_size=30, rgb_dim=6, depth_dim=4, modality_dim=8, word_embedding_dim=8, hidden_dim=16,
                   action_dim=8, dropout=0.0)
KS = (2, 4, 0)  # candidates per row (Kmax = 4); row 2 can only stop
KMAX, B, L = 4, 3, 9
AGENT_HEADS = [(a, h) for a in ("cma", "vlnbert") for h in (SELECT, LOWLEVEL)]


@pytest.fixture(scope="module")
def policies():
    """Each agent x head built once under seed 0, in eval mode (VLN-BERT loads the real MiniLM)."""
    out = {}
    for agent, head in AGENT_HEADS:
        torch.manual_seed(0)
        out[agent, head] = build_policy(agent, head, CFG).eval()
    return out


def make_batch(agent: str, head: str, seed: int = 0, lengths=(9, 4, 6)) -> dict:
    """A fixed random decision batch laid out as the trainer must (STOP at Kmax, padding in between)."""
    g = torch.Generator().manual_seed(seed)
    lo, hi = (1000, 2000) if agent == "vlnbert" else (2, CFG.vocab_size)
    tokens = torch.randint(lo, hi, (B, L), generator=g)
    mask = torch.arange(L)[None] < torch.tensor(lengths)[:, None]
    tokens = tokens * mask
    rows = [np.concatenate([torch.rand(k, CFG.feature_dim, generator=g).numpy(), np.zeros((1, CFG.feature_dim))]) for k in KS]
    cands, cmask = pad_candidates(rows, KMAX)
    prev = torch.rand(B, CFG.feature_dim, generator=g) if head == SELECT else torch.tensor([0, 2, 4])
    return {"tokens": tokens, "mask": mask, "views": torch.rand(B, N_VIEWS, CFG.view_dim, generator=g),
            "candidates": cands if head == SELECT else None, "cand_mask": cmask if head == SELECT else None,
            "prev_action": prev, "active": torch.ones(B, dtype=torch.bool)}


def step(policy, batch: dict, state: State | None = None):
    """encode_instruction + one act."""
    ctx = policy.encode_instruction(batch["tokens"], batch["mask"])
    state = policy.initial_state(B) if state is None else state
    return policy.act(ctx, state, batch["views"], batch["candidates"], batch["cand_mask"], batch["prev_action"], batch["active"])


def test_unknown_agent_or_head_names_the_valid_ones():
    with pytest.raises(ValueError, match="cma, vlnbert"):
        build_policy("seq2seq", SELECT, CFG)
    with pytest.raises(ValueError, match="select, lowlevel"):
        build_policy("cma", "teleport", CFG)


@pytest.mark.parametrize("agent,head", AGENT_HEADS)
def test_forward_shapes_and_masks(policies, agent, head):
    policy = policies[agent, head]
    batch = make_batch(agent, head)
    with torch.no_grad():
        logits, state, extras = step(policy, batch)
    assert state.hidden.shape == (B, policy.state_dim) and state.started.all()
    assert extras["lang_attn"].shape == (B, L)
    assert torch.allclose(extras["probs"].sum(-1), torch.ones(B))
    if head == LOWLEVEL:
        assert logits.shape == (B, N_LOWLEVEL) and torch.isfinite(logits).all()
        return
    assert logits.shape == (B, KMAX + 1)
    assert torch.equal(torch.isfinite(logits), batch["cand_mask"])  # -inf exactly on padding
    assert (extras["probs"][~batch["cand_mask"]] == 0).all()
    assert torch.isfinite(logits[:, KMAX]).all()  # STOP valid in every row
    assert extras["lang_attn"][~batch["mask"]].abs().max() == 0  # padded words get no attention


@pytest.mark.parametrize("agent", ["cma", "vlnbert"])
def test_valid_logits_ignore_padded_candidate_content(policies, agent):
    policy = policies[agent, SELECT]
    batch = make_batch(agent, SELECT)
    noisy = dict(batch, candidates=torch.where(batch["cand_mask"][..., None], batch["candidates"], torch.randn_like(batch["candidates"]) * 50))
    with torch.no_grad():
        a, sa, _ = step(policy, batch)
        b, sb, _ = step(policy, noisy)
    m = batch["cand_mask"]
    assert torch.allclose(a[m], b[m], atol=1e-5) and torch.allclose(sa.hidden, sb.hidden, atol=1e-5)


def test_cma_candidate_context_masks_padding():
    torch.manual_seed(0)
    policy = build_policy("cma", SELECT, dataclasses.replace(CFG, cma_visual_context="candidates")).eval()
    batch = make_batch("cma", SELECT)
    noisy = dict(batch, candidates=torch.where(batch["cand_mask"][..., None], batch["candidates"], torch.randn_like(batch["candidates"])))
    with torch.no_grad():
        (a, _, extras), (b, _, _) = step(policy, batch), step(policy, noisy)
    assert torch.allclose(a, b, atol=1e-6) and (extras["cand_attn"][~batch["cand_mask"]] == 0).all()


def test_vlnbert_language_no_grad_freezes_the_language_only_parts():
    torch.manual_seed(0)
    policy = build_policy("vlnbert", LOWLEVEL, dataclasses.replace(CFG, language_no_grad=True, bert_cross_layers=2))
    frozen = {n for n, p in policy.named_parameters() if not p.requires_grad}
    assert "bert.encoder.layer.3.output.dense.weight" in frozen and "bert.encoder.layer.4.output.dense.weight" not in frozen
    assert all(n.startswith("bert.embeddings") or n.startswith("bert.encoder.layer.") for n in frozen)


@pytest.mark.parametrize("agent,head", AGENT_HEADS)
def test_a_gradient_step_reduces_cross_entropy(policies, agent, head):
    policy = copy.deepcopy(policies[agent, head])
    batch = make_batch(agent, head, seed=1)
    target = torch.tensor([1, 3, KMAX]) if head == SELECT else torch.tensor([1, 2, 0])
    params = [p for p in policy.parameters() if p.requires_grad]
    lr = 0.2 if agent == "cma" else 0.003  # fine-tuning BERT needs small steps
    losses = []
    for _ in range(3):  # plain gradient descent (a torch.optim first step costs seconds of lazy imports)
        loss = F.cross_entropy(step(policy, batch)[0], target)
        grads = torch.autograd.grad(loss, params, allow_unused=True)  # VLN-BERT's state refinement acts at t+1 only
        with torch.no_grad():
            for p, g in zip(params, grads):
                if g is not None:
                    p -= lr * g
        losses.append(loss.item())
    assert losses[2] < losses[1] < losses[0], losses


@pytest.mark.parametrize("agent,head", [("cma", SELECT), ("vlnbert", LOWLEVEL)])
def test_finished_episodes_keep_their_state(policies, agent, head):
    policy = policies[agent, head]
    batch = make_batch(agent, head)
    with torch.no_grad():
        _, s1, _ = step(policy, batch)
        active = torch.tensor([True, False, True])
        _, s2, _ = step(policy, dict(batch, active=active), s1)
        _, s0, _ = step(policy, dict(batch, active=torch.tensor([True, False, False])))
    assert torch.equal(s2.hidden[1], s1.hidden[1]) and not torch.equal(s2.hidden[0], s1.hidden[0])
    assert s0.started.tolist() == [True, False, False] and torch.equal(s0.hidden[1:], torch.zeros_like(s0.hidden[1:]))


def test_first_step_starts_from_the_context_state(policies):
    policy = policies["vlnbert", SELECT]
    batch = make_batch("vlnbert", SELECT)
    with torch.no_grad():
        ctx = policy.encode_instruction(batch["tokens"], batch["mask"])
        a, _, _ = step(policy, batch)
        b, _, _ = step(policy, batch, State(ctx.init_state, torch.ones(B, dtype=torch.bool)))
    assert torch.allclose(a, b, equal_nan=True) and torch.allclose(ctx.init_state, ctx.words[:, 0])


@pytest.mark.parametrize("agent", ["cma", "vlnbert"])
def test_no_language_sees_no_instruction(policies, agent):
    torch.manual_seed(0)
    policy = policies[agent, SELECT]
    blind = build_policy(agent, SELECT, dataclasses.replace(CFG, no_language=True)).eval()
    blind.load_state_dict(policy.state_dict())
    one, two = make_batch(agent, SELECT, seed=0), make_batch(agent, SELECT, seed=0)
    two["tokens"] = make_batch(agent, SELECT, seed=5, lengths=(3, 9, 2))["tokens"]
    two["mask"] = two["tokens"] != 0
    with torch.no_grad():
        blind_logits = [step(blind, b)[0] for b in (one, two)]
        seeing_logits = [step(policy, b)[0] for b in (one, two)]
    assert torch.equal(blind_logits[0], blind_logits[1])
    assert not torch.allclose(seeing_logits[0][one["cand_mask"]], seeing_logits[1][one["cand_mask"]])


def test_vlnbert_weights_come_from_minilm(policies):
    from safetensors.torch import load_file

    from vlnrepro.data.tokenize import minilm_model_dir

    ckpt = load_file(str(minilm_model_dir() / "model.safetensors"))
    bert = policies["vlnbert", SELECT].bert
    assert torch.equal(bert.encoder["layer"][5].attention["self"]["query"].weight, ckpt["encoder.layer.5.attention.self.query.weight"])
    assert torch.equal(bert.embeddings["word_embeddings"].weight, ckpt["embeddings.word_embeddings.weight"])
    assert not bert.embeddings["word_embeddings"].weight.requires_grad


def test_cma_is_deterministic_given_the_seed():
    batch = make_batch("cma", SELECT)
    outs = []
    for _ in range(2):
        torch.manual_seed(3)
        policy = build_policy("cma", SELECT, CFG).eval()
        with torch.no_grad():
            outs.append(step(policy, batch)[0])
    assert torch.equal(outs[0], outs[1]) and count_parameters(policy) > 0


def test_padding_layout_helpers():
    feats, mask = pad_candidates([np.ones((3, 5)), np.full((1, 5), 2.0)], kmax=3)
    assert feats.shape == (2, 4, 5) and mask.tolist() == [[True, True, False, True], [False, False, False, True]]
    assert feats[1, 3, 0] == 2.0 and feats[1, :3].abs().sum() == 0
    k = torch.tensor([2, 0])
    col = torch.tensor([3, 3])
    assert logit_to_candidate_index(col, k, 3).tolist() == [2, 0]
    assert candidate_to_logit_index(torch.tensor([1, 0]), k, 3).tolist() == [1, 3]
    with pytest.raises(ValueError, match="kmax"):
        pad_candidates([np.ones((6, 5))], kmax=3)
