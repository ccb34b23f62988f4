"""Notebook 00_agent_walkthrough: one val_unseen episode followed decision by decision, and the figures it draws.

`record_episode` runs ONE episode with the engine's own pieces (`engine.start` / `episode_stats`, `build_candidates`,
`Oracle`, `execute`) and keeps, at every decision, what the paper describes: the predictor's 120 x 12 heatmap and its
NMS waypoints, the candidates (open or blocked on the navmesh), the agent's attention over the instruction tokens and
its candidate probabilities (`Policy.act` extras `lang_attn` / `probs`), the oracle's choice and the executed 0.25 m
sub-steps (free, slid along a wall, blocked). Its trajectory and per-episode stats are those of `engine.run_batch`
on the same episode (`engine_check`, tests/test_walkthrough.py).
`walkthrough_policy` loads the profile's trained run (the run folder is the cache, vlnrepro.training.trainer.train)
or, when it is missing, trains the smallest run that shows the idea (smoke: the profile's own run; other profiles: a
capped run in `runs/walkthrough-<run_id>`, so it never collides with the real one).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Hashable, Mapping, Sequence

import numpy as np
import pandas as pd
import torch

from vlnrepro import metrics
from vlnrepro.agents.action_spaces import ActionSpace, action_space
from vlnrepro.agents.candidates import build_candidates
from vlnrepro.agents.execution import STUCK_MOVE, ExecutionResult, SubStep, simulate
from vlnrepro.agents.networks import logit_to_candidate_index, pad_candidates
from vlnrepro.agents.random_policy import random_action
from vlnrepro.agents.rollout import blank_observation, record_decision
from vlnrepro.agents.types import SELECT, Candidates, Observation
from vlnrepro.environment import Env
from vlnrepro.predictor.geometry import ANGLE_BIN, DIST_BIN, polar_to_world
from vlnrepro.training import engine
from vlnrepro.training.world import EpisodeTask

LOWLEVEL_NAMES = ("STOP", "FORWARD", "LEFT", "RIGHT")
SUBSTEP_COLORS = {"free": "tab:blue", "slid": "tab:orange", "blocked": "tab:red"}
# capped stand-in runs (profiles other than smoke, when the real run is missing): 1 epoch on a few train episodes, sized
# to about 5 minutes on 2 cores (estimated from smoke rollouts: ~30 ms per episode-step; low-level episodes run up to 500)
CAPPED_TRAIN_EPISODES = {"cma": 48, "vlnbert": 16}
CAPPED_LONG_TRAIN_EPISODES = 8  # spaces with up to 500 decisions (lowlevel, graph-select, short fixed steps)
CAPPED_EVAL_EPISODES = 4


# ------------------------------------------------------------------------------------------------ recording
@dataclass(frozen=True)
class Decision:
    """What one decision saw, chose and did (select spaces: candidate indices with STOP = K; low-level: action ids)."""

    t: int
    position: np.ndarray
    heading: float
    node: Hashable | None
    candidates: Candidates | None
    heatmap: np.ndarray | None  # (120, 12) predictor heatmap (predictor spaces)
    ends: np.ndarray  # (K, 3) where each candidate points (waypoint or node)
    open: np.ndarray  # (K,) bool: the agent fits along the straight line to it
    reach: np.ndarray  # (K, 3) where executing each candidate would really end (sliding rule, simulated)
    probs: np.ndarray | None  # (K + 1,) or (4,) the network's probabilities
    lang_attn: np.ndarray | None  # (n_tokens,) attention over the real instruction tokens
    choice: int
    oracle: int
    result: ExecutionResult
    goal_distance: float  # geodesic distance to the goal after the decision

    @property
    def is_stop(self) -> bool:
        """Whether the decision was STOP."""
        return self.result.stopped


@dataclass
class EpisodeRecord:
    """One recorded episode: every decision, the predictions-file trajectory and the engine's per-episode stats."""

    label: str
    space: ActionSpace
    task: EpisodeTask
    decisions: list[Decision]
    trajectory: list[dict[str, Any]]
    stats: dict[str, Any]
    tokens: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) trajectory positions, start included."""
        return np.array([e["position"] for e in self.trajectory], float)


def substep_kinds(start: np.ndarray, result: ExecutionResult) -> list[str]:
    """Per sub-step 'free', 'slid' (collided but moved along the wall) or 'blocked' (collided, moved < 1 cm)."""
    out, prev = [], np.asarray(start, float)
    for st in result.steps:
        moved = float(np.hypot(*(st.position - prev)[[0, 2]]))
        out.append("free" if not st.collided else ("slid" if moved >= STUCK_MOVE else "blocked"))
        prev = st.position
    return out


def goal_distance(env: Env, position: np.ndarray, goal: np.ndarray) -> float:
    """Geodesic distance to the goal as the oracle measures it (also from points a slide left just off the island grid)."""
    from vlnrepro.agents.oracles import goal_distances

    return float(goal_distances(env, np.asarray(position, float)[None], goal)[0])


def candidate_geometry(space: ActionSpace, env: Env, cands: Candidates, graph: Any, node: Hashable | None) -> tuple[np.ndarray, ...]:
    """(ends, open flags, simulated ends) of a decision's candidates, seen from the env's pose."""
    s = env.state
    nominal = polar_to_world(s.position, s.heading, cands.angle, cands.distance).reshape(-1, 3)
    ends = np.where(np.isfinite(cands.positions), cands.positions, nominal)
    ok = np.array([env.navmesh.unobstructed(s.position, e) for e in ends], bool)
    reach = np.array([simulate(space, env, cands, i, graph=graph, node=node).position for i in range(cands.k)]).reshape(-1, 3)
    return ends, ok, reach


def _heatmap(space: ActionSpace, obs: Observation, predictor: Any) -> np.ndarray | None:
    """The predictor's heatmap of one panorama (memoized like the engine's), None without the predictor."""
    if not space.needs_predictor or predictor is None:
        return None
    feats = {"rgb": obs.rgb, "depth": obs.depth}
    if hasattr(predictor, "heatmaps_of"):
        return predictor.heatmaps_of([feats])[0]
    return predictor.heatmaps({"rgb": obs.rgb[None], "depth": obs.depth[None]})[0]


def policy_step(policy: Any, ctx: Any, state: Any, obs: Observation, cands: Candidates | None,
                prev: Any) -> tuple[int, Any, dict[str, np.ndarray]]:
    """One greedy network decision of a single episode -> (choice, new state, {'probs', 'lang_attn'} as numpy)."""
    views = torch.from_numpy(obs.views)[None]
    active = torch.ones(1, dtype=torch.bool)
    if policy.head == SELECT:
        cand, mask = pad_candidates([cands.features])
        prev_t = torch.as_tensor(prev if prev is not None else np.zeros(cand.shape[-1], np.float32)).float()[None]
        logits, state, extras = policy.act(ctx, state, views, cand, mask, prev_t, active)
        best = logit_to_candidate_index(logits.argmax(dim=1), torch.as_tensor([cands.k]), logits.shape[1] - 1)
    else:
        logits, state, extras = policy.act(ctx, state, views, None, None, torch.as_tensor([int(prev or 0)]), active)
        best = logits.argmax(dim=1)
    return int(best[0]), state, {k: v[0].detach().numpy() for k, v in extras.items()}


def advance(live: engine.Live, space: ActionSpace, cands: Candidates | None, choice: int) -> ExecutionResult:
    """Execute a choice and record it as the engine does (it is the engine's step); returns the ExecutionResult."""
    return engine.advance(live, space, cands, choice)


@dataclass
class _Run:
    """One episode in flight in the recorder: the engine's Live plus what choosing needs."""

    live: engine.Live
    space: ActionSpace
    observe: Callable[[str, Env], Observation]
    predictor: Any
    policy: Any
    agent: str
    rng: np.random.Generator
    ctx: Any = None
    state: Any = None
    path: Sequence[Mapping[str, Any]] = ()  # agent "follow": the predictions-file trajectory to follow


def record_episode(world: Any, task: EpisodeTask, space: ActionSpace | str, policy: Any = None, predictor: Any = None,
                   agent: str = "network", label: str = "", seed: int = 0,
                   observe: Callable[[str, Env], Observation] | None = None,
                   path: Sequence[Mapping[str, Any]] | None = None) -> EpisodeRecord:
    """Run one episode greedily (agent 'network' with a policy, 'oracle' or 'random') and record every decision;
    with `path` (an evaluation's predictions-file trajectory of the episode) the agent is "follow": at each decision
    the choice whose execution reproduces the path's next entries (follow_choice), no network needed."""
    space = action_space(space) if isinstance(space, str) else space
    if path is not None:
        agent, policy = "follow", None
    sid = task.episode.scene_id
    env, graph = world.env(sid, 0), world.graph(sid, space.graph)
    if observe is None:
        observe = world.observe if (policy is not None or space.needs_predictor) else (lambda _sid, e: blank_observation(e))
    if space.needs_predictor and predictor is None:
        predictor = world.predictor()
    live = engine.start(task, env, space, graph, getattr(world, "dataset", "r2r"))
    run = _Run(live, space, observe, predictor, policy, agent,
               np.random.default_rng([seed, 11]), path=tuple(path or ()))
    was_training = bool(policy.training) if policy is not None else False
    decisions: list[Decision] = []
    try:
        with torch.no_grad():
            if policy is not None:
                tokens = torch.as_tensor(task.tokens[None], dtype=torch.long)
                run.ctx, run.state = policy.eval().encode_instruction(tokens, tokens != 0), policy.initial_state(1)
            for t in range(space.max_steps):
                if live.done or (agent == "follow" and space.kind == SELECT and past_path_end(live, run.path)):
                    break
                decisions.append(_decide(run, t))
    finally:
        if policy is not None:
            policy.train(was_training)
    live.done = True
    return EpisodeRecord(label or agent, space, task, decisions, live.trajectory, engine.episode_stats(live), task.tokens)


def _decide(run: _Run, t: int) -> Decision:
    """One decision of the recorder: observe, candidates, teacher, choice, execution (the engine's order)."""
    live, space, env = run.live, run.space, run.live.env
    s = env.state
    obs = run.observe(live.task.episode.scene_id, env)
    hm = _heatmap(space, obs, run.predictor)
    cands = None
    if space.kind == SELECT:
        cands = build_candidates(space, obs, graph=live.graph, node=live.node, navmesh=env.navmesh, predictor=run.predictor,
                                 heatmap=hm, training=False, rng=run.rng)
    teacher = live.oracle.act(cands, live.node)
    extras: dict[str, np.ndarray] = {}
    segment: list[Mapping[str, Any]] = []
    if run.agent == "follow":
        choice, exact = follow_choice(space, env, cands, live, run.path)
        if not exact and space.kind == SELECT:
            segment = path_segment(run.path, len(live.trajectory))
            choice = OFF_CANDIDATES if segment else choice
    elif run.policy is not None:
        choice, run.state, extras = policy_step(run.policy, run.ctx, run.state, obs, cands, live.prev)
    else:
        choice = teacher if run.agent == "oracle" else random_action(space, cands, run.rng)
    if cands is not None:
        ends, ok, reach = candidate_geometry(space, env, cands, live.graph, live.node)
    else:
        ends, ok, reach = np.zeros((0, 3)), np.zeros(0, bool), np.zeros((0, 3))
    node = live.node
    res = walk_segment(live, space, segment) if segment else advance(live, space, cands, int(choice))
    attn = extras.get("lang_attn")
    n_tok = int((live.task.tokens != 0).sum())
    return Decision(t, s.position, s.heading, node, cands, hm, ends, ok, reach, extras.get("probs"),
                    None if attn is None else attn[:n_tok], int(choice), int(teacher), res,
                    goal_distance(env, env.state.position, live.task.goal))


def _options(space: ActionSpace, cands: Candidates | None) -> range:
    """Every choice of a decision: candidate indices with STOP = K (select spaces), else the low-level action ids."""
    return range(cands.k + 1) if space.kind == SELECT and cands is not None else range(len(LOWLEVEL_NAMES))


HEADING_WEIGHT = 2.0  # m per radian in _entry_gap: a 15 deg turn towards the next entry beats a 0.25 m step beside it


def _entry_gap(position: np.ndarray, heading: float, entry: Mapping[str, Any]) -> float:
    """Distance (m) between a pose and a predictions-file entry, a heading mismatch counting HEADING_WEIGHT m per radian."""
    turn = abs(math.remainder(float(heading) - float(entry["heading"]), 2 * math.pi))
    return float(np.linalg.norm(np.asarray(position, float) - np.asarray(entry["position"], float))) + HEADING_WEIGHT * turn


def follow_choice(space: ActionSpace, env: Env, cands: Candidates | None, live: engine.Live,
                  path: Sequence[Mapping[str, Any]], tol: float = 1e-6) -> tuple[int, bool]:
    """(choice, whether its execution reproduces the path's next entries).

    The choice whose execution (simulated from the env's pose) reproduces `path` from the entry the episode has
    reached: STOP when the path ends there with its stop flag; else, among the choices whose sub-steps equal the
    path's next entries, the one that covers most of them (fewest decisions; lowest index on ties). Otherwise the
    choice that ends closest to the path's next entries: a turn without a sub-step (low-level spaces write no entry
    for a turn) towards the next entry's heading, or, when the candidates differ from those of the evaluation that
    wrote the path (another predictor export), the nearest candidate, from which a replay would leave the path
    (record_episode pins such a decision to the path instead: walk_segment). A nearer waypoint on the path's heading
    than the evaluation's also matches: the replay then spends one more decision there, and with another export it
    may reach the decision cap before the path's end (then left_path_at names the decision)."""
    at = len(live.trajectory)
    rest = list(path[at:])
    stop_ok = not rest and bool(path) and bool(path[-1].get("stop"))
    best, best_key = 0, (math.inf,)
    for c in _options(space, cands):
        sim = simulate(space, env, cands, c, graph=live.graph, node=live.node)
        steps = list(sim.steps)
        if sim.stopped:
            key: tuple[float, ...] = (0, 0.0) if stop_ok else (3, 0.0)
        elif not steps:  # a turn (or a fully blocked move): where it leaves the agent against the next entry
            key = (1, _entry_gap(sim.position, sim.heading, rest[0]) if rest else 0.0)
        elif not rest:
            key = (2, 0.0)  # a move past the path's end
        else:
            gaps = [_entry_gap(st.position, st.heading, rest[min(i, len(rest) - 1)]) for i, st in enumerate(steps)]
            exact = len(steps) <= len(rest) and max(gaps) <= tol
            key = (0, -float(len(steps))) if exact else (1, float(np.mean(gaps)))
        if key < best_key:
            best, best_key = c, key
    return int(best), best_key[0] == 0


OFF_CANDIDATES = -1  # Decision.choice of a pinned decision: the path's move, which no candidate reproduces


def path_segment(path: Sequence[Mapping[str, Any]], at: int, tol: float = 1e-6) -> list[Mapping[str, Any]]:
    """The path's entries from `at` up to the next change of heading: one waypoint decision's sub-steps (a turn, then
    straight 0.25 m steps, slid or not, at one heading); empty at the path's end."""
    seg = list(path[at:at + 1])
    for e in path[at + 1:]:
        if abs(math.remainder(float(e["heading"]) - float(seg[0]["heading"]), 2 * math.pi)) > tol:
            break
        seg.append(e)
    return seg


def walk_segment(live: engine.Live, space: ActionSpace, segment: Sequence[Mapping[str, Any]]) -> ExecutionResult:
    """Pin a followed episode to its path where no candidate reproduces it: move the env along the path's segment
    (a teleport to its end) and count one decision, its turn and steps, as `advance` does (no collisions: the path
    does not record them; no previous candidate)."""
    steps = tuple(SubStep(np.asarray(e["position"], float), float(e["heading"]), False) for e in segment)
    end = steps[-1]
    live.env.teleport(end.position, end.heading)
    res = ExecutionResult(steps, end.position, end.heading, n_actions=len(steps) + 1)
    record_decision(live, space, res, None)
    return res


def past_path_end(live: engine.Live, path: Sequence[Mapping[str, Any]]) -> bool:
    """Whether a followed episode has used up a path that ends without STOP (the evaluation hit its decision cap):
    a select space's replay ends there (a low-level one turns in place up to the cap, as turns write no entry)."""
    return len(live.trajectory) >= len(path) and not (path and path[-1].get("stop"))


def left_path_at(record: EpisodeRecord, path: Sequence[Mapping[str, Any]], tol: float = 1e-6) -> int | None:
    """The first decision whose execution leaves `path` (None when the record reproduces it entry for entry,
    stop flag included)."""
    n = 0
    for d in record.decisions:
        n_after = n + len(d.result.steps)
        for k in range(n + 1, n_after + 1):
            if k >= len(path) or _entry_gap(record.trajectory[k]["position"], record.trajectory[k]["heading"], path[k]) > tol:
                return d.t
        if d.is_stop and not (n_after == len(path) - 1 and path[-1].get("stop")):
            return d.t
        n = n_after
    same_end = len(record.trajectory) == len(path) and bool(record.trajectory[-1].get("stop")) == bool(path[-1].get("stop"))
    return None if same_end else (record.decisions[-1].t if record.decisions else 0)


def engine_check(record: EpisodeRecord, world: Any, policy: Any = None, predictor: Any = None, agent: str = "oracle") -> pd.DataFrame:
    """The record's per-episode stats beside the engine's (`evaluate_tasks` on the same single episode), equal or not."""
    from vlnrepro.training.trainer import evaluate_tasks

    if record.space.needs_predictor and predictor is None:
        predictor = world.predictor()
    per_ep, _, preds = evaluate_tasks([record.task], record.space, world, policy, predictor, 1, getattr(world, "dataset", "r2r"),
                                      agent="network" if policy is not None else agent, progress=False)
    eng = per_ep[record.task.episode.episode_id]
    same_path = preds[record.task.episode.episode_id] == record.trajectory
    rows = [{"stat": k, "walkthrough": record.stats[k], "engine": eng[k], "equal": _same(record.stats[k], eng[k])} for k in eng]
    rows.append({"stat": "trajectory", "walkthrough": len(record.trajectory), "engine": len(preds[record.task.episode.episode_id]),
                 "equal": bool(same_path)})
    return pd.DataFrame(rows).set_index("stat")


def _same(a: Any, b: Any) -> bool:
    """Equal numbers (NaN == NaN, inf == inf, float tolerance 1e-9)."""
    a, b = float(a), float(b)
    return (math.isnan(a) and math.isnan(b)) or a == b or abs(a - b) <= 1e-9 * max(1.0, abs(a))


# ------------------------------------------------------------------------------------------------ trained agents
def walkthrough_policy(profile: Any, results_dir: str | Path, world: Any, agent: str, actions: str, seed: int = 0,
                       progress: bool = False) -> tuple[Any, dict[str, Any]]:
    """(eval-mode network, info) of the profile's trained run; when missing, trains the smallest run that shows the idea."""
    from vlnrepro.io_utils import DataError
    from vlnrepro.training.trainer import load_trained_policy, run_spec, train

    spec = run_spec(profile, world.dataset, agent, actions, seed=seed)
    runs = Path(results_dir) / "runs"
    run_dir = runs / spec.run_id
    digest = spec.key
    if (run_dir / "best.pt").exists():
        try:
            _, policy = load_trained_policy(run_dir, world)
            current = holds_spec(run_dir, digest)
            return policy, {"run": spec.run_id, "folder": str(run_dir), "source": "cached run", "current_code": current}
        except (DataError, FileNotFoundError, RuntimeError, TypeError, KeyError):
            pass  # unusable (other network sizes): train a stand-in below
    own = profile.name == "smoke" and (not (run_dir / "spec.json").exists() or holds_spec(run_dir, digest))
    if not own:
        spec = replace(spec, epochs=1, max_train_episodes=capped_episodes(agent, actions), max_eval_episodes=CAPPED_EVAL_EPISODES)
        run_dir = runs / f"walkthrough-{spec.run_id}"
        drop_unusable_stand_in(run_dir, spec.key)
    train(spec, run_dir, world, progress)
    _, policy = load_trained_policy(run_dir, world)
    source = "trained now (the profile's run)" if own else f"trained now (capped: 1 epoch, {spec.max_train_episodes} episodes)"
    return policy, {"run": spec.run_id, "folder": str(run_dir), "source": source, "current_code": True}


def holds_spec(run_dir: Path, digest: str) -> bool:
    """Whether a run folder's spec.json has this run key (raises DataError / FileNotFoundError as read_json)."""
    from vlnrepro.io_utils import read_json
    from vlnrepro.training.keys import run_key

    return run_key(read_json(run_dir / "spec.json")) == digest


def drop_unusable_stand_in(run_dir: Path, digest: str) -> bool:
    """Remove a capped stand-in run folder that cannot serve (another spec, e.g. a changed learning rate, or finished
    without weights, as in a fresh clone: checkpoints are not committed) so it is retrained; True when removed."""
    import shutil

    from vlnrepro.io_utils import DataError

    if not (run_dir / "spec.json").exists():
        return False
    try:
        stale = not holds_spec(run_dir, digest)
    except DataError:
        stale = True
    if stale or ((run_dir / "result.json").exists() and not (run_dir / "best.pt").exists()):
        shutil.rmtree(run_dir)
        return True
    return False


def capped_episodes(agent: str, actions: str) -> int:
    """Train episodes of a capped stand-in run: fewer for long (low-level) episodes and for VLN-BERT."""
    from vlnrepro.agents.action_spaces import HIGH_LEVEL_MAX_DECISIONS

    return CAPPED_LONG_TRAIN_EPISODES if action_space(actions).max_steps > HIGH_LEVEL_MAX_DECISIONS else CAPPED_TRAIN_EPISODES[agent]


def pick_episode(tasks: Sequence[EpisodeTask]) -> EpisodeTask:
    """The episode of median start-goal geodesic distance (first on ties): a typical one, chosen without looking at results."""
    d = np.array([t.episode.geodesic_distance or 0.0 for t in tasks], float)
    return tasks[int(np.argsort(d, kind="stable")[(len(d) - 1) // 2])]


# ------------------------------------------------------------------------------------------------ tables
def token_table(words_task: EpisodeTask, bert_task: EpisodeTask, vocab: Mapping[str, Any]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(CMA word ids with their words, VLN-BERT WordPiece ids with their pieces) of one instruction."""
    words = pd.DataFrame({"word": word_labels(words_task.tokens, vocab), "CMA id": _real(words_task.tokens)})
    pieces = pd.DataFrame({"WordPiece": bert_labels(bert_task.tokens), "VLN-BERT id": _real(bert_task.tokens)})
    return words, pieces


def _real(tokens: np.ndarray) -> np.ndarray:
    """The real (non-padding) prefix of padded token ids."""
    tokens = np.asarray(tokens)
    return tokens[: int((tokens != 0).sum())]


def word_labels(tokens: np.ndarray, vocab: Mapping[str, Any]) -> list[str]:
    """Words of CMA word ids (padding dropped)."""
    from vlnrepro.data.tokenize import decode_words

    return decode_words(_real(tokens), vocab)


def bert_labels(tokens: np.ndarray) -> list[str]:
    """WordPiece strings of VLN-BERT ids ([CLS] and [SEP] kept, padding dropped)."""
    from vlnrepro.data.tokenize import load_bert_tokenizer

    tok = load_bert_tokenizer()
    return [tok.id_to_token(int(i)) for i in _real(tokens)]


def choice_label(d: Decision) -> str:
    """'STOP', 'FORWARD' ..., or 'c<i> <angle> deg <distance> m' of a decision's choice."""
    return option_label(d, d.choice)


def option_label(d: Decision, i: int) -> str:
    """Label of option i of a decision (candidate, STOP or low-level action)."""
    c = d.candidates
    if i == OFF_CANDIDATES:
        return "the evaluated path's move (no candidate here reproduces it)"
    if c is None:
        return LOWLEVEL_NAMES[i]
    if i == c.stop_index:
        return "STOP"
    return f"c{i} {math.degrees(c.angle[i]):.0f} deg {c.distance[i]:.2f} m"


def decision_table(record: EpisodeRecord) -> pd.DataFrame:
    """One row per decision: pose, candidates (open), choice with its probability, oracle, sub-steps, distance left."""
    rows = []
    for d in record.decisions:
        kinds = substep_kinds(d.position, d.result)
        k = d.candidates.k if d.candidates is not None else 0
        rows.append({"t": d.t, "x": d.position[0], "z": d.position[2], "heading_deg": math.degrees(d.heading) % 360,
                     "candidates": k, "open": int(d.open.sum()), "choice": choice_label(d),
                     "p_choice": float(d.probs[d.choice]) if d.probs is not None else math.nan,
                     "oracle": option_label(d, d.oracle), "agrees": d.choice == d.oracle, "substeps": len(kinds),
                     "slid": kinds.count("slid"), "blocked": kinds.count("blocked"),
                     "travelled_m": d.result.travelled(d.position), "goal_dist_after_m": d.goal_distance})
    return pd.DataFrame(rows).set_index("t")


def comparison_table(records: Sequence[EpisodeRecord]) -> pd.DataFrame:
    """One row per agent: action space, decisions, low-level actions, sub-steps, collisions and the paper's metrics."""
    rows = []
    for r in records:
        s = r.stats
        rows.append({"agent": r.label, "actions": r.space.name, "decisions": s["decisions"], "low-level actions": s["steps_taken"],
                     "positions": len(r.trajectory), "collisions": s["collisions"], "stopped": r.trajectory[-1]["stop"],
                     "TL": s["path_length"], "NE": s["distance_to_goal"], "SR": s["success"], "SPL": s["spl"],
                     "nDTW": s["ndtw"], "SDTW": s["sdtw"]})
    return pd.DataFrame(rows).set_index("agent")


def lowlevel_actions(record: EpisodeRecord) -> str:
    """The low-level actions as letters (S stop, F forward, L left, R right)."""
    return "".join("SFLR"[d.choice] for d in record.decisions)


METRIC_TERMS = (
    ("TL", "path_length", "trajectory length: the summed 0.25 m sub-steps (and teleports), in metres"),
    ("NE", "distance_to_goal", "navigation error: geodesic distance from where the agent stopped to the goal"),
    ("OSR", "oracle_success", "oracle success: some visited position was within 3 m (geodesic) of the goal"),
    ("SR", "success", "success: the agent called STOP and NE <= 3 m"),
    ("SPL", "spl", "success weighted by path length: SR * d0 / max(d0, TL), d0 the start-goal geodesic"),
    ("nDTW", "ndtw", "exp(-DTW(path, reference) / (|reference| * 3 m)): how closely the path follows the reference"),
    ("SDTW", "sdtw", "success-weighted nDTW: SR * nDTW"),
)


def metric_steps(record: EpisodeRecord, env: Env) -> pd.DataFrame:
    """The episode's metrics computed term by term with vlnrepro.metrics, beside the engine's per-episode stats."""
    p, ref, goal = record.positions, record.task.reference, record.task.goal
    stopped = bool(record.trajectory[-1]["stop"])
    d0 = env.geodesic(p[0], goal)
    tl = metrics.path_length(p)
    ne = metrics.navigation_error(p, goal, env.geodesic)
    sr = float(stopped and metrics.is_within(ne))
    dtw = metrics.dtw(p, ref)
    nd = metrics.ndtw(p, ref)
    values = {"TL": tl, "NE": ne, "OSR": float(metrics.oracle_success(p, goal, env.geodesic)), "SR": sr,
              "SPL": metrics.spl(sr, d0, tl), "nDTW": nd, "SDTW": metrics.sdtw(p, ref, sr)}
    inputs = {"TL": f"{len(p) - 1} steps", "NE": f"stopped={stopped}", "OSR": f"min dist {min(env.geodesic(q, goal) for q in p):.2f} m",
              "SR": f"stop={stopped}, NE={ne:.2f}", "SPL": f"d0={d0:.2f} m, TL={tl:.2f} m",
              "nDTW": f"DTW={dtw:.2f} m, |R|={len(ref)}", "SDTW": f"SR={sr:.0f}, nDTW={nd:.3f}"}
    rows = [{"metric": m, "meaning": text, "inputs": inputs[m], "value": values[m], "engine": record.stats[key],
             "equal": _same(values[m], record.stats[key])} for m, key, text in METRIC_TERMS]
    return pd.DataFrame(rows).set_index("metric")


def full_decisions(record: EpisodeRecord, n: int = 3) -> list[int]:
    """Decisions worth showing in full: the first, the first with a collision (else the middle), the last."""
    ds = record.decisions
    if not ds:
        return []
    hit = next((d.t for d in ds if d.t > 0 and any(d.result.collisions)), None)
    picks = [0, hit if hit is not None else len(ds) // 2, len(ds) - 1]
    return sorted(dict.fromkeys(picks))[:n]


# ------------------------------------------------------------------------------------------------ figures
def render_panorama(world: Any, scene_id: str, position: np.ndarray, heading: float, res: int = 96) -> dict[str, np.ndarray]:
    """The 12-view RGB-D panorama at a pose, rendered at `res` pixels for display."""
    from vlnrepro.environment.renderer import RenderConfig, Renderer

    rend = Renderer(world.scene(scene_id), RenderConfig.from_env(world.profile.env, rgb_res=res, depth_res=res))
    return rend.render_panorama(position, heading, world.agent.camera_height)


def plot_panorama(axes: Sequence[Any], pano: Mapping[str, np.ndarray], d: Decision | None = None, max_depth: float = 10.0) -> None:
    """RGB and depth 360-degree strips (view 0 = heading, clockwise) with the candidates' directions."""
    from vlnrepro.experiments.table3 import panorama_strip, strip_degrees
    from vlnrepro.predictor.geometry import SECTOR_OFFSET

    half = SECTOR_OFFSET * math.degrees(ANGLE_BIN)
    for ax, key in zip(axes, ("rgb", "depth")):
        strip = panorama_strip(pano[key])
        kw = {"cmap": "viridis", "vmin": 0.0, "vmax": max_depth} if key == "depth" else {}
        ax.imshow(strip, extent=(-half, 360 - half, strip.shape[0], 0), aspect="auto", **kw)
        ax.set_yticks([])
        ax.set_xticks([] if key == "rgb" else np.arange(0, 360, 30))
        if d is not None and d.candidates is not None:
            for i, a in enumerate(d.candidates.angle):
                x = float(strip_degrees(a))
                ax.axvline(x, color="lime" if d.open[i] else "red", lw=2 if i == d.choice else 1, ls="-" if d.open[i] else "--")
                if key == "rgb":
                    ax.text(x, strip.shape[0] * 0.12, f"c{i}", color="white", fontsize=7, ha="center",
                            bbox={"facecolor": "black", "alpha": 0.5, "pad": 1})
    axes[0].set_title("RGB panorama (view 0 = heading, clockwise); lines = candidates (green open, red dashed blocked)", fontsize=8)
    axes[1].set_title(f"depth (0 to {max_depth:g} m)", fontsize=8)
    axes[1].set_xlabel("relative angle, clockwise (deg)")


def plot_heatmap_polar(ax: Any, d: Decision) -> None:
    """The predictor's 120 x 12 heatmap on a polar grid (0 deg = heading, clockwise) with the NMS waypoints."""
    hm = np.asarray(d.heatmap, float)
    theta = (np.arange(hm.shape[0] + 1) - 0.5) * ANGLE_BIN
    r = (np.arange(hm.shape[1] + 1) + 0.5) * DIST_BIN
    ax.set_theta_zero_location("N")
    ax.set_theta_direction(-1)
    mesh = ax.pcolormesh(theta, r, hm.T, cmap="magma", vmin=0.0, vmax=max(float(hm.max()), 1e-6), shading="flat")
    c = d.candidates
    for i, (a, dist) in enumerate(zip(c.angle, c.distance) if c is not None else ()):
        ax.scatter([a], [dist], s=70 if i != d.choice else 140, marker="o", facecolors="lime" if d.open[i] else "none",
                   edgecolors="lime" if d.open[i] else "red", linewidths=1.5, zorder=5)
        ax.annotate(f"c{i}", (a, dist), xytext=(4, 4), textcoords="offset points", color="white", fontsize=7)
    ax.set_ylim(0, r[-1])
    ax.set_yticks([1, 2, 3])
    ax.tick_params(labelsize=6)
    ax.set_title("predictor heatmap + NMS peaks", fontsize=8)
    ax.figure.colorbar(mesh, ax=ax, fraction=0.04, pad=0.1)


def plot_house(ax: Any, world: Any, task: EpisodeTask, records: Sequence[EpisodeRecord] = (), graph: bool = False,
               legend: bool = True, style_offset: int = 0) -> None:
    """Top-down house map: navigable overlay, reference path, start, goal (3 m circle) and the agents' trajectories
    (record i drawn in `agent_style(style_offset + i)`, so one agent keeps its colour across panels)."""
    from vlnrepro.graphs.plot import draw_graph
    from vlnrepro.scenes.plot import draw_topdown

    sid = task.episode.scene_id
    nav = world.navmesh(sid)
    draw_topdown(world.scene(sid), ax, labels=False)
    overlay = np.zeros(nav.shape + (4,), np.float32)
    overlay[~nav.navigable] = (0.1, 0.1, 0.1, 0.45)
    ax.imshow(overlay, extent=nav.extent, zorder=6, interpolation="nearest")
    if graph:
        draw_graph(world.graph(sid, "habitat"), ax, color="tab:cyan", node_size=8, label="graph", lw=0.6)
    ref = task.reference
    ax.plot(ref[:, 0], ref[:, 2], "-", color="green", lw=4, alpha=0.5, zorder=7, label="reference path")
    for i, r in enumerate(records):
        p = r.positions
        ax.plot(p[:, 0], p[:, 2], marker=".", ms=3, lw=1.5, zorder=8, label=r.label, **agent_style(style_offset + i, r))
    start, goal = task.episode.start_position, task.goal
    ax.scatter([start[0]], [start[2]], s=90, c="black", marker="o", zorder=9, label="start")
    ax.scatter([goal[0]], [goal[2]], s=200, c="gold", edgecolors="black", marker="*", zorder=9, label="goal")
    ax.add_patch(_circle(goal, 3.0))
    ax.set_xlim(nav.extent[0], nav.extent[1])
    ax.set_ylim(nav.extent[2], nav.extent[3])
    if legend:
        ax.legend(fontsize=7, loc="best")


def _circle(centre: np.ndarray, radius: float) -> Any:
    """A dashed success-radius circle in the (x, z) plane."""
    from matplotlib.patches import Circle

    return Circle((centre[0], centre[2]), radius, fill=False, ls="--", color="goldenrod", zorder=7)


def agent_style(i: int, record: EpisodeRecord) -> dict[str, Any]:
    """Line colour (the i-th of the cycle) and style (oracles dashed) of an agent's curves."""
    return {"color": f"C{i % 10}", "ls": "--" if record.label.startswith("oracle") else "-"}


def plot_candidates_topdown(ax: Any, world: Any, record: EpisodeRecord, d: Decision, radius: float = 3.5) -> None:
    """Around the agent: candidates (open solid, blocked dashed), where each would really end, the executed sub-steps."""
    plot_house(ax, world, record.task, legend=False)
    p, fwd = d.position, np.array([-math.sin(d.heading), -math.cos(d.heading)]) * 0.5
    past = record.positions[: 1 + sum(len(x.result.steps) for x in record.decisions[: d.t])]
    ax.plot(past[:, 0], past[:, 2], "-", color="gray", lw=1.5, zorder=8, label="path so far")
    for i, e in enumerate(d.ends):
        color = "lime" if d.open[i] else "red"
        ax.plot([p[0], e[0]], [p[2], e[2]], ls="-" if d.open[i] else "--", color=color, lw=3 if i == d.choice else 1.5, zorder=9)
        ax.scatter([d.reach[i][0]], [d.reach[i][2]], s=25, marker="s", facecolors="none", edgecolors=color, zorder=10)
        ax.annotate(f"c{i}", (e[0], e[2]), xytext=(3, 3), textcoords="offset points", fontsize=8, zorder=11)
    if 0 <= d.oracle < len(d.ends):
        o = d.ends[d.oracle]
        ax.scatter([o[0]], [o[2]], s=220, marker="*", facecolors="none", edgecolors="green", linewidths=1.5, zorder=11,
                   label="oracle's choice")
    kinds = substep_kinds(p, d.result)
    for kind in SUBSTEP_COLORS:
        pts = np.array([st.position for st, k in zip(d.result.steps, kinds) if k == kind]).reshape(-1, 3)
        if len(pts):
            ax.scatter(pts[:, 0], pts[:, 2], s=18, c=SUBSTEP_COLORS[kind], zorder=12, label=f"sub-step {kind}")
    ax.annotate("", xy=(p[0] + fwd[0], p[2] + fwd[1]), xytext=(p[0], p[2]), zorder=12,
                arrowprops={"arrowstyle": "->", "color": "black", "lw": 2})
    ax.set_xlim(p[0] - radius, p[0] + radius)
    ax.set_ylim(p[2] + radius, p[2] - radius)
    ax.legend(fontsize=6, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3)
    ax.set_title("candidates on the map (square = where walking there ends)", fontsize=8)


def plot_attention(ax: Any, labels: Sequence[str], weights: np.ndarray | None, title: str) -> None:
    """Bar chart of the attention over the instruction tokens."""
    if weights is None:
        ax.set_axis_off()
        return
    w = np.asarray(weights, float)
    ax.bar(np.arange(len(w)), w, color="tab:blue")
    ax.set_xticks(np.arange(len(w)))
    ax.set_xticklabels(list(labels)[: len(w)], rotation=90, fontsize=6)
    ax.set_xlim(-0.5, len(w) - 0.5)
    ax.set_ylabel("attention")
    ax.set_title(title, fontsize=8)


def plot_probabilities(ax: Any, d: Decision) -> None:
    """Bar chart of the network's probabilities over the options (candidates + STOP); the oracle's option in green."""
    if d.probs is None:
        ax.set_axis_off()
        return
    labels = [option_label(d, i) for i in range(len(d.probs))]
    colors = ["tab:green" if i == d.oracle else "tab:gray" for i in range(len(d.probs))]
    bars = ax.barh(np.arange(len(d.probs)), d.probs, color=colors)
    bars[d.choice].set_edgecolor("black")
    bars[d.choice].set_linewidth(2)
    ax.set_yticks(np.arange(len(d.probs)))
    ax.set_yticklabels(labels, fontsize=7)
    ax.invert_yaxis()
    ax.set_xlim(0, 1)
    ax.set_xlabel("probability")
    ax.set_title("probabilities (green = oracle's choice, black edge = agent's)", fontsize=8)


def decision_figure(world: Any, record: EpisodeRecord, t: int, labels: Sequence[str], res: int = 96) -> Any:
    """One decision in full: panorama, heatmap, candidates on the map, attention, probabilities, sub-steps."""
    import matplotlib.pyplot as plt

    d = record.decisions[t]
    fig = plt.figure(figsize=(15, 10))
    grid = fig.add_gridspec(3, 3, height_ratios=[0.7, 0.7, 2.4], width_ratios=[1.1, 1.2, 1.0], hspace=0.45, wspace=0.3)
    pano = render_panorama(world, record.task.episode.scene_id, d.position, d.heading, res)
    plot_panorama([fig.add_subplot(grid[0, :]), fig.add_subplot(grid[1, :])], pano, d, world.profile.env.max_depth)
    if d.heatmap is not None:
        plot_heatmap_polar(fig.add_subplot(grid[2, 0], projection="polar"), d)
    plot_candidates_topdown(fig.add_subplot(grid[2, 1]), world, record, d)
    right = grid[2, 2].subgridspec(2, 1, hspace=0.8)
    plot_attention(fig.add_subplot(right[0]), labels, d.lang_attn, f"{record.label}: attention over the instruction")
    plot_probabilities(fig.add_subplot(right[1]), d)
    fig.suptitle(f"{record.label}, decision {d.t} of {len(record.decisions)}: chose {choice_label(d)}, "
                 f"oracle {option_label(d, d.oracle)}; {len(d.result.steps)} sub-steps, {d.goal_distance:.2f} m to the goal after",
                 fontsize=10)
    return fig


def heatmap_strip(record: EpisodeRecord, skip: Sequence[int] = (), max_panels: int = 12) -> Any:
    """Compact strip of the other decisions: each one's heatmap and candidates (thick = chosen, star = oracle)."""
    import matplotlib.pyplot as plt

    ds = [d for d in record.decisions if d.t not in set(skip) and d.heatmap is not None][:max_panels]
    n = max(len(ds), 1)
    fig, axes = plt.subplots(1, n, figsize=(2.2 * n, 2.6), subplot_kw={"projection": "polar"}, squeeze=False)
    for ax, d in zip(axes[0], ds):
        theta = (np.arange(d.heatmap.shape[0] + 1) - 0.5) * ANGLE_BIN
        r = (np.arange(d.heatmap.shape[1] + 1) + 0.5) * DIST_BIN
        ax.set_theta_zero_location("N")
        ax.set_theta_direction(-1)
        ax.pcolormesh(theta, r, np.asarray(d.heatmap).T, cmap="magma", shading="flat")
        c = d.candidates
        ax.scatter(c.angle, c.distance, s=[60 if i == d.choice else 20 for i in range(c.k)], c=["lime" if o else "red" for o in d.open])
        if d.oracle < c.k:
            ax.scatter([c.angle[d.oracle]], [c.distance[d.oracle]], s=120, marker="*", facecolors="none", edgecolors="cyan")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(f"t={d.t}: {'STOP' if d.is_stop else f'c{d.choice}'}", fontsize=8)
    for ax in axes[0][len(ds):]:
        ax.set_axis_off()
    fig.suptitle(f"{record.label}: the other decisions (dot = candidate, big = chosen, star = oracle)", fontsize=9)
    return fig


def plot_progress(ax: Any, records: Sequence[EpisodeRecord], env: Env) -> None:
    """Geodesic distance to the goal against path length travelled, per agent (3 m success radius dashed)."""
    for i, r in enumerate(records):
        p, style = r.positions, agent_style(i, r)
        tl = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
        dist = [goal_distance(env, q, r.task.goal) for q in p]
        ax.plot(tl, dist, label=f"{r.label} ({r.stats['decisions']} decisions)", **style)
        if r.trajectory[-1]["stop"]:
            ax.scatter([tl[-1]], [dist[-1]], marker="s", color=style["color"], zorder=5)
    ax.axhline(3.0, ls="--", color="goldenrod", label="3 m success radius")
    ax.set_xlabel("path length so far (m)")
    ax.set_ylabel("geodesic distance to goal (m)")
    ax.legend(fontsize=7)
    ax.set_title("progress (square = STOP)", fontsize=9)
