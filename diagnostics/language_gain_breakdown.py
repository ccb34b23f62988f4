"""Where a language agent's gain over its instruction-blind twin comes from (REPRODUCE.md, the RxR language question).

Reads two committed per-episode stats files of the same split (`runs/<run>/stats_ep_ckpt_<split>.json`), joins them
with the split's benchmark episodes (geodesic distance, instruction words) and prints both agents' SR and nDTW over all
episodes and, per tercile of path length and of instruction length, both agents' SR, each with the paired difference
and its 95% bootstrap interval (vlnrepro.stats, 10,000 resamples over the episodes); then the 2 x 2 table of
successes and how many episodes each agent ended without moving (path length 0). Nothing is evaluated or written.

    python diagnostics/language_gain_breakdown.py --dataset rxr --language rxr-cma-predictor-aug-s0 \
        --blind rxr-cma-predictor-aug-no-language-s0
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd

from vlnrepro.data.benchmark_episodes import load_benchmark_split
from vlnrepro.data.tokenize import word_tokens
from vlnrepro.stats import bootstrap, mean
from vlnrepro.training.cli import cache_dir, runs_root
from vlnrepro.training.compare import read_episode_stats


def episode_table(episodes_dir: Path, dataset: str, split: str) -> pd.DataFrame:
    """One row per episode: id, geodesic distance (m), instruction words."""
    rows = [{"episode": str(e.episode_id), "geodesic_m": float(e.geodesic_distance),
             "words": len(word_tokens(e.instruction_text))} for e in load_benchmark_split(episodes_dir, dataset, split)]
    return pd.DataFrame(rows).set_index("episode")


def read_stats(path: Path) -> dict[str, Mapping[str, Any]]:
    """Per-episode stats {episode id: {success, path_length, ...}} of one evaluation (training.compare's reader, which
    names the file and field of a bad record), with a hint when the evaluation was never run."""
    if not path.exists():
        raise FileNotFoundError(f"{path}: no per-episode stats (evaluate the run on this split first)")
    return read_episode_stats(path)


def paired(lang: np.ndarray, blind: np.ndarray, seed: int = 0) -> str:
    """'lang / blind: +d [lo, hi]' in points (per-episode values in [0, 1]), the interval from a paired bootstrap over
    the episodes."""
    iv = bootstrap(mean(100.0 * (lang - blind)), len(lang), seed=seed)
    return f"{100 * lang.mean():5.1f} / {100 * blind.mean():5.1f}: {iv.estimate:+5.1f} [{iv.lo:+5.1f}, {iv.hi:+5.1f}]"


def breakdown(table: pd.DataFrame, column: str, bins: int = 3, seed: int = 0) -> pd.DataFrame:
    """Both agents' SR and the paired difference per quantile bin of `column`."""
    labels = pd.qcut(table[column], bins, duplicates="drop")
    out = []
    for interval, part in table.groupby(labels, observed=True):
        out.append({column: f"{interval.left:.1f}-{interval.right:.1f}", "episodes": len(part),
                    "SR language / blind: difference [95%]": paired(part["lang"].to_numpy(), part["blind"].to_numpy(), seed)})
    return pd.DataFrame(out)


def main() -> None:
    """Parse the arguments and print the breakdowns."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--profile", default="full")
    ap.add_argument("--dataset", default="rxr", choices=("r2r", "rxr"))
    ap.add_argument("--split", default="val_unseen")
    ap.add_argument("--language", required=True, help="run id of the language agent")
    ap.add_argument("--blind", required=True, help="run id of its no-language twin")
    ap.add_argument("--stats", default="stats_ep_ckpt_{split}.json", help="stats file name in each run folder")
    args = ap.parse_args()
    runs = runs_root(args.profile)
    name = args.stats.format(split=args.split)
    lang, blind = read_stats(runs / args.language / name), read_stats(runs / args.blind / name)
    if set(lang) != set(blind):
        raise ValueError(f"{name}: {args.language} and {args.blind} hold different episodes ({len(lang)} vs {len(blind)})")
    table = episode_table(cache_dir(args.profile) / "episodes", args.dataset, args.split).loc[sorted(lang, key=int)]
    table["lang"] = [float(lang[e]["success"]) for e in table.index]
    table["blind"] = [float(blind[e]["success"]) for e in table.index]
    print(f"{args.dataset} {args.split}, {len(table)} episodes: {args.language} against {args.blind}")
    print("all, SR:", paired(table["lang"].to_numpy(), table["blind"].to_numpy()))
    ndtw = [np.array([float(stats[e]["ndtw"]) for e in table.index]) for stats in (lang, blind)]
    print("all, nDTW:", paired(*ndtw))
    for column in ("geodesic_m", "words"):
        print()
        print(breakdown(table, column).to_string(index=False))
    both = pd.crosstab(table["lang"].astype(bool), table["blind"].astype(bool), rownames=["language succeeds"],
                       colnames=["blind succeeds"])
    print()
    print(both.to_string())
    for run, stats in ((args.language, lang), (args.blind, blind)):
        still = sum(float(s["path_length"]) == 0.0 for s in stats.values())
        print(f"{run}: {still} of {len(stats)} episodes ended without moving")


if __name__ == "__main__":
    main()
