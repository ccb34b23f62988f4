"""Peak memory of one training batch of a run, in one process (REPRODUCE.md, "Where the grid stands").

Builds the run's World and (untrained) policy as `train` does, then runs training batches of `--episodes` episodes
(one process's share of a 2-process batch of 8 is 4) with the given teacher-forcing ratio, backward included, and
prints the process's resident memory before and its peak after each batch. Nothing is written: the run folder is
not touched. `--ratio 0` lets the untrained policy act on its own, so its episodes run toward the action cap: the
worst case of late epochs, when the ratio has decayed.

`--checkpoint` measures re-key item 8 before it is made: the policy's per-decision step (`_step`) is patched, in this
process only, to run under `torch.utils.checkpoint` (non-reentrant, RNG state saved and restored), so that backward
recomputes each decision's activations instead of keeping them. `--compare` runs every batch twice from the same
weights and random states, plain and checkpointed, and prints the loss and the largest gradient difference between
the two (peak memory is one number per process, so compare the two modes' memory with two runs of the probe).
`--offload DIR` runs each batch under `vlnrepro.training.offload.offload_activations(DIR)` (what `train
--offload-activations DIR` does): large activations saved for backward go to files instead of memory; with
`--compare` the second mode is this one instead of checkpointing, and the line adds what was written.
`--no-stop` (low-level spaces) pushes the STOP logit down by 30 so that the episodes run to the action cap: the
batch that the OOM killer met, measured directly.

    python diagnostics/training_memory_probe.py --agent vlnbert --actions lowlevel --ratio 0.75 --batches 2
    python diagnostics/training_memory_probe.py --agent vlnbert --actions lowlevel --ratio 0.75 --batches 2 --checkpoint
    python diagnostics/training_memory_probe.py --agent vlnbert --actions lowlevel --ratio 0.75 --compare
    python diagnostics/training_memory_probe.py --agent vlnbert --actions lowlevel --ratio 0 --no-stop --checkpoint
    python diagnostics/training_memory_probe.py --agent vlnbert --actions lowlevel --ratio 0.75 --compare --offload /tmp/act
"""

from __future__ import annotations

import argparse
import json
import resource
import time
from contextlib import nullcontext
from pathlib import Path

import numpy as np
import torch
from torch.utils.checkpoint import checkpoint

from vlnrepro.agents.types import LOWLEVEL
from vlnrepro.training.engine import BatchConfig, run_batch
from vlnrepro.training.offload import offload_activations


def rss_gib() -> float:
    """This process's current resident memory, GiB (from /proc)."""
    pages = int(Path("/proc/self/statm").read_text().split()[1])
    return pages * resource.getpagesize() / 2**30


def peak_gib() -> float:
    """This process's peak resident memory so far, GiB."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def checkpointed(step):
    """A policy `_step` that runs under activation checkpointing whenever autograd records (training)."""
    def run(self, *args):
        """Checkpointed call of the wrapped step (plain under no_grad)."""
        if not torch.is_grad_enabled():
            return step(self, *args)
        return checkpoint(step, self, *args, use_reentrant=False, preserve_rng_state=True)
    return run


def patch_checkpointing(policy: torch.nn.Module) -> None:
    """Route this policy's per-decision step through `checkpointed` (this instance only)."""
    policy._step = checkpointed(type(policy)._step).__get__(policy)  # type: ignore[method-assign]


def patch_no_stop(policy: torch.nn.Module) -> None:
    """Make this low-level policy's STOP (column 0) 30 logits less likely, so that its episodes run to the cap."""
    act = policy.act

    def run(*args):
        """The wrapped act with the STOP column lowered."""
        logits, state, extras = act(*args)
        return torch.cat([logits[:, :1] - 30.0, logits[:, 1:]], dim=1), state, extras
    policy.act = run  # type: ignore[method-assign]


def gradients(policy: torch.nn.Module) -> dict[str, torch.Tensor]:
    """Copies of the policy's parameter gradients (parameters without one are left out)."""
    return {n: p.grad.detach().clone() for n, p in policy.named_parameters() if p.grad is not None}


