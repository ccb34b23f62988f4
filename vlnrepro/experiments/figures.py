"""The agent tables' figures: our numbers beside the paper's, ours with their 95% intervals as error bars.

A table's lines (`FIGURES`: evaluation row, label, the paper's row and column prefix) are turned into two frames, ours
(`row_intervals`: mean over the row's episodes with its percentile bootstrap interval, vlnrepro.stats) and the paper's
(`paper_values`), which `comparison_figure` draws as horizontal bars, one panel per metric. Table 2 is also drawn
against its forward distance (`distance_figure`). The interval is over the episodes of the row (its uncertainty from
the episodes drawn), not over training seeds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd

from vlnrepro.experiments.agent_tables import METRICS, Row, seconds_stats
from vlnrepro.experiments.comparison_tables import TABLE5_METHODS, TABLE5_ROWS, TABLE6_METHODS, TABLE6_ROWS, TABLEA2_AGENTS
from vlnrepro.experiments.r2r_tables import TABLE1_FLAGS, TABLE1_ROWS, TABLE2_FLAGS, TABLE2_ROWS, TABLEA1_ROWS
from vlnrepro.experiments.table4 import PAPER_ROWS as TABLE4_ROWS
from vlnrepro.stats import N_RESAMPLES, bootstrap, mean

Evaluations = Mapping[tuple[str, str], Mapping[str, Mapping[str, Any]]]  # (row id, split) -> episode id -> stats
NOT_RUN = "not run"
OURS_COLOR, PAPER_COLOR = "C0", "0.6"


@dataclass(frozen=True)
class Line:
    """One line of a figure: our evaluation row, its label, the paper's row (column -> value) and the prefix of the
    paper's metric columns ('<prefix>_<metric>')."""

    row: str
    label: str
    paper: tuple[tuple[str, str], ...]
    prefix: str


@dataclass(frozen=True)
class FigureSpec:
    """A table's figure: title, the split our numbers are on, the metrics (one panel each) and the lines."""

    title: str
    split: str
    metrics: tuple[str, ...]
    lines: tuple[Line, ...]


def _numbered(rows: Sequence[Row], prefix: str, label: Any) -> tuple[Line, ...]:
    """Lines of rows matched to the paper's by row id."""
    return tuple(Line(r.row, label(r), (("row", r.row),), prefix) for r in rows)


def _t1_label(r: Row) -> str:
    """'#2 graph-select (select, walk)': the row's action space and the paper's two flags."""
    select, teleport = TABLE1_FLAGS[r.row]
    return f"#{r.row} {r.actions} ({'select' if select else 'no select'}, {'teleport' if teleport else 'walk'})"


def _t4_label(r: Row) -> str:
    """'#2 CMA graph -> predictor'."""
    return f"#{r.row} {r.label} {r.actions}" + (f" -> {r.eval_actions}" if r.eval_actions else "")


FIGURES: dict[str, FigureSpec] = {
    "table1": FigureSpec("Table 1, R2R val-unseen", "val_unseen", ("SR", "SPL"),
                         _numbered(TABLE1_ROWS, "unseen", _t1_label)),
    "table2": FigureSpec("Table 2, R2R val-unseen", "val_unseen", ("SR", "SPL"),
                         _numbered(TABLE2_ROWS, "unseen", lambda r: f"#{r.row} {r.actions}")),
    "table4": FigureSpec("Table 4, R2R val-unseen", "val_unseen", ("SR", "SPL"), _numbered(TABLE4_ROWS, "unseen", _t4_label)),
    "table5": FigureSpec("Table 5, R2R test", "test", ("SR", "SPL"),
                         tuple(Line(r.row, TABLE5_METHODS[r.row], (("method", TABLE5_METHODS[r.row]),), "test") for r in TABLE5_ROWS)),
    "table6": FigureSpec("Table 6, RxR test", "test", ("SR", "SPL", "nDTW"),
                         tuple(Line(r.row, TABLE6_METHODS[r.row], (("method", TABLE6_METHODS[r.row]),), "test") for r in TABLE6_ROWS)),
    "tableA1": FigureSpec("Table A1, R2R val-unseen", "val_unseen", ("SR", "SPL"),
                          tuple(Line(r.row, f"{r.label}, {'MP3D' if r.row.endswith(':mp3d') else 'constructed'} graph",
                                     (("agent", r.label), ("val", "unseen")), r.row.split(":")[1]) for r in TABLEA1_ROWS)),
    "tableA2": FigureSpec("Table A2, RxR val-unseen", "val_unseen", ("SR", "SPL"),
                          tuple(Line(f"{label}:{mode}", f"{label}, {'sliding' if mode == 'slide' else 'no sliding'}",
                                     (("agent", label),), mode) for label, _ in TABLEA2_AGENTS for mode in ("noslide", "slide"))),
}


