"""Rollouts of a batch of episodes side by side, for every agent: a network (trained or training), the oracle, random.

One loop for all: at each decision every live episode observes (panorama features), builds its candidates (select
spaces), asks its teacher (vlnrepro.agents.oracles.Oracle) for the oracle action when the oracle agent or training
needs it, and the agent chooses:
- `oracle`: the teacher's action; `random`: uniform over candidates + STOP / the 4 low-level actions;
- a network: logits from `Policy.act` on the padded batch; in training the cross-entropy to the teacher is
  accumulated over active episode-steps and the executed action is the teacher's with probability `ratio`
  (schedule sampling), else the network's argmax; in evaluation the argmax (greedy).
The choice is executed through the env (vlnrepro.agents.execution), recording every 0.25 m sub-step, so the
trajectory is the predictions-file list (docs/experiments.md §5). Metrics come from vlnrepro.metrics only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np
import torch

from vlnrepro import metrics
from vlnrepro.agents.action_spaces import ActionSpace
from vlnrepro.agents.candidates import build_candidates, nearest_node
from vlnrepro.agents.execution import ExecutionResult, execute
from vlnrepro.agents.networks import Policy, candidate_to_logit_index, logit_to_candidate_index, pad_candidates
from vlnrepro.agents.oracles import Oracle, snapped_geodesic
from vlnrepro.agents.random_policy import random_action
from vlnrepro.agents.rollout import Tally, record_decision, trajectory_entry
from vlnrepro.agents.types import LOWLEVEL, N_VIEWS, SELECT, Candidates, Observation
from vlnrepro.data.episodes import episode_record
from vlnrepro.environment import Env
from vlnrepro.training.world import EpisodeTask

CONTROL_AGENTS = ("oracle", "random")


@dataclass(kw_only=True)
class Live(Tally):
    """One episode in flight: its Tally (trajectory, node, counters, previous choice) and what runs it."""

    task: EpisodeTask
    env: Env
    oracle: Oracle
    graph: Any


@dataclass(frozen=True)
class EpisodeOutcome:
    """What an episode left: its predictions entries, per-episode stats (result-file keys) and counters."""

    episode_id: Any
    trajectory: list[dict[str, Any]]
    stats: dict[str, Any]


def start(task: EpisodeTask, env: Env, space: ActionSpace, graph: Any, dataset: str) -> Live:
    """Reset the env to the episode's start and set up its teacher."""
    env.reset(episode_record(task.episode), render=False)
    s = env.state
    node = nearest_node(graph, s.position, env.navmesh) if space.needs_graph else None
    oracle = Oracle(space, env, task.goal, graph=graph, reference_path=task.reference, dataset=dataset)
    return Live([trajectory_entry(s.position, s.heading)], node, task=task, env=env, oracle=oracle, graph=graph)


def episode_stats(live: Live) -> dict[str, Any]:
    """Result-file keys of a finished episode (vlnrepro.metrics: geodesic NE / OSR — a slide's end just off the walkable
    cells snapped back as the oracles do, so NE is not inf there — Euclidean TL / nDTW)."""
    positions = np.array([e["position"] for e in live.trajectory], float)
    env, goal = live.env, live.task.goal
    m = metrics.episode_metrics(positions, live.task.reference, goal, env.geodesic(positions[0], goal),
                                called_stop=live.stopped, dist=snapped_geodesic(env), dtw_dist=None)
    return {"steps_taken": live.actions, "distance_to_goal": m["NE"], "success": m["SR"], "oracle_success": m["OSR"],
            "path_length": m["TL"], "collisions": live.collisions, "spl": m["SPL"], "ndtw": m["nDTW"], "sdtw": m["SDTW"],
            "decisions": live.decisions, "escapes": live.escapes}