def main() -> None:
    """Parse the arguments, run the batches, print one JSON line per batch."""
    from run_setup import add_run_arguments, build_run  # diagnostics/, on the path when this runs as a script

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_run_arguments(ap, actions="lowlevel")
    ap.add_argument("--checkpoint", action="store_true", help="activation checkpointing of the per-decision step")
    ap.add_argument("--no-stop", action="store_true", help="low-level: lower STOP so that episodes run to the action cap")
    ap.add_argument("--compare", action="store_true", help="each batch plain and checkpointed (or offloaded): loss and gradient difference")
    ap.add_argument("--offload", default=None, help="a folder: activations saved for backward go to files there")
    args = ap.parse_args()
    if args.checkpoint and (args.compare or args.offload):
        ap.error("--checkpoint goes alone: --compare runs both modes itself, --offload is the other memory strategy")

    run = build_run(args)
    spec, world, space, policy, predictor, roll = run.spec, run.world, run.space, run.policy, run.predictor, run.roll
    if args.checkpoint:
        patch_checkpointing(policy)
    if args.no_stop:
        if space.kind != LOWLEVEL:
            ap.error("--no-stop needs a low-level action space")
        patch_no_stop(policy)
    for b in range(args.batches):
        batch = run.batch(b, args.episodes)
        if args.compare:
            print(json.dumps({"run": spec.run_id, "batch": b, **compare_modes(batch, space, world, spec, args.ratio, roll, policy, predictor,
                                                                                args.offload)}), flush=True)
            continue
        before, t0 = rss_gib(), time.perf_counter()
        with (offload_activations(args.offload) if args.offload else nullcontext()) as off:
            loss, outcomes = run_batch(batch, space, world, BatchConfig("network", True, args.ratio, spec.dataset), roll, policy, predictor)
            if loss is not None:
                loss.backward()
        policy.zero_grad(set_to_none=True)
        print(json.dumps({"run": spec.run_id, "batch": b, "episodes": len(batch), "ratio": args.ratio, "checkpoint": args.checkpoint,
                          "offload": _offload_fields(off), "no_stop": args.no_stop,
                          "decisions": int(sum(o.stats["decisions"] for o in outcomes)),
                          "longest": int(max(o.stats["decisions"] for o in outcomes)),
                          "rss_before_gib": round(before, 2), "peak_gib": round(peak_gib(), 2),
                          "seconds": round(time.perf_counter() - t0, 1)}), flush=True)


def _offload_fields(stats) -> dict | None:
    """An offloading context's counts for the JSON line (None without one)."""
    if stats is None:
        return None
    gib = 2**30
    return {"held": stats.held, "written": stats.written, "written_gib": round(stats.written_bytes / gib, 3), "peak_disk_gib": round(stats.peak_disk_bytes / gib, 3),
            "kept": stats.kept, "kept_small_gib": round(stats.kept_small_bytes / gib, 3)}


def compare_modes(batch, space, world, spec, ratio: float, roll: np.random.Generator, policy, predictor, offload: str | None = None) -> dict:
    """One batch plain, then again checkpointed (or offloaded to files under `offload`) from the same weights and
    random states: loss, gradients, seconds."""
    weights = {k: v.clone() for k, v in policy.state_dict().items()}
    roll_state, torch_state = roll.bit_generator.state, torch.get_rng_state()
    other = "offload" if offload else "checkpoint"
    out: dict = {"episodes": len(batch), "ratio": ratio}
    grads = {}
    for mode in ("plain", other):
        policy.load_state_dict(weights)
        roll.bit_generator.state = roll_state
        torch.set_rng_state(torch_state)
        if mode == "checkpoint":
            patch_checkpointing(policy)
        t0 = time.perf_counter()
        with (offload_activations(offload) if mode == "offload" else nullcontext()) as off:
            loss, outcomes = run_batch(batch, space, world, BatchConfig("network", True, ratio, spec.dataset), roll, policy, predictor)
            loss.backward()
        out[f"{mode}_seconds"] = round(time.perf_counter() - t0, 1)
        out[f"{mode}_loss"] = float(loss.detach())
        out[f"{mode}_decisions"] = int(sum(o.stats["decisions"] for o in outcomes))
        if off is not None:
            out["offload"] = _offload_fields(off)
        grads[mode] = gradients(policy)
        policy.zero_grad(set_to_none=True)
    if other == "checkpoint":
        del policy._step  # back to the class's plain step for the next batch
    plain, second = grads["plain"], grads[other]
    out["same_parameters_with_grad"] = sorted(plain) == sorted(second)
    out["max_abs_grad_diff"] = max(float((plain[n] - second[n]).abs().max()) for n in plain)
    out["identical_gradients"] = all(torch.equal(plain[n], second[n]) for n in plain)
    out["max_abs_grad"] = max(float(g.abs().max()) for g in plain.values())
    return out

if __name__ == "__main__":
    main()
