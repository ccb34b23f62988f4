"""What re-key item 7 would change, measured before it is made (REPRODUCE.md, "Changes waiting for the next re-key").

Evaluates the oracle, or a trained `predictor-aug` run as it was trained, on a split with the predictor's candidate
lists never empty (when NMS keeps no waypoint, the heatmap's best cell becomes the one candidate: `--fallback`) and/or
another decision cap (`--cap`). The fallback is patched into `vlnrepro.agents.candidates.predicted_waypoints` for this
process only; the library is unchanged, so nothing cached is touched. With neither option the numbers are those of
the committed evaluation (a check of the probe). Writes `<out>/stats_ep_<split>.json`; two such files go to
`python -m vlnrepro compare A B`.

    python diagnostics/empty_candidates_probe.py --dataset rxr --agent oracle --fallback --cap 40 --out /tmp/probe
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from vlnrepro.agents import candidates
from vlnrepro.agents.action_spaces import action_space, capped
from vlnrepro.config import PROFILES, load_profile
from vlnrepro.predictor.api import peak_to_candidate
from vlnrepro.predictor.nms import NMSConfig, nms
from vlnrepro.training.cli import cache_dir, runs_root
from vlnrepro.training.trainer import action_cap, evaluate_tasks, load_trained_policy, tokens_kind
from vlnrepro.training.world import World


def with_fallback(counts: dict[str, int]) -> Any:
    """predicted_waypoints that answers an empty NMS result with the heatmap's best cell (counted in `counts`)."""
    original = candidates.predicted_waypoints

    def predicted_waypoints(obs: Any, predictor: Any = None, heatmap: np.ndarray | None = None) -> tuple[list[Any], np.ndarray]:
        wps, hm = original(obs, predictor, heatmap)
        counts["lists"] += 1
        if not wps:
            counts["fallbacks"] += 1
            wps = [peak_to_candidate(p) for p in nms(np.asarray(hm, np.float32), NMSConfig(threshold=-np.inf, max_peaks=1))]
        return wps, hm

    return predicted_waypoints


def main() -> None:
    """Parse the arguments, evaluate, print a one-line summary and write the per-episode stats."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--profile", default="full", choices=PROFILES)
    ap.add_argument("--dataset", default="rxr", choices=("r2r", "rxr"))
    ap.add_argument("--agent", default="oracle", help="oracle, or cma / vlnbert: the run <dataset>-<agent>-predictor-aug-s0")
    ap.add_argument("--split", default="val_unseen")
    ap.add_argument("--fallback", action="store_true", help="never an empty candidate list")
    ap.add_argument("--cap", type=int, default=0, help="decision cap (default: the action space's)")
    ap.add_argument("--limit", type=int, default=0, help="episodes (0 = the whole split)")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()

    counts = {"lists": 0, "fallbacks": 0}
    if args.fallback:
        candidates.predicted_waypoints = with_fallback(counts)
    profile = load_profile(args.profile)
    world = World(profile, cache_dir(profile.name), 0, args.dataset, None)
    policy, kind, tokens = None, "oracle", "words"
    if args.agent != "oracle":
        spec, policy = load_trained_policy(runs_root(profile.name) / f"{args.dataset}-{args.agent}-predictor-aug-s0", world)
        kind, tokens = "network", tokens_kind(spec.agent)
    space = capped(action_space("predictor"), action_cap(profile))
    if args.cap:
        space = dataclasses.replace(space, max_steps=args.cap)
    tasks = world.tasks(args.split, tokens, args.limit)
    t0 = time.perf_counter()
    per_episode, _, _ = evaluate_tasks(tasks, space, world, policy, world.predictor(), profile.training.batch_size,
                                       args.dataset, kind, 0)
    vals = list(per_episode.values())
    summary = {"dataset": args.dataset, "agent": args.agent, "fallback": args.fallback, "cap": space.max_steps,
               "episodes": len(vals), **{m: 100 * float(np.mean([v[k] for v in vals])) for m, k in
                                         (("SR", "success"), ("SPL", "spl"), ("nDTW", "ndtw"))},
               "fallbacks": counts["fallbacks"], "seconds": round(time.perf_counter() - t0, 1)}
    print(json.dumps(summary))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / f"stats_ep_{args.split}.json").write_text(json.dumps(per_episode))


if __name__ == "__main__":
    main()
