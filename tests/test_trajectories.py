"""Notebook F_trajectories_and_waypoints' logic (vlnrepro.experiments.trajectories): the success / failure choice
rule on per-episode stats, and on the tiny stand-in world that the replays equal the engine's evaluation and the
table and figures hold a line / panel per (episode, agent)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from vlnrepro.agents.action_spaces import action_space, capped
from vlnrepro.environment import R2R_AGENT, Env
from vlnrepro.experiments import trajectories as tr
from vlnrepro.training.trainer import evaluate_tasks

from test_walkthrough import TinyWorld, tiny_policy


def stats(success: float, spl: float = 0.0, ne: float = 5.0, ndtw: float = 0.5) -> dict[str, float]:
    return {"success": success, "spl": spl, "distance_to_goal": ne, "ndtw": ndtw}


def evals(pred: dict[str, dict], graph: dict[str, dict] | None = None) -> dict[str, dict[str, dict]]:
    ids = list(pred)
    return {"1": graph or {e: stats(0.0) for e in ids}, "4": pred, "5": {e: stats(0.0) for e in ids}}


def test_success_is_the_best_spl_and_failure_prefers_what_the_graph_agent_solved() -> None:
    pred = {"1": stats(1.0, 0.4), "2": stats(1.0, 0.9), "3": stats(0.0, ne=9.0), "4": stats(0.0, ne=4.0), "5": stats(0.0, ne=4.0)}
    graph = {e: stats(1.0 if e in ("4", "5") else 0.0) for e in pred}
    s, f = tr.choose_episodes(evals(pred, graph))
    assert (s.case, s.episode_id, s.exact) == ("success", "2", True)
    assert (f.case, f.episode_id, f.exact) == ("failure", "4", True)  # graph solved 4 and 5: same NE, lowest id
    s, f = tr.choose_episodes(evals(pred))  # the graph agent solved none: the largest NE
    assert f.episode_id == "3"


def test_failure_comes_from_another_reference_path_and_only_shared_episodes_count() -> None:
    pred = {"10": stats(1.0, 0.9), "11": stats(0.0, ne=9.0), "12": stats(0.0, ne=3.5)}
    s, f = tr.choose_episodes(evals(pred), paths={"10": "a", "11": "a", "12": "b"})
    assert (s.episode_id, f.episode_id) == ("10", "12")
    e = evals(pred)
    del e["5"]["12"]  # 12 not evaluated by every agent
    s, f = tr.choose_episodes(e, paths={"10": "a", "11": "a", "12": "b"})
    assert f.episode_id == "11"  # no failure on another path left: the same path is used


def test_stand_ins_when_one_outcome_is_missing() -> None:
    none_won = {"1": stats(0.0, ne=6.0), "2": stats(0.0, ne=2.5, ndtw=0.2), "3": stats(0.0, ne=2.5, ndtw=0.3)}
    s, f = tr.choose_episodes(evals(none_won))
    assert (s.episode_id, s.exact, f.episode_id, f.exact) == ("3", False, "1", True)
    assert "stand-in" in s.title and f.title == "failure"
    all_won = {"1": stats(1.0, 0.9), "2": stats(1.0, 0.3), "3": stats(1.0, 0.5)}
    s, f = tr.choose_episodes(evals(all_won))
    assert (s.episode_id, s.exact, f.episode_id, f.exact) == ("1", True, "2", False)
    with pytest.raises(ValueError):
        tr.choose_episodes({"4": {"1": stats(1.0)}, "1": {"2": stats(1.0)}})


class MapWorld(TinyWorld):
    """The tiny room with what the house maps read: scene(id), navmesh(id), the profile's depth range."""

    def __init__(self) -> None:
        super().__init__()
        self.room = self.__dict__.pop("scene")
        self.profile = SimpleNamespace(env=SimpleNamespace(max_depth=10.0))

    def env(self, scene_id: str, slot: int = 0) -> Env:
        key = (scene_id, slot)
        if key not in self.envs:
            self.envs[key] = Env(self.room, R2R_AGENT, navmesh=self._navmesh)
            self._navmesh = self.envs[key].navmesh
        return self.envs[key]

    def scene(self, scene_id: str):
        return self.room

    def navmesh(self, scene_id: str):
        return self.env(scene_id).navmesh


