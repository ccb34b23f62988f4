"""Golden behaviour cases: small trainings and evaluations on the tiny stand-in world whose outputs are recorded.

Each case returns plain JSON values: per-epoch training logs (loss, schedule-sampling ratio, model-selection SR / SPL),
the loss and per-episode stats of one training batch from a fresh network, a digest and a float summary of the trained
tensors, and a greedy evaluation (per-episode stats: decisions, collisions, metrics; every predictions entry: position,
heading, stop). `tests/golden/regenerate.py` writes them to `tests/golden/data/<case>.json` with the behaviour versions
(vlnrepro.training.keys) and the machine they were made on; `test_golden.py` compares.
"""

from __future__ import annotations

import tempfile
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np
import torch

from vlnrepro.agents.action_spaces import action_space, capped
from vlnrepro.agents.networks import PolicyConfig
from vlnrepro.environment import RXR_AGENT, Env
from vlnrepro.training import trainer
from vlnrepro.training.engine import BatchConfig, run_batch
from vlnrepro.training.keys import tensors_digest

from tiny_world import DEPTH, RGB, VOCAB, TinyWorld

HOUSES = ("tiny-a", "tiny-b")
MAX_ACTIONS = 40  # low-level step cap of the cases (the tiny room's episodes need ~5-20 steps)


def policy_config(spec: trainer.RunSpec, world: Any) -> PolicyConfig:
    """Tiny networks for the stand-in world (VLN-BERT: the real MiniLM, one cross layer, language without gradients)."""
    return PolicyConfig(vocab_size=VOCAB, rgb_dim=RGB, depth_dim=DEPTH, modality_dim=8, word_embedding_dim=8, hidden_dim=16,
                        action_dim=8, bert_cross_layers=1, language_no_grad=True, no_language=spec.variant == "no-language")


@contextmanager
def tiny_networks() -> Iterator[None]:
    """trainer.policy_config set to the tiny networks while a case runs."""
    original = trainer.policy_config
    trainer.policy_config = policy_config
    try:
        yield
    finally:
        trainer.policy_config = original


def spec(agent: str, actions: str, **kw: Any) -> trainer.RunSpec:
    """A 2-epoch run spec of the stand-in world."""
    base = trainer.RunSpec("golden", "r2r", agent, actions, epochs=2, batch_size=4, lr=1e-3, max_eval_episodes=4,
                           max_actions=MAX_ACTIONS if action_space(actions).kind == "lowlevel" else 0, code="golden")
    return replace(base, **kw)


def _trajectory(entries: list[dict[str, Any]]) -> list[list[float]]:
    """Predictions entries as [x, y, z, heading, stop] rows."""
    return [[*map(float, e["position"]), float(e["heading"]), float(bool(e["stop"]))] for e in entries]


def evaluation(world: Any, space_name: str, max_actions: int, agent: str = "network", policy: Any = None,
               seed: int = 0) -> dict[str, Any]:
    """Greedy per-episode stats and trajectories of the world's val_unseen tasks."""
    space = capped(action_space(space_name), max_actions)
    per_episode, _, predictions = trainer.evaluate_tasks(world.tasks("val_unseen"), space, world, policy, None, 4, "r2r", agent,
                                                         seed, progress=False)
    return {str(e): {"stats": per_episode[e], "trajectory": _trajectory(predictions[e])} for e in sorted(per_episode)}


def one_batch(world: Any, s: trainer.RunSpec) -> dict[str, Any]:
    """Loss and per-episode stats of one training batch (schedule sampling at the spec's ratio) from a fresh network."""
    policy = trainer.build_run_policy(s, world).train()
    space = capped(action_space(s.actions), s.max_actions)
    loss, outcomes = run_batch(world.tasks("train")[: s.batch_size], space, world, BatchConfig("network", True, s.ratio, "r2r"),
                               np.random.default_rng([s.seed, 7, 1]), policy, None)
    return {"loss": float(loss.detach()), "episodes": {str(o.episode_id): {"stats": o.stats, "trajectory": _trajectory(o.trajectory)}
                                                      for o in outcomes}}


def _tensors(run_dir: Path) -> dict[str, Any]:
    """Digest and float summary (sum of |w| per tensor) of a run's trained weights (last.pt)."""
    state = torch.load(run_dir / "last.pt", weights_only=True)["model"]
    return {"digest": tensors_digest(state), "abs_sums": {k: float(v.double().abs().sum()) for k, v in sorted(state.items())}}


