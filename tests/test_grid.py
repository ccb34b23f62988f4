"""The agent grid's status (vlnrepro.experiments.grid) read from run folders, and the `runs` sub-command."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from vlnrepro.__main__ import main
from vlnrepro.experiments import comparison_tables as ct
from vlnrepro.experiments import grid
from vlnrepro.io_utils import DataError


def _log(folder: Path, seconds: list[float]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    lines = ["epoch,loss,oracle_ratio,val_seen_sr,val_seen_spl,seconds"]
    lines += [f"{i},1.0,0.75,0.1,0.1,{s}" for i, s in enumerate(seconds)]
    (folder / "train_log.csv").write_text("\n".join(lines) + "\n")


def _done(runs: Path, run_id: str, epochs: int = 4) -> None:
    _log(runs / run_id, [60.0] * epochs)
    (runs / run_id / "spec.json").write_text(json.dumps({"epochs": epochs}))
    (runs / run_id / "result.json").write_text(json.dumps({"complete": True, "run_id": run_id, "epochs_done": epochs}))
    (runs / run_id / "evaluations.json").write_text(json.dumps({"val_unseen": {}, "test": {}}))


def _training(runs: Path, run_id: str, seconds: list[float], epochs: int = 18) -> None:
    _log(runs / run_id, seconds)
    (runs / run_id / "spec.json").write_text(json.dumps({"epochs": epochs}))
    (runs / run_id / "last.pt").write_bytes(b"")


def test_states_epochs_and_hours_left(tmp_path: Path) -> None:
    _done(tmp_path, "rxr-cma-predictor-aug-s0")
    (tmp_path / "rxr-cma-predictor-aug-s0" / "best.pt").write_bytes(b"")
    _training(tmp_path, "rxr-cma-lowlevel-s0", [100.0, 200.0, 300.0])
    done = grid.run_status(tmp_path, "rxr-cma-predictor-aug-s0", ("06:cma",), 18)
    assert (done.state, done.epochs_done, done.epochs, done.hours_left, done.checkpoint) == (grid.DONE, 4, 4, 0.0, True)
    assert done.evaluated == ("val_unseen", "test")
    train = grid.run_status(tmp_path, "rxr-cma-lowlevel-s0", ("06:vlnce",), 12)
    assert (train.state, train.epochs_done, train.epochs, train.checkpoint) == (grid.TRAINING, 3, 18, False)
    assert train.seconds_per_epoch == pytest.approx(200.0) and train.fastest_epoch == 100.0
    assert train.hours_left == pytest.approx(15 * 200.0 / 3600.0)
    none = grid.run_status(tmp_path, "rxr-vlnbert-predictor-aug-s0", (), 12)
    assert (none.state, none.epochs_done, none.epochs) == (grid.NOT_STARTED, 0, 12)
    assert math.isnan(none.hours_left) and math.isnan(none.seconds_per_epoch)


def test_a_logged_run_without_last_pt_is_interrupted_and_starts_again(tmp_path: Path) -> None:
    _training(tmp_path, "rxr-cma-predictor-aug-sliding-s0", [100.0, 300.0])
    (tmp_path / "rxr-cma-predictor-aug-sliding-s0" / "last.pt").unlink()  # its machine is gone
    lost = grid.run_status(tmp_path, "rxr-cma-predictor-aug-sliding-s0", ("A2:CMA:slide",), 18)
    assert (lost.state, lost.epochs_done) == (grid.INTERRUPTED, 2)
    assert lost.hours_left == pytest.approx(18 * 200.0 / 3600.0)  # every epoch again, not the 16 left
    started = tmp_path / "rxr-vlnbert-predictor-aug-s0"  # spec.json written, epoch 0 running: no log, no last.pt yet
    started.mkdir()
    (started / "spec.json").write_text(json.dumps({"epochs": 18}))
    assert grid.run_status(tmp_path, started.name, (), 18).state == grid.TRAINING
    assert "A2:CMA:slide" not in grid.ready_rows(ct.TABLEA2_NOTEBOOK, tmp_path)
    text = grid.status_markdown([lost])
    assert "| interrupted |" in text and "1 runs: 0 done, 0 training, 1 interrupted, 0 not started" in text
    assert "about 1.0 h of training left" in text and "not counted" not in text
    text = grid.status_markdown([lost, grid.run_status(tmp_path, started.name, (), 18)])
    assert "about 1.0 h of training left" in text and f"not counted, with no epoch logged yet: {started.name}" in text


def test_the_finished_runs_logged_training_time_is_summed(tmp_path: Path) -> None:
    for run_id, seconds in (("r2r-cma-graph-s0", [1800.0] * 4), ("rxr-cma-lowlevel-s0", [1800.0, 5400.0])):
        _done(tmp_path, run_id, epochs=len(seconds))
        _log(tmp_path / run_id, seconds)
    _training(tmp_path, "rxr-cma-predictor-aug-s0", [3600.0])  # unfinished: not in the sum
    runs = [grid.run_status(tmp_path, r, (), 18) for r in ("r2r-cma-graph-s0", "rxr-cma-lowlevel-s0", "rxr-cma-predictor-aug-s0")]
    assert [r.hours_logged for r in runs] == pytest.approx([2.0, 2.0, 1.0])
    assert [r.hours_at_fastest for r in runs] == pytest.approx([2.0, 1.0, 18.0])
    text = grid.status_markdown(runs)
    assert "Training logged by the 2 runs done: 4.0 h of epochs (3.0 h with every epoch at its run's fastest)" in text
    assert "Training logged" not in grid.status_markdown(runs[2:])
    assert grid.run_status(tmp_path, "rxr-vlnbert-predictor-aug-s0", (), 18).hours_logged == 0.0  # not started


def test_grid_lists_every_trained_run_once_with_the_rows_it_feeds(tmp_path: Path) -> None:
    runs = grid.grid_status(tmp_path, 18)
    ids = [r.run_id for r in runs]
    trained = {r.run_id(0) for rows in grid.table_rows().values() for r in rows if r.trained}
    assert len(ids) == len(set(ids)) and set(ids) == trained
    feeds = {r.run_id: r.rows for r in runs}
    assert set(feeds["r2r-cma-predictor-aug-s0"]) == {"04:4", "05:4"}  # Table 5's rows are Table 4's runs
    assert set(feeds["rxr-vlnbert-predictor-aug-s0"]) == {"06:vlnbert", "A2:VLN-BERT:noslide"}
    assert feeds["rxr-cma-predictor-aug-sliding-s0"] == ("A2:CMA:slide",)
    assert all(r.state == grid.NOT_STARTED for r in runs)
    text = grid.status_markdown(runs)
    assert f"{len(runs)} runs: 0 done, 0 training, 0 interrupted, {len(runs)} not started" in text


def test_ready_rows_are_controls_and_finished_runs(tmp_path: Path) -> None:
    untrained = [r.row for r in ct.TABLE6_ROWS + ct.TABLE6_CONTROLS if not r.trained]
    assert grid.ready_rows(ct.TABLE6_NOTEBOOK, tmp_path) == untrained
    _done(tmp_path, "rxr-cma-predictor-aug-s0")
    _training(tmp_path, "rxr-vlnbert-predictor-aug-s0", [50.0])  # in training: not ready
    ready = grid.ready_rows(ct.TABLE6_NOTEBOOK, tmp_path)
    assert "cma" in ready and "vlnbert" not in ready and set(ready) - {"cma"} == set(untrained)
    with pytest.raises(ValueError, match="not an agent table notebook"):
        grid.ready_rows("03_table3_waypoint_predictors", tmp_path)


def test_a_bad_train_log_names_the_file(tmp_path: Path) -> None:
    folder = tmp_path / "r2r-cma-graph-s0"
    folder.mkdir()
    (folder / "train_log.csv").write_text("epoch,seconds\n0,fast\n")
    with pytest.raises(DataError, match=r"train_log\.csv: field .seconds."):
        grid.run_status(tmp_path, "r2r-cma-graph-s0", (), 18)


def test_runs_command(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    _done(tmp_path / "results" / "smoke" / "runs", "rxr-cma-predictor-aug-s0")
    assert main(["runs", "--profile", "smoke", "--ready", ct.TABLE6_NOTEBOOK]) == 0
    assert "cma" in json.loads(capsys.readouterr().out)
    assert main(["runs", "--profile", "smoke"]) == 0
    out = capsys.readouterr().out
    assert "| rxr-cma-predictor-aug-s0 | 06:cma, A2:CMA:noslide | done | 4 / 4 |" in out
    assert main(["runs", "--profile", "smoke", "--ready", "nope"]) == 2
    assert "not an agent table notebook" in capsys.readouterr().err


def test_runs_outside_the_grid_are_listed_apart(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    runs_dir = tmp_path / "results" / "smoke" / "runs"
    _done(runs_dir, "rxr-cma-predictor-aug-s0")  # a grid row
    _done(runs_dir, "rxr-cma-predictor-aug-s1")  # its second seed
    (runs_dir / "rxr-cma-predictor-aug-s1" / "stats_ckpt_val_unseen.json").write_text("{}")
    (runs_dir / "rxr-cma-predictor-aug-s1" / "stats_ckpt_val_unseen_last.json").write_text("{}")
    _training(runs_dir, "rxr-cma-predictor-aug-no-language-s1", [90.0])
    _done(runs_dir, "walkthrough-r2r-cma-graph-s0", 1)  # a walkthrough stand-in: not listed
    (runs_dir / "rxr-oracle-predictor-s0").mkdir()  # a control's folder (a grid row, untrained)
    (runs_dir / "rxr-oracle-predictor-s0" / "train_log.csv").write_text("epoch,seconds\n")
    extra = grid.outside_grid(runs_dir, 18)
    assert [r.run_id for r in extra] == ["rxr-cma-predictor-aug-no-language-s1", "rxr-cma-predictor-aug-s1"]
    assert [r.state for r in extra] == [grid.TRAINING, grid.DONE] and extra[1].evaluated == ("val_unseen", "val_unseen_last")
    text = grid.status_markdown(grid.grid_status(runs_dir, 18), extra)
    assert "2 runs outside the grid" in text and "| rxr-cma-predictor-aug-s1 | outside the grid | done | 4 / 4 |" in text
    assert f"{len(grid.grid_status(runs_dir, 18))} runs: 1 done," in text  # the counts are the grid's
    monkeypatch.chdir(tmp_path)
    assert main(["runs", "--profile", "smoke"]) == 0
    assert "| rxr-cma-predictor-aug-no-language-s1 | outside the grid | training | 1 / 18 |" in capsys.readouterr().out


def test_status_table_one_row_per_run(tmp_path: Path) -> None:
    _done(tmp_path, "rxr-cma-predictor-aug-s0")
    _training(tmp_path, "rxr-cma-lowlevel-s0", [360.0, 360.0])
    table = grid.status_table(grid.grid_status(tmp_path, 18))
    assert table.index.is_unique and table.loc["rxr-cma-predictor-aug-s0", "state"] == grid.DONE
    assert table.loc["rxr-cma-lowlevel-s0", "hours_left"] == pytest.approx(16 * 360.0 / 3600.0)
    assert math.isnan(table.loc["rxr-cma-predictor-aug-s0", "hours_left"])
    assert table.loc["rxr-cma-predictor-aug-s0", "evaluated"] == "val_unseen test"
    assert (table["state"] == grid.NOT_STARTED).sum() == len(table) - 2
