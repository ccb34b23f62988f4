"""Episodes (R2R-CE / RxR-CE IO and validation) and trajectory adjustment (instruction generation, splits in sibling modules)."""

from vlnrepro.data.episodes import (
    Episode,
    build_instruction_vocab,
    encode_instruction,
    load_episode_file,
    load_episodes,
    load_gt,
    load_instruction_vocab,
    make_instruction_vocab,
    save_episodes,
    save_gt,
)
from vlnrepro.data.trajectory_adjustment import (
    AdjustmentConfig,
    adjust_episodes,
    adjust_trajectory,
    adjustment_counts,
    r2r_ce_split,
)

__all__ = [
    "AdjustmentConfig",
    "Episode",
    "adjust_episodes",
    "adjust_trajectory",
    "adjustment_counts",
    "build_instruction_vocab",
    "encode_instruction",
    "load_episode_file",
    "load_episodes",
    "load_gt",
    "load_instruction_vocab",
    "make_instruction_vocab",
    "r2r_ce_split",
    "save_episodes",
    "save_gt",
]
# `tokenize` (VLN-CE word tokenizer) lives in vlnrepro.data.episodes; not re-exported here because the
# sibling module vlnrepro.data.tokenize would shadow it.
from vlnrepro.data.instructions import generate_instructions, path_facts, word_count  # noqa: E402,F401  (instruction grammar)
