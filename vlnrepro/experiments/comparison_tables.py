"""Tables 5, 6 and A2 (docs/experiments.md §6): our agents beside the low-level CMA ("VLN-CE") on R2R and RxR, and RxR
agents with and without sliding. Rows are `agent_tables.Row`s; Table 5 reuses Table 4's runs (rows 4, 9 and 5:
same `Row`s, same run ids, trained once), Table A2's no-sliding rows are Table 6's runs and its sliding rows are the
same agents on RxR with the `sliding` variant (`Row(..., dataset="rxr", variant="sliding")`, run id
`rxr-<agent>-predictor-aug-sliding-s<seed>`: the RxR-CE body with sliding on).

The paper's other methods (LAW, SASRA, Waypoint Models) are printed from its table, marked "paper only".

RxR runs train on the RxR benchmark's `train` split and select the model on its `val_seen`; Table 6 is judged on
`test`, Table A2 on `val_unseen` (data.benchmark_episodes.split_sizes). A profile whose RxR benchmark has no episodes
in a split a row needs is reported by `rxr_blockers`, and the pipelines list such rows (and the claims that need them)
as not run instead of failing.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd

from vlnrepro.config import Profile, load_profile
from vlnrepro.experiments.agent_tables import (ORACLE_SR, AgentRunner, Row, agent_table, beats_spec, better_part, claims_of_rows,
                                                  contrast, oracle_spec, parts_spec, pick_rows, row_metrics)
from vlnrepro.experiments.claims import bootstrap_claim
from vlnrepro.experiments.failures import endings_figures, endings_table, recorded_export
from vlnrepro.experiments.results import Claim
from vlnrepro.experiments.seeds import note_seed_check, seed_check
from vlnrepro.experiments.table4 import PAPER_ROWS as TABLE4_ROWS
from vlnrepro.experiments.table4 import RANDOM_OF_SPACE
from vlnrepro.io_utils import atomic_write_text

PAPER_ONLY = "paper only"

# ---------------------------------------------------------------------------------------------------- Table 5
TABLE5_NOTEBOOK = "05_table5_r2r_ce_comparison"
TABLE5_SPLITS = ("val_seen", "val_unseen", "test")
TABLE5_COLUMNS = ("TL", "NE", "nDTW", "OSR", "SR", "SPL")
_T4 = {r.row: r for r in TABLE4_ROWS}
TABLE5_ROWS: tuple[Row, ...] = (_T4["5"], _T4["4"], _T4["9"])  # the Table 4 runs themselves: low-level CMA, CMA / VLN-BERT predictor-aug
TABLE5_METHODS = {"5": "VLN-CE", "4": "Ours (CMA)", "9": "Ours (VLN-BERT)"}  # row id -> the paper's method name

# ---------------------------------------------------------------------------------------------------- Table 6
TABLE6_NOTEBOOK = "06_table6_rxr_ce_comparison"
TABLE6_SPLITS = ("val_unseen", "test")
TABLE6_COLUMNS = ("TL", "NE", "SR", "SPL", "nDTW", "SDTW")
TABLE6_ROWS: tuple[Row, ...] = (Row("vlnce", "cma", "lowlevel", dataset="rxr", label="CMA"),
                                Row("cma", "cma", "predictor-aug", dataset="rxr", label="CMA"),
                                Row("vlnbert", "vlnbert", "predictor-aug", dataset="rxr", label="VLN-BERT"))
TABLE6_METHODS = {"vlnce": "VLN-CE", "cma": "Ours (CMA)", "vlnbert": "Ours (VLN-BERT)"}
# beyond the paper: the RxR oracle (upper bound) and the random agent (floor) of each evaluated action space (no
# training), for the sanity claims S.oracle / S.random on RxR (docs/experiments.md §6)
TABLE6_SPACES = ("predictor", "lowlevel")
# and the instruction-blind variant of each trained predictor-aug row (S.language on RxR: the trained agent beats it)
TABLE6_LANGUAGE_OF: dict[str, Row] = {r.row: Row(f"no-language:{r.row}", r.agent, r.actions, variant="no-language", dataset="rxr",
                                                  group="control", label=r.label)
                                      for r in TABLE6_ROWS if r.actions == "predictor-aug"}  # trained row id -> its blind variant
TABLE6_LANGUAGE: tuple[Row, ...] = tuple(TABLE6_LANGUAGE_OF.values())
TABLE6_CONTROLS: tuple[Row, ...] = (
    *(Row(f"oracle:{a}", "oracle", a, dataset="rxr", group="control", label="oracle") for a in TABLE6_SPACES),
    *(Row(f"random:{a}", "random", a, dataset="rxr", group="control", label="random") for a in TABLE6_SPACES),
    *TABLE6_LANGUAGE)
INFERENCE_FILE = "inference_{split}_rxr.jsonl"  # VLN-CE's RxR leaderboard format, in the run folder
R2R_INFERENCE_FILE = "inference_{split}_r2r.json"  # VLN-CE's R2R leaderboard format, in the run folder (Table 5)

# ---------------------------------------------------------------------------------------------------- Table A2
TABLEA2_NOTEBOOK = "tableA2_rxr_sliding"
TABLEA2_COLUMNS = ("NE", "SR", "SPL", "nDTW")
TABLEA2_AGENTS = (("CMA", "cma"), ("VLN-BERT", "vlnbert"))
A2_MODES = (("noslide", ""), ("slide", "sliding"))  # (column prefix, Row variant): the RxR-CE body, then with sliding on
TABLEA2_ROWS: tuple[Row, ...] = tuple(Row(f"{label}:{mode}", agent, "predictor-aug", variant=variant, dataset="rxr", label=label)
                                      for label, agent in TABLEA2_AGENTS for mode, variant in A2_MODES)
# beyond the paper: the RxR oracle with predicted waypoints (no training; without sliding = Table 6's control)
TABLEA2_CONTROLS: tuple[Row, ...] = tuple(Row(f"oracle:{mode}", "oracle", "predictor", variant=variant, dataset="rxr",
                                              group="control", label="oracle")
                                          for mode, variant in A2_MODES)


@dataclass
class ComparisonResult:
    """What a comparison notebook shows: the table, claims, what was not run (and why), evaluations, files."""

    table: pd.DataFrame
    claims: list[Claim]
    not_run: list[str]
    evaluations: dict[tuple[str, str], dict[str, Any]]
    timings: dict[str, float] = field(default_factory=dict)
    files: dict[str, str] = field(default_factory=dict)  # row id -> inference file written
    endings: pd.DataFrame = field(default_factory=pd.DataFrame)  # how the val-unseen failures end (failures.endings_table)
    exports: dict[str, str] = field(default_factory=dict)  # row id -> predictor export its evaluation used (predictor_exports)
    seeds: pd.DataFrame = field(default_factory=pd.DataFrame)  # the sanity claims on every seed trained for both rows (seeds.seed_check)

    def figures(self, prefix: str, splits: Sequence[str]) -> dict[str, float]:
        """figures.json entries: SR / SPL of every evaluated row on the splits (e.g. t5_test_sr_4), and the endings'
        shares of the val-unseen failures (e.g. t6_unseen_fail_cap_pct_cma; failures.endings_figures)."""
        out: dict[str, float] = {}
        for (row, split), stats in self.evaluations.items():
            if split in splits and stats:
                m = row_metrics(stats, ["SR", "SPL"])
                tag = split.replace("val_", "")
                out[f"{prefix}_{tag}_sr_{row}"], out[f"{prefix}_{tag}_spl_{row}"] = m["SR"], m["SPL"]
        return out | endings_figures(self.endings, prefix)


# ---------------------------------------------------------------------------------------------------- helpers
def paper_only_rows(paper: pd.DataFrame, computed: Sequence[str], columns: Sequence[str]) -> pd.DataFrame:
    """The paper's methods we do not compute, as table lines (group "paper only"; its numbers, no episodes)."""
    part = paper[~paper["method"].isin(list(computed))]
    records = []
    for rec in part.to_dict("records"):
        line: dict[str, Any] = {"row": "", "method": rec["method"], "group": PAPER_ONLY}
        line.update({c: rec.get(c, np.nan) for c in columns})
        records.append(line)
    return pd.DataFrame.from_records(records, columns=["row", "method", "group", *columns])


