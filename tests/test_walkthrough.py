"""The agent walkthrough's step recorder (vlnrepro.experiments.walkthrough) on a tiny stand-in world: its rollouts are
the engine's, its metric terms are vlnrepro.metrics', its sub-step kinds and run choice are right."""

from __future__ import annotations

import math
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pytest
import torch

from vlnrepro.agents.action_spaces import action_space
from vlnrepro.agents.candidates import view_candidates
from vlnrepro.agents.execution import execute
from vlnrepro.agents.networks import PolicyConfig, build_policy
from vlnrepro.experiments import walkthrough as wk
from vlnrepro.training.world import EpisodeTask

import tiny_world
from tiny_world import DEPTH, RGB, VOCAB


class TinyWorld(tiny_world.TinyWorld):
    """The tests' tiny room with three episodes that carry reference lengths and a midpoint on their paths."""

    def tasks(self, split: str = "val_unseen", tokens: str = "words", limit: int = 0) -> list[EpisodeTask]:
        out = [self.task(i, a, b, reference=True, midpoint=True) for i, (a, b) in enumerate(tiny_world.PAIRS[:3])]
        return out[: limit or None]


@pytest.fixture(scope="module")
def world() -> TinyWorld:
    return TinyWorld()


def tiny_policy(head: str):
    torch.manual_seed(0)
    return build_policy("cma", head, PolicyConfig(vocab_size=VOCAB, rgb_dim=RGB, depth_dim=DEPTH, modality_dim=8, word_embedding_dim=8,
                                                  hidden_dim=16)).eval()


@pytest.mark.parametrize("actions", ["graph", "fixed-select:1", "lowlevel"])
def test_oracle_record_equals_the_engine_and_metrics(world, actions) -> None:
    task = world.tasks()[0]
    rec = wk.record_episode(world, task, actions, agent="oracle")
    assert wk.engine_check(rec, world, agent="oracle")["equal"].all()
    steps = wk.metric_steps(rec, world.env("tiny"))
    assert steps["equal"].all() and steps.loc["SR", "value"] == 1.0
    assert len(rec.decisions) == rec.stats["decisions"] and all(d.choice == d.oracle for d in rec.decisions)
    assert rec.decisions[-1].is_stop


@pytest.mark.parametrize("actions, head", [("graph", "select"), ("fixed-select:1", "select"), ("lowlevel", "lowlevel")])
def test_network_record_equals_the_engine_and_keeps_attention(world, actions, head) -> None:
    policy = tiny_policy(head)
    for task in world.tasks()[:2]:
        rec = wk.record_episode(world, task, actions, policy)
        assert wk.engine_check(rec, world, policy)["equal"].all()
        d = rec.decisions[0]
        assert d.lang_attn is not None and len(d.lang_attn) == 3 and math.isclose(float(d.lang_attn.sum()), 1.0, rel_tol=1e-5)
        assert math.isclose(float(d.probs.sum()), 1.0, rel_tol=1e-5) and int(np.argmax(d.probs)) == d.choice
        if head == "select":
            assert len(d.probs) == d.candidates.k + 1 and len(d.open) == len(d.ends) == len(d.reach) == d.candidates.k
        table = wk.decision_table(rec)
        assert len(table) == len(rec.decisions) and table["substeps"].sum() == len(rec.trajectory) - 1


def test_substep_kinds_tell_free_slid_and_blocked(world) -> None:
    env = world.env("tiny")
    space = action_space("fixed-select:1")
    env.teleport(np.array([1.0, 0.0, 0.5]), 0.0)  # 0.5 m from the z = 0 wall
    obs = world.observe("tiny", env)
    straight = execute(space, env, view_candidates(obs, 1.0), 0)  # 1 m straight into the wall
    kinds = wk.substep_kinds(obs.position, straight)
    assert kinds[0] == "free" and "blocked" in kinds
    env.teleport(np.array([1.0, 0.0, 0.5]), 0.0)
    slant = execute(space, env, view_candidates(obs, 1.0), 1)  # 30 deg to the right of the wall's normal: slides
    assert "slid" in wk.substep_kinds(obs.position, slant)
    assert sum(k != "free" for k in wk.substep_kinds(obs.position, slant)) == sum(slant.collisions)