@dataclass(frozen=True)
class BatchConfig:
    """How a batch is run: agent kind, training (loss + schedule sampling) or greedy evaluation."""

    agent: str  # "oracle" | "random" | "network"
    training: bool = False
    ratio: float = 0.0  # probability of executing the teacher's action while training
    dataset: str = "r2r"


def run_batch(tasks: Sequence[EpisodeTask], space: ActionSpace, world: Any, cfg: BatchConfig, rng: np.random.Generator,
              policy: Policy | None = None, predictor: Any = None,
              observe: Callable[[str, Env], Observation] | None = None) -> tuple[torch.Tensor | None, list[EpisodeOutcome]]:
    """Run the episodes side by side (module doc); returns (mean cross-entropy over active steps or None, outcomes)."""
    if observe is None:  # controls on spaces without the predictor need no features: skip rendering
        observe = world.observe if (policy is not None or space.needs_predictor) else _blank
    lives: list[Live] = []
    for t in tasks:
        slot = sum(lv.task.episode.scene_id == t.episode.scene_id for lv in lives)  # same house: a separate env
        env = world.env(t.episode.scene_id, slot)
        graph = world.graph(t.episode.scene_id, space.graph)
        lives.append(start(t, env, space, graph, cfg.dataset))
    row_of = {id(lv): i for i, lv in enumerate(lives)}
    ctx = state = None
    if policy is not None:
        tokens = torch.as_tensor(np.stack([lv.task.tokens for lv in lives]), dtype=torch.long)
        ctx, state = policy.encode_instruction(tokens, tokens != 0), policy.initial_state(len(lives))
    losses: list[torch.Tensor] = []
    n_terms = 0
    for _ in range(space.max_steps):
        live = [lv for lv in lives if not lv.done]
        if not live:
            break
        obs = [observe(lv.task.episode.scene_id, lv.env) for lv in live]
        heatmaps = _heatmaps(space, obs, predictor)
        cands = [_candidates(space, o, lv, predictor, cfg, rng, hm) for o, lv, hm in zip(obs, live, heatmaps)]
        # the teacher acts for the oracle agent and for training; a greedy network or the random agent never reads it
        teacher = [lv.oracle.act(c, lv.node) for lv, c in zip(live, cands)] if cfg.agent == "oracle" or cfg.training else []
        choices = teacher if cfg.agent == "oracle" else [random_action(space, c, rng) for c in cands] if cfg.agent == "random" else None
        if policy is not None:
            logits, state = _act(policy, ctx, state, lives, live, obs, cands)
            if cfg.training:
                target = _targets(space, live, teacher, cands, logits.shape[1] - 1)
                rows = torch.as_tensor([row_of[id(lv)] for lv in live])
                losses.append(torch.nn.functional.cross_entropy(logits[rows], target, reduction="sum"))
                n_terms += len(live)
            greedy = _greedy(space, logits, row_of, live, cands)
            if cfg.training:
                choices = [t if rng.random() < cfg.ratio else g for t, g in zip(teacher, greedy)]
            else:
                choices = greedy
        for lv, c, choice in zip(live, cands, choices):
            advance(lv, space, c, int(choice))
    for lv in lives:
        if not lv.done:
            lv.done = True  # cut off by the step limit: no STOP, no success
    loss = torch.stack(losses).sum() / max(n_terms, 1) if losses else None
    outcomes = [EpisodeOutcome(lv.task.episode.episode_id, lv.trajectory, episode_stats(lv)) for lv in lives]
    return loss, outcomes


def _blank(scene_id: str, env: Env) -> Observation:
    """All-zero features at the env's pose (for the oracle / random agents, which never read them)."""
    s = env.state
    z = np.zeros((N_VIEWS, 1), np.float32)
    return Observation(z, z, s.position, s.heading)


