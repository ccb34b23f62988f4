"""How failed episodes end (experiments.failures): the three endings read from real engine rollouts in the tiny world
with a stand-in waypoint predictor, the rebuilt candidate list at the last pose, the table and the runner wrapper."""

import json

import numpy as np
import pytest
from tiny_world import TinyWorld

from vlnrepro.agents.action_spaces import action_space, capped
from vlnrepro.config import load_profile
from vlnrepro.experiments import failures as fl
from vlnrepro.experiments.agent_tables import AgentRunner, Row
from vlnrepro.predictor.api import peak_to_candidate
from vlnrepro.predictor.nms import NMSConfig, nms
from vlnrepro.training import result_files
from vlnrepro.training.trainer import evaluate_tasks


class StandInPredictor:
    """One waypoint 1 m ahead wherever the agent's x is below `empty_from`, none elsewhere (TinyWorld's features carry x)."""

    def __init__(self, empty_from: float):
        self.empty_from = empty_from

    def heatmaps(self, features):
        rgb = np.asarray(features["rgb"])
        out = np.zeros((len(rgb), 120, 12), np.float32)
        out[rgb[:, 0, 0] < self.empty_from, 0, 3] = 10.0  # the target peak height (nms threshold 3)
        return out

    def decode(self, heatmap):
        return [peak_to_candidate(p) for p in nms(np.asarray(heatmap), NMSConfig())]


class World(TinyWorld):
    def __init__(self, predictor=None):
        super().__init__()
        self._pred = predictor

    def predictor(self):
        return self._pred


def _rollouts(world, space, predictor, seed=0):
    """(stats, predictions, scene_of) of the random agent on every tiny episode, keyed by str(episode id)."""
    tasks = world.tasks()
    stats, _, preds = evaluate_tasks(tasks, space, world, None, predictor, 4, "r2r", "random", seed, progress=False)
    return ({str(k): v for k, v in stats.items()}, {str(k): v for k, v in preds.items()},
            {str(t.episode.episode_id): t.episode.scene_id for t in tasks})


def test_no_waypoint_anywhere_every_failure_is_a_forced_stop():
    pred = StandInPredictor(empty_from=-np.inf)
    world, space = World(pred), action_space("predictor")
    stats, preds, scenes = _rollouts(world, space, pred)
    endings = fl.failure_endings(world, space, stats, preds, scenes, pred)
    failed = {e for e, s in stats.items() if s["success"] < 0.5}
    assert failed and set(endings) == failed  # successes are left out
    assert set(endings.values()) == {fl.EMPTY}
    assert all(stats[e]["decisions"] == 1 for e in failed)  # STOP was the only action at the start


def test_waypoints_everywhere_cap_or_chosen_never_empty():
    pred = StandInPredictor(empty_from=np.inf)
    world, space = World(pred), capped(action_space("predictor"), 2)
    endings = {}
    for seed in range(4):
        stats, preds, scenes = _rollouts(world, space, pred, seed)
        ends = fl.failure_endings(world, space, stats, preds, scenes, pred)
        for e, v in ends.items():  # the cap is exactly the failures left at the step limit without a STOP
            assert (v == fl.CAP) == (not preds[e][-1]["stop"])
            assert v != fl.CAP or stats[e]["decisions"] == 2
        endings.update({f"{seed}:{e}": v for e, v in ends.items()})
    assert set(endings.values()) == {fl.CAP, fl.CHOSEN}  # both occur over the seeds; an empty list never


def test_candidates_rebuilt_at_the_last_pose_not_the_start():
    pred = StandInPredictor(empty_from=3.0)
    world, space = World(pred), action_space("predictor")
    stats = {"1": {"success": 0.0}, "2": {"success": 0.0}, "3": {"success": 1.0}, "4": {"success": 0.0}}
    step = lambda x, stop: {"position": [x, 0.0, 1.5], "heading": 0.0, "stop": stop}  # noqa: E731
    preds = {"1": [step(0.75, False), step(4.0, True)],  # stopped where there is no waypoint
             "2": [step(4.0, False), step(2.0, True)],  # stopped where there is one
             "3": [step(0.75, True)],  # a success: not counted
             "4": [step(1.0, False), step(2.0, False)]}  # cut off
    scenes = dict.fromkeys(stats, "tiny")
    assert fl.failure_endings(world, space, stats, preds, scenes, pred) == {"1": fl.EMPTY, "2": fl.CHOSEN, "4": fl.CAP}
    assert fl.candidates_at(world, space, "tiny", [4.0, 0.0, 1.5], 0.0, pred) == 0
    assert fl.candidates_at(world, space, "tiny", [2.0, 0.0, 1.5], 0.0, pred) == 1
    # a low-level space has no candidate list: every STOP was chosen
    low = fl.failure_endings(world, action_space("lowlevel"), stats, preds, scenes)
    assert low == {"1": fl.CHOSEN, "2": fl.CHOSEN, "4": fl.CAP}
    with pytest.raises(KeyError, match="failed episode 2"):
        fl.failure_endings(world, space, stats, {k: v for k, v in preds.items() if k != "2"}, scenes, pred)


