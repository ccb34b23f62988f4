"""The checkpointing patch of diagnostics/training_memory_probe.py: same loss and gradients, one policy instance only."""

from __future__ import annotations

import dataclasses

import torch
from policy_unroll import B, CFG, L, grads as _grads, unroll_loss as _unroll_loss

from vlnrepro.agents.networks import build_policy
from vlnrepro.agents.types import LOWLEVEL, N_VIEWS


def test_checkpointed_step_gives_the_same_loss_and_gradients(diagnostic) -> None:
    probe = diagnostic("training_memory_probe")
    torch.manual_seed(0)
    plain = build_policy("vlnbert", LOWLEVEL, CFG).train()
    ckpt = build_policy("vlnbert", LOWLEVEL, CFG).train()
    ckpt.load_state_dict(plain.state_dict())
    probe.patch_checkpointing(ckpt)
    assert "_step" in vars(ckpt) and "_step" not in vars(plain)  # the instance is patched, not the class
    a, b = _unroll_loss(plain, seed=5), _unroll_loss(ckpt, seed=5)
    a.backward()
    b.backward()
    assert torch.equal(a.detach(), b.detach())
    ga, gb = _grads(plain), _grads(ckpt)
    assert sorted(ga) == sorted(gb) and ga
    for name in ga:
        torch.testing.assert_close(ga[name], gb[name], rtol=0, atol=1e-6, msg=name)
    c = _unroll_loss(plain, seed=6)  # another dropout draw does change the loss: the check above can fail
    assert not torch.equal(a.detach(), c.detach())


def test_no_grad_calls_skip_checkpointing(monkeypatch, diagnostic) -> None:
    probe = diagnostic("training_memory_probe")
    calls = []
    monkeypatch.setattr(probe, "checkpoint", lambda *a, **k: calls.append(1))
    torch.manual_seed(0)
    policy = build_policy("vlnbert", LOWLEVEL, dataclasses.replace(CFG, dropout=0.0)).eval()
    probe.patch_checkpointing(policy)
    with torch.no_grad():
        _unroll_loss(policy, seed=0)
    assert calls == []


def test_no_stop_lowers_only_the_stop_column(diagnostic) -> None:
    probe = diagnostic("training_memory_probe")
    torch.manual_seed(0)
    policy = build_policy("vlnbert", LOWLEVEL, dataclasses.replace(CFG, dropout=0.0)).eval()
    g = torch.Generator().manual_seed(2)
    tokens, mask = torch.randint(1000, 2000, (B, L), generator=g), torch.ones(B, L, dtype=torch.bool)
    views = torch.rand(B, N_VIEWS, CFG.view_dim, generator=g)
    args = (policy.encode_instruction(tokens, mask), policy.initial_state(B), views, None, None,
            torch.zeros(B, dtype=torch.long), torch.ones(B, dtype=torch.bool))
    with torch.no_grad():
        before = policy.act(*args)[0]
        probe.patch_no_stop(policy)
        after = policy.act(*args)[0]
    torch.testing.assert_close(after[:, 0], before[:, 0] - 30.0)
    torch.testing.assert_close(after[:, 1:], before[:, 1:])
    assert (after.argmax(dim=1) != 0).all()
