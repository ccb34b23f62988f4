"""Why the graph-select oracle fails (REPRODUCE.md, "Sanity controls of Tables 1 and 2").

Replays the oracle's failing val_unseen episodes (and as many successes) of a profile and counts, per episode, the
graph-path nodes the teacher passed because the agent reached them (<= one 0.25 m step) and those it passed because
it stalled (`oracles.STALL_DECISIONS` decisions without progress), and how far from the goal node the last "reached"
was. Needs the oracle's cached evaluation (`results/<profile>/runs/r2r-oracle-graph-select-s0/`).

    python diagnostics/graph_select_oracle_stalls.py --profile full
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from vlnrepro.agents import oracles
from vlnrepro.config import load_profile
from vlnrepro.experiments.agent_tables import AgentRunner, Row
from vlnrepro.io_utils import read_json
from vlnrepro.training.trainer import evaluate_tasks

ROW = Row("oracle:graph-select", "oracle", "graph-select", group="control")


def trace_target_reached() -> list[dict[str, Any]]:
    """Wrap Oracle._target_reached so each Oracle counts nodes passed by reaching / stalling; returns the records."""
    records: list[dict[str, Any]] = []
    original = oracles.Oracle._target_reached

    def traced(self: oracles.Oracle, p: np.ndarray) -> bool:
        reached = original(self, p)
        if reached:
            rec = getattr(self, "_trace", None)
            if rec is None:
                rec = self._trace = {"reached": 0, "stalled": 0, "goal_gap": None}
                records.append(rec)
            gap = float(np.hypot(*(oracles.node_position(self.graph, self._target) - p)[[0, 2]]))
            rec["reached" if gap <= oracles.FORWARD_STEP + 1e-9 else "stalled"] += 1
            if self._target == self.goal_node:
                rec["goal_gap"] = gap
        return reached

    oracles.Oracle._target_reached = traced
    return records


def main() -> None:
    """Print the stall statistics of failures and successes."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="full")
    ap.add_argument("--split", default="val_unseen")
    args = ap.parse_args()
    runner = AgentRunner(load_profile(args.profile), f"results/{args.profile}", 0, False)
    cached = read_json(runner.run_dir(ROW) / f"stats_ep_ckpt_{args.split}.json")
    failures = {k for k, v in cached.items() if not v["success"]}
    successes = set(sorted(k for k, v in cached.items() if v["success"])[:len(failures)])
    world = runner.world("r2r")
    space, _, agent, tokens, _ = runner.actor(ROW, runner.run_dir(ROW), world)
    records = trace_target_reached()
    print(f"{args.split}: {len(failures)} failures of {len(cached)} episodes")
    for name, ids in (("failures", failures), ("successes", successes)):
        records.clear()
        tasks = [t for t in world.tasks(args.split, tokens, 0) if str(t.episode.episode_id) in ids]
        per, agg, _ = evaluate_tasks(tasks, space, world, None, None, 8, "r2r", agent, 0, False)
        same = sum(abs(per[k]["distance_to_goal"] - cached[str(k)]["distance_to_goal"]) < 1e-6 for k in per)
        stalled = np.array([r["stalled"] for r in records])
        reached = np.array([r["reached"] for r in records])
        gaps = np.array([r["goal_gap"] for r in records if r["goal_gap"] is not None])
        print(f"{name}: {len(per)} replayed ({same} equal to the cached distance_to_goal), SR {agg['success']:.3f}; "
              f"nodes passed by stalling {stalled.mean():.2f} per episode ({(stalled > 0).mean():.0%} of episodes stall), "
              f"by reaching {reached.mean():.2f}; goal node passed {gaps.mean():.2f} m from the agent on average")


if __name__ == "__main__":
    main()
