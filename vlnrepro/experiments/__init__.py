"""Experiments: run cache, paper numbers, side-by-side comparison, claims, figures.json / claims.json."""

from vlnrepro.experiments.cache import RunCache, spec_hash
from vlnrepro.experiments.claims import all_of, at_most, evaluate, greater, less, pairwise, summary
from vlnrepro.experiments.paper import compare, paper_facts, paper_table, sync_paper_tables
from vlnrepro.experiments.paths import find_repo_root, resolve_notebook_paths
from vlnrepro.experiments.results import (
    NOT_RUN_FILE,
    PAPER_CLAIMS,
    Claim,
    claims_frame,
    claims_not_run,
    load_results,
    record_claims,
    record_figures,
    save_figure,
    table_links,
    to_markdown,
    verdict_counts,
    verdict_table,
    write_table,
)

__all__ = [
    "NOT_RUN_FILE", "PAPER_CLAIMS", "Claim", "RunCache", "all_of", "at_most", "claims_frame", "claims_not_run", "compare", "evaluate", "find_repo_root", "greater",
    "less", "load_results", "pairwise", "paper_facts", "paper_table", "record_claims", "record_figures",
    "resolve_notebook_paths", "save_figure", "spec_hash", "summary", "sync_paper_tables", "table_links",
    "to_markdown", "verdict_counts", "verdict_table", "write_table",
]
