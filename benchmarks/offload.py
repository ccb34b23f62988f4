"""Benchmark: one training unroll of the full-size VLN-BERT low-level policy, plain vs activations offloaded to disk.

A batch of 4 episodes, T decisions each (random views, teacher targets), cross-entropy summed, one backward: what
the trainer does per batch of a low-level run (Table 4 row 10). Three modes from the same weights and random state:
plain (every activation in memory), `offload_activations(dir)` with no memory budget (every large activation
through a file), with a budget of half the plain run's activations (the rest spills) and with one that holds them
all (the hooks and malloc's fixed mmap threshold without any file). Prints the seconds of each,
the ratios against plain, the activation bytes per decision, and whether the gradients are identical (they must be:
the files hold the same bytes). The network is untrained (same cost as a trained one); one torch thread.

Usage: python benchmarks/offload.py [--quick]   (--quick: 12 decisions; default 60)
"""

from __future__ import annotations

import argparse
import tempfile
import time

import torch
import torch.nn.functional as F

from vlnrepro.agents.networks import PolicyConfig, build_policy
from vlnrepro.agents.types import LOWLEVEL, N_VIEWS
from vlnrepro.training.offload import offload_activations

B, L = 4, 80  # a process's share of a batch of 8; an R2R-length instruction in WordPieces


def unroll(policy: torch.nn.Module, decisions: int, seed: int) -> torch.Tensor:
    """The summed cross-entropy of `decisions` steps of a fixed random batch (dropout from `seed`)."""
    g = torch.Generator().manual_seed(1)
    tokens = torch.randint(1000, 2000, (B, L), generator=g)
    torch.manual_seed(seed)
    ctx = policy.encode_instruction(tokens, torch.ones(B, L, dtype=torch.bool))
    state, prev = policy.initial_state(B), torch.zeros(B, dtype=torch.long)
    loss = torch.zeros(())
    for _ in range(decisions):
        views = torch.rand(B, N_VIEWS, policy.cfg.view_dim, generator=g)
        logits, state = policy.act(ctx, state, views, None, None, prev, torch.ones(B, dtype=torch.bool))[:2]
        target = torch.randint(0, logits.shape[1], (B,), generator=g)
        loss = loss + F.cross_entropy(logits, target)
        prev = target
    return loss


def timed(policy: torch.nn.Module, weights: dict, decisions: int, folder: str | None, budget: int) -> tuple[float, dict, object]:
    """(seconds, gradients, offload stats or None) of one unroll + backward from the given weights."""
    policy.load_state_dict(weights)
    policy.zero_grad(set_to_none=True)
    t0 = time.perf_counter()
    if folder is None:
        unroll(policy, decisions, seed=3).backward()
        stats = None
    else:
        with offload_activations(folder, budget) as stats:
            unroll(policy, decisions, seed=3).backward()
    seconds = time.perf_counter() - t0
    return seconds, {n: p.grad.clone() for n, p in policy.named_parameters() if p.grad is not None}, stats


def main() -> None:
    """Run the three modes and print the BENCH lines."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    decisions = 12 if args.quick else 60
    torch.manual_seed(0)
    policy = build_policy("vlnbert", LOWLEVEL, PolicyConfig()).train()
    weights = {k: v.clone() for k, v in policy.state_dict().items()}
    timed(policy, weights, 2, None, 0)  # warm-up
    plain_s, plain_g, _ = timed(policy, weights, decisions, None, 0)
    with tempfile.TemporaryDirectory() as d:
        disk_s, disk_g, disk = timed(policy, weights, decisions, d, 0)
        per_decision = disk.written_bytes / decisions
        half_s, half_g, half = timed(policy, weights, decisions, d, disk.written_bytes // 2)
        held_s, held_g, _ = timed(policy, weights, decisions, d, 2 * disk.written_bytes)  # nothing spills
    same = all(torch.equal(plain_g[n], g[n]) for g in (disk_g, half_g, held_g) for n in plain_g)
    print(f"{decisions} decisions x {B} episodes: plain {plain_s:.2f} s, all to disk {disk_s:.2f} s "
          f"({disk.written} files, {disk.written_bytes / 2**20:.0f} MiB), half the activations in memory {half_s:.2f} s "
          f"({half.held} held, {half.written} written), all held {held_s:.2f} s")
    print(f"BENCH offload_activation_mib_per_decision={per_decision / 2**20:.1f} MiB")
    print(f"BENCH offload_small_kept_mib_per_decision={disk.kept_small_bytes / decisions / 2**20:.2f} MiB")
    print(f"BENCH offload_time_ratio_disk_vs_plain={disk_s / plain_s:.2f} x")
    print(f"BENCH offload_time_ratio_half_budget_vs_plain={half_s / plain_s:.2f} x")
    print(f"BENCH offload_time_ratio_all_held_vs_plain={held_s / plain_s:.2f} x")
    print(f"BENCH offload_identical_gradients={int(same)} bool")


if __name__ == "__main__":
    main()
