"""Notebook F_trajectories_and_waypoints (paper App. D, Figs. traj_vis_0 / traj_vis_1) on the benchmark.

One SUCCESS and one FAILURE val_unseen episode of the agent trained with augmented predicted waypoints (Table 4
row 4 for the CMA, row 9 for VLN-BERT: the notebook's `agent` parameter), each followed by that agent's three Table 4
runs on the same episode: graph (row 1 / 6), predicted waypoints (row 4 / 9) and low-level actions (row 5 / 10). The agents are the trained runs Table 4 uses (AgentRunner: a
run folder is the cache, nothing is retrained while it matches the code; the per-episode stats come from its
cached val_unseen evaluation). No checkpoint is needed (checkpoints are not committed): each chosen episode is
replayed with `walkthrough.record_episode` following the path the run's evaluation wrote to its committed
predictions file, the engine's own rollout choosing at every decision the candidate whose execution reproduces the
path's next entries (`walkthrough.follow_choice`), and keeping what the decision saw (the predictor's waypoints,
open or blocked, and the choice). So the trajectory is the evaluated one (`path` column of the episode table) and
its stats equal Table 4's (`table4` column). Where the evaluation recorded another predictor export than this
machine's (exports made on different machines differ) a waypoint decision may have no candidate that reproduces
the path: it is walked along the path (`walkthrough.walk_segment`), its waypoints are this export's at that pose,
and the table counts such decisions (`pinned`).

Figures: a grid with a row per episode and a column per agent (top-down house map, reference path, trajectory,
for waypoint agents the predicted waypoints of every decision), and the panorama of one decision of the predictor
agent with its waypoints (RGB-D strips, the heatmap with its NMS peaks, the waypoints on the map).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from vlnrepro.agents.types import SELECT
from vlnrepro.experiments import walkthrough as wk
from vlnrepro.experiments.agent_tables import AgentRunner, Row, row_metrics
from vlnrepro.experiments.table4 import PAPER_ROWS

NOTEBOOK = "F_trajectories_and_waypoints"
SPLIT = "val_unseen"
PREDICTOR_ROW, GRAPH_ROW, LOWLEVEL_ROW = "4", "1", "5"  # the CMA's (the default agent)
AGENT_ROWS = (GRAPH_ROW, PREDICTOR_ROW, LOWLEVEL_ROW)  # the figure's columns, left to right
FAMILIES = {"cma": AGENT_ROWS, "vlnbert": ("6", "9", "10")}  # agent -> its (graph, predictor, low-level) Table 4 rows
_KINDS = ("graph", "predicted waypoints", "low-level")
AGENT_LABELS = {row: f"{'CMA' if agent == 'cma' else 'VLN-BERT'} {kind} (#{row})"
                for agent, rows in FAMILIES.items() for row, kind in zip(rows, _KINDS)}
SUCCESS, FAILURE = "success", "failure"
TABLE_METRICS = ("SR", "SPL", "nDTW", "NE", "TL")
STAT_KEYS = ("success", "spl", "ndtw", "distance_to_goal", "path_length", "oracle_success", "collisions")


def family(agent: str = "cma") -> tuple[str, str, str]:
    """The (graph, predictor, low-level) Table 4 row ids of an agent ("cma": 1 / 4 / 5, "vlnbert": 6 / 9 / 10)."""
    if agent not in FAMILIES:
        raise ValueError(f"{NOTEBOOK} parameter agent: unknown agent {agent!r}; known: {list(FAMILIES)}")
    return FAMILIES[agent]  # type: ignore[return-value]


def predictor_row(agent: str = "cma") -> str:
    """The row whose agent (predicted waypoints, augmented) chooses the episodes: 4 for the CMA, 9 for VLN-BERT."""
    return family(agent)[1]


def agent_rows(rows: Sequence[str] | None = None, agent: str = "cma") -> tuple[Row, ...]:
    """The agent's Table 4 rows graph / predictor-aug / low-level (CMA 1 / 4 / 5, VLN-BERT 6 / 9 / 10) in the figure's
    column order, or those of them named in `rows` (None / empty: all three); the predictor row is required, it
    chooses the episodes."""
    own = family(agent)
    wanted = [str(r) for r in rows] if rows else list(own)
    unknown = [r for r in wanted if r not in own]
    if unknown:
        raise ValueError(f"{NOTEBOOK} parameter rows: unknown row ids {unknown} for agent {agent!r}; known: {list(own)}")
    if predictor_row(agent) not in wanted:
        raise ValueError(f"{NOTEBOOK} parameter rows: row {predictor_row(agent)} (the predictor agent, which "
                         f"chooses the episodes) is required, got {wanted}")
    by_id = {r.row: r for r in PAPER_ROWS}
    return tuple(by_id[i] for i in own if i in wanted)


# ------------------------------------------------------------------------------------------------ choice
@dataclass(frozen=True)
class Pick:
    """A chosen episode: which case it shows, and whether the predictor agent really has that outcome on it."""

    case: str  # SUCCESS | FAILURE
    episode_id: str
    exact: bool  # False: a stand-in (no episode of that outcome on the split)
    rule: str  # why this episode

    @property
    def title(self) -> str:
        """'success' / 'failure', or 'success (stand-in: ...)' when no episode has that outcome."""
        return self.case if self.exact else f"{self.case} (stand-in: {self.rule})"


def _order(eid: str) -> tuple[int, Any]:
    """Episode ids in numeric order when they are numbers (then as text)."""
    return (0, int(eid)) if str(eid).isdigit() else (1, str(eid))


def _value(stats: Mapping[str, Any], key: str, default: float = 0.0) -> float:
    """A per-episode stat as a float (missing / None / NaN -> default)."""
    v = stats.get(key)
    v = default if v is None else float(v)
    return default if math.isnan(v) else v


def choose_episodes(evals: Mapping[str, Mapping[str, Mapping[str, Any]]], paths: Mapping[str, Any] | None = None,
                    predictor: str = PREDICTOR_ROW, graph: str = GRAPH_ROW) -> tuple[Pick, Pick]:
    """(success, failure) episodes of the predictor agent among those every row of `evals` evaluated (row id ->
    {episode id: per-episode stats}); deterministic, from the cached stats only:

    - success: the predictor agent's success with the highest SPL, then highest nDTW, then lowest episode id.
      None on the split: a stand-in, the failure that ended closest to the goal (lowest NE, then highest nDTW, id).
    - failure: among the predictor agent's failures (on another reference path than the success when `paths`,
      episode id -> path id, leaves one): first those the graph agent succeeded on (the gap Table 4 measures),
      then the largest NE (the clearest failure), then the lowest id. None on the split: a stand-in, the other
      episode with the lowest SPL (then lowest nDTW, id).
    """
    shared = set.intersection(*(set(map(str, v)) for v in evals.values())) if evals else set()
    if not shared:
        raise ValueError("no episode is evaluated for every agent: nothing to choose from")
    ids = sorted(shared, key=_order)
    pred = {e: evals[predictor][e] for e in ids}
    won = {e: bool(_value(pred[e], "success")) for e in ids}
    winners = [e for e in ids if won[e]]
    if winners:
        s = min(winners, key=lambda e: (-_value(pred[e], "spl"), -_value(pred[e], "ndtw"), _order(e)))
        success = Pick(SUCCESS, s, True, "highest SPL among the predictor agent's successes")
    else:
        s = min(ids, key=lambda e: (_value(pred[e], "distance_to_goal", math.inf), -_value(pred[e], "ndtw"), _order(e)))
        success = Pick(SUCCESS, s, False, "no success on the split, the failure that ended closest to the goal")
    rest = [e for e in ids if e != s]
    if paths is not None:
        other_path = [e for e in rest if paths.get(e) is None or paths.get(e) != paths.get(s)]
        if any(not won[e] for e in other_path):
            rest = other_path
    losers = [e for e in rest if not won[e]]
    if losers:
        graph_won = evals.get(graph, {})
        f = min(losers, key=lambda e: (-_value(graph_won.get(e, {}), "success"), -_value(pred[e], "distance_to_goal", math.inf),
                                       _order(e)))
        return success, Pick(FAILURE, f, True, "a predictor failure the graph agent solved, else the largest NE")
    if not rest:
        raise ValueError("a single shared episode: no second one to show")
    f = min(rest, key=lambda e: (_value(pred[e], "spl"), _value(pred[e], "ndtw"), _order(e)))
    return success, Pick(FAILURE, f, False, "no failure on the split, the success with the lowest SPL")


# ------------------------------------------------------------------------------------------------ recording
@dataclass
class Case:
    """One chosen episode followed by each agent (row id -> EpisodeRecord, the figure's column order)."""

    pick: Pick
    task: Any  # EpisodeTask
    records: dict[str, wk.EpisodeRecord]
    table4: dict[str, Mapping[str, Any]] = field(default_factory=dict)  # row id -> the cached per-episode stats
    paths: dict[str, Sequence[Mapping[str, Any]]] = field(default_factory=dict)  # row id -> the evaluated path followed


@dataclass
class TrajectoriesResult:
    """Everything the notebook shows."""

    cases: list[Case]
    table: pd.DataFrame
    world: Any
    timings: dict[str, float] = field(default_factory=dict)
    not_run: tuple[str, ...] = ()  # the figure's agents (row ids) left out by the notebook's `rows` parameter
    agent: str = "cma"  # whose Table 4 rows are shown (the notebook's `agent` parameter)

    @property
    def predictor_row(self) -> str:
        """The shown agent's predictor row (its panorama is the notebook's second figure)."""
        return predictor_row(self.agent)

    def figures(self) -> dict[str, Any]:
        """figures.json entries: the chosen episodes, whether they are stand-ins, and each agent's SR / SPL / NE."""
        out: dict[str, Any] = {}
        for c in self.cases:
            out[f"{c.pick.case}_episode"] = c.pick.episode_id
            out[f"{c.pick.case}_scene"] = c.task.episode.scene_id
            out[f"{c.pick.case}_exact"] = c.pick.exact
            for row, r in c.records.items():
                m = episode_metrics(r)
                out.update({f"{c.pick.case}_{k}_{row}": m[k] for k in ("SR", "SPL", "NE")})
                out[f"{c.pick.case}_decisions_{row}"] = int(r.stats["decisions"])
        out["replays_equal_table4"] = bool(self.table["table4"].all()) if len(self.table) else False
        out["paths_equal_evaluation"] = bool(self.table["path"].all()) if len(self.table) else False
        out["decisions_pinned"] = int(self.table["pinned"].sum()) if len(self.table) else 0
        out["rows_not_run"] = list(self.not_run)
        out["agent"] = self.agent
        return out


def episode_metrics(record: wk.EpisodeRecord) -> dict[str, float]:
    """The record's SR / SPL / nDTW (points) and NE / TL (metres), as Table 4 reports them."""
    return row_metrics({"e": record.stats}, TABLE_METRICS)


def same_stats(record: Mapping[str, Any], cached: Mapping[str, Any]) -> bool:
    """Whether a replay's per-episode stats equal the cached evaluation's (the keys both hold)."""
    keys = [k for k in STAT_KEYS if k in record and k in cached]
    return bool(keys) and all(wk._same(record[k], cached[k]) for k in keys)


def record_cases(world: Any, picks: Sequence[Pick], agents: Mapping[str, tuple[Any, Any]], tasks: Sequence[Any],
                 predictor: Any = None, evals: Mapping[str, Mapping[str, Mapping[str, Any]]] | None = None,
                 seed: int = 0, paths: Mapping[str, Mapping[str, Sequence[Mapping[str, Any]]]] | None = None) -> list[Case]:
    """Replay each picked episode with each agent (row id -> (action space, policy or None)) via
    walkthrough.record_episode; a row in `paths` (row id -> {episode id: its evaluation's predictions-file
    trajectory}) follows its evaluated path instead of running a policy (walkthrough.follow_choice)."""
    by_id = {str(t.episode.episode_id): t for t in tasks}
    paths = paths or {}
    cases = []
    for p in picks:
        task = by_id[p.episode_id]
        records, followed = {}, {}
        for row, (space, policy) in agents.items():
            needs = getattr(space, "needs_predictor", False)
            if row in paths:
                if p.episode_id not in paths[row]:
                    raise KeyError(f"row {row}: its evaluation has no path of episode {p.episode_id}")
                followed[row] = paths[row][p.episode_id]
            records[row] = wk.record_episode(world, task, space, policy, predictor if needs else None,
                                             label=AGENT_LABELS.get(row, row), seed=seed, path=followed.get(row))
        cached = {row: dict((evals or {}).get(row, {}).get(p.episode_id, {})) for row in agents}
        cases.append(Case(p, task, records, cached, followed))
    return cases


def episode_table(cases: Sequence[Case]) -> pd.DataFrame:
    """One line per recorded (episode, agent): case, episode, house, row, agent, actions, the metrics, decisions,
    waypoints seen, whether the replay's stats equal Table 4's cached evaluation of the episode (`table4`), whether
    it is the evaluated path entry for entry (`path`: None when no path was followed) and how many of its decisions
    no candidate of this machine's export reproduces (`pinned`: walked along the path, walkthrough.walk_segment)."""
    lines = []
    for c in cases:
        for row, r in c.records.items():
            m = episode_metrics(r)
            cached = c.table4.get(row) or {}
            path = c.paths.get(row)
            lines.append({"case": c.pick.case, "exact": c.pick.exact, "episode": c.pick.episode_id,
                          "house": c.task.episode.scene_id, "row": row, "agent": r.label, "actions": r.space.name,
                          **m, "decisions": int(r.stats["decisions"]), "waypoints": n_waypoints(r),
                          "stopped": bool(r.trajectory[-1]["stop"]),
                          "table4": same_stats(r.stats, cached) if cached else False,
                          "path": None if path is None else wk.left_path_at(r, path) is None, "pinned": n_pinned(r)})
    return pd.DataFrame.from_records(lines)


def trajectories(profile: str, output_dir: str | Path, seed: int = 0, progress: bool = False,
                 runner: AgentRunner | None = None, rows: Sequence[str] | None = None, agent: str = "cma"
                 ) -> TrajectoriesResult:
    """Evaluate (cached) the agent's Table 4 rows (CMA 1 / 4 / 5, VLN-BERT 6 / 9 / 10, or those in `rows`, see
    agent_rows) on val_unseen, choose the episodes among those every shown agent evaluated, replay them with each."""
    from vlnrepro.agents.action_spaces import action_space, capped
    from vlnrepro.config import load_profile
    from vlnrepro.training.trainer import action_cap

    t0 = time.perf_counter()
    prof = load_profile(profile)
    runner = runner or AgentRunner(prof, output_dir, seed, progress)
    rows = agent_rows(rows, agent)
    not_run = tuple(i for i in family(agent) if i not in {r.row for r in rows})
    evals = {r.row: runner.evaluate(r, SPLIT) for r in rows}  # trains / evaluates only what Table 4 has not cached
    t1 = time.perf_counter()
    world = runner.world("r2r")
    tasks = world.tasks(SPLIT, "words")
    paths = {str(t.episode.episode_id): t.episode.trajectory_id for t in tasks}
    picks = choose_episodes(evals, paths, predictor_row(agent), family(agent)[0])
    agents = {r.row: (capped(action_space(r.evaluated_actions), action_cap(prof)), None) for r in rows}
    followed = {r.row: evaluated_paths(runner, r, [p.episode_id for p in picks]) for r in rows}
    needs = any(s.needs_predictor for s, _ in agents.values())
    cases = record_cases(world, picks, agents, tasks, world.predictor() if needs else None, evals, seed, followed)
    t2 = time.perf_counter()
    return TrajectoriesResult(cases, episode_table(cases), world,
                              {"evaluations (cached)": t1 - t0, "replays": t2 - t1, **dict(runner.timings)}, not_run, agent)


def evaluated_paths(runner: AgentRunner, row: Row, episodes: Sequence[str]) -> dict[str, list[dict[str, Any]]]:
    """{episode id: its path} in the row's val_unseen predictions file (the run folder's, committed with its
    stats); KeyError naming the file when an episode is missing."""
    from vlnrepro.training import result_files

    obs = runner.profile.training.observations
    name = row.split_name(SPLIT, obs, obs)
    predictions = result_files.read_predictions(runner.run_dir(row), name)
    missing = [e for e in episodes if e not in predictions]
    if missing:
        raise KeyError(f"{result_files.result_paths(runner.run_dir(row), name)['predictions']}: no path of episodes {missing}")
    return {e: predictions[e] for e in episodes}


# ------------------------------------------------------------------------------------------------ figures
def shows_waypoints(record: wk.EpisodeRecord) -> bool:
    """Whether the record's candidates are waypoints around the agent (select spaces without a graph)."""
    return record.space.kind == SELECT and not record.space.needs_graph


def n_pinned(record: wk.EpisodeRecord) -> int:
    """Decisions of a followed episode that no candidate reproduces (walked along the evaluated path)."""
    return sum(d.choice == wk.OFF_CANDIDATES for d in record.decisions)


def n_waypoints(record: wk.EpisodeRecord) -> int:
    """Waypoint candidates the agent was offered over the episode (0 for graph and low-level agents)."""
    return int(sum(len(d.ends) for d in record.decisions)) if shows_waypoints(record) else 0


def plot_waypoints(ax: Any, record: wk.EpisodeRecord, color: str = "black") -> None:
    """Every decision's predicted waypoints: open (green circle), blocked (red cross), the chosen one filled;
    the decision's pose numbered by its step."""
    for d in record.decisions:
        ends, ok = np.asarray(d.ends).reshape(-1, 3), np.asarray(d.open, bool)
        for e in ends:
            ax.plot([d.position[0], e[0]], [d.position[2], e[2]], "-", color="gray", lw=0.4, alpha=0.5, zorder=8)
        if ok.any():
            ax.scatter(ends[ok, 0], ends[ok, 2], s=22, facecolors="none", edgecolors="lime", linewidths=1.0, zorder=9)
        if (~ok).any():
            ax.scatter(ends[~ok, 0], ends[~ok, 2], s=22, marker="x", c="red", linewidths=1.0, zorder=9)
        if not d.is_stop and 0 <= d.choice < len(ends):
            ax.scatter([ends[d.choice, 0]], [ends[d.choice, 2]], s=40, c="lime" if ok[d.choice] else "red",
                       edgecolors="black", linewidths=0.8, zorder=10)
        ax.annotate(str(d.t), (d.position[0], d.position[2]), xytext=(2, 2), textcoords="offset points", fontsize=6,
                    color=color, zorder=11)


def _legend_handles() -> list[Any]:
    """Legend entries of the waypoint markers."""
    from matplotlib.lines import Line2D

    return [Line2D([], [], ls="none", marker="o", mfc="none", mec="lime", label="waypoint (open)"),
            Line2D([], [], ls="none", marker="x", color="red", label="waypoint (blocked)"),
            Line2D([], [], ls="none", marker="o", mfc="lime", mec="black", label="chosen waypoint")]


def panel_title(record: wk.EpisodeRecord) -> str:
    """'<agent>' over 'SR .. SPL .. nDTW .. NE .. m, N decisions'."""
    m = episode_metrics(record)
    return (f"{record.label}\nSR {m['SR']:.0f}  SPL {m['SPL']:.0f}  nDTW {m['nDTW']:.0f}  NE {m['NE']:.2f} m, "
            f"{record.stats['decisions']} decisions")


def trajectories_figure(world: Any, cases: Sequence[Case], panel: float = 4.6, not_run: Sequence[str] = ()) -> Any:
    """A row per case and a column per agent: the house from above (walkthrough.plot_house: reference path, start,
    goal with its 3 m circle, the agent's trajectory; the graph for graph agents) and, for waypoint agents, the
    predicted waypoints of every decision (numbered by step); the agents in `not_run` (row ids) get an empty panel
    that says so."""
    import matplotlib.pyplot as plt

    n_cols = max((len(c.records) for c in cases), default=1) + len(not_run)
    fig, axes = plt.subplots(len(cases), n_cols, figsize=(panel * n_cols, panel * len(cases) + 0.6), squeeze=False)
    for i, c in enumerate(cases):
        for j, (row, r) in enumerate(c.records.items()):
            ax = axes[i][j]
            wk.plot_house(ax, world, c.task, [r], graph=bool(r.space.needs_graph), legend=False, style_offset=j)
            if shows_waypoints(r):
                plot_waypoints(ax, r)
            ax.set_title(panel_title(r), fontsize=8)
            ax.tick_params(labelsize=6)
            if j == 0:
                ax.set_ylabel(f"{c.pick.title}\nepisode {c.pick.episode_id}, {c.task.episode.scene_id}\nz (m)", fontsize=8)
        for ax in axes[i][len(c.records):]:
            ax.set_axis_off()
        for ax, row in zip(axes[i][len(c.records):], not_run):
            ax.text(0.5, 0.5, f"{AGENT_LABELS.get(row, row)}:\nnot run (the notebook's rows parameter)", ha="center",
                    va="center", fontsize=9, transform=ax.transAxes)
    handles, labels = [], []
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    extra = _legend_handles()
    fig.legend(handles + extra, labels + [h.get_label() for h in extra], loc="lower center", ncol=5, fontsize=8,
               bbox_to_anchor=(0.5, 0.0))
    fig.suptitle(f"{SPLIT}: trajectories and predicted waypoints of the same episodes, per agent", fontsize=11)
    fig.tight_layout(rect=(0, 0.05, 1, 0.97))
    return fig


def panorama_decision(record: wk.EpisodeRecord) -> int:
    """The decision whose panorama is shown: the first where a predicted waypoint is blocked (the paper's
    'inaccessible waypoints'), else the one with the most waypoints (first on ties), 0 without decisions."""
    ds = [d for d in record.decisions if len(d.ends)]
    if not ds:
        return 0
    blocked = next((d.t for d in ds if not np.asarray(d.open, bool).all()), None)
    return blocked if blocked is not None else max(ds, key=lambda d: (len(d.ends), -d.t)).t


def panorama_figure(world: Any, record: wk.EpisodeRecord, t: int | None = None, res: int = 96,
                    render: Callable[..., Mapping[str, np.ndarray]] | None = None) -> Any:
    """One decision of a waypoint agent: the RGB-D panorama with its waypoints' directions (walkthrough.plot_panorama),
    the predictor's heatmap with its NMS peaks (plot_heatmap_polar) and the waypoints on the map."""
    import matplotlib.pyplot as plt

    t = panorama_decision(record) if t is None else t
    d = record.decisions[t]
    pano = (render or wk.render_panorama)(world, record.task.episode.scene_id, d.position, d.heading, res)
    fig = plt.figure(figsize=(14, 8.5))
    grid = fig.add_gridspec(3, 2, height_ratios=[0.7, 0.7, 2.2], hspace=0.45, wspace=0.25)
    wk.plot_panorama([fig.add_subplot(grid[0, :]), fig.add_subplot(grid[1, :])], pano, d, world.profile.env.max_depth)
    if d.heatmap is not None:
        wk.plot_heatmap_polar(fig.add_subplot(grid[2, 0], projection="polar"), d)
    else:
        fig.add_subplot(grid[2, 0]).set_axis_off()
    wk.plot_candidates_topdown(fig.add_subplot(grid[2, 1]), world, record, d)
    blocked = int((~np.asarray(d.open, bool)).sum())
    fig.suptitle(f"{record.label}, episode {record.task.episode.episode_id}, decision {d.t} of {len(record.decisions)}: "
                 f"{len(d.ends)} waypoints ({blocked} blocked), chose {wk.choice_label(d)}, oracle {wk.option_label(d, d.oracle)}",
                 fontsize=10)
    return fig