def test_pick_episode_is_the_median_length(world) -> None:
    tasks = world.tasks()
    lengths = sorted(t.episode.geodesic_distance for t in tasks)
    assert wk.pick_episode(tasks).episode.geodesic_distance == lengths[1]


def test_walkthrough_policy_uses_a_capped_separate_run_outside_smoke(world, tmp_path, monkeypatch) -> None:
    from vlnrepro.config import load_profile
    from vlnrepro.training import trainer

    calls = []
    monkeypatch.setattr(trainer, "train", lambda spec, run_dir, w, progress=True: calls.append((spec, Path(run_dir))) or {})
    monkeypatch.setattr(trainer, "load_trained_policy", lambda run_dir, w, which="best": (None, "policy"))
    policy, info = wk.walkthrough_policy(load_profile("full"), tmp_path, world, "cma", "lowlevel")
    spec, run_dir = calls[0]
    assert policy == "policy" and run_dir == tmp_path / "runs" / "walkthrough-r2r-cma-lowlevel-s0"
    assert spec.epochs == 1 and spec.max_train_episodes == wk.CAPPED_LONG_TRAIN_EPISODES == wk.capped_episodes("cma", "lowlevel")
    assert wk.capped_episodes("vlnbert", "predictor-aug") == wk.CAPPED_TRAIN_EPISODES["vlnbert"]
    calls.clear()
    wk.walkthrough_policy(load_profile("smoke"), tmp_path, world, "cma", "lowlevel")  # smoke: the profile's own run
    assert calls[0][1] == tmp_path / "runs" / "r2r-cma-lowlevel-s0" and calls[0][0] == trainer.run_spec("smoke", "r2r", "cma", "lowlevel")


def test_a_stale_or_weightless_stand_in_is_retrained(world, tmp_path, monkeypatch) -> None:
    from vlnrepro.config import load_profile
    from vlnrepro.io_utils import atomic_write_json
    from vlnrepro.training import trainer

    seen = []
    monkeypatch.setattr(trainer, "train", lambda spec, run_dir, w, progress=True: seen.append(sorted(p.name for p in Path(run_dir).glob("*"))) or {})
    monkeypatch.setattr(trainer, "load_trained_policy", lambda run_dir, w, which="best": (None, "policy"))
    stand_in = tmp_path / "runs" / "walkthrough-r2r-cma-lowlevel-s0"
    spec = replace(trainer.run_spec("full", "r2r", "cma", "lowlevel"), epochs=1, max_train_episodes=wk.capped_episodes("cma", "lowlevel"),
                   max_eval_episodes=wk.CAPPED_EVAL_EPISODES)
    cases = [(replace(spec, lr=spec.lr * 10), False, []),  # another spec (a changed learning rate): removed
             (spec, False, []),  # finished without weights (a fresh clone): removed
             (spec, True, ["best.pt", "result.json", "spec.json"])]  # usable: kept
    for doc, weights, expected in cases:
        stand_in.mkdir(parents=True, exist_ok=True)
        atomic_write_json(stand_in / "spec.json", asdict(doc))
        atomic_write_json(stand_in / "result.json", {"best": {}})
        if weights:
            (stand_in / "best.pt").write_bytes(b"weights")
        wk.walkthrough_policy(load_profile("full"), tmp_path, world, "cma", "lowlevel")
        assert seen[-1] == expected


def test_bert_labels_keep_special_tokens() -> None:
    assert wk.bert_labels(np.array([101, 2735, 2187, 102, 0, 0])) == ["[CLS]", "turn", "left", "[SEP]"]
