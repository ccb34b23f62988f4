"""Where one training batch's time goes, part by part of the engine's decision loop (REPRODUCE.md, Budget).

Builds the run's World and (untrained) policy as `train` does (as `training_memory_probe.py` does), then runs
`--batches` training batches of `--episodes` episodes (one process's share of a 2-process batch of 8 is 4) at the given
teacher-forcing ratio, backward included, on one torch thread (as each `torchrun` process of `train`). The parts of
`vlnrepro.training.engine.run_batch` are timed by wrapping them in this process only (no source file changes, so no run
is re-keyed): the observations (`World.observe`: lattice lookups), the predictor's heatmaps (`engine._heatmaps`), the
candidates (`engine._candidates`), the teacher (`Oracle.act`), the policy's forward (`engine._act`), execution in the
simulator (`engine.advance`), episode starts (`engine.start`: reset and the teacher's set-up) and the instruction
encoder (`encode_instruction`); `other` is the rest of `run_batch` (loss terms, greedy choice), and `backward` is
timed around `loss.backward()`. Untrained policies act like epoch 0: episode lengths are those of its ratio.
Nothing is written. One JSON line per batch, then the total with each part's share.

    python diagnostics/training_time_breakdown.py --dataset rxr --agent vlnbert --actions predictor-aug --batches 3
    python diagnostics/training_time_breakdown.py --agent cma --actions lowlevel --batches 2
"""

from __future__ import annotations

import argparse
import functools
import json
import time
from collections import defaultdict
from contextlib import contextmanager
from typing import Any, Callable, Iterator, Mapping, Sequence

import torch

PARTS = ("observe", "heatmaps", "candidates", "teacher", "policy_forward", "execution", "episode_start", "instruction")


class PartTimer:
    """Seconds and calls per named part; nested calls of one part are counted once (the outermost)."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self._depth: dict[str, int] = defaultdict(int)

    def wrap(self, part: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        """fn, timed under part."""
        @functools.wraps(fn)
        def timed(*args: Any, **kwargs: Any) -> Any:
            self._depth[part] += 1
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self._depth[part] -= 1
                if not self._depth[part]:
                    self.seconds[part] += time.perf_counter() - t0
                    self.calls[part] += 1
        return timed

    def reset(self) -> None:
        """Forget what was timed so far."""
        self.seconds.clear()
        self.calls.clear()


@contextmanager
def timed_parts(timer: PartTimer, targets: Mapping[str, tuple[Any, str]]) -> Iterator[PartTimer]:
    """Replace each {part: (owner, attribute)} by its timed wrapper for the block; the originals are put back after."""
    saved = [(owner, name, owner.__dict__[name] if name in vars(owner) else None) for owner, name in targets.values()]
    try:
        for part, (owner, name) in targets.items():
            setattr(owner, name, timer.wrap(part, getattr(owner, name)))
        yield timer
    finally:
        for owner, name, original in saved:
            if original is None:
                delattr(owner, name)  # it was inherited or bound: drop the instance / subclass attribute
            else:
                setattr(owner, name, original)


def shares(seconds: Mapping[str, float], total: float) -> dict[str, float]:
    """Each part's share of total, in percent (one decimal)."""
    return {k: round(100.0 * v / total, 1) if total > 0 else 0.0 for k, v in seconds.items()}


def batch_line(timer: PartTimer, unroll_s: float, backward_s: float, extra: Mapping[str, Any]) -> dict[str, Any]:
    """One JSON record: seconds per part, `other` (the rest of the unroll), backward, and each one's share."""
    parts = {p: round(timer.seconds.get(p, 0.0), 3) for p in PARTS}
    parts["other"] = round(max(unroll_s - sum(timer.seconds.get(p, 0.0) for p in PARTS), 0.0), 3)
    parts["backward"] = round(backward_s, 3)
    total = unroll_s + backward_s
    return {**extra, "seconds": round(total, 2), "parts_s": parts, "share_pct": shares(parts, total),
            "calls": {p: timer.calls.get(p, 0) for p in PARTS}}


def engine_targets(world: Any, policy: Any) -> dict[str, tuple[Any, str]]:
    """The engine's parts to time: {part: (owner, attribute)}."""
    from vlnrepro.agents.oracles import Oracle
    from vlnrepro.training import engine

    return {"observe": (type(world), "observe"), "heatmaps": (engine, "_heatmaps"), "candidates": (engine, "_candidates"),
            "teacher": (Oracle, "act"), "policy_forward": (engine, "_act"), "execution": (engine, "advance"),
            "episode_start": (engine, "start"), "instruction": (policy, "encode_instruction")}


def sum_lines(lines: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The total over batch lines: seconds per part, shares, decisions."""
    parts: dict[str, float] = defaultdict(float)
    for line in lines:
        for k, v in line["parts_s"].items():
            parts[k] += v
    total = sum(parts.values())
    return {"batches": len(lines), "decisions": int(sum(line["decisions"] for line in lines)), "seconds": round(total, 2),
            "parts_s": {k: round(v, 3) for k, v in parts.items()}, "share_pct": shares(parts, total)}


def main() -> None:
    """Parse the arguments, run the batches, print one JSON line per batch and the total."""
    from run_setup import add_run_arguments, build_run  # diagnostics/, on the path when this runs as a script

    from vlnrepro.training.engine import BatchConfig, run_batch

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_run_arguments(ap, actions="predictor-aug")
    ap.set_defaults(batches=2)
    ap.add_argument("--warmup", type=int, default=1, help="batches run first and not counted (caches, lazy loads)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (train: 1 per process)")
    args = ap.parse_args()

    torch.set_num_threads(args.threads)
    run = build_run(args)
    cfg = BatchConfig("network", True, args.ratio, run.spec.dataset)
    lines = []
    with timed_parts(PartTimer(), engine_targets(run.world, run.policy)) as timer:
        for b in range(args.warmup + args.batches):
            batch = run.batch(b, args.episodes)
            timer.reset()
            t0 = time.perf_counter()
            loss, outcomes = run_batch(batch, run.space, run.world, cfg, run.roll, run.policy, run.predictor)
            t1 = time.perf_counter()
            if loss is not None:
                loss.backward()
            t2 = time.perf_counter()
            run.policy.zero_grad(set_to_none=True)
            line = batch_line(timer, t1 - t0, t2 - t1, {"run": run.spec.run_id, "batch": b, "warmup": b < args.warmup,
                                                        "episodes": len(batch), "ratio": args.ratio,
                                                        "decisions": int(sum(o.stats["decisions"] for o in outcomes))})
            print(json.dumps(line), flush=True)
            if b >= args.warmup:
                lines.append(line)
    print(json.dumps({"run": run.spec.run_id, "total": sum_lines(lines)}), flush=True)


if __name__ == "__main__":
    main()