def _heatmaps(space: ActionSpace, obs: list[Observation], predictor: Any) -> list[np.ndarray | None]:
    """The predictor's heatmaps of every live episode's panorama in one batched pass (Nones without the predictor)."""
    if not space.needs_predictor or predictor is None:
        return [None] * len(obs)
    feats = [{"rgb": o.rgb, "depth": o.depth} for o in obs]
    if hasattr(predictor, "heatmaps_of"):  # memoized (training.world.MemoizedPredictor)
        return list(predictor.heatmaps_of(feats))
    return list(predictor.heatmaps({"rgb": np.stack([f["rgb"] for f in feats]), "depth": np.stack([f["depth"] for f in feats])}))


def _candidates(space: ActionSpace, obs: Observation, lv: Live, predictor: Any, cfg: BatchConfig,
                rng: np.random.Generator, heatmap: np.ndarray | None = None) -> Candidates | None:
    """The episode's candidates at this decision (None for low-level spaces)."""
    if space.kind != SELECT:
        return None
    return build_candidates(space, obs, graph=lv.graph, node=lv.node, navmesh=lv.env.navmesh, predictor=predictor,
                            heatmap=heatmap, training=cfg.training, rng=rng)


def _act(policy: Policy, ctx: Any, state: Any, lives: list[Live], live: list[Live], obs: list[Observation],
         cands: list[Candidates | None]) -> tuple[torch.Tensor, Any]:
    """One network step for the whole batch (finished episodes padded and inactive)."""
    b = len(lives)
    index = {id(lv): i for i, lv in enumerate(live)}
    view_dim = obs[0].views.shape[1]
    views = torch.zeros(b, obs[0].views.shape[0], view_dim)
    active = torch.zeros(b, dtype=torch.bool)
    for i, lv in enumerate(lives):
        if id(lv) in index:
            views[i] = torch.from_numpy(obs[index[id(lv)]].views)
            active[i] = True
    if policy.head == SELECT:
        feats = [cands[index[id(lv)]].features if id(lv) in index else np.zeros((1, view_dim + 64), np.float32) for lv in lives]
        cand, mask = pad_candidates(feats)
        prev = torch.stack([torch.as_tensor(lv.prev if lv.prev is not None else np.zeros(view_dim + 64, np.float32)) for lv in lives])
        logits, state, _ = policy.act(ctx, state, views, cand, mask, prev.float(), active)
    else:
        prev = torch.as_tensor([int(lv.prev or 0) for lv in lives], dtype=torch.long)
        logits, state, _ = policy.act(ctx, state, views, None, None, prev, active)
    return logits, state


def _targets(space: ActionSpace, live: list[Live], teacher: list[int], cands: list[Candidates | None], kmax: int) -> torch.Tensor:
    """Teacher actions as logit columns (select: STOP -> Kmax)."""
    t = torch.as_tensor(teacher, dtype=torch.long)
    if space.kind == LOWLEVEL:
        return t
    k = torch.as_tensor([c.k for c in cands], dtype=torch.long)
    return candidate_to_logit_index(t, k, kmax)


def _greedy(space: ActionSpace, logits: torch.Tensor, row_of: dict[int, int], live: list[Live], cands: list[Candidates | None]) -> list[int]:
    """Argmax choice of each live episode (select: as an index into its Candidates; row_of: id(live) -> batch row)."""
    rows = torch.as_tensor([row_of[id(lv)] for lv in live])
    best = logits.detach()[rows].argmax(dim=1)
    if space.kind == LOWLEVEL:
        return best.tolist()
    k = torch.as_tensor([c.k for c in cands], dtype=torch.long)
    return logit_to_candidate_index(best, k, logits.shape[1] - 1).tolist()


def advance(lv: Live, space: ActionSpace, cands: Candidates | None, choice: int) -> ExecutionResult:
    """Execute one decision of an episode and record it (agents.rollout.record_decision); returns its result."""
    res = execute(space, lv.env, cands, choice, graph=lv.graph, node=lv.node)
    record_decision(lv, space, res, cands.features[choice] if cands is not None else choice + 1)
    return res
