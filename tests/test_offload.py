"""Activations offloaded to disk during training (vlnrepro.training.offload): the same loss and gradients, bit for bit."""

from __future__ import annotations

import pytest
import torch
from policy_unroll import CFG, grads, unroll_loss

from vlnrepro.agents.networks import build_policy
from vlnrepro.agents.types import LOWLEVEL
from vlnrepro.training.offload import _OnDisk, OffloadStats, offload_activations


def _pair():
    """Two VLN-BERT low-level policies with the same weights, in training mode (dropout on)."""
    torch.manual_seed(0)
    a = build_policy("vlnbert", LOWLEVEL, CFG).train()
    b = build_policy("vlnbert", LOWLEVEL, CFG).train()
    b.load_state_dict(a.state_dict())
    return a, b


def test_offloaded_backward_gives_identical_loss_and_gradients(tmp_path) -> None:
    plain, off = _pair()
    a = unroll_loss(plain, seed=5)
    a.backward()
    with offload_activations(tmp_path, min_bytes=0) as stats:
        b = unroll_loss(off, seed=5)
        assert any(tmp_path.rglob("*.bin"))  # activations really are in files before backward
        b.backward()
    assert stats.written > 0 and stats.written_bytes > 0
    assert torch.equal(a.detach(), b.detach())
    ga, gb = grads(plain), grads(off)
    assert sorted(ga) == sorted(gb) and ga
    for name in ga:
        assert torch.equal(ga[name], gb[name]), name
    c = unroll_loss(plain, seed=6)  # another dropout draw changes the loss: the equality above can fail
    assert not torch.equal(a.detach(), c.detach())


def test_files_go_when_backward_is_done_and_the_folder_at_exit(tmp_path) -> None:
    _, off = _pair()
    with offload_activations(tmp_path, min_bytes=0) as stats:
        loss = unroll_loss(off, seed=1)
        assert stats.disk_bytes > 0
        loss.backward()
        del loss
        assert stats.disk_bytes == 0 and stats.peak_disk_bytes > 0
        assert not any(tmp_path.rglob("*.bin"))
    assert list(tmp_path.iterdir()) == []


def test_parameters_and_small_tensors_stay_in_memory(tmp_path) -> None:
    w = torch.randn(300, 300, requires_grad=True)  # a leaf: 360 kB
    x = torch.randn(8, 300, requires_grad=True)
    with offload_activations(tmp_path) as stats:  # the default threshold (64 kB)
        h = torch.tanh(x @ w)  # saves x and w (leaves that require grad, kept) and tanh's 9.6 kB output (small, kept)
        big = torch.exp(torch.randn(300, 300) @ w)  # a fresh 360 kB input that needs no grad and exp's output: written
        assert stats.written == 2 and stats.kept == 3 and stats.kept_small_bytes == 8 * 300 * 4
        (h.sum() + big.sum()).backward()
    assert w.grad is not None


def test_a_sparse_saved_tensor_stays_as_it_is(tmp_path) -> None:
    s = torch.randn(300, 300).relu().to_sparse()  # sparse: no storage to write or to count
    x = torch.randn(300, 300, requires_grad=True)
    with offload_activations(tmp_path, min_bytes=16) as stats:
        torch.sparse.mm(s, x * 2).sum().backward()
    assert stats.kept >= 1 and stats.kept_small_bytes == 0
    assert torch.equal(x.grad, torch.sparse.sum(s, dim=0).to_dense().expand(300, 300).t() * 2)


def test_backward_after_the_block_is_a_clear_error(tmp_path) -> None:
    w = torch.randn(300, 300, requires_grad=True)
    with offload_activations(tmp_path):
        big = torch.exp(torch.randn(300, 300) @ w)
    with pytest.raises(RuntimeError, match="inside offload_activations"):
        big.sum().backward()


def test_a_strided_view_comes_back_with_its_strides(tmp_path) -> None:
    base = torch.arange(60, dtype=torch.float32).reshape(6, 10)
    view = base.t()[2:7:2]  # non-contiguous, with a storage offset
    handle = _OnDisk(tmp_path / "v.bin", view, view.untyped_storage().nbytes(), OffloadStats())
    back = handle.load()
    assert torch.equal(back, view) and back.stride() == view.stride() and back.storage_offset() == view.storage_offset()
    del handle
    assert not (tmp_path / "v.bin").exists()


def test_a_budget_holds_activations_in_memory_and_spills_the_rest(tmp_path) -> None:
    w = torch.randn(300, 300, requires_grad=True)
    size = 300 * 300 * 4
    with offload_activations(tmp_path, memory_budget=2 * size) as stats:
        xs = [torch.randn(300, 300, requires_grad=True) for _ in range(5)]  # leaves: kept as they are
        outs = [torch.exp(x @ w) for x in xs]  # each exp saves its 360 kB output
        assert stats.held == 2 and stats.written == 3
        assert stats.memory_bytes == 2 * size and stats.disk_bytes == 3 * size
        sum(o.sum() for o in outs).backward()
        del outs
        assert stats.memory_bytes == 0 and stats.disk_bytes == 0 and stats.peak_memory_bytes == 2 * size
    torch.manual_seed(0)
    xs = [torch.randn(300, 300) for _ in range(3)]
    grads_by_budget = []
    for budget in (0, size, 10 * size):
        v = w.detach().clone().requires_grad_(True)
        with offload_activations(tmp_path, memory_budget=budget):
            sum(torch.exp(x @ v).sum() for x in xs).backward()
        grads_by_budget.append(v.grad)
    assert torch.equal(grads_by_budget[0], grads_by_budget[1]) and torch.equal(grads_by_budget[0], grads_by_budget[2])


def test_the_mmap_threshold_is_fixed_on_glibc() -> None:
    import platform

    from vlnrepro.training.offload import fix_mmap_threshold

    ok = fix_mmap_threshold()
    if platform.system() == "Linux" and platform.libc_ver()[0] == "glibc":
        assert ok