def with_methods(table: pd.DataFrame, methods: Mapping[str, str]) -> pd.DataFrame:
    """Insert the paper's method name of each row after `row` (controls: their label and variant)."""
    out = table.copy()
    out.insert(1, "method", [methods.get(r, " ".join(filter(None, (a, v))) + " (control)")
                             for r, a, v in zip(out["row"], out["agent"], out["variant"])])
    return out


def add_paper_only(table: pd.DataFrame, paper: pd.DataFrame, methods: Mapping[str, str]) -> pd.DataFrame:
    """Our rows, then the paper-only methods with the paper's numbers in the same metric columns."""
    metric_cols = [c for c in table.columns if c in paper.columns and c != "method"]
    extra = paper_only_rows(paper, list(methods.values()), metric_cols)
    if extra.empty:
        return table
    return pd.concat([table, extra], ignore_index=True)


def vs_paper(table: pd.DataFrame, paper: pd.DataFrame) -> pd.DataFrame:
    """Our computed rows beside the paper's (matched on `method`), metric by metric (`<m>`, `<m>_paper`)."""
    ours = table[table["group"] != PAPER_ONLY]
    ours = ours[ours["method"].isin(paper["method"])]
    metrics = [c for c in paper.columns if c != "method" and c in ours.columns]
    merged = ours[["method", "row"] + metrics].merge(paper[["method"] + metrics], on="method", suffixes=("", "_paper"))
    return merged[["method", "row"] + [c for m in metrics for c in (m, f"{m}_paper")]]


