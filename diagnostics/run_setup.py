"""What the training probes under diagnostics/ share: a run's arguments, and its World, policy and training episodes
built as `train` builds them (nothing written, the run folder untouched)."""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch


def add_run_arguments(ap: argparse.ArgumentParser, actions: str) -> None:
    """The options that name a run and one process's batches (--profile, --dataset, --agent, --actions, --episodes,
    --batches, --ratio, --seed)."""
    from vlnrepro.config import PROFILES

    ap.add_argument("--profile", default="full", choices=PROFILES)
    ap.add_argument("--dataset", default="r2r", choices=("r2r", "rxr"))
    ap.add_argument("--agent", default="vlnbert", choices=("cma", "vlnbert"))
    ap.add_argument("--actions", default=actions)
    ap.add_argument("--episodes", type=int, default=4, help="episodes per batch (one process's share of 8 is 4)")
    ap.add_argument("--batches", type=int, default=1)
    ap.add_argument("--ratio", type=float, default=0.75, help="teacher-forcing ratio (epoch 0: 0.75)")
    ap.add_argument("--seed", type=int, default=0)


@dataclass
class RunSetup:
    """A run's spec, World, capped action space, (untrained) policy in train mode, predictor, training episodes in a
    seeded order and the roll-out generator."""

    spec: Any
    world: Any
    space: Any
    policy: torch.nn.Module
    predictor: Any
    tasks: list
    order: np.ndarray
    roll: np.random.Generator

    def batch(self, b: int, episodes: int) -> list:
        """The b-th batch of `episodes` training episodes."""
        return [self.tasks[i] for i in self.order[b * episodes:(b + 1) * episodes]]


def build_run(args: argparse.Namespace) -> RunSetup:
    """The run named by the arguments, built as `train` builds it; torch seeded with --seed."""
    from vlnrepro.agents.action_spaces import action_space, capped
    from vlnrepro.config import load_profile
    from vlnrepro.training.cli import cache_dir
    from vlnrepro.training.trainer import build_run_policy, run_spec, tokens_kind
    from vlnrepro.training.world import World

    profile = load_profile(args.profile)
    spec = run_spec(profile, args.dataset, args.agent, args.actions, seed=args.seed)
    world = World(profile, cache_dir(profile.name), 0, spec.dataset, spec.observations, spec.sliding)
    space = capped(action_space(spec.actions), spec.max_actions)
    policy = build_run_policy(spec, world).train()
    predictor = world.predictor() if space.needs_predictor else None
    tasks = world.tasks("train", tokens_kind(spec.agent), 0)
    order = np.random.default_rng([args.seed, 7]).permutation(len(tasks))
    roll = np.random.default_rng([args.seed, 7, 1])
    torch.manual_seed(args.seed)
    return RunSetup(spec, world, space, policy, predictor, tasks, order, roll)
