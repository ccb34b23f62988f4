"""Compact agent checkpoints (vlnrepro.training.compact) on the tiny stand-in world: fp16 trainable tensors, frozen parts
by digest, greedy evaluation as with best.pt, load_trained_policy's fallback to the committed file, the CLI."""

from __future__ import annotations

import shutil
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pytest
import torch

from vlnrepro import artifacts as art
from vlnrepro.agents.action_spaces import action_space
from vlnrepro.io_utils import DataError, atomic_write_json, read_json
from vlnrepro.training import compact, keys, trainer
from vlnrepro.training.checkpoint import load_checkpoint, save_checkpoint

from tiny_world import DEPTH, RGB, VOCAB, TinyWorld


@pytest.fixture(scope="module")
def world() -> TinyWorld:
    return TinyWorld()


def _cfg(s, w):
    """Tiny networks and a fixed vocabulary for the stand-in world (VLN-BERT: one cross-modal layer)."""
    from vlnrepro.agents.networks import PolicyConfig

    return PolicyConfig(vocab_size=VOCAB, rgb_dim=RGB, depth_dim=DEPTH, modality_dim=8, word_embedding_dim=8, hidden_dim=16,
                        bert_cross_layers=1)


@pytest.fixture(autouse=True)
def _tiny_policy(monkeypatch):
    """Every test builds the tiny networks."""
    monkeypatch.setattr(trainer, "policy_config", _cfg)


def spec(**kw) -> trainer.RunSpec:
    base = trainer.RunSpec("smoke", "r2r", "cma", "graph", epochs=1, batch_size=4, lr=1e-3, max_eval_episodes=4, code="test")
    return replace(base, **kw)


@pytest.fixture(scope="module")
def trained(world, tmp_path_factory) -> Path:
    """A CMA run trained for one epoch on the tiny world, at <tmp>/runs/<run_id> (artifacts at <tmp>/artifacts)."""
    s = spec()
    run_dir = tmp_path_factory.mktemp("profile") / "runs" / s.run_id
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(trainer, "policy_config", _cfg)
        trainer.train(s, run_dir, world, progress=False)
    return run_dir


def _copy(run_dir: Path, tmp_path: Path) -> Path:
    """A copy of a run folder at <tmp_path>/runs/<run_id> (its own artifacts folder)."""
    dst = tmp_path / "runs" / run_dir.name
    shutil.copytree(run_dir, dst)
    return dst


def _greedy(world, policy):
    return trainer.evaluate_tasks(world.tasks("val_unseen"), action_space("graph"), world, policy, None, 4, "r2r", progress=False)[0]


def test_compact_round_trip_matches_fp32_greedy_evaluation(world, trained, tmp_path) -> None:
    run_dir = _copy(trained, tmp_path)
    out = compact.compact_path(tmp_path / "artifacts", run_dir.name)
    side = compact.write_compact(run_dir, out, world=world, machine={"cpu": "test"})
    best = load_checkpoint(run_dir / "best.pt")
    assert side["run_id"] == run_dir.name and side["run_key"] == keys.run_key(read_json(run_dir / "spec.json"))
    assert side["dtype"] == "float16" and side["epoch"] == best["epoch"] and side["fp32_digest"] == keys.tensors_digest(best["model"])
    assert side["frozen"]["names"] == [] and side["parameters"]["stored"] == sum(t.numel() for t in best["model"].values())
    tensors, _ = art.load_artifact(out)
    assert {t.dtype for t in tensors.values()} == {torch.float16} and out.stat().st_size < (run_dir / "best.pt").stat().st_size / 4
    entry = art.find_entry(tmp_path / "artifacts", "checkpoint", run_id=run_dir.name)
    assert entry["path"] == f"checkpoints/{run_dir.name}.safetensors" and art.verify_manifest(tmp_path / "artifacts") == []

    _, fp32 = trainer.load_trained_policy(run_dir, world)
    fresh = trainer.build_run_policy(spec(), world)
    compact.load_compact(out, fresh, side["run_key"], listed_in=tmp_path / "artifacts")
    diff = max(float((fresh.state_dict()[n] - t).abs().max()) for n, t in best["model"].items())
    assert 0 < diff == pytest.approx(side["max_abs_rounding"]) and diff < 1e-3  # fp16 rounding, quantified
    assert keys.tensors_digest(fresh.state_dict()) == side["loaded_digest"]
    assert _greedy(world, fresh.eval()) == _greedy(world, fp32)  # identical per-episode results on the tiny case


def test_load_trained_policy_falls_back_to_the_committed_compact(world, trained, tmp_path) -> None:
    run_dir = _copy(trained, tmp_path)
    out = compact.compact_path(tmp_path / "artifacts", run_dir.name)
    side = compact.write_compact(run_dir, out, torch.bfloat16, world)
    (run_dir / "best.pt").unlink()
    (run_dir / "last.pt").unlink()
    s, policy = trainer.load_trained_policy(run_dir, world)
    assert s.run_id == run_dir.name and not policy.training and keys.tensors_digest(policy.state_dict()) == side["loaded_digest"]
    assert side["dtype"] == "bfloat16"
    with pytest.raises(FileNotFoundError):
        trainer.load_trained_policy(run_dir, world, "last")  # only best falls back
    data = bytearray(out.read_bytes())
    data[-1] ^= 1
    out.write_bytes(bytes(data))
    with pytest.raises(DataError, match=r"safetensors.*sha256"):
        trainer.load_trained_policy(run_dir, world)
    art.manifest_path(tmp_path / "artifacts").unlink()
    with pytest.raises(FileNotFoundError):  # not listed: as without any checkpoint
        trainer.load_trained_policy(run_dir, world)