@pytest.fixture(scope="module")
def cases():
    world = MapWorld()
    agents = {"1": (action_space("graph"), tiny_policy("select")),
              "4": (action_space("fixed-select:1"), tiny_policy("select")),  # waypoints around the agent, no predictor
              "5": (capped(action_space("lowlevel"), 24), tiny_policy("lowlevel"))}
    tasks = world.tasks()
    cached = {row: {str(k): v for k, v in evaluate_tasks(tasks, space, world, policy, None, 2, "r2r", progress=False)[0].items()}
              for row, (space, policy) in agents.items()}
    picks = tr.choose_episodes(cached)
    return world, tr.record_cases(world, picks, agents, tasks, evals=cached)


def test_replays_equal_the_cached_evaluation_and_fill_the_table(cases) -> None:
    world, cs = cases
    assert [c.pick.case for c in cs] == ["success", "failure"] and cs[0].pick.episode_id != cs[1].pick.episode_id
    table = tr.episode_table(cs)
    assert len(table) == 6 and list(table["row"]) == ["1", "4", "5"] * 2
    assert {"episode", "house", "agent", "SR", "SPL", "nDTW", "NE", "decisions"} <= set(table.columns)
    assert table["table4"].all()  # the replay is the engine's rollout of the episode
    assert (table.loc[table["row"] == "4", "waypoints"] > 0).all() and (table.loc[table["row"] != "4", "waypoints"] == 0).all()
    assert list(table["decisions"]) == [len(r.decisions) for c in cs for r in c.records.values()]


def test_figures_have_a_panel_per_episode_and_agent(cases) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    world, cs = cases
    fig = tr.trajectories_figure(world, cs)
    assert len(fig.axes) == 6
    ax = np.array(fig.axes).reshape(2, 3)
    for i, c in enumerate(cs):
        for j, r in enumerate(c.records.values()):
            assert r.label in ax[i, j].get_title()
            assert any(line.get_label() == r.label for line in ax[i, j].get_lines())
    assert len(ax[0, 1].collections) > len(ax[0, 2].collections)  # the waypoint agent's markers
    rec = cs[0].records["4"]
    t = tr.panorama_decision(rec)
    assert 0 <= t < len(rec.decisions)
    render = lambda w, sid, p, h, res: {"rgb": np.zeros((12, 8, 8, 3), np.uint8), "depth": np.ones((12, 8, 8), np.float32)}
    pano = tr.panorama_figure(world, rec, render=render)
    assert len(pano.axes) == 4  # RGB strip, depth strip, (empty) heatmap, waypoints on the map
    plt.close("all")


def test_rows_parameter_picks_the_shown_agents_and_requires_the_predictor_row() -> None:
    assert [r.row for r in tr.agent_rows()] == ["1", "4", "5"]
    assert [r.row for r in tr.agent_rows(["4", "1"])] == ["1", "4"]  # the figure's column order, not the argument's
    with pytest.raises(ValueError, match="row 4"):
        tr.agent_rows(["1", "5"])
    with pytest.raises(ValueError, match="unknown row ids"):
        tr.agent_rows(["4", "9"])


def test_agent_parameter_shows_vlnbert_rows_6_9_10() -> None:
    assert [r.row for r in tr.agent_rows(agent="vlnbert")] == ["6", "9", "10"]
    assert [r.agent for r in tr.agent_rows(agent="vlnbert")] == ["vlnbert"] * 3
    assert [r.row for r in tr.agent_rows(["9", "6"], agent="vlnbert")] == ["6", "9"]
    assert tr.predictor_row("vlnbert") == "9" and tr.predictor_row() == tr.PREDICTOR_ROW == "4"
    assert tr.AGENT_LABELS["9"].startswith("VLN-BERT") and tr.AGENT_LABELS["4"].startswith("CMA")
    with pytest.raises(ValueError, match="row 9"):
        tr.agent_rows(["6", "10"], agent="vlnbert")
    with pytest.raises(ValueError, match="unknown row ids"):
        tr.agent_rows(["4"], agent="vlnbert")  # a CMA row under agent vlnbert
    with pytest.raises(ValueError, match="parameter agent"):
        tr.agent_rows(agent="seq2seq")
    res = tr.TrajectoriesResult([], pd.DataFrame(), None, agent="vlnbert")
    assert res.predictor_row == "9" and res.figures()["agent"] == "vlnbert"