def trained(agent: str, actions: str, **kw: Any) -> dict[str, Any]:
    """One batch, a 2-epoch training and its greedy evaluation of an agent on an action space."""
    s = spec(agent, actions, **kw)
    world = TinyWorld()
    with tiny_networks(), tempfile.TemporaryDirectory() as tmp:
        torch.manual_seed(0)
        batch = one_batch(world, s)
        result = trainer.train(s, Path(tmp) / "run", world, progress=False)
        _, policy = trainer.load_trained_policy(Path(tmp) / "run", world, "last")
        out = {"batch": batch, "log": [{k: v for k, v in r.items() if k != "seconds"} for r in result["log"]],
               "best_epoch": result["best_epoch"], "tensors": _tensors(Path(tmp) / "run"),
               "evaluation": evaluation(world, actions, s.max_actions, policy=policy)}
    return out


class NoSlideWorld(TinyWorld):
    """The tiny world with the RxR body (no sliding along walls)."""

    def env(self, scene_id: str, slot: int = 0) -> Env:
        key = (scene_id, slot)
        if key not in self.envs:
            self.envs[key] = Env(self.scene, RXR_AGENT)
        return self.envs[key]


def controls() -> dict[str, Any]:
    """The oracle and the random agent on the graph and low-level spaces (greedy evaluation, seeded)."""
    world = TinyWorld()
    return {f"{agent}:{space}": evaluation(world, space, MAX_ACTIONS if space == "lowlevel" else 0, agent=agent, seed=3)
            for agent in ("oracle", "random") for space in ("graph", "lowlevel")}


def sliding() -> dict[str, Any]:
    """Forward steps into the tiny room's wall at 30 degrees, with and without sliding (positions, collisions), and the
    random low-level agent's evaluation in both bodies."""
    from vlnrepro.environment.agent import MOVE_FORWARD

    out: dict[str, Any] = {}
    for name, world in (("sliding", TinyWorld()), ("no_sliding", NoSlideWorld())):
        env = world.env("tiny")
        env.teleport(np.array([4.5, 0.0, 1.5]), -np.pi / 2 - np.pi / 6)  # facing +x (the far wall), 30 deg off its normal
        steps = []
        for _ in range(10):
            env.step(MOVE_FORWARD, render=False)
            steps.append([*map(float, env.state.position), float(env.previous_step_collided)])
        out[name] = {"wall": steps, "random": evaluation(world, "lowlevel", MAX_ACTIONS, agent="random", seed=5)}
    return out


def _worker(rank: int, size: int, init_file: str, run_dir: str) -> None:
    """One process of the 2-process gloo training."""
    import torch.distributed as dist

    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank, world_size=size)
    try:
        with tiny_networks():
            trainer.train(spec("cma", "graph"), Path(run_dir), TinyWorld(HOUSES), progress=False)
        dist.barrier()
    finally:
        dist.destroy_process_group()


def distributed_2proc() -> dict[str, Any]:
    """A 2-epoch CMA training over two gloo processes (each its house's episodes of every batch)."""
    import torch.multiprocessing as mp

    from vlnrepro.io_utils import read_json

    with tempfile.TemporaryDirectory() as tmp:
        mp.spawn(_worker, args=(2, str(Path(tmp) / "init"), str(Path(tmp) / "run")), nprocs=2, join=True)
        result = read_json(Path(tmp) / "run" / "result.json")
        return {"log": [{k: v for k, v in r.items() if k != "seconds"} for r in result["log"]], "best_epoch": result["best_epoch"],
                "tensors": _tensors(Path(tmp) / "run")}


CASES: dict[str, Callable[[], dict[str, Any]]] = {
    "cma_select": lambda: trained("cma", "graph"),
    "cma_lowlevel": lambda: trained("cma", "lowlevel"),
    "vlnbert_select": lambda: trained("vlnbert", "graph", lr=1e-4),
    "vlnbert_lowlevel": lambda: trained("vlnbert", "lowlevel", lr=1e-4),
    "controls": controls,
    "sliding": sliding,
    "distributed_2proc": distributed_2proc,
}
