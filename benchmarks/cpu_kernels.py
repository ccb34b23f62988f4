"""Benchmark: the cost of the common CPU kernel path (vlnrepro.cpu_kernels, `make ... CPU_KERNELS=avx2`) vs the native one.

The measurements run in child processes, because the libraries read the kernel variables once, when a process
starts: children with the default environment ("native") and with the capped one ("avx2":
vlnrepro.cpu_kernels.kernel_environment) take turns, one pair after another (the order inside a pair alternating:
A B, B A, A B, ...), so a load that comes and goes on the machine falls on both; each child makes every measurement
below, and a ratio is the median over the capped children divided by the median over the default ones (the spread of
the per-pair ratios is printed too). On a machine shared with other work, read the 2-thread ratio with the load
average printed beside it.

- cpu_cap_matmul_ratio: a plain fp32 matmul of the agents' sizes (4 x 512 @ 512 x 512, the CMA state projections of
  one decision, and 64 x 1280 @ 1280 x 512, a batch of views through a 1280-wide layer), one thread, geometric mean of
  the two sizes' ratios.
- cpu_cap_train_step_ratio_{1thread,2threads}: one training step of the full-size CMA policy (paper sizes, select head,
  a batch of 8 instructions of 40 words, 6 decisions with 5 candidates): forward, cross-entropy, backward, gradient
  clipping and an AdamW step, on random inputs.
- cpu_cap_changes_numbers: 1 if the trained weights and the loss of one identical training step (same seed and inputs,
  one thread) differ bitwise between the two environments, 0 if they are the same bits.

Usage: python benchmarks/cpu_kernels.py [--quick]   (--quick: 2 pairs of children, ~1 s of steps per thread count;
       default: 7 pairs, ~6 s)
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

B, L, T, K = 8, 40, 6, 5  # instructions, words, decisions, candidates of the CMA step (full profile: batch 8)
MATMULS = ((4, 512, 512), (64, 1280, 512))  # (m, k, n)


def child_environment(mode: str) -> dict[str, str]:
    """The environment a child starts with: this one, the kernel variables removed, then the mode's set."""
    from vlnrepro.cpu_kernels import VARIABLES, kernel_environment

    env = {k: v for k, v in os.environ.items() if k not in VARIABLES}
    env.update(kernel_environment(mode))
    env["PYTHONPATH"] = os.pathsep.join([str(Path(__file__).resolve().parents[1]), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def seconds_of(fn, budget: float, min_reps: int) -> float:
    """Median seconds of fn over repetitions filling about `budget` seconds (after one warm-up call)."""
    fn()
    times: list[float] = []
    t_end = time.perf_counter() + budget
    while len(times) < min_reps or time.perf_counter() < t_end:
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def cma_setup(seed: int = 0):
    """A full-size CMA select-head policy, its AdamW and one fixed random batch of T decisions."""
    import torch

    from vlnrepro.agents.networks import PolicyConfig, build_policy, pad_candidates
    from vlnrepro.agents.types import N_VIEWS, SELECT

    torch.manual_seed(seed)
    cfg = PolicyConfig(vocab_size=2000)
    policy = build_policy("cma", SELECT, cfg).train()
    opt = torch.optim.AdamW(policy.parameters(), lr=1e-4, weight_decay=1e-2)
    g = torch.Generator().manual_seed(seed + 1)
    lengths = torch.randint(L // 2, L + 1, (B,), generator=g)
    mask = torch.arange(L)[None] < lengths[:, None]
    tokens = torch.randint(2, cfg.vocab_size, (B, L), generator=g) * mask
    steps = []
    for _ in range(T):
        rows = [torch.rand(K + 1, cfg.feature_dim, generator=g).numpy() for _ in range(B)]  # K candidates + STOP
        cands, cmask = pad_candidates(rows, K)
        steps.append({"views": torch.rand(B, N_VIEWS, cfg.view_dim, generator=g), "candidates": cands, "cand_mask": cmask,
                      "target": torch.randint(0, K + 1, (B,), generator=g)})
    prev0 = torch.rand(B, cfg.feature_dim, generator=g)
    return policy, opt, tokens, mask, steps, prev0


def cma_train_step(policy, opt, tokens, mask, steps, prev0) -> float:
    """Forward over T decisions, summed cross-entropy, backward, clipping, AdamW: the trainer's step."""
    import torch
    import torch.nn.functional as F

    opt.zero_grad(set_to_none=True)
    ctx = policy.encode_instruction(tokens, mask)
    state, prev, active = policy.initial_state(B), prev0, torch.ones(B, dtype=torch.bool)
    loss = torch.zeros(())
    for s in steps:
        logits, state = policy.act(ctx, state, s["views"], s["candidates"], s["cand_mask"], prev, active)[:2]
        loss = loss + F.cross_entropy(logits, s["target"])
        prev = s["candidates"][torch.arange(B), s["target"]]  # the chosen candidate is the next previous action
    loss.backward()
    torch.nn.utils.clip_grad_norm_(policy.parameters(), 1.0)
    opt.step()
    return float(loss.detach())


def child(mm_budget: float, step_budget: float) -> dict:
    """Every measurement in this process (started with the environment under test): the bits of one training step
    from a fresh network (one thread), the matmuls (one thread), training steps on 1 and 2 threads."""
    import torch

    torch.set_num_threads(1)
    out: dict = {"capability": torch.backends.cpu.get_cpu_capability()}
    policy, opt, *rest = cma_setup()
    loss = cma_train_step(policy, opt, *rest)
    h = hashlib.sha256(repr(loss).encode())
    for name, t in sorted(policy.state_dict().items()):
        h.update(name.encode() + t.detach().contiguous().reshape(-1).view(torch.uint8).numpy().tobytes())
    out.update(loss=loss, digest=h.hexdigest()[:16])
    g = torch.Generator().manual_seed(0)
    for m, k, n in MATMULS:
        a, b = torch.randn(m, k, generator=g), torch.randn(k, n, generator=g)
        out[f"matmul_{m}x{k}x{n}"] = seconds_of(lambda: torch.mm(a, b), mm_budget / len(MATMULS), 20)
    args = (policy, opt, *rest)
    for threads in (1, 2):
        torch.set_num_threads(threads)
        out[f"step_{threads}"] = seconds_of(lambda: cma_train_step(*args), step_budget, 2)
    return out


def run_child(mode: str, mm_budget: float, step_budget: float) -> dict:
    """One child process with the mode's kernel environment; its JSON answer."""
    cmd = [sys.executable, __file__, "--child", "--budgets", str(mm_budget), str(step_budget)]
    p = subprocess.run(cmd, env=child_environment(mode), capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"child {mode} failed:\n{p.stderr[-2000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def main() -> None:
    """Print the measurements and the BENCH lines."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--budgets", type=float, nargs=2, default=(1.0, 2.0), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(*args.budgets)))
        return
    from vlnrepro.cpu_kernels import kernel_environment

    pairs, budgets = (2, (0.3, 1.0)) if args.quick else (7, (2.0, 6.0))
    print(f"capped environment: {kernel_environment('avx2')}; {pairs} interleaved pairs of children; load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} CPUs")
    runs: dict[str, list[dict]] = {"native": [], "avx2": []}
    for i in range(pairs):  # A, B, B, A, A, B, ...: neither mode always runs first
        for mode in (("native", "avx2") if i % 2 == 0 else ("avx2", "native")):
            runs[mode].append(run_child(mode, *budgets))

    def ratio(key: str) -> float:
        a, b = (statistics.median(r[key] for r in runs[m]) for m in ("native", "avx2"))
        per_pair = [c[key] / n[key] for n, c in zip(runs["native"], runs["avx2"])]
        unit, scale = ("us", 1e6) if key.startswith("matmul") else ("ms", 1e3)
        print(f"{key}: native {a * scale:.1f} {unit}, avx2 {b * scale:.1f} {unit} -> {b / a:.3f} x "
              f"(pairs {min(per_pair):.2f}..{max(per_pair):.2f})")
        return b / a

    digests = {m: {(r["digest"], r["loss"]) for r in runs[m]} for m in runs}
    for m in runs:
        print(f"one CMA step, {m}: capability {runs[m][0]['capability']}, (digest, loss) {sorted(digests[m])}")
    changes = int(digests["native"] != digests["avx2"])
    mm = [ratio(f"matmul_{m}x{k}x{n}") for m, k, n in MATMULS]
    steps = {threads: ratio(f"step_{threads}") for threads in (1, 2)}
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"BENCH cpu_cap_matmul_ratio={math.prod(mm) ** (1 / len(mm)):.3f} x")
    print(f"BENCH cpu_cap_train_step_ratio_1thread={steps[1]:.3f} x")
    print(f"BENCH cpu_cap_train_step_ratio_2threads={steps[2]:.3f} x")
    print(f"BENCH cpu_cap_changes_numbers={changes}")


if __name__ == "__main__":
    main()