def test_compact_of_another_run_or_network_is_refused(world, trained, tmp_path) -> None:
    run_dir = _copy(trained, tmp_path)
    out = compact.compact_path(tmp_path / "artifacts", run_dir.name)
    compact.write_compact(run_dir, out, world=world)
    with pytest.raises(DataError, match="run_key"):
        compact.load_compact(out, trainer.build_run_policy(spec(), world), run_key="0" * 16)
    with pytest.raises(DataError, match="tensors"):
        compact.load_compact(out, trainer.build_run_policy(spec(actions="lowlevel"), world))
    with pytest.raises(art.ArtifactExists):
        compact.write_compact(run_dir, out, world=world)
    with pytest.raises(ValueError, match="bfloat16"):
        compact._cast("w", torch.tensor([1e6]), torch.float16)


@pytest.fixture(scope="module")
def vlnbert_run(world, tmp_path_factory) -> Path:
    """A VLN-BERT run folder whose best.pt holds perturbed trainable weights (no training: the package's frozen parts)."""
    s = spec(agent="vlnbert")
    run_dir = tmp_path_factory.mktemp("bert") / "runs" / s.run_id
    run_dir.mkdir(parents=True)
    atomic_write_json(run_dir / "spec.json", asdict(s))
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(trainer, "policy_config", _cfg)
        policy = trainer.build_run_policy(s, world)
    g = torch.Generator().manual_seed(1)
    with torch.no_grad():
        for p in policy.parameters():
            if p.requires_grad:
                p.add_(0.01 * torch.randn(p.shape, generator=g))
    opt = torch.optim.AdamW([p for p in policy.parameters() if p.requires_grad])
    save_checkpoint(run_dir / "best.pt", spec_hash=s.key, epoch=1, model=policy, optimizer=opt,
                    rng=np.random.default_rng(0), log=[])
    return run_dir


def test_vlnbert_frozen_word_embeddings_are_referenced_by_digest(world, vlnbert_run, tmp_path) -> None:
    out = compact.compact_path(tmp_path / "artifacts", vlnbert_run.name)
    side = compact.write_compact(vlnbert_run, out, world=world)
    assert side["frozen"]["names"] == ["bert.embeddings.word_embeddings.weight"]
    frozen, stored = side["parameters"]["frozen"], side["parameters"]["stored"]
    assert frozen == 30522 * 384 and 0.45 < frozen / (frozen + stored) < 0.55  # about half of the tiny VLN-BERT is frozen
    assert out.stat().st_size < 2.1 * stored + 1e5  # fp16 trainable values only
    policy = trainer.build_run_policy(spec(agent="vlnbert"), world)
    compact.load_compact(out, policy, side["run_key"])
    best = load_checkpoint(vlnbert_run / "best.pt")["model"]
    assert torch.equal(policy.state_dict()["bert.embeddings.word_embeddings.weight"], best["bert.embeddings.word_embeddings.weight"])
    from_compact = _greedy(world, policy.eval())
    policy.load_state_dict(best)
    assert from_compact == _greedy(world, policy)  # the same greedy episodes as the fp32 best.pt
    with torch.no_grad():
        policy.bert.embeddings["word_embeddings"].weight[5, 0] += 1.0  # as if built from another pretrained package
    with pytest.raises(DataError, match="frozen.sha256"):
        compact.load_compact(out, policy)


def test_frozen_tensor_changed_in_best_pt_cannot_be_dropped(world, vlnbert_run, tmp_path) -> None:
    run_dir = tmp_path / "runs" / vlnbert_run.name
    run_dir.mkdir(parents=True)
    shutil.copy(vlnbert_run / "spec.json", run_dir / "spec.json")
    ckpt = load_checkpoint(vlnbert_run / "best.pt")
    ckpt["model"]["bert.embeddings.word_embeddings.weight"][0, 0] += 1.0
    torch.save({**ckpt, "optimizer": {}}, run_dir / "best.pt")
    with pytest.raises(DataError, match=r"best\.pt.*word_embeddings"):
        compact.write_compact(run_dir, compact.compact_path(tmp_path / "artifacts", run_dir.name), world=world)


def test_compact_checkpoint_and_verify_artifacts_commands(world, trained, tmp_path, monkeypatch, capsys) -> None:
    from vlnrepro.__main__ import main

    root = tmp_path / "results" / "smoke"
    _copy(trained, root)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(trainer, "run_world", lambda s, cache_dir=None: world)
    assert main(["compact-checkpoint", "--profile", "smoke", "--run", trained.name]) == 0
    assert main(["compact-checkpoint", "--profile", "smoke", "--all"]) == 0  # already the compact of its best.pt
    assert "up to date" in capsys.readouterr().out
    assert main(["verify-artifacts", "--profile", "smoke"]) == 0
    path = root / "artifacts" / "checkpoints" / f"{trained.name}.safetensors"
    path.write_bytes(path.read_bytes() + b"\x00")
    assert main(["verify-artifacts", "--profile", "smoke"]) == 1
    assert f"{trained.name}.safetensors" in capsys.readouterr().err
