"""The training engine on a tiny stand-in world: schedule sampling, loss masks, metrics, resume bit-identity, CLI errors."""

from __future__ import annotations

import json

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from vlnrepro import metrics
from vlnrepro.agents.action_spaces import action_space
from vlnrepro.io_utils import DataError
from vlnrepro.training import engine, result_files, trainer
from vlnrepro.training.engine import BatchConfig, run_batch

from tiny_world import DEPTH, RGB, VOCAB, TinyWorld


@pytest.fixture(scope="module")
def world() -> TinyWorld:
    return TinyWorld()


def spec(**kw) -> trainer.RunSpec:
    base = trainer.RunSpec("smoke", "r2r", "cma", "graph", epochs=2, batch_size=4, lr=1e-3, max_eval_episodes=4, code="test")
    return replace(base, **kw)


@pytest.fixture(autouse=True)
def _tiny_policy(monkeypatch):
    """Tiny networks and a fixed vocabulary for the stand-in world."""
    from vlnrepro.agents.networks import PolicyConfig

    def cfg(s, w):
        return PolicyConfig(vocab_size=VOCAB, rgb_dim=RGB, depth_dim=DEPTH, modality_dim=8, word_embedding_dim=8, hidden_dim=16,
                            no_language=s.variant == "no-language")

    monkeypatch.setattr(trainer, "policy_config", cfg)


def test_schedule_sampling_ratio_per_epoch() -> None:
    assert [trainer.oracle_ratio(0.75, e) for e in (0, 4, 5, 9, 10)] == [0.75, 0.75, 0.75 ** 2, 0.75 ** 2, 0.75 ** 3]
    assert trainer.oracle_ratio(0.5, 3, decay_every=2) == 0.25
    from vlnrepro.config import load_profile

    t = load_profile("full").training
    assert t.ratio("r2r", "vlnbert") == 0.5 and t.ratio("rxr", "vlnbert") == 0.75 and t.ratio("r2r", "cma") == 0.75
    assert trainer.run_spec("full", "rxr", "vlnbert", "predictor").ratio == 0.75


def test_oracle_batch_succeeds_and_metrics_equal_vlnrepro_metrics(world) -> None:
    tasks = world.tasks("val_seen")
    loss, out = run_batch(tasks, action_space("graph"), world, BatchConfig("oracle"), np.random.default_rng(0))
    assert loss is None and len(out) == len(tasks)
    for o, t in zip(out, tasks):
        assert o.stats["success"] == 1.0 and o.trajectory[-1]["stop"] and not any(e["stop"] for e in o.trajectory[:-1])
        pos = np.array([e["position"] for e in o.trajectory])
        env = world.env("tiny")
        assert o.stats["path_length"] == pytest.approx(metrics.path_length(pos))
        assert o.stats["ndtw"] == pytest.approx(metrics.ndtw(pos, t.reference))
        assert o.stats["distance_to_goal"] == pytest.approx(env.geodesic(pos[-1], t.goal))
    walk = run_batch(tasks[:2], action_space("fixed-select:1"), world, BatchConfig("oracle"), np.random.default_rng(0))[1]
    for o in walk:  # continuous spaces record every 0.25 m sub-step
        pos = np.array([e["position"] for e in o.trajectory])
        assert np.all(np.hypot(*np.diff(pos[:, [0, 2]], axis=0).T) <= 0.25 + 1e-6)


def test_training_loss_only_over_active_steps_and_masks(world) -> None:
    policy = trainer.build_run_policy(spec(), world)
    tasks = world.tasks("train")[:4]
    loss, out = run_batch(tasks, action_space("graph"), world, BatchConfig("network", True, 1.0), np.random.default_rng(0), policy)
    assert loss is not None and torch.isfinite(loss) and loss.requires_grad
    # with ratio 1 the teacher is executed: every episode succeeds, and episodes of different lengths end on their own
    assert all(o.stats["success"] == 1.0 for o in out)
    assert len({o.stats["decisions"] for o in out}) > 1
    loss.backward()
    assert all(p.grad is None or torch.isfinite(p.grad).all() for p in policy.parameters())


