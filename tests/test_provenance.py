"""Machine provenance of runs and evaluations (vlnrepro.training.provenance)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vlnrepro.training import provenance as pv
from vlnrepro.training.result_files import spec_digest, write_spec

CPUINFO = """processor\t: 0
model name\t: Example CPU @ 2.00GHz
flags\t\t: fpu sse sse2 avx avx2 fma avx512f avx512_vnni
processor\t: 1
model name\t: Example CPU @ 2.00GHz
"""
INFO = {"cpu": "Example CPU", "isa": ["avx2"], "cpus": 2, "python": "3", "torch": "t", "numpy": "n", "system": "Linux"}


def test_cpu_model_and_isa_flags_from_cpuinfo() -> None:
    assert pv.cpu_model(CPUINFO) == "Example CPU @ 2.00GHz"
    assert pv.isa_flags(CPUINFO) == ["avx", "avx2", "fma", "avx512f", "avx512_vnni"]
    assert pv.isa_flags("processor : 0\n") == []
    assert pv.machine_label(INFO) == "Example CPU [avx2], torch t"
    info = pv.machine_info()
    assert set(INFO) <= set(info) and info["cpus"] >= 1


def test_record_training_appends_per_start_and_skips_finished_or_foreign_runs(tmp_path) -> None:
    spec = {"agent": "cma", "seed": 0}
    run = tmp_path / "run"
    assert pv.record_training(run, spec_digest(spec), 2, INFO)  # a new run: the folder is created
    write_spec(run, spec)
    (run / "train_log.csv").write_text("epoch,loss\n0,1.0\n1,0.9\n")
    assert pv.record_training(run, spec_digest(spec), 1, INFO)  # a resume after 2 epochs
    entries = json.loads((run / pv.MACHINES_FILE).read_text())
    assert [(e["from_epoch"], e["processes"]) for e in entries] == [(0, 2), (2, 1)]
    assert all(e["cpu"] == "Example CPU" and e["spec"] == spec_digest(spec) and e["started_utc"] for e in entries)
    assert not pv.record_training(run, spec_digest({"agent": "vlnbert"}), 1, INFO)  # another spec's folder
    (run / "result.json").write_text("{}")
    assert not pv.record_training(run, spec_digest(spec), 1, INFO)  # finished: nothing is trained
    assert len(json.loads((run / pv.MACHINES_FILE).read_text())) == 2


def test_a_corrupt_machines_file_is_named(tmp_path) -> None:
    (tmp_path / pv.MACHINES_FILE).write_text('{"not": "a list"}')
    with pytest.raises(ValueError, match="machines.json"):
        pv.record_training(tmp_path, spec_digest({}), 1, INFO)


def _oracle_runner(tmp_path):
    """An AgentRunner over the tiny world (one val_unseen file) and the graph oracle's control row."""
    from tiny_world import TinyWorld

    from vlnrepro.config import load_profile
    from vlnrepro.experiments.agent_tables import AgentRunner, Row

    episodes = tmp_path / "val_unseen.json.gz"
    episodes.write_bytes(b"tiny")

    class World(TinyWorld):
        def episode_files(self):
            return {"val_unseen": str(episodes)}

    runner = AgentRunner(load_profile("smoke"), tmp_path, 0, False, world_factory=lambda *a: World())
    row = Row("oracle:graph", "oracle", "graph", group="control")
    return runner, row


def test_evaluations_record_their_machine_outside_the_key(tmp_path) -> None:
    runner, row = _oracle_runner(tmp_path)
    first = runner.evaluate(row, "val_unseen")
    index = json.loads((runner.run_dir(row) / "evaluations.json").read_text())
    assert index["val_unseen"]["machine"] == pv.machine_label()
    index["val_unseen"]["machine"] = "another machine"  # provenance only: the cached evaluation is still reused
    (runner.run_dir(row) / "evaluations.json").write_text(json.dumps(index))
    assert runner.evaluate(row, "val_unseen") == first
    assert json.loads((runner.run_dir(row) / "evaluations.json").read_text())["val_unseen"]["machine"] == "another machine"


def test_an_evaluation_of_other_recorded_inputs_is_kept_and_only_remade_on_request(tmp_path, monkeypatch) -> None:
    runner, row = _oracle_runner(tmp_path)
    first = runner.evaluate(row, "val_unseen")
    path = runner.run_dir(row) / "evaluations.json"
    index = json.loads(path.read_text())
    index["val_unseen"]["predictor_weights"] = "recorded-export"
    path.write_text(json.dumps(index))
    monkeypatch.setattr(type(runner), "_local_inputs", lambda self, r: {"predictor_weights": "this-machine"})
    assert runner.evaluate(row, "val_unseen") == first  # the result of record is used; the difference is noted
    assert runner.input_changes == {("oracle:graph", "val_unseen"): {"predictor_weights": ("recorded-export", "this-machine")}}
    runner.evaluate_changed_inputs = True
    runner.evaluate(row, "val_unseen")
    after = json.loads(path.read_text())
    (new,) = [k for k in after if k.startswith("val_unseen-inputs-")]
    assert after["val_unseen"] == index["val_unseen"] and after[new]["key"] == index["val_unseen"]["key"]  # not overwritten
    assert (runner.run_dir(row) / f"stats_ep_ckpt_{new}.json").exists()


