"""Data-parallel training (vlnrepro.training.distributed): two gloo processes, each running its house's episodes of
every batch, end with the parameters of one process trained on the whole batches."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from vlnrepro.agents.networks import PolicyConfig
from vlnrepro.io_utils import DataError
from vlnrepro.training import distributed, trainer

from tiny_world import DEPTH, RGB, VOCAB, TinyWorld

HOUSES = ("tiny-a", "tiny-b")
# teacher forcing (ratio 1) and no dropout: the rollouts do not depend on which process draws the random numbers
SPEC = trainer.RunSpec("smoke", "r2r", "cma", "graph", epochs=2, batch_size=4, lr=1e-3, ratio=1.0, max_eval_episodes=4, code="test")


def _policy_config(spec, world) -> PolicyConfig:
    return PolicyConfig(vocab_size=VOCAB, rgb_dim=RGB, depth_dim=DEPTH, modality_dim=8, word_embedding_dim=8, hidden_dim=16,
                        dropout=0.0)


def _train(run_dir: Path, spec: trainer.RunSpec = SPEC) -> dict:
    trainer.policy_config = _policy_config  # this process only (the workers are fresh interpreters)
    return trainer.train(spec, run_dir, TinyWorld(HOUSES), progress=False)


def _worker(rank: int, size: int, init_file: str, run_dir: str, spec: trainer.RunSpec = SPEC) -> None:
    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank, world_size=size)
    try:
        assert distributed.current() == distributed.Group(rank, size)
        _train(Path(run_dir), spec)
        dist.barrier()  # leave together: a rank destroying the group while its peer still talks aborts gloo (SIGABRT, seen once in CI)
    finally:
        dist.destroy_process_group()


def _params(run_dir: Path) -> dict[str, torch.Tensor]:
    return torch.load(run_dir / "last.pt", weights_only=True)["model"]


@pytest.fixture(autouse=True)
def _restore_policy_config():
    original = trainer.policy_config
    yield
    trainer.policy_config = original


def test_houses_are_dealt_round_robin_and_batches_split_by_house() -> None:
    owners = distributed.house_owners(["c", "a", "b", "a"], 2)
    assert owners == {"a": 0, "b": 1, "c": 0}
    tasks = TinyWorld(HOUSES).tasks("train")
    own = distributed.house_owners([t.episode.scene_id for t in tasks], 2)
    parts = [distributed.mine(tasks, own, distributed.Group(r, 2)) for r in range(2)]
    assert sorted(t.episode.episode_id for p in parts for t in p) == sorted(t.episode.episode_id for t in tasks)
    assert all(len({t.episode.scene_id for t in p}) == 1 for p in parts)
    assert distributed.mine(tasks, own, distributed.SINGLE) == tasks


@pytest.mark.parametrize("batch_size", [4, 1])  # 4: both processes in every batch; 1: one of them idle in each
def test_two_processes_match_one_process_on_the_whole_batches(tmp_path, batch_size) -> None:
    spec = replace(SPEC, batch_size=batch_size)
    one = _train(tmp_path / "one", spec)
    mp.spawn(_worker, args=(2, str(tmp_path / "init"), str(tmp_path / "two"), spec), nprocs=2, join=True)
    two = trainer.read_json(tmp_path / "two" / "result.json")
    a, b = _params(tmp_path / "one"), _params(tmp_path / "two")
    assert set(a) == set(b)
    # the candidate scores are softmaxed over candidates, so the key bias adds one constant to every score: its
    # gradient is zero up to rounding, which Adam scales to lr-sized steps of either sign - compared loosely
    noise = {"key.bias"}
    differ = [k for k in a if not torch.allclose(a[k], b[k], atol=1e-5, rtol=1e-4) and k not in noise]
    assert not differ, f"parameters differ after data-parallel training: {differ}"
    assert all(torch.allclose(a[k], b[k], atol=spec.epochs * 8 / batch_size * spec.lr) for k in noise)
    start = trainer.build_run_policy(spec, TinyWorld(HOUSES)).state_dict()
    assert sum(not torch.allclose(start[k], b[k], atol=1e-4) for k in b) > len(b) // 2  # training did move them
    for ra, rb in zip(one["log"], two["log"]):
        assert rb["loss"] == pytest.approx(ra["loss"], rel=1e-4)
        assert (rb["val_seen_sr"], rb["val_seen_spl"]) == pytest.approx((ra["val_seen_sr"], ra["val_seen_spl"]))
    assert two["best_epoch"] == one["best_epoch"]
    ranks = torch.load(tmp_path / "two" / "last.pt", weights_only=True)["extra"]["ranks"]
    assert len(ranks) == 2 and ranks[0]["numpy"] != ranks[1]["numpy"]


def test_resuming_with_another_number_of_processes_is_refused(tmp_path) -> None:
    mp.spawn(_worker, args=(2, str(tmp_path / "init"), str(tmp_path / "two")), nprocs=2, join=True)
    (tmp_path / "two" / "result.json").unlink()  # pretend the run was cut off after its last checkpoint
    with pytest.raises(DataError, match="extra.ranks"):
        _train(tmp_path / "two")