def test_endings_row_counts_and_percentages():
    line = fl.endings_row("cma", 10, {"1": fl.CAP, "2": fl.CAP, "3": fl.EMPTY, "4": fl.CHOSEN})
    assert line["episodes"] == 10 and line["failures"] == 4
    assert (line[fl.CAP], line[fl.EMPTY], line[fl.CHOSEN]) == (2, 1, 1)
    assert line[f"{fl.CAP} %"] == 50.0 and line[f"{fl.CHOSEN} %"] == 25.0
    assert np.isnan(fl.endings_row("x", 3, {})[f"{fl.EMPTY} %"]) and np.isnan(line[fl.START_MEAN])  # low-level: no starts
    starts = fl.endings_row("cma", 4, {}, {"1": 0, "2": 2, "3": 3, "4": 3})
    assert starts[fl.START_MEAN] == 2.0 and starts[fl.START_NONE] == 25.0


def test_endings_table_reads_the_runs_predictions_file(tmp_path):
    pred = StandInPredictor(empty_from=3.0)
    runner = AgentRunner(load_profile("smoke"), tmp_path, 0, False, world_factory=lambda *a: World(pred))
    row = Row("random:predictor", "random", "predictor", group="control")
    world = runner.world("r2r")
    stats, preds, _ = _rollouts(world, action_space("predictor"), pred)
    result_files.write_predictions(runner.run_dir(row), "val_unseen", preds)
    table = fl.endings_table(runner, [row, Row("oracle:predictor", "oracle", "predictor")], {(row.row, "val_unseen"): stats})
    assert list(table["row"]) == ["random:predictor"]  # the row without an evaluation is skipped
    failed = sum(s["success"] < 0.5 for s in stats.values())
    assert table.loc[0, "episodes"] == len(stats) and table.loc[0, "failures"] == failed
    assert table.loc[0, [fl.CAP, fl.EMPTY, fl.CHOSEN]].sum() == failed
    # every tiny episode starts where the stand-in offers a waypoint (x < 3) but those at nodes 2 and 3 (x = 3.5, 5)
    starts = [t.episode.start_position[0] for t in world.tasks()]
    assert table.loc[0, fl.START_NONE] == pytest.approx(100.0 * np.mean(np.array(starts) >= 3.0))
    assert table.loc[0, fl.START_MEAN] == pytest.approx(np.mean(np.array(starts) < 3.0))
    figures = fl.endings_figures(table, "t6")
    assert figures["t6_unseen_fail_empty_pct_random:predictor"] == table.loc[0, f"{fl.EMPTY} %"]
    none_failed = fl.endings_figures(table.assign(failures=0), "t6")
    assert none_failed == {}  # a row without failures has no shares (not NaN entries)


def test_table4_figures_carry_the_endings_shares():
    import pandas as pd

    from vlnrepro.experiments.table4 import Table4Result

    endings = pd.DataFrame([fl.endings_row("4", 10, {"1": fl.CAP, "2": fl.EMPTY, "3": fl.CHOSEN, "4": fl.CHOSEN}, {"1": 2}),
                            fl.endings_row("oracle:lowlevel", 10, {})])
    res = Table4Result(pd.DataFrame(), [], [], {}, pd.DataFrame(), endings=endings)
    figs = res.figures()
    assert figs == {"t4_unseen_fail_cap_pct_4": 25.0, "t4_unseen_fail_empty_pct_4": 25.0, "t4_unseen_fail_chosen_pct_4": 50.0}


def _random_row_evaluated(tmp_path):
    """(runner, the random predictor row, its per-episode stats, evaluations) with its predictions file written."""
    pred = StandInPredictor(empty_from=3.0)
    runner = AgentRunner(load_profile("smoke"), tmp_path, 0, False, world_factory=lambda *a: World(pred))
    row = Row("random:predictor", "random", "predictor", group="control")
    stats, preds, _ = _rollouts(runner.world("r2r"), action_space("predictor"), pred)
    result_files.write_predictions(runner.run_dir(row), "val_unseen", preds)
    return runner, row, stats, {(row.row, "val_unseen"): stats}


