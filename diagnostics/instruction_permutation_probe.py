"""Does a trained agent read its instruction? Evaluates a trained run on a split twice: with each episode's own
instruction, and with the instruction of another path in the same house (a within-house shuffle, `--seed`), everything
else equal (start pose, goal, reference path, greedy policy, cap). An agent that follows its instruction loses SR and
nDTW when the instruction describes another path; an agent that ignores it scores the same. The no-language control
(instruction replaced by padding) is the other reference: it measures what the action space and the houses give
without any instruction, and this probe measures whether the language agent's instruction is what it acts on.

The library is not changed and nothing cached is written; the run's own evaluation is redone (a check of the probe:
it must equal the committed stats). Writes `<out>/stats_ep_own_<split>.json` and `<out>/stats_ep_shuffled_<split>.json`
(per-episode stats) and `<out>/summary_<split>.json`; the paired difference with its interval is
`python -m vlnrepro compare <out>/stats_ep_own_<split>.json <out>/stats_ep_shuffled_<split>.json --metric success`.

    python diagnostics/instruction_permutation_probe.py --dataset rxr --agent cma --variant sliding --out /tmp/perm
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from collections import defaultdict
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from vlnrepro.agents.action_spaces import action_space, capped
from vlnrepro.config import PROFILES, load_profile
from vlnrepro.experiments.agent_tables import Row
from vlnrepro.training import result_files
from vlnrepro.training.cli import cache_dir, runs_root
from vlnrepro.training.trainer import action_cap, evaluate_tasks, load_trained_policy, tokens_kind
from vlnrepro.training.world import World

METRICS = (("SR", "success"), ("SPL", "spl"), ("nDTW", "ndtw"), ("NE", "distance_to_goal"))


def shuffled_instructions(tasks: Sequence[Any], seed: int) -> tuple[list[Any], int]:
    """(tasks whose tokens are another path's instruction in the same house, number of tasks left with their own
    because their house has one path only). The donor path is drawn uniformly among the house's other paths and its
    instruction among that path's instructions."""
    rng = np.random.default_rng([seed, 7])
    by_scene: dict[str, dict[str, list[int]]] = defaultdict(lambda: defaultdict(list))
    for i, t in enumerate(tasks):
        by_scene[t.episode.scene_id][str(t.episode.trajectory_id)].append(i)
    out, alone = [], 0
    for t in tasks:
        paths = by_scene[t.episode.scene_id]
        others = sorted(p for p in paths if p != str(t.episode.trajectory_id))
        if not others:
            out.append(t)
            alone += 1
            continue
        donors = paths[others[int(rng.integers(len(others)))]]
        donor = tasks[donors[int(rng.integers(len(donors)))]]
        out.append(dataclasses.replace(t, tokens=np.array(donor.tokens, copy=True)))
    return out, alone


def summary(per_episode: dict[Any, dict[str, Any]]) -> dict[str, float]:
    """Mean SR / SPL / nDTW (%) and NE (m) of per-episode stats."""
    vals = list(per_episode.values())
    return {m: (1.0 if m == "NE" else 100.0) * float(np.mean([float(v[k]) for v in vals])) for m, k in METRICS}


def same_as_committed(per_episode: dict[Any, dict[str, Any]], run: Path, split: str) -> str:
    """'k of n': how many episodes of the own-instruction evaluation repeat the run's committed stats on the split
    (steps and nDTW), or why there is nothing to compare with."""
    try:
        _, committed = result_files.read_stats(run, split)
    except FileNotFoundError:
        return f"no committed stats of {split} in {run}"
    shared = [e for e in per_episode if str(e) in committed]
    same = sum(int(per_episode[e]["steps_taken"]) == int(committed[str(e)]["steps_taken"])
               and abs(float(per_episode[e]["ndtw"]) - float(committed[str(e)]["ndtw"])) < 1e-9 for e in shared)
    return f"{same} of {len(shared)}"


def main() -> None:
    """Parse the arguments, evaluate with own and shuffled instructions, print and write the results."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--profile", default="full", choices=PROFILES)
    ap.add_argument("--dataset", default="rxr", choices=("r2r", "rxr"))
    ap.add_argument("--agent", default="cma", choices=("cma", "vlnbert"))
    ap.add_argument("--actions", default="predictor-aug", help="the run's training action space")
    ap.add_argument("--eval-actions", default="", help="the evaluation's action space (default: the training one)")
    ap.add_argument("--variant", default="", choices=("", "sliding", "no-language"))
    ap.add_argument("--split", default="val_unseen")
    ap.add_argument("--seed", type=int, default=0, help="of the shuffle")
    ap.add_argument("--limit", type=int, default=0, help="episodes (0 = the whole split)")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()

    profile = load_profile(args.profile)
    row = Row("probe", args.agent, args.actions, args.eval_actions, args.variant, args.dataset)
    run = runs_root(profile.name) / row.run_id(0)
    world = World(profile, cache_dir(profile.name), 0, args.dataset, None, row.sliding)
    spec, policy = load_trained_policy(run, world)
    space = capped(action_space(row.evaluated_actions), action_cap(profile))
    predictor = world.predictor() if space.needs_predictor else None
    tasks = world.tasks(args.split, tokens_kind(spec.agent), args.limit)
    shuffled, alone = shuffled_instructions(tasks, args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    result: dict[str, Any] = {"run": run.name, "split": args.split, "episodes": len(tasks), "own_instruction_kept": alone,
                              "shuffle_seed": args.seed}
    for name, ts in (("own", tasks), ("shuffled", shuffled)):
        t0 = time.perf_counter()
        per_episode, _, _ = evaluate_tasks(ts, space, world, policy, predictor, profile.training.batch_size, args.dataset,
                                           "network", 0)
        (args.out / f"stats_ep_{name}_{args.split}.json").write_text(json.dumps(per_episode))
        result[name] = summary(per_episode) | {"seconds": round(time.perf_counter() - t0, 1)}
        if name == "own":
            result["own_equals_committed"] = same_as_committed(per_episode, run, args.split)
    (args.out / f"summary_{args.split}.json").write_text(json.dumps(result, indent=2))
    print(json.dumps(result))


if __name__ == "__main__":
    main()
