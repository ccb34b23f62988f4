"""Tables 1, 2 and A1 (docs/experiments.md §6): the value of high-level actions, the fixed forward distance, and agents on
the raw MP3D-like vs the constructed graph. Rows are `agent_tables.Row`s; runs shared with Table 4 are trained once.

Time columns: seconds per episode of exact inference (render + encode + act, one episode at a time, one process) on
the first `time_episodes` val-unseen episodes, the same episodes for every row (paired for the Time claims).

Controls (not trained, not timed): the oracle and the random agent of every action space of Tables 1 and 2 that
Table 4 does not already hold (`graph` and `lowlevel` are its controls), for the sanity claims S.oracle.<space>
(oracle SR >= 95%) and S.random.t1:<row> / S.random.t2:<row> (the trained row beats the random agent of its space).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from time import perf_counter
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from vlnrepro.config import load_profile
from vlnrepro.experiments.agent_tables import (ORACLE_SR, AgentRunner, ClaimSpec, Row, agent_table, auto_count, beats_spec, better,
                                                  better_part, claims_of_rows, oracle_spec, parts_spec, pick_rows, row_metrics,
                                                  seconds_stats, within)
from vlnrepro.experiments.failures import endings_figures, endings_table
from vlnrepro.experiments.results import Claim

SPLITS = ("val_seen", "val_unseen")
NOT_TIMED = ("Time: not measured in this regeneration (time_episodes < 0), so the Time column is empty and the Time "
             "claims wait for a regeneration that times (time_episodes >= 0)")
TIME_PER = 30  # time_episodes=0: one val-unseen episode in 30 is timed (full 20; smoke 0: its 8 episodes time none,
# since uncached exact inference of its untrained stand-ins, walking to the action cap, cost ~9 min; time_episodes > 0 times them)
COLUMNS = ("NE", "nDTW", "SR", "SPL")

TABLE1_NOTEBOOK = "01_table1_high_level_actions"
TABLE1_ROWS = (Row("1", "cma", "graph", label="CMA"), Row("2", "cma", "graph-select", label="CMA"),
               Row("3", "cma", "graph-teleport", label="CMA"), Row("4", "cma", "lowlevel", label="CMA"))
TABLE1_FLAGS = {"1": (1, 1), "2": (1, 0), "3": (0, 1), "4": (0, 0)}  # (select, teleport) as in the paper's table

TABLE2_NOTEBOOK = "02_table2_fixed_forward_distance"
TABLE2_ROWS = (Row("1", "cma", "lowlevel", label="CMA"), Row("2", "cma", "fixed:1", label="CMA"),
               Row("3", "cma", "fixed:2", label="CMA"), Row("4", "cma", "fixed:3", label="CMA"),
               Row("5", "cma", "fixed-select:0.25", label="CMA"), Row("6", "cma", "fixed-select:1", label="CMA"),
               Row("7", "cma", "fixed-select:2", label="CMA"), Row("8", "cma", "fixed-select:3", label="CMA"))
TABLE2_FLAGS = {"1": (0, 0.25), "2": (0, 1.0), "3": (0, 2.0), "4": (0, 3.0), "5": (1, 0.25), "6": (1, 1.0), "7": (1, 2.0), "8": (1, 3.0)}


def controls(spaces: Sequence[str]) -> tuple[Row, ...]:
    """The oracle and the random agent of each action space (no training), rows `oracle:<space>` / `random:<space>`."""
    return tuple(Row(f"{agent}:{a}", agent, a, group="control", label=agent) for agent in ("oracle", "random") for a in spaces)


TABLE1_CONTROLS = controls(("graph-select", "graph-teleport"))  # graph / lowlevel: Table 4's controls
TABLE2_CONTROLS = controls(tuple(r.actions for r in TABLE2_ROWS if r.actions != "lowlevel"))

TABLEA1_NOTEBOOK = "tableA1_agents_mp3d_vs_habitat_graphs"
TABLEA1_ROWS = (Row("CMA:mp3d", "cma", "mp3d-graph", label="CMA"), Row("CMA:habitat", "cma", "graph", label="CMA"),
                Row("VLN-BERT:mp3d", "vlnbert", "mp3d-graph", label="VLN-BERT"),
                Row("VLN-BERT:habitat", "vlnbert", "graph", label="VLN-BERT"))
TABLEA1_COLUMNS = ("TL", "NE", "SR", "SPL")


@dataclass
class AgentTableResult:
    """What a table notebook shows: the table, claims, claims not run, evaluations, timings."""

    table: pd.DataFrame
    claims: list[Claim]
    not_run: list[str]
    evaluations: dict[tuple[str, str], dict[str, Any]]
    times: dict[str, dict[str, float]] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    endings: pd.DataFrame = field(default_factory=pd.DataFrame)  # how the val-unseen failures end (failures.endings_table)

    def figures(self, prefix: str) -> dict[str, float]:
        """figures.json entries: val_unseen SR / SPL (and seconds per episode) of every row, and the endings' shares of
        its val-unseen failures (<prefix>_unseen_fail_{cap,empty,chosen}_pct_<row>)."""
        out: dict[str, float] = {}
        for (row, split), stats in self.evaluations.items():
            if split == "val_unseen" and stats:
                m = row_metrics(stats, ["SR", "SPL"])
                out[f"{prefix}_unseen_sr_{row}"], out[f"{prefix}_unseen_spl_{row}"] = m["SR"], m["SPL"]
        for row, t in self.times.items():
            if t:
                out[f"{prefix}_time_s_{row}"] = float(np.mean(list(t.values())))
        return out | endings_figures(self.endings, prefix)


def _time_table(times: Mapping[str, Mapping[str, float]], rows: Sequence[Row], timed_runs: Mapping[str, str] | None = None
                ) -> dict[str, dict[str, Any]]:
    """{row: {"time_s_per_episode": mean, "time_episodes": n, "time_run": run id timed}} for every row (NaN / 0 / ""
    when not timed, e.g. controls), so the Time columns exist whichever rows were chosen."""
    runs = timed_runs or {}
    return {r.row: {"time_s_per_episode": float(np.mean(list(times[r.row].values()))) if times.get(r.row) else float("nan"),
                    "time_episodes": len(times.get(r.row, {})), "time_run": runs.get(r.row, "") if times.get(r.row) else ""}
            for r in rows}


def _timed_elsewhere(claims: Sequence[Claim], timed_runs: Mapping[str, str], rows: Sequence[Row], seed: int) -> list[Claim]:
    """The Time claims' details name the runs timed when those are not the rows' own (another seed of each row)."""
    own = {r.row: r.run_id(seed) for r in rows}
    other = {r: run for r, run in sorted(timed_runs.items()) if run != own.get(r)}
    if not other:
        return list(claims)
    note = "; timed on other runs of the same specs: " + ", ".join(f"#{r} {run}" for r, run in other.items())
    return [replace(c, detail=c.detail + note) if ".time" in c.id else c for c in claims]


def sanity_claims(evals: Mapping[str, Mapping[str, Any]], rows: Sequence[Row], prefix: str, seed: int = 0
                  ) -> tuple[list[Claim], list[str]]:
    """S.random.<prefix>:<row> for every trained row whose action space has a random control among `rows`, and
    S.oracle.<space> for every oracle control, on val_unseen (evals: row id -> per-episode stats)."""
    ids = {r.row for r in rows}
    specs = [beats_spec(f"S.random.{prefix}:{r.row}", f"row {r.row} ({r.evaluated_actions}) beats the random agent of its action space (SR)",
                        evals, r.row, f"random:{r.evaluated_actions}", seed)
             for r in rows if r.group == "paper" and f"random:{r.evaluated_actions}" in ids]
    specs += [oracle_spec(f"S.oracle.{r.actions}", f"oracle SR >= {ORACLE_SR:g}% with {r.actions} actions", evals, r.row, seed)
              for r in rows if r.agent == "oracle"]
    return claims_of_rows(specs, {k for k, v in evals.items() if v})


def _metric_and_time_claims(specs: Sequence[ClaimSpec], evals: Mapping[str, Mapping[str, Any]], time_specs: Sequence[ClaimSpec],
                            times: Mapping[str, Mapping[str, Any]]) -> tuple[list[Claim], list[str]]:
    """The claims of specs (rows with evaluations) and of time_specs (rows with timings), and those not run."""
    claims, missing = claims_of_rows(specs, {k for k, v in evals.items() if v})
    tc, tm = claims_of_rows(time_specs, {k for k, v in times.items() if v})
    return claims + tc, missing + tm


ROWS_1_4 = ["1", "2", "3", "4"]  # Table 1's paper rows, in the order a claim's missing rows are named


def table1claims_of_rows(evals: Mapping[str, Mapping[str, Any]], times: Mapping[str, Mapping[str, float]], seed: int = 0) -> tuple[list[Claim], list[str]]:
    """T1.select, T1.close, T1.time on val_unseen (times: per-episode exact seconds)."""
    t = {r: seconds_stats(v) for r, v in times.items()}
    specs: list[ClaimSpec] = [
        parts_spec("T1.select", "view selection helps (SR and SPL #1 > #3, #2 > #4)",
                   [better_part(evals, w, lo, m, seed) for w, lo in (("1", "3"), ("2", "4")) for m in ("SR", "SPL")], ROWS_1_4),
        ("T1.close", "knowing navigable directions gets close to the graph (|SR #2 - SR #1| within 5 points)", ["1", "2"],
         lambda: [within("5 - |SR #2 - SR #1|", evals, "1", "2", "SR", 5.0, seed)]),
    ]
    time = parts_spec("T1.time", "teleportation is faster (Time #1 < #2, #3 < #4)",
                      [better_part(t, lo, w, "Time", seed) for w, lo in (("1", "2"), ("3", "4"))], ROWS_1_4)
    return _metric_and_time_claims(specs, evals, [time], t)


def table2claims_of_rows(evals: Mapping[str, Mapping[str, Any]], times: Mapping[str, Mapping[str, float]], seed: int = 0) -> tuple[list[Claim], list[str]]:
    """T2.select and T2.time on val_unseen."""
    t = {r: seconds_stats(v) for r, v in times.items()}
    pairs = (("5", "1"), ("6", "2"), ("7", "3"), ("8", "4"))
    specs: list[ClaimSpec] = [parts_spec("T2.select", "view selection beats no selection at every distance (SR and SPL #5 > #1, #6 > #2, #7 > #3, #8 > #4)",
                                         [better_part(evals, w, lo, m, seed) for w, lo in pairs for m in ("SR", "SPL")],
                                         [r for p in pairs for r in p])]
    chain = (("1", "2"), ("2", "3"), ("3", "4"), ("5", "6"), ("6", "7"), ("7", "8"))
    time = parts_spec("T2.time", "longer forward steps are faster (Time decreases with D in both groups)",
                      [better_part(t, slow, fast, "Time", seed) for slow, fast in chain], [str(i) for i in range(1, 9)])
    return _metric_and_time_claims(specs, evals, [time], t)


def tableA1claims_of_rows(evals: Mapping[tuple[str, str], Mapping[str, Any]], seed: int = 0) -> tuple[list[Claim], list[str]]:
    """A1.mp3d: SR on the raw MP3D-like graph > on the constructed graph, seen and unseen, both agents."""
    parts_needed = [f"{a}:{g}" for a in ("CMA", "VLN-BERT") for g in ("mp3d", "habitat")]
    have = {r for (r, s), v in evals.items() if v and s == "val_unseen"} & {r for (r, s), v in evals.items() if v and s == "val_seen"}

    def parts() -> list[Claim]:
        out = []
        for split in SPLITS:
            per = {r: evals[(r, split)] for r in parts_needed}
            out += [replace(c, name=f"{c.name} ({split})")
                    for c in (better(per, f"{a}:mp3d", f"{a}:habitat", "SR", seed) for a in ("CMA", "VLN-BERT"))]
        return out

    return claims_of_rows([("A1.mp3d", "agents on the raw MP3D-like graph reach higher SR than on the constructed graph (seen and unseen)",
                     parts_needed, parts)], have)


def _run(profile: str, output_dir: str | Path, seed: int, rows: Sequence[Row], time_episodes: int, progress: bool,
         retime: bool = False, time_seed: int | None = None) -> tuple[AgentRunner, Any, Any, dict[str, str]]:
    """Train + evaluate rows (and time them when asked; retime: time every paper row again, in one interleaved pass;
    time_seed: time the runs of that seed instead of the rows' own): (runner, evals, times, {row: timed run id})."""
    prof = load_profile(profile)
    runner = AgentRunner(prof, output_dir, seed, progress)
    n = auto_count(prof, time_episodes, TIME_PER, 0) if time_episodes >= 0 else 0
    own = time_seed is None or int(time_seed) == int(seed)
    evals, times = runner.regenerate(rows, SPLITS, "val_unseen" if n > 0 and own else "", n, retime)
    timer = runner
    if n > 0 and not own:
        timer = AgentRunner(prof, output_dir, int(time_seed), progress)
        t0 = perf_counter()
        times = timer.time_rows([r for r in rows if r.group == "paper"], "val_unseen", n, retime)
        runner.timings["timing"] = perf_counter() - t0
        runner.untimed.update(timer.untimed)
    return runner, evals, times, {row.row: timer.run_dir(row).name for row in rows if row.row in times}


def _flag_columns(table: pd.DataFrame, flags: Mapping[str, tuple[Any, Any]], names: tuple[str, str], paper: Sequence[Row]
                  ) -> pd.DataFrame:
    """The paper's row descriptors (e.g. select / teleport) as columns after `row`; a control takes the descriptors
    of the paper row of its action space."""
    of_space = {r.actions: flags[r.row] for r in paper}
    per_row = [flags[r] if r in flags else of_space[a] for r, a in zip(table["row"], table["eval_actions"])]
    for i, name in enumerate(names):
        table.insert(1 + i, name, [f[i] for f in per_row])
    return table


@dataclass(frozen=True)
class FlaggedTable:
    """What tells Tables 1 and 2 apart: their rows and controls, the paper's row descriptors (two flag columns), their
    claims and the prefix of their S.random claims."""

    name: str
    rows: tuple[Row, ...]
    controls: tuple[Row, ...]
    flags: Mapping[str, tuple[Any, Any]]
    flag_names: tuple[str, str]
    claims: Callable[[Mapping[str, Mapping[str, Any]], Mapping[str, Mapping[str, float]], int], tuple[list[Claim], list[str]]]
    prefix: str


TABLE1 = FlaggedTable("Table 1", TABLE1_ROWS, TABLE1_CONTROLS, TABLE1_FLAGS, ("select", "teleport"), table1claims_of_rows, "t1")
TABLE2 = FlaggedTable("Table 2", TABLE2_ROWS, TABLE2_CONTROLS, TABLE2_FLAGS, ("select", "dist_m"), table2claims_of_rows, "t2")


def flagged_table(spec: FlaggedTable, profile: str, output_dir: str | Path, seed: int = 0, time_episodes: int = 0,
                  progress: bool = True, rows: Sequence[str] | None = None, retime: bool = False,
                  time_seed: int | None = None) -> AgentTableResult:
    """Train, evaluate and time the chosen rows of Table 1 or 2, and judge its claims (time_episodes 0: auto, < 0: no
    timing; rows: the row ids to regenerate, None = all; claims needing other rows are listed as not run; retime: time
    every chosen paper row again in one interleaved pass, for Times measured under the same load; time_seed: time the
    runs of that seed (the same specs, trained when missing) instead of the rows' own, e.g. when the rows' checkpoints
    are gone; the `time_run` column and the Time claims' details name the runs timed)."""
    chosen = pick_rows(spec.rows + spec.controls, rows, spec.name)
    runner, evals, times, timed_runs = _run(profile, output_dir, seed, chosen, time_episodes, progress, retime, time_seed)
    table = _flag_columns(agent_table(chosen, evals, SPLITS, COLUMNS, _time_table(times, chosen, timed_runs)), spec.flags,
                          spec.flag_names, spec.rows)
    unseen = {r.row: evals[(r.row, "val_unseen")] for r in chosen}
    claims, missing = spec.claims(unseen, times, seed)
    claims = _timed_elsewhere(claims, timed_runs, chosen, seed)
    sc, sm = sanity_claims(unseen, chosen, spec.prefix, seed)
    untimed = [f"Time of row {r}: {why}" for r, why in getattr(runner, "untimed", {}).items()]
    if time_episodes < 0:
        untimed.append(NOT_TIMED)
    endings = endings_table(runner, chosen, evals, "val_unseen")
    return AgentTableResult(table, claims + sc, missing + sm + untimed, evals, times, dict(runner.timings), endings)


def table1(profile: str, output_dir: str | Path, seed: int = 0, time_episodes: int = 0, progress: bool = True,
           rows: Sequence[str] | None = None, retime: bool = False, time_seed: int | None = None) -> AgentTableResult:
    """Table 1: CMA with graph / graph-select / graph-teleport / low-level actions, + controls (as flagged_table)."""
    return flagged_table(TABLE1, profile, output_dir, seed, time_episodes, progress, rows, retime, time_seed)


def table2(profile: str, output_dir: str | Path, seed: int = 0, time_episodes: int = 0, progress: bool = True,
           rows: Sequence[str] | None = None, retime: bool = False, time_seed: int | None = None) -> AgentTableResult:
    """Table 2: CMA with low-level / fixed:D / fixed-select:D actions, + controls (as flagged_table)."""
    return flagged_table(TABLE2, profile, output_dir, seed, time_episodes, progress, rows, retime, time_seed)


def tableA1(profile: str, output_dir: str | Path, seed: int = 0, progress: bool = True,
            rows: Sequence[str] | None = None) -> AgentTableResult:
    """Table A1: CMA and VLN-BERT trained and evaluated on the raw MP3D-like vs the constructed graph (rows: as table1;
    an agent without any chosen row is left out of the table)."""
    chosen = pick_rows(TABLEA1_ROWS, rows, "Table A1")
    runner, evals, _, _ = _run(profile, output_dir, seed, chosen, -1, progress)
    records = []
    for agent in ("CMA", "VLN-BERT"):
        if not any(r.label == agent for r in chosen):
            continue
        for split in SPLITS:
            rec: dict[str, Any] = {"agent": agent, "val": split.replace("val_", "")}
            for graph in ("mp3d", "habitat"):
                stats = evals.get((f"{agent}:{graph}", split), {})
                rec.update({f"{graph}_{c}": v for c, v in row_metrics(stats, TABLEA1_COLUMNS).items()})
                rec[f"{graph}_episodes"] = len(stats)
            records.append(rec)
    claims, missing = tableA1claims_of_rows(evals, seed)
    return AgentTableResult(pd.DataFrame.from_records(records), claims, missing, evals, {}, dict(runner.timings))


def vs_paper(table: pd.DataFrame, paper: pd.DataFrame, on: Sequence[str], metrics: Sequence[str]) -> pd.DataFrame:
    """Ours beside the paper's on the key columns, metric by metric (`<m>` and `<m>_paper`)."""
    ours = table.copy()
    for k in on:
        ours[k] = ours[k].astype(str)
    theirs = paper.copy()
    for k in on:
        theirs[k] = theirs[k].astype(str)
    merged = ours[list(on) + list(metrics)].merge(theirs[list(on) + list(metrics)], on=list(on), suffixes=("", "_paper"))
    return merged[list(on) + [c for m in metrics for c in (m, f"{m}_paper")]]


def plot_fixed_distance(axes: Sequence[Any], table: pd.DataFrame, paper_numbers: pd.DataFrame | None = None) -> None:
    """SR, SPL and Time against D for the two groups (no selection / view selection) of Table 2; with paper_numbers
    (the paper's Table 2: select, dist_m, unseen_SR, unseen_SPL, time_s_per_episode) its values as dashed lines. Our
    lines break at a distance whose row is not in the table (NaN), rather than joining the rows on either side."""
    ours = table[table["group"] == "paper"] if "group" in table else table
    for ax, col, label in zip(axes, ("unseen_SR", "unseen_SPL", "time_s_per_episode"), ("SR (%)", "SPL (%)", "s / episode")):
        for sel, name, color in ((0, "no selection (fixed:D)", "C0"), (1, "view selection (fixed-select:D)", "C1")):
            part = ours[ours["select"] == sel].set_index("dist_m")[col]
            grid = sorted(d for s, d in TABLE2_FLAGS.values() if s == sel) if len(part) else []
            ax.plot(grid, part.reindex(grid).to_numpy(float), "o-", color=color, label=f"ours: {name}")
            if paper_numbers is not None:
                theirs = paper_numbers[paper_numbers["select"] == sel].sort_values("dist_m")
                ax.plot(theirs["dist_m"], theirs[col], "x--", color=color, alpha=0.6, label=f"paper: {name}")
        ax.set_xlabel("forward distance D (m)")
        ax.set_ylabel(label)
    axes[0].legend(fontsize=7)