def test_kill_and_resume_is_bit_identical(world, tmp_path) -> None:
    s = spec()
    full = trainer.train(s, tmp_path / "a", world, progress=False)
    part = trainer.train(s, tmp_path / "b", world, progress=False, stop_after=1)
    assert part == {"complete": False, "epochs_done": 1}
    resumed = trainer.train(s, tmp_path / "b", world, progress=False)
    assert full["log"][0]["loss"] == resumed["log"][0]["loss"]
    strip = lambda log: [{k: v for k, v in r.items() if k != "seconds"} for r in log]  # noqa: E731
    assert strip(full["log"]) == strip(resumed["log"])
    a = torch.load(tmp_path / "a" / "last.pt", weights_only=True)["model"]
    b = torch.load(tmp_path / "b" / "last.pt", weights_only=True)["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert (tmp_path / "a" / "train_log.csv").read_text().count("\n") == 3
    assert trainer.train(s, tmp_path / "a", world, progress=False) == full  # finished: never repeated


@pytest.mark.parametrize("kill_after", [1, 3])  # inside epoch 0; inside epoch 1 (2 batches of 4 episodes per epoch)
def test_kill_mid_epoch_and_resume_is_bit_identical(world, tmp_path, kill_after) -> None:
    s = spec()
    full = trainer.train(s, tmp_path / "a", world, progress=False)
    part = trainer.train(s, tmp_path / "b", world, progress=False, stop_after_batches=kill_after)
    assert part["complete"] is False and part["in_epoch"] == (kill_after - 1) // 2
    ckpt = torch.load(tmp_path / "b" / "last.pt", weights_only=True)
    assert ckpt["extra"]["in_epoch"]["next"] == 4 and len(ckpt["extra"]["in_epoch"]["losses"]) == 1
    resumed = trainer.train(s, tmp_path / "b", world, progress=False)
    strip = lambda log: [{k: v for k, v in r.items() if k != "seconds"} for r in log]  # noqa: E731
    assert strip(full["log"]) == strip(resumed["log"]) and full["best_epoch"] == resumed["best_epoch"]
    for name in ("last.pt", "best.pt"):
        a = torch.load(tmp_path / "a" / name, weights_only=True)["model"]
        b = torch.load(tmp_path / "b" / name, weights_only=True)["model"]
        assert all(torch.equal(a[k], b[k]) for k in a), name


def test_checkpoints_inside_an_epoch_by_batch_count(world, tmp_path) -> None:
    seen = []
    original = trainer.save_checkpoint

    def spy(path, **kw):
        seen.append((Path(path).name, kw["epoch"], (kw.get("extra") or {}).get("in_epoch", {}).get("next")))
        return original(path, **kw)

    trainer.save_checkpoint = spy
    try:
        trainer.train(spec(epochs=1), tmp_path / "r", world, progress=False, checkpoint=trainer.CheckpointEvery(batches=1, minutes=0))
    finally:
        trainer.save_checkpoint = original
    assert ("last.pt", 0, 4) in seen and seen[-1] == ("last.pt", 1, None)  # one inside the epoch, then the epoch's own


def test_run_folder_refuses_another_spec_and_corrupt_checkpoints(world, tmp_path) -> None:
    trainer.train(spec(epochs=1), tmp_path / "r", world, progress=False)
    with pytest.raises(DataError, match="epochs"):
        trainer.train(spec(epochs=2), tmp_path / "r", world, progress=False)
    (tmp_path / "r" / "best.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(DataError, match="best.pt"):
        trainer.load_trained_policy(tmp_path / "r", world)


def test_trained_greedy_evaluation_writes_result_files(world, tmp_path) -> None:
    trainer.train(spec(epochs=1), tmp_path / "r", world, progress=False)
    s, policy = trainer.load_trained_policy(tmp_path / "r", world)
    per_ep, agg, preds = trainer.evaluate_tasks(world.tasks("val_unseen"), action_space("graph"), world, policy, None, 4, "r2r",
                                                progress=False)
    paths = result_files.write_stats(tmp_path / "r", "val_unseen", per_ep)
    result_files.write_predictions(tmp_path / "r", "val_unseen", preds)
    agg2, per2 = result_files.read_stats(tmp_path / "r", "val_unseen")
    assert set(result_files.STAT_KEYS) <= set(next(iter(per2.values()))) and paths["stats"].exists()
    assert agg2["success"] == pytest.approx(agg["success"])
    assert set(result_files.read_predictions(tmp_path / "r", "val_unseen")) == {str(k) for k in per_ep}


def test_no_language_variant_ignores_the_instruction(world) -> None:
    policy = trainer.build_run_policy(spec(variant="no-language"), world)
    tasks = world.tasks("val_seen")[:2]
    ctx_a = policy.encode_instruction(torch.tensor([[1, 2, 3, 0]]), torch.tensor([[True, True, True, False]]))
    ctx_b = policy.encode_instruction(torch.tensor([[4, 5, 6, 7]]), torch.tensor([[True, True, True, True]]))
    assert torch.equal(ctx_a.words, ctx_b.words) and torch.equal(ctx_a.init_state, ctx_b.init_state)
    assert len(tasks) == 2


def test_spec_names_are_validated() -> None:
    with pytest.raises(ValueError, match="agent"):
        spec(agent="gpt")
    with pytest.raises(ValueError, match="valid|expected|unknown"):
        spec(actions="teleport-everywhere")
    assert spec(actions="fixed-select:1").run_id == "r2r-cma-fixed-select:1-s0"
    assert engine.CONTROL_AGENTS == ("oracle", "random")


def test_paired_comparison_of_released_format_files(tmp_path) -> None:
    import json

    from vlnrepro.training.compare import RELEASED_KEYS, compare_episode_files

    def write(name, success):
        doc = {str(i): {**{k: 0.0 for k in RELEASED_KEYS}, "success": float(s)} for i, s in success.items()}
        (tmp_path / name).write_text(json.dumps(doc))
        return tmp_path / name

    a = write("a.json", {i: i % 4 == 0 for i in range(200)})  # 25 %
    b = write("b.json", {i: i % 4 != 1 for i in range(1, 201)})  # 75 %, one id not in a
    res = compare_episode_files(a, b, "success", 2000, 0)
    assert res.shared == 199 and res.only_a == 1 and res.only_b == 1
    assert res.verdict == "held" and res.interval.lo > 0.3
    assert compare_episode_files(b, a, "success", 2000, 0).verdict == "not held"
    assert compare_episode_files(a, a, "success", 2000, 0).verdict == "inconclusive"
    (tmp_path / "bad.json").write_text(json.dumps({"1": {"success": "yes"}}))
    with pytest.raises(DataError, match="1.success"):
        compare_episode_files(a, tmp_path / "bad.json")


def test_compare_command_prints_interval_and_verdict(tmp_path, capsys) -> None:
    import json

    from vlnrepro.__main__ import main

    for name, rate in (("a.json", 4), ("b.json", 2)):
        (tmp_path / name).write_text(json.dumps({str(i): {"success": float(i % rate == 0), "spl": 0.5} for i in range(400)}))
    assert main(["compare", str(tmp_path / "a.json"), str(tmp_path / "b.json"), "--metric", "success", "--metric", "spl"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("success: B - A = +25.00 [") and out[0].endswith("B > A: held") and "400 shared episodes" in out[0]
    assert out[1].startswith("spl: B - A = +0.00") and out[1].endswith("B > A: inconclusive")
    (tmp_path / "bad.json").write_text(json.dumps({"1": {"success": "yes"}}))
    assert main(["compare", str(tmp_path / "a.json"), str(tmp_path / "bad.json")]) == 1
    assert "bad.json" in capsys.readouterr().err


def test_sliding_variant_switches_only_the_motion_rule() -> None:
    from vlnrepro.training.world import RXR_AGENT, agent_of

    s = spec(dataset="rxr", variant="sliding")
    assert s.run_id == "rxr-cma-graph-sliding-s0" and s.sliding is True and spec(dataset="rxr").sliding is None
    with pytest.raises(ValueError, match="slides already"):
        spec(variant="sliding")  # the R2R agent slides by default
    slid = agent_of("rxr", True)
    assert slid.allow_sliding and not RXR_AGENT.allow_sliding
    assert replace(slid, allow_sliding=False) == RXR_AGENT and agent_of("rxr") == RXR_AGENT == agent_of("rxr", False)

    class World:  # a stand-in with the wrong motion rule for the spec
        agent = RXR_AGENT
    with pytest.raises(ValueError, match="allow_sliding"):
        trainer._check_world(s, World())


def test_rxr_benchmark_has_a_selection_and_a_test_split() -> None:
    from vlnrepro.config import load_profile
    from vlnrepro.data.benchmark_episodes import split_sizes

    sizes = split_sizes(load_profile("smoke"), "rxr")
    assert set(sizes) == {"train", "val_seen", "val_unseen", "test"}
    assert sizes["val_seen"] == sizes["test"] == sizes["val_unseen"] > 0


def test_leaderboard_formats() -> None:
    import json

    preds = {7: [{"position": [0.0, 0.1, 0.2], "heading": 0.5, "stop": False}, {"position": [0.25, 0.1, 0.2], "heading": 0.5, "stop": True}]}
    r2r = json.loads(result_files.leaderboard_text(preds, "r2r"))
    assert list(r2r) == ["7"] and r2r["7"][-1]["stop"] is True and len(r2r["7"]) == 2
    lines = result_files.leaderboard_text(preds, "rxr", {7: 70}).splitlines()
    assert [json.loads(x) for x in lines] == [{"instruction_id": 70, "path": [[0.0, 0.1, 0.2], [0.25, 0.1, 0.2]]}]
    with pytest.raises(ValueError, match="format"):
        result_files.leaderboard_text(preds, "csv")


def test_benchmark_evaluate_runs_every_episode_unless_limited(tmp_path, monkeypatch) -> None:
    import argparse

    from vlnrepro.training import cli, trainer

    limits: list[int] = []

    class _World:
        def __init__(self, *args, **kwargs):
            pass

        def tasks(self, split, tokens="words", limit=0):
            limits.append(limit)
            return []

    def _evaluate_tasks(tasks, *args, **kwargs):
        stats = {"steps_taken": 1, "distance_to_goal": 0.5, "success": 1.0, "oracle_success": 1.0, "path_length": 2.0,
                 "collisions": 0, "spl": 1.0, "ndtw": 1.0, "sdtw": 1.0}
        return {"1": stats}, {}, {"1": [{"position": [0.0, 0.0, 0.0], "heading": 0.0, "stop": True}]}

    monkeypatch.setattr(cli, "World", _World)
    monkeypatch.setattr(trainer, "evaluate_tasks", _evaluate_tasks)
    base = dict(profile="smoke", agent="oracle", dataset="r2r", run=None, actions="lowlevel", eval_actions=None, seed=0,
                split="val_unseen", out=tmp_path, observations=None)
    cli.evaluate_benchmark(argparse.Namespace(**base))
    cli.evaluate_benchmark(argparse.Namespace(**base, limit=5))
    assert limits == [0, 5] and (tmp_path / "stats_ep_ckpt_val_unseen.json").exists()


def test_permuted_instructions_never_keep_their_own_path() -> None:
    from dataclasses import dataclass

    import numpy as np

    from vlnrepro.training.cli import permute_instructions

    @dataclass(frozen=True)
    class _Ep:
        trajectory_id: int

    @dataclass(frozen=True)
    class _Task:
        episode: _Ep
        tokens: np.ndarray

    tasks = [_Task(_Ep(i // 3), np.array([i])) for i in range(30)]  # 10 paths x 3 instructions, like the benchmark
    for seed in range(20):
        out = permute_instructions(tasks, seed)
        donors = [int(t.tokens[0]) for t in out]
        assert sorted(donors) == list(range(30))  # a permutation: every instruction used once
        assert all(d // 3 != i // 3 for i, d in enumerate(donors))  # never the episode's own path
        assert [t.episode for t in out] == [t.episode for t in tasks]
    assert [int(t.tokens[0]) for t in permute_instructions(tasks, 3)] == [int(t.tokens[0]) for t in permute_instructions(tasks, 3)]
    with pytest.raises(ValueError, match="two trajectories"):
        permute_instructions(tasks[:3], 0)


def test_benchmark_evaluate_of_a_run_builds_the_runs_own_world(tmp_path, monkeypatch) -> None:
    import argparse

    from vlnrepro.training import cli, result_files, trainer

    worlds: list[tuple] = []

    class _World:
        def __init__(self, profile, cache, seed, dataset, observations=None, sliding=None):
            worlds.append((dataset, sliding))

        def tasks(self, split, tokens="words", limit=0):
            return []

        def predictor(self):
            return None

    loaded: list[str] = []

    def _load(run_dir, world, which="best"):
        loaded.append(which)
        return cli.run_spec_of(run_dir), None

    def _evaluate_tasks(tasks, *args, **kwargs):
        return {}, {}, {}

    run = tmp_path / "runs" / "rxr-cma-predictor-aug-sliding-s0"
    spec = trainer.RunSpec(profile="smoke", dataset="rxr", agent="cma", actions="predictor-aug", variant="sliding")
    from dataclasses import asdict

    result_files.write_spec(run, asdict(spec))
    monkeypatch.setattr(cli, "World", _World)
    monkeypatch.setattr(cli, "runs_root", lambda profile: tmp_path / "runs")
    monkeypatch.setattr(trainer, "load_trained_policy", _load)
    monkeypatch.setattr(trainer, "evaluate_tasks", _evaluate_tasks)
    args = dict(profile="smoke", agent="cma", dataset="r2r", run=run.name, actions=None, eval_actions="predictor", seed=0,
                split="val_unseen", out=tmp_path / "out", observations=None)
    cli.evaluate_benchmark(argparse.Namespace(**args))  # --dataset left at its default: the run's is used
    assert worlds == [("rxr", True)]  # one World, the run's (an R2R World's vocabulary does not fit an RxR network)
    assert loaded == ["best"] and (tmp_path / "out" / "stats_ep_ckpt_val_unseen_predictor.json").exists()
    cli.evaluate_benchmark(argparse.Namespace(**args, checkpoint="last"))  # the model-selection check: its own split name
    assert loaded == ["best", "last"] and (tmp_path / "out" / "stats_ep_ckpt_val_unseen_predictor_last.json").exists()
    record = json.loads((tmp_path / "out" / cli.PROVENANCE).read_text())  # what each evaluation used, split by split
    assert set(record) == {"val_unseen_predictor", "val_unseen_predictor_last"}
    assert record["val_unseen_predictor_last"] == {"predictor_weights": "", "checkpoint": "last", "permuted": False, "seed": 0,
                                                   "episodes": 0}
    (run / "spec.json").write_text('{"dataset": "rxr", "nonsense": 1}')
    with pytest.raises(ValueError, match="spec.json"):
        cli.evaluate_benchmark(argparse.Namespace(**args))


def test_offloaded_activations_train_the_same_run(world, tmp_path) -> None:
    from vlnrepro.training.offload import offload_activations

    s = spec(agent="vlnbert")
    plain = trainer.train(s, tmp_path / "plain", world, progress=False)
    with offload_activations(tmp_path / "act", min_bytes=0) as stats:
        off = trainer.train(s, tmp_path / "off", world, progress=False)
    assert stats.written > 0  # the run really went through the files
    part = trainer.train(s, tmp_path / "mixed", world, progress=False, stop_after=1)  # a plain start, resumed offloaded
    with offload_activations(tmp_path / "act", min_bytes=0):
        mixed = trainer.train(s, tmp_path / "mixed", world, progress=False)
    assert part["epochs_done"] == 1
    strip = lambda log: [{k: v for k, v in r.items() if k != "seconds"} for r in log]  # noqa: E731
    assert strip(plain["log"]) == strip(off["log"]) == strip(mixed["log"])
    a, b, c = (torch.load(tmp_path / d / "last.pt", weights_only=True)["model"] for d in ("plain", "off", "mixed"))
    assert all(torch.equal(a[k], b[k]) and torch.equal(a[k], c[k]) for k in a)
