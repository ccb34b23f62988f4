"""Peak memory of one training batch of a run, in one process (REPRODUCE.md, "Where the grid stands").

Builds the run's World and (untrained) policy as `train` does, then runs training batches of `--episodes` episodes
(one process's share of a 2-process batch of 8 is 4) with the given teacher-forcing ratio, backward included, and
prints the process's resident memory before and its peak after each batch. Nothing is written: the run folder is
not touched. `--ratio 0` lets the untrained policy act on its own, so its episodes run toward the action cap: the
worst case of late epochs, when the ratio has decayed.

    python diagnostics/training_memory_probe.py --agent vlnbert --actions lowlevel --ratio 0.75 --batches 2
"""

from __future__ import annotations

import argparse
import json
import resource
import time
from pathlib import Path

import numpy as np
import torch

from vlnrepro.agents.action_spaces import action_space, capped
from vlnrepro.config import PROFILES, load_profile
from vlnrepro.training.cli import cache_dir
from vlnrepro.training.engine import BatchConfig, run_batch
from vlnrepro.training.trainer import build_run_policy, run_spec, tokens_kind
from vlnrepro.training.world import World


def rss_gib() -> float:
    """This process's current resident memory, GiB (from /proc)."""
    pages = int(Path("/proc/self/statm").read_text().split()[1])
    return pages * resource.getpagesize() / 2**30


def peak_gib() -> float:
    """This process's peak resident memory so far, GiB."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def main() -> None:
    """Parse the arguments, run the batches, print one JSON line per batch."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--profile", default="full", choices=PROFILES)
    ap.add_argument("--dataset", default="r2r", choices=("r2r", "rxr"))
    ap.add_argument("--agent", default="vlnbert", choices=("cma", "vlnbert"))
    ap.add_argument("--actions", default="lowlevel")
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--batches", type=int, default=1)
    ap.add_argument("--ratio", type=float, default=0.75, help="teacher-forcing ratio (epoch 0: 0.75)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    profile = load_profile(args.profile)
    spec = run_spec(profile, args.dataset, args.agent, args.actions, seed=args.seed)
    world = World(profile, cache_dir(profile.name), 0, spec.dataset, spec.observations, spec.sliding)
    space = capped(action_space(spec.actions), spec.max_actions)
    policy = build_run_policy(spec, world).train()
    predictor = world.predictor() if space.needs_predictor else None
    tasks = world.tasks("train", tokens_kind(spec.agent), 0)
    order = np.random.default_rng([args.seed, 7]).permutation(len(tasks))
    roll = np.random.default_rng([args.seed, 7, 1])
    torch.manual_seed(args.seed)
    for b in range(args.batches):
        batch = [tasks[i] for i in order[b * args.episodes:(b + 1) * args.episodes]]
        before, t0 = rss_gib(), time.perf_counter()
        loss, outcomes = run_batch(batch, space, world, BatchConfig("network", True, args.ratio, spec.dataset), roll, policy, predictor)
        if loss is not None:
            loss.backward()
        policy.zero_grad(set_to_none=True)
        print(json.dumps({"run": spec.run_id, "batch": b, "episodes": len(batch), "ratio": args.ratio,
                          "decisions": int(sum(o.stats["decisions"] for o in outcomes)),
                          "longest": int(max(o.stats["decisions"] for o in outcomes)),
                          "rss_before_gib": round(before, 2), "peak_gib": round(peak_gib(), 2),
                          "seconds": round(time.perf_counter() - t0, 1)}), flush=True)


if __name__ == "__main__":
    main()
