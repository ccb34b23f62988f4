"""App. A.2 trajectory adjustment beside the paper's counts, and its claims (notebook A2_trajectory_adjustment).

The paper keeps the R2R-CE episodes whose best discrete graph path reaches nDTW >= 0.92. Its validation labels are
swapped relative to the released files (778 episodes = the files' val_seen, 1,839 = val_unseen), so each split is
compared with the paper's split of the same size. The claims compare totals (no interval); ids `adjust.*`.
"""

from __future__ import annotations

from typing import Any, Mapping

import pandas as pd

from vlnrepro.experiments.results import Claim

PAPER_LABEL = {"train": "train", "val_seen": "val_unseen", "val_unseen": "val_seen"}  # file split -> the paper's label of it
KEPT_TOLERANCE = 0.02  # kept fractions match within 2 points
MOST = 0.9  # "most" validation / benchmark episodes kept
PAPER_NODES = (6.63, 6.00)  # the paper's mean nodes per filtered discrete path vs per R2R path


def paper_counts(counts: pd.DataFrame, facts: Mapping[str, Any], sources: Mapping[str, str] | None = None,
                 estimates: Mapping[str, float] | None = None) -> pd.DataFrame:
    """`adjustment_counts` with the paper's original / kept counts beside each split (by its label and matched by size),
    the paper's kept fraction, and optionally each split's reference source and full-split time estimate (minutes)."""
    out = counts.copy()
    orig = {s: facts[f"r2r_ce_original_episodes_{s}"] for s in PAPER_LABEL}
    kept = {s: facts[f"r2r_ce_adjusted_episodes_{s}"] for s in PAPER_LABEL}
    out["paper original (its label)"] = [orig[s] for s in out.index]
    out["paper kept (its label)"] = [kept[s] for s in out.index]
    out["paper original (matched by size)"] = [orig[PAPER_LABEL[s]] for s in out.index]
    out["paper kept (matched by size)"] = [kept[PAPER_LABEL[s]] for s in out.index]
    out["paper kept fraction"] = out["paper kept (matched by size)"] / out["paper original (matched by size)"]
    if sources is not None:
        out["reference"] = [sources[s] for s in out.index]
    if estimates is not None:
        out["full split est. min"] = [estimates[s] / 60 for s in out.index]
    return out


def _kept_claim(r: pd.Series, split: str, name: str, note: str = "") -> Claim:
    """A split's kept fraction within KEPT_TOLERANCE of the paper's."""
    gap = abs(r["kept_fraction"] - r["paper kept fraction"])
    detail = (f"{int(r['kept'])}/{int(r['episodes'])} kept ({r['kept_fraction']:.3f}, projected {r['kept_projected']:.0f}) vs paper "
              f"{int(r['paper kept (matched by size)'])}/{int(r['paper original (matched by size)'])} ({r['paper kept fraction']:.3f})")
    return Claim(name, bool(gap <= KEPT_TOLERANCE), float(KEPT_TOLERANCE - gap), detail + (f"; {note}" if note else ""),
                 id=f"adjust.kept.{split}")


def adjustment_claims(counts: pd.DataFrame, results: Mapping[str, pd.DataFrame]) -> list[Claim]:
    """adjust.kept.<split> (kept fractions = the paper's within 2 points), adjust.val_most (> 90 % of validation kept),
    adjust.nodes (filtered discrete paths have more nodes than the R2R paths). counts: `paper_counts` output;
    results: per split, `adjust_episodes` output."""
    claims = [_kept_claim(counts.loc[s], s, f"{s} kept fraction matches the paper's (within 2 points; paper label "
                                           f"'{PAPER_LABEL[s].replace('_', ' ')}')") for s in ("val_seen", "val_unseen")]
    claims.append(_kept_claim(counts.loc["train"], "train", "train kept fraction matches the paper's (within 2 points)",
                              "our train reference is the densified reference_path, not the _gt the paper used"))
    val_frac = min(counts.loc[s, "kept_fraction"] for s in ("val_seen", "val_unseen"))
    claims.append(Claim("the strict filter keeps most (> 90%) validation episodes", bool(val_frac > MOST), float(val_frac - MOST),
                        f"lowest val kept fraction {val_frac:.3f}", id="adjust.val_most"))
    n_disc, n_r2r = mean_path_nodes(results)
    claims.append(Claim(f"filtered discrete paths have more nodes than the R2R paths (paper {PAPER_NODES[0]:.2f} vs {PAPER_NODES[1]:.2f})",
                        bool(n_disc > n_r2r), n_disc - n_r2r, f"{n_disc:.2f} vs {n_r2r:.2f} nodes per trajectory", id="adjust.nodes"))
    return claims


def mean_path_nodes(results: Mapping[str, pd.DataFrame]) -> tuple[float, float]:
    """(mean nodes of the kept discrete paths, mean nodes of their R2R reference paths) over every split."""
    kept = pd.concat([df[df["kept"]] for df in results.values()])
    return float(kept["n_path_nodes"].mean()), float(kept["n_reference_path_nodes"].mean())


def benchmark_adjustment_claim(counts: pd.DataFrame) -> Claim:
    """adjust.bench: the filter keeps > 90 % of the benchmark's graph-sampled episodes (counts: `adjustment_counts`)."""
    frac = float(counts["kept"].sum() / counts["episodes"].sum())
    return Claim("benchmark: graph-sampled episodes are kept by the filter (> 90%)", bool(frac > MOST), frac - MOST,
                 f"{int(counts['kept'].sum())}/{int(counts['episodes'].sum())} kept", id="adjust.bench")