def row_intervals(evaluations: Evaluations, rows: Sequence[str], split: str, metrics: Sequence[str], seed: int = 0,
                  n_resamples: int = N_RESAMPLES) -> pd.DataFrame:
    """Per row: episodes, and each metric's mean over the row's episodes of the split (points for rates, as the
    tables) with its percentile bootstrap 95% interval, <m>, <m>_lo, <m>_hi (NaN for a row without episodes)."""
    records = []
    for row in rows:
        stats = evaluations.get((row, split), {}) or {}
        rec: dict[str, Any] = {"row": row, "episodes": len(stats)}
        for m in metrics:
            key, scale = METRICS[m]
            vals = np.array([float(s[key]) * scale for s in stats.values() if s.get(key) is not None], float)
            vals = vals[np.isfinite(vals)]
            iv = bootstrap(mean(vals), len(vals), n_resamples, seed)
            rec |= {m: iv.estimate, f"{m}_lo": iv.lo, f"{m}_hi": iv.hi}
        records.append(rec)
    return pd.DataFrame.from_records(records, columns=["row", "episodes", *[f"{m}{s}" for m in metrics for s in ("", "_lo", "_hi")]])


def paper_values(spec: FigureSpec, paper: pd.DataFrame) -> pd.DataFrame:
    """The paper's number of each line and metric (NaN where its table has none): label, <m>."""
    records = []
    for line in spec.lines:
        match = np.ones(len(paper), bool)
        for col, value in line.paper:
            match &= paper[col].astype(str).to_numpy() == str(value)
        found = paper[match]
        rec: dict[str, Any] = {"label": line.label}
        for m in spec.metrics:
            col = f"{line.prefix}_{m}"
            rec[m] = float(pd.to_numeric(found[col], errors="coerce").iloc[0]) if len(found) and col in found else float("nan")
        records.append(rec)
    return pd.DataFrame.from_records(records, columns=["label", *spec.metrics])


def ours_values(spec: FigureSpec, evaluations: Evaluations, seed: int = 0, n_resamples: int = N_RESAMPLES) -> pd.DataFrame:
    """Our numbers of each line with their intervals (row_intervals), labelled: label, episodes, <m>, <m>_lo, <m>_hi."""
    ours = row_intervals(evaluations, [line.row for line in spec.lines], spec.split, spec.metrics, seed, n_resamples)
    return ours.drop(columns="row").assign(label=[line.label for line in spec.lines])[["label", *ours.columns[1:]]]


def comparison_figure(ours: pd.DataFrame, paper: pd.DataFrame, metrics: Sequence[str], title: str = "") -> Any:
    """Horizontal bars, one panel per metric and one line per label of `paper` (in its order, first on top): ours with
    its 95% interval as error bars and its value written beside (ours: label, <m>, <m>_lo, <m>_hi) beside the paper's
    (paper: label, <m>); a line without our number is marked 'not run'."""
    import matplotlib.pyplot as plt

    labels = list(paper["label"])
    mine = ours.set_index("label").reindex(labels)
    theirs = paper.set_index("label").reindex(labels)
    n, h = len(labels), 0.38
    fig, axes = plt.subplots(1, len(metrics), figsize=(3.6 * len(metrics) + 2.0, 0.55 * n + 1.4), sharey=True, squeeze=False)
    y = np.arange(n)
    for ax, m in zip(axes[0], metrics):
        est = mine[m].to_numpy(float)
        err = np.vstack([est - mine[f"{m}_lo"].to_numpy(float), mine[f"{m}_hi"].to_numpy(float) - est])
        ax.barh(y - h / 2, np.nan_to_num(est), h, xerr=np.where(np.isfinite(err), err, 0.0), color=OURS_COLOR,
                error_kw={"ecolor": "black", "capsize": 3, "elinewidth": 1}, label="ours (95% interval)")
        ax.barh(y + h / 2, theirs[m].to_numpy(float), h, color=PAPER_COLOR, hatch="//", edgecolor="white", label="paper")
        ends = np.where(np.isfinite(err[1]), est + err[1], est)
        for yi, value, end in zip(y, est, ends):  # our value at the end of its error bar (0 stays visible), or 'not run'
            ax.text(end + 0.5 if np.isfinite(value) else 0.5, yi - h / 2, f"{value:.1f}" if np.isfinite(value) else NOT_RUN,
                    va="center", ha="left", fontsize=7, color="0.2")
        top = np.nanmax(np.concatenate([ends, theirs[m].to_numpy(float), [1.0]]))
        ax.set_xlim(0, top * 1.15)  # room for the values written beside the bars
        ax.set_title(m)
        ax.set_xlabel(f"{m} (%)")
        ax.grid(axis="x", alpha=0.3)
        ax.set_axisbelow(True)
    axes[0, 0].set_yticks(y, labels)
    axes[0, 0].invert_yaxis()
    _head(fig, axes[0, 0], title)
    return fig