def at_least(evals: Mapping[str, Mapping[str, Any]], winner: str, loser: str, metric: str, seed: int = 0) -> Claim:
    """'metric #winner >= #loser' by paired bootstrap: held when the interval of the difference is above zero (a tie is
    inconclusive: a bootstrap cannot show >= without a tolerance, and docs/experiments.md names none)."""
    iv = contrast(evals, {winner: 1.0, loser: -1.0}, metric, seed)
    return bootstrap_claim(f"{metric} #{winner} >= #{loser}", iv,
                           f"{iv.estimate:+.2f} [{iv.lo:+.2f}, {iv.hi:+.2f}] over {iv.n_units} episodes")


def _have(evals: Mapping[tuple[str, str], Mapping[str, Any]], split: str) -> dict[str, Mapping[str, Any]]:
    """{row: stats} of the rows evaluated (non-empty) on a split."""
    return {r: v for (r, s), v in evals.items() if s == split and v}


def predictor_exports(runner: AgentRunner, rows: Sequence[Row], split: str) -> dict[str, str]:
    """{row id: `predictor_weights` of its cached evaluation on split} for the rows evaluated on predicted waypoints
    (the export's weights digest that evaluations.json keeps as provenance; exports differ across machines)."""
    exports = {r.row: recorded_export(runner, r, split) for r in rows}
    return {row: digest for row, digest in exports.items() if digest}


def note_mixed_exports(claims: Sequence[Claim], exports: Mapping[str, str], pairs: Mapping[str, Sequence[tuple[str, str]]]
                       ) -> list[Claim]:
    """The claims, each whose compared rows (pairs: claim id -> (row, row) pairs) were evaluated with different
    predictor exports saying so in its detail: such a difference mixes the rows' factor with the export's weights and
    the machine that made them. Verdicts are left as computed."""
    out = []
    for c in claims:
        mixed = [f"{a} {exports[a]} vs {b} {exports[b]}" for a, b in pairs.get(c.id, ())
                 if a in exports and b in exports and exports[a] != exports[b]]
        out.append(replace(c, detail=f"{c.detail}; evaluated with different predictor exports ({'; '.join(mixed)}): the "
                                     "difference mixes the rows' factor with the export and the machine") if mixed else c)
    return out


