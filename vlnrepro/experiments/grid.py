"""Where the agent grid stands: every trained run of every agent table, done / in training / interrupted / not started.

The agent tables share their runs (Table 4's rows are Table 5's, Table 6's no-sliding rows are Table A2's...), and a
profile's runs take hours each on 2 cores, so the grid is trained in parts. `grid_status` reads the run folders
(`spec.json`, `train_log.csv`, `result.json`, `best.pt`, `evaluations.json`) and says for each run which table rows
it feeds, how far its training is, what its epochs cost, and which splits are evaluated; `ready_rows` gives the rows
of one notebook that can be regenerated without training (its controls, and trained rows whose run has finished),
for the notebooks' `rows` parameter. Nothing here trains or evaluates.

A run whose train_log.csv has epochs but whose `last.pt` is not in the folder is "interrupted": the trainer writes
`last.pt` before the log at the end of every epoch, so its checkpoint was lost (checkpoints are not committed, and a
machine's go with it) and `train` starts it again from epoch 0.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Mapping, Sequence

import pandas as pd

from vlnrepro.experiments import comparison_tables as ct
from vlnrepro.experiments import r2r_tables as rt
from vlnrepro.experiments import table4 as t4
from vlnrepro.experiments.agent_tables import Row
from vlnrepro.io_utils import DataError, read_json

DONE, TRAINING, INTERRUPTED, NOT_STARTED = "done", "training", "interrupted", "not started"
STATES = (DONE, TRAINING, INTERRUPTED, NOT_STARTED)
UNFINISHED = (TRAINING, INTERRUPTED)  # states with training left
DATASETS = ("r2r", "rxr")  # first part of a run id (docs/experiments.md §5)


def table_rows() -> dict[str, tuple[Row, ...]]:
    """{notebook stem: its rows, controls included} of every agent table."""
    return {rt.TABLE1_NOTEBOOK: rt.TABLE1_ROWS + rt.TABLE1_CONTROLS,
            rt.TABLE2_NOTEBOOK: rt.TABLE2_ROWS + rt.TABLE2_CONTROLS,
            t4.NOTEBOOK: t4.ALL_ROWS,
            ct.TABLE5_NOTEBOOK: ct.TABLE5_ROWS,
            ct.TABLE6_NOTEBOOK: ct.TABLE6_ROWS + ct.TABLE6_CONTROLS,
            rt.TABLEA1_NOTEBOOK: rt.TABLEA1_ROWS,
            ct.TABLEA2_NOTEBOOK: ct.TABLEA2_ROWS + ct.TABLEA2_CONTROLS}


def table_label(stem: str) -> str:
    """The short name of an agent table notebook: '04' for 04_table4_..., 'A1' for tableA1_..."""
    head = stem.split("_", 1)[0]
    return head.removeprefix("table")


@dataclass(frozen=True)
class RunStatus:
    """One trained run of the grid, read from its folder."""

    run_id: str
    rows: tuple[str, ...]  # "<table label>:<row id>" of every table row it feeds ('04:9', 'A2:CMA:slide')
    state: str  # done | training | interrupted | not started
    epochs_done: int
    epochs: int  # planned (spec.json; the profile's when the run has no folder yet)
    seconds_per_epoch: float  # mean over its logged epochs (nan without one)
    fastest_epoch: float  # its quickest logged epoch, seconds (an epoch beside other jobs takes up to ~4x longer; nan without one)
    checkpoint: bool  # best.pt present (timing, trajectories and the walkthrough need it; not committed)
    evaluated: tuple[str, ...]  # splits in evaluations.json

    @property
    def hours_left(self) -> float:
        """Remaining training at the run's own mean epoch time (0 when done; every epoch when interrupted; nan when
        not started or unlogged)."""
        if self.state == DONE:
            return 0.0
        left = self.epochs if self.state == INTERRUPTED else self.epochs - self.epochs_done
        return left * self.seconds_per_epoch / 3600.0

    @property
    def hours_logged(self) -> float:
        """Training time its train_log.csv records, hours (0 without a logged epoch)."""
        return self.epochs_done * self.seconds_per_epoch / 3600.0 if self.epochs_done else 0.0

    @property
    def hours_at_fastest(self) -> float:
        """All its planned epochs at its quickest logged epoch, hours (a quiet machine's cost; nan without a log)."""
        return self.epochs * self.fastest_epoch / 3600.0


def _epoch_seconds(log: Path) -> list[float]:
    """The `seconds` column of a run's train_log.csv (empty when the file is absent)."""
    if not log.exists():
        return []
    with log.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    try:
        return [float(r["seconds"]) for r in rows]
    except (KeyError, TypeError, ValueError) as exc:
        raise DataError(log, "seconds", f"missing or not a number ({exc})") from exc


def _json_or_empty(path: Path) -> dict:
    """A run folder's JSON file, {} when it is not written (yet)."""
    return read_json(path) if path.exists() else {}


def run_status(runs_dir: Path, run_id: str, rows: Sequence[str], planned_epochs: int) -> RunStatus:
    """The status of one run folder (absent folder: not started; logged epochs without last.pt: interrupted)."""
    folder = Path(runs_dir) / run_id
    result, spec = _json_or_empty(folder / "result.json"), _json_or_empty(folder / "spec.json")
    seconds = _epoch_seconds(folder / "train_log.csv")
    done = bool(result.get("complete"))
    lost = bool(seconds) and not (folder / "last.pt").exists()
    state = DONE if done else INTERRUPTED if lost else TRAINING if (spec or seconds) else NOT_STARTED
    evaluations = _json_or_empty(folder / "evaluations.json")
    return RunStatus(run_id=run_id, rows=tuple(rows), state=state,
                     epochs_done=int(result.get("epochs_done", len(seconds))) if done else len(seconds),
                     epochs=int(spec.get("epochs", planned_epochs)),
                     seconds_per_epoch=sum(seconds) / len(seconds) if seconds else math.nan,
                     fastest_epoch=min(seconds) if seconds else math.nan,
                     checkpoint=(folder / "best.pt").exists(), evaluated=tuple(evaluations))


def grid_status(runs_dir: Path, planned_epochs: int, tables: Mapping[str, Sequence[Row]] | None = None,
                seed: int = 0) -> list[RunStatus]:
    """Every trained run of the tables (default: all agent tables), once each, in table order."""
    feeds: dict[str, list[str]] = {}
    for stem, rows in (table_rows() if tables is None else tables).items():
        for r in rows:
            if r.trained:
                feeds.setdefault(r.run_id(seed), []).append(f"{table_label(stem)}:{r.row}")
    return [run_status(runs_dir, run_id, rows, planned_epochs) for run_id, rows in feeds.items()]


def evaluated_splits(folder: Path) -> tuple[str, ...]:
    """Split names a run folder holds aggregate stats for (`stats_ckpt_<S>.json`, as `evaluate --run` writes them)."""
    return tuple(sorted(p.name[len("stats_ckpt_"):-len(".json")] for p in Path(folder).glob("stats_ckpt_*.json")))


def outside_grid(runs_dir: Path, planned_epochs: int, tables: Mapping[str, Sequence[Row]] | None = None,
                 seed: int = 0) -> list[RunStatus]:
    """Trained run folders of a dataset (`r2r-...`, `rxr-...`) under runs_dir that no table row names (another seed:
    `train --seed 1`), by name, each with its status and the splits it holds stats for (such runs are evaluated with
    `evaluate --run`, not by a table). The walkthrough's stand-ins (`walkthrough-...`) are not listed."""
    known = {r.run_id(seed) for rows in (table_rows() if tables is None else tables).values() for r in rows}
    folders = sorted(p for p in Path(runs_dir).glob("*") if p.is_dir() and p.name not in known
                     and p.name.split("-", 1)[0] in DATASETS and (p / "train_log.csv").exists())
    return [replace(run_status(runs_dir, p.name, ("outside the grid",), planned_epochs), evaluated=evaluated_splits(p))
            for p in folders]


def ready_rows(stem: str, runs_dir: Path, seed: int = 0) -> list[str]:
    """Row ids of a notebook that need no training: its controls, and trained rows whose run has finished."""
    tables = table_rows()
    if stem not in tables:
        raise ValueError(f"{stem!r} is not an agent table notebook (one of {', '.join(tables)})")
    return [r.row for r in tables[stem]
            if not r.trained or run_status(runs_dir, r.run_id(seed), (), 0).state == DONE]


def status_table(runs: Sequence[RunStatus]) -> pd.DataFrame:
    """The grid as a table, one row per run (index: run id); hours left is NaN for runs done or not started."""
    rows = [{"run": r.run_id, "rows": " ".join(r.rows), "state": r.state, "epochs_done": r.epochs_done, "epochs": r.epochs,
             "s_per_epoch": r.seconds_per_epoch, "fastest_epoch_s": r.fastest_epoch,
             "hours_left": r.hours_left if r.state in UNFINISHED else math.nan,
             "best_pt": r.checkpoint, "evaluated": " ".join(r.evaluated)} for r in runs]
    return pd.DataFrame(rows, columns=["run", "rows", "state", "epochs_done", "epochs", "s_per_epoch", "fastest_epoch_s",
                                       "hours_left", "best_pt", "evaluated"]).set_index("run")


def _markdown_lines(runs: Sequence[RunStatus]) -> list[str]:
    """One markdown table line per run, under its header."""
    def fmt(x: float, spec: str) -> str:
        return "" if math.isnan(x) else format(x, spec)

    lines = ["| run | rows | state | epochs | s / epoch (mean, fastest) | h left (at the mean) | best.pt | evaluated |",
             "|---|---|---|---|---|---|---|---|"]
    for r in runs:
        lines.append(f"| {r.run_id} | {', '.join(r.rows)} | {r.state} | {r.epochs_done} / {r.epochs} | "
                     f"{fmt(r.seconds_per_epoch, '.0f')}{'' if math.isnan(r.fastest_epoch) else ', ' + fmt(r.fastest_epoch, '.0f')} | "
                     f"{fmt(r.hours_left, '.1f') if r.state != DONE else ''} | "
                     f"{'yes' if r.checkpoint else 'no'} | {' '.join(r.evaluated)} |")
    return lines


def status_markdown(runs: Sequence[RunStatus], extra: Sequence[RunStatus] = ()) -> str:
    """The grid as a markdown table, with a count per state and the training hours left of the runs in training
    (interrupted runs: all their epochs, since they start again; runs with no logged epoch named as not counted), the
    training time the finished runs logged (what retraining them after a re-key costs); then the runs outside the grid
    (`outside_grid`), which the counts leave out."""
    lines = _markdown_lines(runs)
    counts = {s: sum(r.state == s for r in runs) for s in STATES}
    left = sum(r.hours_left for r in runs if r.state in UNFINISHED and not math.isnan(r.hours_left))
    unlogged = [r.run_id for r in runs if r.state in UNFINISHED and math.isnan(r.hours_left)]
    lines += ["", f"{len(runs)} runs: " + ", ".join(f"{n} {s}" for s, n in counts.items())
              + f"; about {left:.1f} h of training left in the runs in training or interrupted (at their own epoch times;"
              " an interrupted run has lost its last.pt and starts again from epoch 0)"
              + (f"; not counted, with no epoch logged yet: {', '.join(unlogged)}" if unlogged else "")]
    done = [r for r in runs if r.state == DONE]
    if done:
        lines += ["", f"Training logged by the {len(done)} runs done: {sum(r.hours_logged for r in done):.1f} h of epochs "
                  f"({sum(r.hours_at_fastest for r in done):.1f} h with every epoch at its run's fastest): what retraining "
                  "them costs after a change of their spec or code; a fresh clone reuses their committed results"]
    if extra:
        lines += ["", f"{len(extra)} runs outside the grid (no table row; e.g. other seeds, read by 06's seed check):", "",
                  *_markdown_lines(extra)]
    return "\n".join(lines)
