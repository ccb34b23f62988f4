"""Training and evaluation: result files of a run (docs/experiments.md §5) and episode-rollout evaluation.

Imitation learning, checkpoints and DDP come with the agents (a later issue); today `evaluate` runs the
controls that need no training (`oracle`, `random`) with the `lowlevel` action space.
"""

from vlnrepro.training.result_files import (
    STAT_KEYS, aggregate_stats, read_predictions, read_stats, result_paths, run_id, split_name, write_predictions,
    write_stats,
)

__all__ = [
    "STAT_KEYS", "aggregate_stats", "read_predictions", "read_stats", "result_paths", "run_id", "split_name",
    "write_predictions", "write_stats",
]