A2_PAIRS = {"A2.slide": tuple((f"{label}:slide", f"{label}:noslide") for label, _ in TABLEA2_AGENTS)}
# S.language on RxR as winner / loser rows, for the seed check (runs trained with other seeds outside the grid)
T6_LANGUAGE_ROWS = {f"S.language.rxr:{r.row}": (r, TABLE6_LANGUAGE_OF[r.row]) for r in TABLE6_ROWS if r.row in TABLE6_LANGUAGE_OF}
# Table 6's val-unseen sanity claims that compare two rows on predicted waypoints (T6.sota's loser, the low-level CMA, has none)
T6_PAIRS = {**{f"S.language.rxr:{w}": ((w, b.row),) for w, b in TABLE6_LANGUAGE_OF.items()},
            **{f"S.random.rxr:{r.row}": ((r.row, RANDOM_OF_SPACE[r.evaluated_actions]),) for r in TABLE6_ROWS}}


# ---------------------------------------------------------------------------------------------------- claims
def table5_claims(test: Mapping[str, Mapping[str, Any]], seed: int = 0) -> tuple[list[Claim], list[str]]:
    """T5.sota and T5.bert on R2R test (test: row id -> per-episode stats)."""
    specs = [
        parts_spec("T5.sota", "on test, both our agents beat the low-level CMA (VLN-CE row) in SR and SPL (#4 > #5, #9 > #5)",
                   [better_part(test, w, "5", m, seed) for w in ("4", "9") for m in ("SR", "SPL")]),
        ("T5.bert", "on test, VLN-BERT >= CMA in SPL (#9 >= #4)", ["4", "9"], lambda: [at_least(test, "9", "4", "SPL", seed)]),
    ]
    return claims_of_rows(specs, {k for k, v in test.items() if v})


def table6_claims(test: Mapping[str, Mapping[str, Any]], seed: int = 0) -> tuple[list[Claim], list[str]]:
    """T6.sota on RxR test: CMA and VLN-BERT (predictor-aug) beat the low-level CMA in SR, SPL, nDTW, SDTW."""
    specs = [parts_spec("T6.sota", "RxR test: both our agents beat the low-level CMA in SR, SPL, nDTW and SDTW",
                        [better_part(test, w, "vlnce", m, seed) for w in ("cma", "vlnbert") for m in ("SR", "SPL", "nDTW", "SDTW")])]
    return claims_of_rows(specs, {k for k, v in test.items() if v})


def table6_sanity_claims(unseen: Mapping[str, Mapping[str, Any]], seed: int = 0) -> tuple[list[Claim], list[str]]:
    """S.random, S.oracle and S.language on RxR val_unseen (unseen: row id -> per-episode stats): every trained Table 6
    row beats the random agent of its evaluated action space in SR, the RxR oracle reaches SR >= 95% in each space, and
    each trained predictor-aug row beats its no-language variant in SR."""
    specs = [beats_spec(f"S.random.rxr:{r.row}", f"RxR row {r.row} beats the random agent of its action space (SR, val_unseen)",
                        unseen, r.row, RANDOM_OF_SPACE[r.evaluated_actions], seed) for r in TABLE6_ROWS]
    specs += [oracle_spec(f"S.oracle.rxr:{a}", f"RxR oracle SR >= {ORACLE_SR:g}% with {a} actions (val_unseen)", unseen, f"oracle:{a}", seed)
              for a in TABLE6_SPACES]
    specs += [beats_spec(f"S.language.rxr:{w}", f"the trained RxR {b.agent} beats its no-language variant (SR, predictor-aug, val_unseen)",
                         unseen, w, b.row, seed) for w, b in TABLE6_LANGUAGE_OF.items()]
    return claims_of_rows(specs, {k for k, v in unseen.items() if v})