def test_timings_record_their_machine_and_are_reused_while_the_key_matches(tmp_path) -> None:
    runner, row = _oracle_runner(tmp_path)
    first = runner.time_episodes(row, "val_unseen", 2)
    assert len(first) == 2 and all(v > 0 for v in first.values())
    index = json.loads((runner.run_dir(row) / "evaluations.json").read_text())
    assert index["time:val_unseen:2"]["machine"] == pv.machine_label()
    assert runner.time_episodes(row, "val_unseen", 2) == first  # cached: the same seconds, not a new timing


def test_rows_are_timed_in_one_interleaved_pass_and_retimed_on_request(tmp_path, monkeypatch) -> None:
    from vlnrepro.experiments.agent_tables import Row
    from vlnrepro.training import trainer

    runner, graph = _oracle_runner(tmp_path)
    rnd = Row("random:graph", "random", "graph", group="control")
    order = []
    real = trainer.evaluate_tasks

    def spy(tasks, space, world, policy, predictor, batch, dataset, agent, seed, progress=False):
        order.append((agent, str(tasks[0].episode.episode_id)))
        return real(tasks, space, world, policy, predictor, batch, dataset, agent, seed, progress=progress)

    monkeypatch.setattr(trainer, "evaluate_tasks", spy)
    first = runner.time_rows([graph, rnd], "val_unseen", 2)
    assert [a for a, _ in order] == ["oracle", "random", "oracle", "random"]  # episode i of every row, then i + 1
    assert order[0][1] == order[1][1] != order[2][1] == order[3][1]
    entry = json.loads((runner.run_dir(rnd) / "evaluations.json").read_text())["time:val_unseen:2"]
    assert entry["timed_with"] == ["oracle:graph", "random:graph"] and set(entry["cpu_seconds_per_episode"]) == set(first["random:graph"])
    assert len(entry["loadavg"]) == 2
    order.clear()
    assert runner.time_rows([graph, rnd], "val_unseen", 2) == first and order == []  # cached
    again = runner.time_rows([rnd], "val_unseen", 2, retime=True)
    assert [a for a, _ in order] == ["random", "random"] and set(again["random:graph"]) == set(first["random:graph"])
    assert json.loads((runner.run_dir(rnd) / "evaluations.json").read_text())["time:val_unseen:2"]["timed_with"] == ["random:graph"]
    trained = Row("1", "cma", "graph")
    runner.train = lambda r: None  # a committed run folder (spec.json, results) without its checkpoint
    runner.run_dir(trained).mkdir(parents=True)
    (runner.run_dir(trained) / "spec.json").write_text("{}")
    assert set(runner.time_rows([rnd, trained], "val_unseen", 2, retime=True)) == {"random:graph"}
    assert "best.pt" in runner.untimed["1"] and "only runs trained on this machine" in runner.untimed["1"]
    with pytest.raises(FileNotFoundError, match="best.pt"):
        runner.time_episodes(trained, "val_unseen", 2)


def test_train_command_records_the_machine_before_training(tmp_path, monkeypatch) -> None:
    import argparse

    from vlnrepro.training import cli, trainer

    seen = {}

    def fake_train(spec, out, world, progress=True, checkpoint=None):
        seen["entries"] = json.loads((out / pv.MACHINES_FILE).read_text())  # written before training starts
        return {"epochs_done": 0}

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(cli, "World", lambda *a, **k: None)
    monkeypatch.setattr(trainer, "train", fake_train)
    args = argparse.Namespace(profile="smoke", dataset="r2r", agent="cma", actions="graph", variant="", seed=0, epochs=None)
    cli.train_command(args)
    (entry,) = seen["entries"]
    assert entry["event"] == "train" and entry["from_epoch"] == 0 and entry["processes"] == 1
    assert entry["cpu"] == pv.machine_info()["cpu"]


def test_timing_features_render_and_encode_every_pose() -> None:
    from vlnrepro.encoders import UncachedFeatureCache

    calls = []
    cache = UncachedFeatureCache("enc")
    compute = lambda p, h: calls.append((tuple(p), h)) or {"rgb": np.zeros(2)}
    for _ in range(3):
        cache.get_or_compute("bench_train_000", [1.0, 0.0, 2.0], 0.5, compute)
    assert len(calls) == 3 and cache.stats["misses"] == 3  # no memory, no disk


def test_train_with_other_epochs_goes_to_its_own_folder(tmp_path, monkeypatch) -> None:
    import argparse

    from vlnrepro.training import cli, trainer

    outs = []
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(cli, "World", lambda *a, **k: None)
    monkeypatch.setattr(trainer, "train", lambda spec, out, world, progress=True, checkpoint=None: outs.append((out.name, spec.epochs)) or {"epochs_done": 0})
    profile_epochs = trainer.run_spec("smoke", "r2r", "cma", "graph").epochs
    for epochs in (None, profile_epochs, profile_epochs + 3):
        cli.train_command(argparse.Namespace(profile="smoke", dataset="r2r", agent="cma", actions="graph", variant="", seed=0, epochs=epochs))
    assert outs == [("r2r-cma-graph-s0", profile_epochs), ("r2r-cma-graph-s0", profile_epochs),
                    (f"r2r-cma-graph-s0-e{profile_epochs + 3}", profile_epochs + 3)]
    with pytest.raises(ValueError, match="--epochs must be >= 1"):
        cli.train_command(argparse.Namespace(profile="smoke", dataset="r2r", agent="cma", actions="graph", variant="", seed=0, epochs=0))