def _head(fig: Any, ax: Any, title: str, inches: float = 0.75) -> None:
    """Title and legend (of ax's handles) above the panels, in `inches` kept free at the top of the figure."""
    height = fig.get_figheight()
    fig.tight_layout(rect=(0, 0, 1, 1 - inches / height))
    if title:
        fig.suptitle(title, y=1 - 0.12 / height, va="top")
    handles, names = ax.get_legend_handles_labels()
    fig.legend(handles, names, loc="upper center", ncol=2, bbox_to_anchor=(0.5, 1 - 0.38 / height), frameon=False,
               fontsize=8)


def table_figure(name: str, evaluations: Evaluations, paper: pd.DataFrame, seed: int = 0, n_resamples: int = N_RESAMPLES) -> Any:
    """The figure of one of the agent tables (FIGURES key, e.g. 'table4'): comparison_figure of its lines."""
    spec = FIGURES[name]
    return comparison_figure(ours_values(spec, evaluations, seed, n_resamples), paper_values(spec, paper), spec.metrics, spec.title)


def distance_figure(evaluations: Evaluations, times: Mapping[str, Mapping[str, float]], paper: pd.DataFrame, seed: int = 0,
                    n_resamples: int = N_RESAMPLES) -> Any:
    """Table 2 against the forward distance D: val-unseen SR, SPL and seconds per episode of both groups (no view
    selection / view selection), ours with 95% error bars (a missing row breaks its line), the paper's dashed."""
    import matplotlib.pyplot as plt

    rows = [r.row for r in TABLE2_ROWS]
    ours = row_intervals(evaluations, rows, "val_unseen", ("SR", "SPL"), seed, n_resamples).set_index("row")
    timed = {(r, "time"): seconds_stats(t) for r, t in times.items()}
    ours = ours.join(row_intervals(timed, rows, "time", ("Time",), seed, n_resamples).set_index("row").drop(columns="episodes"))
    flags = pd.DataFrame([{"row": r, "select": s, "dist_m": d} for r, (s, d) in TABLE2_FLAGS.items()]).set_index("row")
    ours = ours.join(flags)
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    panels = (("SR", "unseen_SR", "SR (%)"), ("SPL", "unseen_SPL", "SPL (%)"), ("Time", "time_s_per_episode", "seconds per episode"))
    for ax, (m, paper_col, ylabel) in zip(axes, panels):
        for sel, name, color in ((0, "no selection (fixed:D)", "C0"), (1, "view selection (fixed-select:D)", "C1")):
            part = ours[ours["select"] == sel].sort_values("dist_m")
            est = part[m].to_numpy(float)
            err = np.vstack([est - part[f"{m}_lo"].to_numpy(float), part[f"{m}_hi"].to_numpy(float) - est])
            ax.errorbar(part["dist_m"], est, yerr=np.where(np.isfinite(err), err, 0.0), fmt="o-", color=color, capsize=3,
                        label=f"ours: {name}")
            theirs = paper[paper["select"] == sel].sort_values("dist_m")
            ax.plot(theirs["dist_m"], theirs[paper_col], "x--", color=color, alpha=0.6, label=f"paper: {name}")
        ax.set_xlabel("forward distance D (m)")
        ax.set_ylabel(ylabel)
        ax.set_xticks(sorted({d for _, d in TABLE2_FLAGS.values()}))
        ax.grid(alpha=0.3)
    _head(fig, axes[0], "Table 2 against the forward distance D, R2R val-unseen (ours with 95% intervals)", 0.95)
    return fig