def tableA2_claims(unseen: Mapping[str, Mapping[str, Any]], seed: int = 0) -> tuple[list[Claim], list[str]]:
    """A2.slide on RxR val_unseen: SR and SPL with sliding > without, both agents."""
    specs = [parts_spec("A2.slide", "sliding helps RxR agents: SR and SPL with sliding > without, both agents",
                        [better_part(unseen, f"{a}:slide", f"{a}:noslide", m, seed) for a, _ in TABLEA2_AGENTS for m in ("SR", "SPL")])]
    return claims_of_rows(specs, {k for k, v in unseen.items() if v})


# ---------------------------------------------------------------------------------------------------- RxR feasibility
def rxr_splits(profile: Profile) -> tuple[str, ...]:
    """The splits the RxR benchmark of a profile builds (non-empty ones)."""
    from vlnrepro.data.benchmark_episodes import split_sizes

    return tuple(s for s, n in split_sizes(profile, "rxr").items() if n > 0)


def rxr_blockers(profile: Profile, rows: Sequence[Row], splits: Sequence[str]) -> dict[str, str]:
    """{row id: why it cannot be computed on this profile} for RxR rows (empty when all can): a trained row needs RxR
    `train` and `val_seen` episodes (training, model selection), every row at least one of the table's splits."""
    have = set(rxr_splits(profile))
    out: dict[str, str] = {}
    for r in rows:
        need = [s for s in ("train", "val_seen") if s not in have] if r.trained else []
        if need:
            out[r.row] = f"the {profile.name} RxR benchmark has no {' / '.join(need)} episodes (training needs them)"
        elif not set(splits) & have:
            out[r.row] = f"the {profile.name} RxR benchmark has no episodes in {' / '.join(splits)}"
    return out


def missing_splits(profile: Profile, splits: Sequence[str]) -> list[str]:
    """The table splits the profile's RxR benchmark does not build."""
    have = set(rxr_splits(profile))
    return [s for s in splits if s not in have]


# ---------------------------------------------------------------------------------------------------- inference file
def write_rxr_inference(runner: AgentRunner, row: Row, split: str) -> Path:
    """The row's evaluation trajectories of a split in VLN-CE's RxR leaderboard format: <run folder>/inference_<split>_rxr.jsonl."""
    return write_inference(runner, row, split, "rxr")


def write_inference(runner: AgentRunner, row: Row, split: str, fmt: str) -> Path:
    """The row's evaluation trajectories of a split (its predictions file) in one of VLN-CE's leaderboard formats
    (result_files.leaderboard_text, as `python -m vlnrepro inference --format FMT` writes it), written atomically as
    <run folder>/inference_<split>_rxr.jsonl (rxr) or inference_<split>_r2r.json (r2r)."""
    from vlnrepro.training import result_files

    out = runner.run_dir(row)
    predictions = result_files.read_predictions(out, row.split_name(split))
    ids = None
    if fmt == "rxr":
        tasks = runner.world(row.dataset, None, row.sliding).tasks(split)
        ids = {str(t.episode.episode_id): t.episode.instruction_extra.get("instruction_id", t.episode.episode_id) for t in tasks}
    name = (INFERENCE_FILE if fmt == "rxr" else R2R_INFERENCE_FILE).format(split=split)
    return atomic_write_text(out / name, result_files.leaderboard_text(predictions, fmt, ids))


# ---------------------------------------------------------------------------------------------------- pipelines
def _evaluate(runner: AgentRunner, rows: Sequence[Row], splits: Sequence[str], extras: bool = False) -> dict[tuple[str, str], dict[str, Any]]:
    """Train (once) and evaluate rows on the splits."""
    import time

    evals: dict[tuple[str, str], dict[str, Any]] = {}
    for r in rows:
        t0 = time.perf_counter()
        runner.train(r)
        for split in splits:
            evals[(r.row, split)] = runner.evaluate(r, split, extras=extras)
        runner.timings[f"row {r.row}"] = time.perf_counter() - t0
    return evals


