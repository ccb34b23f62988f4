"""Table 4 (graph vs predicted waypoints vs low-level) with its controls, claims and the exact-vs-lattice table.

Rows 1-5 CMA, 6-10 VLN-BERT (docs/experiments.md §6): trained on the graph, evaluated on the graph (#1/#6) and with
predicted waypoints (#2/#7); trained with the frozen predictor (#3/#8), with waypoint augmentation (#4/#9);
low-level (#5/#10). Controls: the oracle and the random agent of each evaluated action space and the
no-language variants of the `predictor-aug` agents. `rows` picks which rows a run regenerates (the others are
reported as not run); every run is trained once and shared with the other tables (AgentRunner).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import pandas as pd

from vlnrepro.config import load_profile
from vlnrepro.experiments.agent_tables import (ORACLE_SR, AgentRunner, ClaimSpec, Row, agent_table, auto_count, beats_spec, better,
                                                  better_part, claims_of_rows, contrast, oracle_spec, parts_spec, pick_rows,
                                                  row_metrics)
from vlnrepro.experiments.claims import bootstrap_claim
from vlnrepro.experiments.failures import endings_figures, endings_table
from vlnrepro.experiments.r2r_tables import controls
from vlnrepro.experiments.results import Claim

NOTEBOOK = "04_table4_graph_vs_predictor"
COLUMNS = ("TL", "NE", "nDTW", "SR", "SPL")
SPLITS = ("val_seen", "val_unseen")

PAPER_ROWS: tuple[Row, ...] = tuple(
    Row(str(base + i), agent, actions, eval_actions, label=label)
    for base, agent, label in ((1, "cma", "CMA"), (6, "vlnbert", "VLN-BERT"))
    for i, (actions, eval_actions) in enumerate((("graph", ""), ("graph", "predictor"), ("predictor", ""),
                                                  ("predictor-aug", ""), ("lowlevel", "")))
)
CONTROL_ROWS: tuple[Row, ...] = (
    *controls(("graph", "predictor", "lowlevel")),
    Row("no-language:cma", "cma", "predictor-aug", variant="no-language", group="control", label="CMA"),
    Row("no-language:vlnbert", "vlnbert", "predictor-aug", variant="no-language", group="control", label="VLN-BERT"),
)
ALL_ROWS = PAPER_ROWS + CONTROL_ROWS
RANDOM_OF_SPACE = {"graph": "random:graph", "predictor": "random:predictor", "predictor-aug": "random:predictor",
                   "lowlevel": "random:lowlevel"}


@dataclass
class Table4Result:
    """Everything the notebook shows."""

    table: pd.DataFrame
    claims: list[Claim]
    not_run: list[str]  # claims whose rows were not regenerated in this run
    evaluations: dict[tuple[str, str], dict[str, Any]]
    exact_vs_lattice: pd.DataFrame
    timings: dict[str, float] = field(default_factory=dict)
    rows: tuple[Row, ...] = ()
    endings: pd.DataFrame = field(default_factory=pd.DataFrame)  # how the val-unseen failures end (failures.endings_table)

    def figures(self) -> dict[str, float]:
        """figures.json entries: oracle SR with predicted waypoints, every row's val_unseen SR / SPL, and the endings'
        shares of its val-unseen failures (t4_unseen_fail_{cap,empty,chosen}_pct_<row>)."""
        out: dict[str, float] = {}
        unseen = {r.row: self.evaluations.get((r.row, "val_unseen"), {}) for r in self.rows}
        if unseen.get("oracle:predictor"):
            out["oracle_sr_val_unseen_predictor"] = row_metrics(unseen["oracle:predictor"], ["SR"])["SR"]
        for r, stats in unseen.items():
            if stats:
                m = row_metrics(stats, ["SR", "SPL"])
                out[f"val_unseen_sr_{r}"], out[f"val_unseen_spl_{r}"] = m["SR"], m["SPL"]
        return out | endings_figures(self.endings, "t4")


def select_rows(ids: Sequence[str] | None) -> tuple[Row, ...]:
    """The rows named by id (None / empty = all), in table order; ValueError for an unknown id."""
    return pick_rows(ALL_ROWS, ids, "Table 4")


def table4_claims(evals: Mapping[str, Mapping[str, Any]], seed: int = 0) -> tuple[list[Claim], list[str]]:
    """T4.* and S.* claims on val_unseen (evals: row id -> per-episode stats); claims with a missing row are listed."""
    have = {k for k, v in evals.items() if v}
    gain = lambda: bootstrap_claim("SPL (#9 - #10) - (#4 - #5) > 0",  # noqa: E731
                                   contrast(evals, {"9": 1.0, "10": -1.0, "4": -1.0, "5": 1.0}, "SPL", seed))
    pair = lambda w, l, m="SPL": better_part(evals, w, l, m, seed)  # noqa: E731
    specs: list[ClaimSpec] = [
        parts_spec("T4.graph", "graph beats low-level for both agents (SPL #1 > #5, #6 > #10)", [pair("1", "5"), pair("6", "10")]),
        parts_spec("T4.transfer", "a graph-trained agent loses with predicted waypoints (SPL #2 < #1, #7 < #6)",
                   [pair("1", "2"), pair("6", "7")]),
        parts_spec("T4.trainpred", "training with the predictor beats graph transfer (SPL #3 > #2, #8 > #7)",
                   [pair("3", "2"), pair("8", "7")]),
        parts_spec("T4.aug", "waypoint augmentation helps (SR and SPL #4 > #3, #9 > #8)",
                   [pair(w, l, m) for w, l in (("4", "3"), ("9", "8")) for m in ("SR", "SPL")]),
        parts_spec("T4.gap", "predicted waypoints close the gap (SPL #4 > #5, #9 > #10; VLN-BERT's gain > CMA's)",
                   [pair("4", "5"), pair("9", "10"), (("4", "5", "9", "10"), gain)]),
        ("T4.cma_aug_vs_graph", "CMA with augmented waypoints reaches CMA on the graph (SPL #4 >= #1 - 1)", ["1", "4"],
         lambda: [better(evals, "4", "1", "SPL", seed, offset=-1.0)]),
    ]
    specs += [beats_spec(f"S.language.{agent}", f"the trained {agent} beats its no-language variant (SR, predictor-aug)",
                         evals, trained, f"no-language:{agent}", seed) for agent, trained in (("cma", "4"), ("vlnbert", "9"))]
    specs += [beats_spec(f"S.random.{r.row}", f"row {r.row} beats the random agent of its action space (SR)",
                         evals, r.row, RANDOM_OF_SPACE[r.evaluated_actions], seed) for r in PAPER_ROWS + CONTROL_ROWS[-2:]]
    specs += [oracle_spec(f"S.oracle.{space}", f"oracle SR >= {ORACLE_SR:g}% with {space} actions", evals, f"oracle:{space}", seed)
              for space in ("graph", "predictor", "lowlevel")]
    return claims_of_rows(specs, have)


def exact_rows(rows: Sequence[Row]) -> list[Row]:
    """The rows of the exact-vs-lattice table: the first trained paper row of each kind of evaluation (graph nodes,
    predicted waypoints, low-level steps: the random control's space), in table order."""
    kinds: dict[str, Row] = {}
    for r in rows:
        if r.trained and r.group == "paper":
            kinds.setdefault(RANDOM_OF_SPACE[r.evaluated_actions], r)
    return list(kinds.values())


def exact_vs_lattice(runner: AgentRunner, rows: Sequence[Row], split: str, episodes: int) -> pd.DataFrame:
    """The same trained agents evaluated with exact and with lattice observations on the split's first episodes."""
    records = []
    for r in rows:
        exact = runner.evaluate(r, split, "exact", episodes)
        lattice_all = runner.evaluate(r, split, "lattice")
        lattice = {k: v for k, v in lattice_all.items() if k in exact}
        for name, stats in (("exact", exact), ("lattice", lattice)):
            records.append({"row": r.row, "agent": r.label or r.agent, "actions": r.evaluated_actions, "observations": name,
                            **row_metrics(stats, ["SR", "SPL", "nDTW"]), "episodes": len(stats)})
        d = {m: contrast({"e": exact, "l": lattice}, {"l": 1.0, "e": -1.0}, m) for m in ("SR", "SPL", "nDTW")}
        records.append({"row": r.row, "agent": r.label or r.agent, "actions": r.evaluated_actions,
                        "observations": "lattice - exact", **{m: iv.estimate for m, iv in d.items()},
                        "episodes": d["SR"].n_units, **{f"{m}_ci95": f"[{iv.lo:+.1f}, {iv.hi:+.1f}]" for m, iv in d.items()}})
    return pd.DataFrame.from_records(records)


def table4(profile: str, output_dir: str | Path, seed: int = 0, rows: Sequence[str] | None = None,
           exact_episodes: int = 0, progress: bool = True) -> Table4Result:
    """Train (once) and evaluate the chosen rows on val_seen + val_unseen; claims; exact-vs-lattice on exact_rows
    (exact_episodes val-unseen episodes; 0: one in 12 of the profile's, at least 2 — smoke 2, full 50; < 0: none)."""
    prof = load_profile(profile)
    exact_episodes = auto_count(prof, exact_episodes, 12, 2) if exact_episodes >= 0 else 0
    runner = AgentRunner(prof, output_dir, seed, progress)
    chosen = select_rows(rows)
    evals, _ = runner.regenerate(chosen, SPLITS)
    table = agent_table(chosen, evals, SPLITS, COLUMNS)
    claims, missing = table4_claims({r.row: evals.get((r.row, "val_unseen"), {}) for r in chosen}, seed)
    trained = exact_rows(chosen)
    evl = exact_vs_lattice(runner, trained, "val_unseen", exact_episodes) if trained and exact_episodes > 0 else pd.DataFrame()
    endings = endings_table(runner, chosen, evals, "val_unseen")
    return Table4Result(table, claims, missing, evals, evl, dict(runner.timings), chosen, endings)


def vs_paper(table: pd.DataFrame, paper: pd.DataFrame) -> pd.DataFrame:
    """Our paper rows beside the paper's (same row ids), metric by metric."""
    ours = table[table["group"] == "paper"].copy()
    ours["row"] = ours["row"].astype(int)
    cols = [f"{p}_{m}" for p in ("seen", "unseen") for m in COLUMNS]
    merged = ours[["row", "agent", "train_actions", "eval_actions"] + cols].merge(paper[["row"] + cols], on="row",
                                                                                   suffixes=("", "_paper"))
    return merged[["row", "agent", "train_actions", "eval_actions"] + [c for m in cols for c in (m, f"{m}_paper")]]