def test_an_agent_left_out_gets_a_not_run_panel(cases) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    world, cs = cases
    two = [tr.Case(c.pick, c.task, {k: c.records[k] for k in ("1", "4")}, c.table4) for c in cs]
    fig = tr.trajectories_figure(world, two, not_run=["5"])
    ax = np.array(fig.axes).reshape(2, 3)
    assert all("not run" in t.get_text() for t in ax[0, 2].texts) and ax[0, 2].texts
    assert not ax[0, 1].texts or all("not run" not in t.get_text() for t in ax[0, 1].texts)
    res = tr.TrajectoriesResult(two, tr.episode_table(two), world, not_run=("5",))
    assert res.figures()["rows_not_run"] == ["5"] and len(res.table) == 4
    plt.close("all")


@pytest.fixture(scope="module")
def evaluated():
    """The tiny world's three agents evaluated by the engine: (world, agents, tasks, per-episode stats, paths)."""
    world = MapWorld()
    agents = {"1": (action_space("graph"), tiny_policy("select")),
              "4": (action_space("fixed-select:1"), tiny_policy("select")),
              "5": (capped(action_space("lowlevel"), 24), tiny_policy("lowlevel"))}
    tasks = world.tasks()
    stats, paths = {}, {}
    for row, (space, policy) in agents.items():
        per_episode, _, preds = evaluate_tasks(tasks, space, world, policy, None, 2, "r2r", progress=False)
        stats[row] = {str(k): v for k, v in per_episode.items()}
        paths[row] = {str(k): v for k, v in preds.items()}
    return world, agents, tasks, stats, paths


def test_following_the_evaluated_paths_needs_no_policy_and_gives_the_evaluation(evaluated) -> None:
    world, agents, tasks, stats, paths = evaluated
    picks = tr.choose_episodes(stats)
    blind = {row: (space, None) for row, (space, _) in agents.items()}  # no network: the paths decide
    cs = tr.record_cases(world, picks, blind, tasks, evals=stats, paths=paths)
    table = tr.episode_table(cs)
    assert table["path"].all() and table["table4"].all() and (table["pinned"] == 0).all()
    for c in cs:
        for row, r in c.records.items():
            assert r.trajectory == paths[row][c.pick.episode_id]
    assert (table.loc[table["row"] == "4", "waypoints"] > 0).all()
    res = tr.TrajectoriesResult(cs, table, world)
    assert res.figures()["paths_equal_evaluation"] and res.figures()["decisions_pinned"] == 0


def test_a_waypoint_path_no_candidate_reproduces_is_walked_and_counted(evaluated) -> None:
    world, agents, tasks, stats, paths = evaluated
    picks = tr.choose_episodes(stats)
    eid = picks[0].episode_id
    moved = [dict(e, position=[e["position"][0] + 0.01 * (k > 0), e["position"][1], e["position"][2]])
             for k, e in enumerate(paths["4"][eid])]  # as if another predictor export had placed the waypoints
    space = agents["4"][0]
    rec = tr.wk.record_episode(world, next(t for t in tasks if str(t.episode.episode_id) == eid), space, path=moved)
    assert rec.trajectory == moved and tr.wk.left_path_at(rec, moved) is None
    first = rec.decisions[0]  # the shifted first step: no candidate reproduces it; later ones are relative to it
    assert tr.n_pinned(rec) >= 1 and first.choice == tr.wk.OFF_CANDIDATES and "no candidate" in tr.wk.choice_label(first)
    assert tr.wk.left_path_at(rec, paths["4"][eid]) == 0  # the original path is not the walked one
    free = tr.wk.record_episode(world, next(t for t in tasks if str(t.episode.episode_id) == eid), space, path=paths["4"][eid])
    assert tr.n_pinned(free) == 0 and free.stats["path_length"] == stats["4"][eid]["path_length"]


def test_a_missing_path_names_the_predictions_file(tmp_path, evaluated) -> None:
    from vlnrepro.training import result_files

    _, _, _, _, paths = evaluated
    row = tr.agent_rows(["4"])[0]
    runner = SimpleNamespace(run_dir=lambda r: tmp_path / r.row, profile=SimpleNamespace(training=SimpleNamespace(observations="lattice")))
    result_files.write_predictions(tmp_path / "4", tr.SPLIT, paths["4"])
    some = sorted(paths["4"])[:2]
    assert tr.evaluated_paths(runner, row, some) == {e: paths["4"][e] for e in some}
    with pytest.raises(KeyError, match=r"predictions_val_unseen.json.gz.*no path of episodes \['nope'\]"):
        tr.evaluated_paths(runner, row, ["nope"])