def table5(profile: str, output_dir: str | Path, seed: int = 0, progress: bool = True,
           rows: Sequence[str] | None = None) -> ComparisonResult:
    """Table 5: low-level CMA (VLN-CE), CMA and VLN-BERT predictor-aug (Table 4's runs) on R2R val_seen / val_unseen /
    test; the paper's other methods as paper-only lines; T5.* claims on test; the test trajectories of the rows in
    VLN-CE's R2R leaderboard format in their run folders. rows: Table 4 row ids ("5", "4", "9") to regenerate
    (None = all); claims whose rows are missing are listed in not_run."""
    from vlnrepro.experiments.paper import paper_table

    picked = pick_rows(TABLE5_ROWS, rows, "Table 5")
    runner = AgentRunner(load_profile(profile), output_dir, seed, progress)
    evals = _evaluate(runner, picked, TABLE5_SPLITS)
    files = {r.row: str(write_inference(runner, r, "test", "r2r")) for r in picked if evals.get((r.row, "test"))}
    table = with_methods(agent_table(picked, evals, TABLE5_SPLITS, TABLE5_COLUMNS), TABLE5_METHODS)
    table = add_paper_only(table, paper_table("table5"), TABLE5_METHODS)
    claims, missing = table5_claims(_have(evals, "test"), seed)
    return ComparisonResult(table, claims, missing, evals, dict(runner.timings), files)


def table6(profile: str, output_dir: str | Path, seed: int = 0, controls: bool = True, progress: bool = True,
           rows: Sequence[str] | None = None) -> ComparisonResult:
    """Table 6: low-level CMA (VLN-CE), CMA and VLN-BERT predictor-aug trained on the RxR benchmark, on RxR val_unseen and
    test (+ the RxR oracle and random agents and the no-language CMA / VLN-BERT as controls); T6.sota on test, S.random /
    S.oracle / S.language on RxR val_unseen; the test trajectories of trained paper rows in the RxR leaderboard
    format in their run folders. Rows the profile's RxR benchmark cannot feed are listed in not_run with the reason.
    rows: row ids to regenerate (None = all, controls included when `controls`)."""
    from vlnrepro.experiments.paper import paper_table

    prof = load_profile(profile)
    runner = AgentRunner(prof, output_dir, seed, progress)
    rows = pick_rows(TABLE6_ROWS + (TABLE6_CONTROLS if controls else ()), rows, "Table 6")
    blocked = rxr_blockers(prof, rows, TABLE6_SPLITS)
    splits = [s for s in TABLE6_SPLITS if s not in missing_splits(prof, TABLE6_SPLITS)]
    evals = _evaluate(runner, [r for r in rows if r.row not in blocked], splits)
    files = {r.row: str(write_rxr_inference(runner, r, "test")) for r in rows
             if r.group != "control" and r.row not in blocked and r.trained and evals.get((r.row, "test"))}
    table = with_methods(agent_table(rows, evals, TABLE6_SPLITS, TABLE6_COLUMNS), TABLE6_METHODS)
    table = add_paper_only(table, paper_table("table6"), TABLE6_METHODS)
    claims, missing = table6_claims(_have(evals, "test"), seed)
    exports = predictor_exports(runner, [r for r in rows if r.row not in blocked], "val_unseen")
    seeds = pd.DataFrame()
    if controls:
        sanity, sanity_missing = table6_sanity_claims(_have(evals, "val_unseen"), seed)
        seeds = seed_check(runner.runs_dir, T6_LANGUAGE_ROWS, "val_unseen", "SR", seed)
        sanity = note_seed_check(note_mixed_exports(sanity, exports, T6_PAIRS), seeds)
        claims, missing = claims + sanity, missing + sanity_missing
    notes = [f"row {r}: {why}" for r, why in blocked.items()]
    notes += [f"split {s}: the {prof.name} RxR benchmark does not build it" for s in missing_splits(prof, TABLE6_SPLITS)]
    endings = endings_table(runner, rows, evals, "val_unseen")
    return ComparisonResult(table, claims, missing + notes, evals, dict(runner.timings), files, endings, exports, seeds)


