"""App. A.2 adjustment counts beside the paper's and their claims (vlnrepro.experiments.adjustment)."""

from __future__ import annotations

import pandas as pd
import pytest

from vlnrepro.data.trajectory_adjustment import adjustment_counts
from vlnrepro.experiments.adjustment import adjustment_claims, benchmark_adjustment_claim, mean_path_nodes, paper_counts
from vlnrepro.experiments.paper import paper_facts


def _results(kept: dict[str, tuple[int, int]]) -> dict[str, pd.DataFrame]:
    """Per split, an adjust_episodes-shaped frame with `k` of `n` episodes kept (discrete paths 7 nodes, R2R 6)."""
    return {s: pd.DataFrame({"kept": [True] * k + [False] * (n - k), "best_ndtw": [0.95] * k + [0.8] * (n - k),
                             "n_path_nodes": [7] * n, "n_reference_path_nodes": [6] * n, "seconds": [0.01] * n})
            for s, (k, n) in kept.items()}


def test_counts_are_compared_with_the_paper_split_of_the_same_size() -> None:
    facts = paper_facts()
    results = _results({"train": (99, 100), "val_seen": (95, 100), "val_unseen": (96, 100)})
    counts = paper_counts(adjustment_counts(results), facts, {s: "gt" for s in results}, {s: 120.0 for s in results})
    # the files' val_seen (778 episodes) is the paper's "val unseen"
    assert counts.loc["val_seen", "paper original (matched by size)"] == facts["r2r_ce_original_episodes_val_unseen"] == 778
    assert counts.loc["val_seen", "paper kept fraction"] == pytest.approx(745 / 778)
    assert counts.loc["train", "paper kept fraction"] == pytest.approx(10755 / 10819)
    assert counts.loc["val_unseen", "full split est. min"] == 2.0 and counts.loc["train", "reference"] == "gt"
    claims = {c.id: c for c in adjustment_claims(counts, results)}
    assert set(claims) == {"adjust.kept.val_seen", "adjust.kept.val_unseen", "adjust.kept.train", "adjust.val_most", "adjust.nodes"}
    assert claims["adjust.kept.val_seen"].held  # 0.95 vs 745/778 = 0.958
    assert claims["adjust.kept.val_unseen"].held and claims["adjust.kept.train"].held  # 0.96 vs 0.954, 0.99 vs 0.994
    assert claims["adjust.val_most"].margin == pytest.approx(0.05) and claims["adjust.nodes"].margin == pytest.approx(1.0)
    assert mean_path_nodes(results) == (7.0, 6.0)


def test_a_kept_fraction_off_by_more_than_two_points_is_not_held() -> None:
    results = _results({"train": (90, 100), "val_seen": (80, 100), "val_unseen": (96, 100)})
    claims = {c.id: c for c in adjustment_claims(paper_counts(adjustment_counts(results), paper_facts()), results)}
    assert not claims["adjust.kept.val_seen"].held and not claims["adjust.kept.train"].held
    assert not claims["adjust.val_most"].held and claims["adjust.val_most"].margin == pytest.approx(-0.1)
    bench = benchmark_adjustment_claim(adjustment_counts(_results({"train": (9, 10), "val_unseen": (10, 10)})))
    assert bench.id == "adjust.bench" and bench.held and bench.margin == pytest.approx(19 / 20 - 0.9)
