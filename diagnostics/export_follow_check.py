"""Does this machine's predictor export reproduce a run's evaluation? Follow every evaluated path of a run folder's
predictions file with the engine (`walkthrough.record_episode(..., path=...)`, no checkpoint needed) and count the
waypoint decisions that no candidate of this export reproduces (pinned to the path, `walkthrough.walk_segment`).

An evaluation made with this export follows with 0 pinned decisions; one made with another export shows how far the
two exports' waypoints differ along the agent's own path. Nothing is written.

    python diagnostics/export_follow_check.py --run r2r-cma-predictor-aug-s0 --split val_unseen --episodes 600
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Mapping, Sequence

from tqdm import tqdm


def follow_summary(records: Sequence[Any], paths: Mapping[str, Sequence[Mapping[str, Any]]],
                   stats: Mapping[str, Mapping[str, Any]]) -> dict[str, float]:
    """Episodes, those followed without a pinned decision, those whose path and stats equal the evaluation's, the
    decisions that offered candidates and how many of them were pinned (and their share in %)."""
    from vlnrepro.experiments import trajectories as tr
    from vlnrepro.experiments import walkthrough as wk

    eids = [str(r.task.episode.episode_id) for r in records]
    pinned = [tr.n_pinned(r) for r in records]
    offered = sum(sum(d.candidates is not None and d.candidates.k > 0 for d in r.decisions) for r in records)
    same_path = sum(wk.left_path_at(r, paths[e]) is None for r, e in zip(records, eids))
    same_stats = sum(tr.same_stats(r.stats, stats[e]) for r, e in zip(records, eids))
    return {"episodes": len(records), "unpinned episodes": sum(p == 0 for p in pinned), "same path": same_path,
            "same stats": same_stats, "decisions with candidates": offered, "pinned decisions": sum(pinned),
            "pinned %": 100.0 * sum(pinned) / offered if offered else float("nan")}


def main(argv: Sequence[str] | None = None) -> int:
    """Follow a run's evaluated paths; print the recorded and this machine's export and the FOLLOW summary."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="full")
    ap.add_argument("--run", required=True, help="run folder name under results/<profile>/runs/")
    ap.add_argument("--split", default="val_unseen", help="the evaluation's split (episode file split)")
    ap.add_argument("--actions", default="", help="evaluated action space when it is not the run's (result name S_<actions>)")
    ap.add_argument("--episodes", type=int, default=100, help="the first N evaluated episodes (0: all)")
    args = ap.parse_args(argv)

    from vlnrepro.agents.action_spaces import action_space, capped
    from vlnrepro.config import load_profile
    from vlnrepro.experiments import failures
    from vlnrepro.experiments import walkthrough as wk
    from vlnrepro.experiments.agent_tables import AgentRunner, Row, predictor_weights_digest
    from vlnrepro.io_utils import read_json
    from vlnrepro.training import result_files
    from vlnrepro.training.trainer import action_cap

    prof = load_profile(args.profile)
    output_dir = Path("results") / args.profile
    spec = read_json(output_dir / "runs" / args.run / "spec.json")
    row = Row(args.run, spec["agent"], spec["actions"], eval_actions=args.actions, variant=spec.get("variant", ""),
              dataset=spec["dataset"])
    runner = AgentRunner(prof, output_dir, int(spec["seed"]), False)
    if runner.run_dir(row).name != args.run:
        raise SystemExit(f"{args.run}: its spec.json names run {runner.run_dir(row).name}")
    obs = prof.training.observations
    world = runner.world(row.dataset, obs, row.sliding)
    space = capped(action_space(row.evaluated_actions), action_cap(prof))
    name = row.split_name(args.split, obs, obs)
    paths = result_files.read_predictions(runner.run_dir(row), name)
    _, stats = result_files.read_stats(runner.run_dir(row), name)
    predictor = world.predictor() if space.needs_predictor else None
    tasks = {str(t.episode.episode_id): t for t in world.tasks(args.split)}
    eids = [e for e in paths if e in tasks][: args.episodes or None]
    records = [wk.record_episode(world, tasks[e], space, predictor=predictor, path=paths[e])
               for e in tqdm(eids, desc=f"follow {args.run} {name}")]
    print(f"recorded export: {failures.recorded_export(runner, row, args.split) or 'not recorded'}; "
          f"this machine's: {predictor_weights_digest(predictor) if predictor is not None else 'no predictor'}")
    summary = follow_summary(records, paths, stats)
    print("FOLLOW " + " ".join(f"{k.replace(' ', '_')}={v:.1f}" if isinstance(v, float) else f"{k.replace(' ', '_')}={v}"
                               for k, v in summary.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