def test_an_evaluation_with_another_predictor_export_is_not_rebuilt(tmp_path):
    runner, row, stats, evaluations = _random_row_evaluated(tmp_path)
    rebuilt = fl.endings_table(runner, [row], evaluations)
    (runner.run_dir(row) / "evaluations.json").write_text(json.dumps({"val_unseen": {"key": "k", "predictor_weights": "708e479270e7c894"}}))
    assert fl.recorded_export(runner, row, "val_unseen") == "708e479270e7c894"
    other = fl.endings_table(runner, [row], evaluations)  # this machine's stand-in is not that export
    assert other.loc[0, "failures"] == rebuilt.loc[0, "failures"] and other.loc[0, fl.CAP] == rebuilt.loc[0, fl.CAP]
    assert other.loc[0, [fl.EMPTY, f"{fl.EMPTY} %", fl.CHOSEN, fl.START_MEAN, fl.START_NONE]].isna().all()
    if rebuilt.loc[0, fl.EMPTY] + rebuilt.loc[0, fl.CHOSEN] > 0:  # failed STOPs there were: the rebuilt table split them
        assert not np.isnan(rebuilt.loc[0, fl.EMPTY])
    figures = fl.endings_figures(other, "t6")
    assert all(not np.isnan(v) for v in figures.values()) and "t6_unseen_fail_empty_pct_random:predictor" not in figures
    from vlnrepro.experiments.results import to_markdown

    assert all(str(other[c].dtype) == "Int64" for c in ("failures", *fl.ENDINGS))  # counts, not floats, beside NaN
    cells = to_markdown(other).splitlines()[2].split(" | ")
    assert "<NA>" not in cells and cells[3] == str(other.loc[0, fl.CAP]) and cells[5] == ""


def test_a_rebuild_is_kept_in_the_run_folder_and_read_back_for_its_export(tmp_path):
    runner, row, stats, evaluations = _random_row_evaluated(tmp_path)
    rebuilt = fl.endings_table(runner, [row], evaluations)
    path = fl.store_path(runner, row, "val_unseen")
    kept = json.loads(path.read_text())  # this machine rebuilt the lists: it kept the counts and each failure's ending
    assert kept["failures"] == rebuilt.loc[0, "failures"] and sum(kept["counts"].values()) == kept["failures"]
    assert kept["predictions_digest"] == fl.predictions_digest(result_files.read_predictions(runner.run_dir(row), "val_unseen"))
    assert sorted(kept["endings"]) == sorted(e for e, s in stats.items() if s["success"] < 0.5)
    # a machine whose export is not the recorded one reads the counts kept for that export back
    (runner.run_dir(row) / "evaluations.json").write_text(json.dumps({"val_unseen": {"key": "k", "predictor_weights": "708e479270e7c894"}}))
    path.write_text(json.dumps({**kept, "predictor_weights": "708e479270e7c894"}))
    back = fl.endings_table(runner, [row], evaluations)
    cols = ["failures", fl.CAP, fl.EMPTY, fl.CHOSEN, f"{fl.EMPTY} %", fl.START_MEAN, fl.START_NONE]
    assert back.loc[0, cols].astype(float).tolist() == pytest.approx(rebuilt.loc[0, cols].astype(float).tolist(), nan_ok=True)
    # counts kept for another export, or for other predictions, are not used
    path.write_text(json.dumps({**kept, "predictor_weights": "4f9a10f020fa0eb3"}))
    assert np.isnan(fl.endings_table(runner, [row], evaluations).loc[0, fl.START_MEAN])
    path.write_text(json.dumps({**kept, "predictor_weights": "708e479270e7c894", "predictions_digest": "0" * 16}))
    assert np.isnan(fl.endings_table(runner, [row], evaluations).loc[0, fl.START_MEAN])
    # counts that disagree with the evaluation, or a file without a field, are named
    bad = {**kept, "predictor_weights": "708e479270e7c894", "counts": {**kept["counts"], fl.CAP: kept["counts"][fl.CAP] + 1}}
    path.write_text(json.dumps(bad))
    with pytest.raises(ValueError, match="failure_endings_val_unseen.json.*counts.decision cap"):
        fl.endings_table(runner, [row], evaluations)
    path.write_text(json.dumps({k: v for k, v in kept.items() if k != "failures"} | {"predictor_weights": "708e479270e7c894"}))
    with pytest.raises(ValueError, match="missing field 'failures'"):
        fl.endings_table(runner, [row], evaluations)