def escape_stats(stats: Mapping[str, Mapping[str, Any]]) -> dict[str, float]:
    """How often the deadlock escape fired: mean escapes per episode and % of episodes with at least one (NaN when the
    per-episode stats do not carry `escapes`)."""
    vals = np.array([float(s["escapes"]) for s in stats.values() if s.get("escapes") is not None], float)
    if not len(vals):
        return {"escapes": float("nan"), "escaped_pct": float("nan")}
    return {"escapes": float(vals.mean()), "escaped_pct": float(100.0 * (vals > 0).mean())}


def tableA2_table(evals: Mapping[tuple[str, str], Mapping[str, Any]], split: str = "val_unseen", controls: bool = True) -> pd.DataFrame:
    """One line per agent (+ the oracle control): noslide_<m>, slide_<m> (NE / SR / SPL / nDTW, escapes, escaped_pct)
    and <mode>_episodes."""
    records = []
    lines = [(label, "paper") for label, _ in TABLEA2_AGENTS] + ([("oracle", "control")] if controls else [])
    for label, group in lines:
        rec: dict[str, Any] = {"agent": label, "group": group}
        for mode, _ in A2_MODES:
            stats = evals.get((f"{label}:{mode}", split), {})
            rec.update({f"{mode}_{c}": v for c, v in row_metrics(stats, TABLEA2_COLUMNS).items()})
            rec.update({f"{mode}_{k}": v for k, v in escape_stats(stats).items()})
            rec[f"{mode}_episodes"] = len(stats)
        records.append(rec)
    return pd.DataFrame.from_records(records)


def tableA2(profile: str, output_dir: str | Path, seed: int = 0, controls: bool = True, progress: bool = True,
            rows: Sequence[str] | None = None) -> ComparisonResult:
    """Table A2: CMA and VLN-BERT (predictor-aug) on RxR val_unseen without sliding (Table 6's runs) and with sliding
    (the `sliding` variant runs; + the RxR oracle with predicted waypoints, both ways, as a control); how often the
    deadlock escape fired; A2.slide. Rows the profile's RxR benchmark cannot feed are listed in not_run with the reason.
    rows: row ids to regenerate (None = all, controls included when `controls`)."""
    prof = load_profile(profile)
    runner = AgentRunner(prof, output_dir, seed, progress)
    rows = pick_rows(TABLEA2_ROWS + (TABLEA2_CONTROLS if controls else ()), rows, "Table A2")
    blocked = rxr_blockers(prof, rows, ("val_unseen",))
    evals = _evaluate(runner, [r for r in rows if r.row not in blocked], ("val_unseen",), extras=True)
    claims, missing = tableA2_claims(_have(evals, "val_unseen"), seed)
    exports = predictor_exports(runner, [r for r in rows if r.row not in blocked], "val_unseen")
    claims = note_mixed_exports(claims, exports, A2_PAIRS)
    notes = [f"row {r}: {why}" for r, why in blocked.items()]
    return ComparisonResult(tableA2_table(evals, "val_unseen", controls), claims, missing + notes, evals, dict(runner.timings),
                            endings=endings_table(runner, rows, evals, "val_unseen"), exports=exports)


def tableA2_vs_paper(table: pd.DataFrame, paper: pd.DataFrame) -> pd.DataFrame:
    """Our Table A2 beside the paper's, per agent (the paper's agents only)."""
    metrics = [c for c in paper.columns if c != "agent" and c in table.columns]
    merged = table[table["group"] != "control"][["agent"] + metrics].merge(paper[["agent"] + metrics], on="agent", suffixes=("", "_paper"))
    return merged[["agent"] + [c for m in metrics for c in (m, f"{m}_paper")]]
