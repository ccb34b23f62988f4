"""Agent tables (docs/experiments.md §6): rows as specs, runs trained once, evaluations cached, bootstrap claims.

A `Row` names a paper row (or a control) by what decides its numbers: agent, training action space, evaluation
action space, variant, dataset. `AgentRunner` trains each trained row's run once (vlnrepro.training.trainer: the
run folder `results/<profile>/runs/<run_id>/` is the cache, shared by every table), evaluates rows on splits
(result files of docs/experiments.md §5, reused while their evaluation key matches) and times exact inference.
`agent_table` turns evaluations into the paper's columns with `*_episodes`; `paired` is the paired bootstrap
over the episodes two rows share, which every agent claim uses.
"""

from __future__ import annotations

import functools
import hashlib
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from vlnrepro.config import Profile
from vlnrepro.experiments.claims import all_of, bootstrap_claim, part_text
from vlnrepro.experiments.results import Claim
from vlnrepro.io_utils import atomic_write_json, read_json
from vlnrepro.stats import HELD, INCONCLUSIVE, NOT_HELD, Interval, bootstrap, mean
from vlnrepro.training import keys, result_files
from vlnrepro.training.provenance import machine_label, predictor_digest, record_training

TRAINED_AGENTS = ("cma", "vlnbert")
SPLIT_PREFIX = {"val_seen": "seen", "val_unseen": "unseen", "test": "test"}
# metric column -> (per-episode key, scale): SR / SPL / nDTW / SDTW / OSR in points, TL / NE in metres
METRICS = {"TL": ("path_length", 1.0), "NE": ("distance_to_goal", 1.0), "OSR": ("oracle_success", 100.0),
           "nDTW": ("ndtw", 100.0), "SDTW": ("sdtw", 100.0), "SR": ("success", 100.0), "SPL": ("spl", 100.0),
           "Time": ("seconds", 1.0), "Escapes": ("escapes", 1.0)}
# per-episode keys the rollout reports beyond the result files' STAT_KEYS (kept beside them in stats_extra_ckpt_{S}.json)
EXTRA_KEYS = ("decisions", "escapes")


@dataclass(frozen=True)
class Row:
    """One table row: who acts (agent, variant), trained on which action space, evaluated on which."""

    row: str  # the paper's row id, or a control's id
    agent: str  # cma | vlnbert | oracle | random
    actions: str  # training action space (controls: the evaluated one)
    eval_actions: str = ""  # evaluation action space when it differs from training
    variant: str = ""  # "" | "no-language" | "sliding" (the RxR agent with sliding on)
    dataset: str = "r2r"
    group: str = "paper"  # "paper" | "control"
    label: str = ""

    @property
    def trained(self) -> bool:
        """Whether the row needs a training run."""
        return self.agent in TRAINED_AGENTS

    @property
    def sliding(self) -> bool | None:
        """The motion rule of the row's World: True for the sliding variant, else the dataset's (None)."""
        return True if self.variant == "sliding" else None

    @property
    def evaluated_actions(self) -> str:
        """The action space of the row's evaluation."""
        return self.eval_actions or self.actions

    def run_id(self, seed: int = 0) -> str:
        """The run folder name (docs/experiments.md §5), controls included."""
        return result_files.run_id(self.dataset, self.agent, self.actions, seed, self.variant or None)

    def split_name(self, split: str, observations: str = "", default_observations: str = "lattice") -> str:
        """Result-file split name: S, S_<eval actions> when they differ, + _<observations> when not the default."""
        name = split if not self.eval_actions or self.eval_actions == self.actions else f"{split}_{self.eval_actions}"
        return name if not observations or observations == default_observations else f"{name}_{observations}"


def predictor_weights_digest(predictor: Any) -> str:
    """First 16 hex of encoders.rgb.state_dict_digest of a waypoint predictor's network; "" without one.

    Unlike predictor.json's `model_sha256` (a digest of the checkpoint zip, whose entries carry a temporary file
    name) it is equal for equal weights, so evaluations made with different exports can be told apart."""
    return predictor_digest(predictor)  # "" for a stand-in without a network (tests)


@dataclass
class _Timing:
    """One row of a timing pass: where its entry goes, its World, evaluate_tasks' arguments after the tasks, its
    episodes, and the seconds measured so far (wall and process CPU, per episode id)."""

    row: Row
    name: str
    key: str
    world: Any
    run_args: tuple[Any, ...]
    tasks: list[Any]
    wall: dict[str, float] = field(default_factory=dict)
    cpu: dict[str, float] = field(default_factory=dict)


def evaluation_doc(profile: Profile, row: Row, split: str, observations: str, limit: int, seed: int,
                   run_doc: Mapping[str, Any], episodes_sha256: str) -> dict[str, Any]:
    """What an evaluation's numbers depend on: the row, split, observation source, episode count limit, the episodes
    (content digest), the run's key (trained rows: keys.run_key of its spec.json) and the profile values of its inputs."""
    from vlnrepro.agents.action_spaces import action_space

    return {"row": asdict(row) | {"row": "", "label": "", "group": ""}, "split": split, "observations": observations,
            "lattice_spacing": run_doc.get("lattice_spacing", profile.training.lattice_spacing), "limit": int(limit),
            "seed": int(seed), "run": keys.run_key(run_doc) if row.trained else "",
            "inputs": keys.run_inputs(profile, action_space(row.evaluated_actions).needs_predictor, network=False),
            "episodes": episodes_sha256, "profile_env": asdict(profile.env)}


def timing_key(evaluation_key: str) -> str:
    """The key of an exact-inference timing (evaluations.json `time:*`) of the evaluation with this key."""
    return result_files.spec_digest({"evaluation": evaluation_key, "pose_cache": False})


class AgentRunner:
    """Trains and evaluates rows of one profile (worlds per dataset and observation source built lazily)."""

    def __init__(self, profile: Profile, results_dir: str | Path, seed: int = 0, progress: bool = True,
                 world_factory: Callable[..., Any] | None = None, evaluate_changed_inputs: bool = False):
        """evaluate_changed_inputs: an evaluation whose recorded checkpoint or predictor export differs from this
        machine's is made again with this machine's, as a new entry `<split>-inputs-<digest>` (default: the recorded
        one, the result of record, is used and the difference noted in `input_changes`)."""
        self.profile, self.results_dir, self.seed, self.progress = profile, Path(results_dir), int(seed), progress
        self.evaluate_changed_inputs = bool(evaluate_changed_inputs)
        self.input_changes: dict[tuple[str, str], dict[str, tuple[Any, str]]] = {}  # (row, entry) -> {input: (recorded, here)}
        self._predictor_digests: dict[str, str] = {}  # dataset -> digest of its World's predictor
        self.cache_dir = self.results_dir / "cache"
        self.runs_dir = self.results_dir / "runs"
        self._worlds: dict[tuple[str, str, bool | None], Any] = {}
        self.untimed: dict[str, str] = {}  # row id -> why time_rows could not time it
        self._factory = world_factory
        self.timings: dict[str, float] = {}

    def world(self, dataset: str, observations: str | None = None, sliding: bool | None = None) -> Any:
        """The World of a dataset style, observation source and sliding rule (one each, reused)."""
        obs = observations or self.profile.training.observations
        key = (dataset, obs, sliding)
        if key not in self._worlds:
            self._worlds[key] = self._new_world(dataset, obs, sliding)
        return self._worlds[key]

    def _new_world(self, dataset: str, observations: str, sliding: bool | None, pose_cache: bool = True) -> Any:
        """A fresh World (or the tests' stand-in from the world factory), not yet remembered."""
        if self._factory is not None:
            return self._factory(dataset, observations) if sliding is None else self._factory(dataset, observations, sliding)
        from vlnrepro.training.world import World

        return World(self.profile, self.cache_dir, 0, dataset, observations, sliding, pose_cache=pose_cache)

    def timing_world(self, dataset: str, sliding: bool | None = None) -> Any:
        """A World of exact observations whose per-pose feature cache is off, so that a timed episode renders and
        encodes at every decision (a graph agent revisits node poses that an earlier evaluation, or another row,
        has cached on disk; timed through that cache its Time was a fraction of the work)."""
        key = (dataset, "exact-timing", sliding)
        if key not in self._worlds:
            self._worlds[key] = self._new_world(dataset, "exact", sliding, pose_cache=False)
        return self._worlds[key]

    def run_dir(self, row: Row) -> Path:
        """The row's run folder."""
        return self.runs_dir / row.run_id(self.seed)

    def train(self, row: Row) -> dict[str, Any]:
        """Train the row's run (or resume it, or return the finished one); {} for controls."""
        if not row.trained:
            return {}
        from vlnrepro.training.trainer import run_spec, train

        spec = run_spec(self.profile, row.dataset, row.agent, row.actions, row.variant, self.seed)
        self._set_aside_stale(self.run_dir(row), asdict(spec))
        record_training(self.run_dir(row), spec.key, 1)  # provenance; skips a finished run
        t0 = time.perf_counter()
        result = train(spec, self.run_dir(row), self.world(row.dataset, spec.observations, row.sliding), self.progress)
        self.timings.setdefault(f"train {row.run_id(self.seed)}", time.perf_counter() - t0)  # the first call trains
        return result

    @staticmethod
    def _set_aside_stale(run_dir: Path, spec_doc: Mapping[str, Any]) -> None:
        """A run folder holding another run (other settings, inputs or behaviour version) is renamed
        <run_id>.stale-<key>, not lost."""
        path = run_dir / "spec.json"
        if not path.exists():
            return
        old = keys.run_key(read_json(path))
        if old != keys.run_key(spec_doc):
            target = run_dir.with_name(f"{run_dir.name}.stale-{old[:12]}")
            if target.exists():
                import shutil

                shutil.rmtree(target)
            run_dir.rename(target)

    def _eval_key(self, row: Row, split: str, observations: str, limit: int) -> str:
        """keys.evaluation_key of evaluation_doc (the checkpoint and the predictor export are recorded beside the key)."""
        world = self.world(row.dataset, observations, row.sliding)
        episodes = Path(world.episode_files()[split])
        run_doc = read_json(self.run_dir(row) / "spec.json") if row.trained else {}
        return keys.evaluation_key(evaluation_doc(self.profile, row, split, observations, limit, self.seed, run_doc,
                                                  hashlib.sha256(episodes.read_bytes()).hexdigest()))

    @staticmethod
    def _needs_predictor(row: Row) -> bool:
        """Whether the row's evaluation uses the waypoint predictor."""
        from vlnrepro.agents.action_spaces import action_space

        return action_space(row.evaluated_actions).needs_predictor

    def _local_inputs(self, row: Row) -> dict[str, str]:
        """Digests of the checkpoint (`best.pt` tensors) and predictor export this machine would evaluate the row with;
        an input this machine does not have is left out (it cannot differ from the recorded one)."""
        out: dict[str, str] = {}
        best = self.run_dir(row) / "best.pt"
        if row.trained and best.exists():
            from vlnrepro.training.checkpoint import load_checkpoint

            out["checkpoint"] = keys.tensors_digest(load_checkpoint(best)["model"])
        if self._needs_predictor(row) and self._factory is None and exported_predictor_exists(self.cache_dir, self.profile):
            if row.dataset not in self._predictor_digests:  # one digest of the loaded weights per World, not per row
                self._predictor_digests[row.dataset] = predictor_weights_digest(self.world(row.dataset).predictor())
            out["predictor_weights"] = self._predictor_digests[row.dataset]
        return out

    def _entry_name(self, row: Row, index: Mapping[str, Any], name: str, key: str, local: Mapping[str, str]) -> str:
        """The evaluations.json entry of an evaluation: `name`. When that entry (same key) recorded another checkpoint or
        predictor export than this machine's, the difference is noted in `input_changes`, and with
        evaluate_changed_inputs the evaluation is `name-inputs-<digest of this machine's inputs>`, a new entry: the recorded
        one is never overwritten."""
        entry = index.get(name, {})
        changed = {k: (entry.get(k), v) for k, v in local.items() if entry.get("key") == key and entry.get(k) != v}
        if not changed:
            return name
        self.input_changes[(row.row, name)] = changed
        return f"{name}-inputs-{result_files.spec_digest(dict(local))[:8]}" if self.evaluate_changed_inputs else name

    def actor(self, row: Row, out: Path, world: Any) -> tuple[Any, Any, str, str, Any]:
        """What runs a row's episodes in a World: (action space capped as in training, trained policy or None, agent
        name for the engine, instruction tokens, predictor or None)."""
        from vlnrepro.agents.action_spaces import action_space, capped
        from vlnrepro.training.trainer import action_cap, load_trained_policy, tokens_kind

        space = capped(action_space(row.evaluated_actions), action_cap(self.profile))
        policy, agent, tokens = None, row.agent, "words"
        if row.trained:
            spec, policy = load_trained_policy(out, world)
            agent, tokens = "network", tokens_kind(spec.agent)
        predictor = world.predictor() if space.needs_predictor else None
        return space, policy, agent, tokens, predictor

    def evaluate(self, row: Row, split: str, observations: str | None = None, limit: int = 0, extras: bool = False
                 ) -> dict[str, dict[str, Any]]:
        """Per-episode stats of the row on a split (greedy; written as result files; reused while the key matches).

        The EXTRA_KEYS (e.g. `escapes`) are merged in when their side file exists; extras=True re-evaluates a cached
        evaluation written before the side file was kept."""
        from vlnrepro.training.trainer import evaluate_tasks

        obs = observations or self.profile.training.observations
        out = self.run_dir(row)
        if row.trained:
            self.train(row)
        key = self._eval_key(row, split, obs, limit)
        index_path = out / "evaluations.json"
        index = read_json(index_path) if index_path.exists() else {}
        local = self._local_inputs(row)
        name = self._entry_name(row, index, row.split_name(split, obs, self.profile.training.observations), key, local)
        extra = extra_stats_path(out, name)
        if index.get(name, {}).get("key") == key and result_files.result_paths(out, name)["stats_ep"].exists() \
                and (extra.exists() or not extras):
            return read_stats_with_extras(out, name)
        world = self.world(row.dataset, obs, row.sliding)
        space, policy, agent, tokens, predictor = self.actor(row, out, world)
        tasks = world.tasks(split, tokens, limit)
        t0 = time.perf_counter()
        per_episode, _, predictions = evaluate_tasks(tasks, space, world, policy, predictor, self.profile.training.batch_size,
                                                     row.dataset, agent, self.seed, progress=self.progress)
        seconds = time.perf_counter() - t0
        if not row.trained:
            result_files.write_spec(out, {"agent": row.agent, "actions": row.actions, "dataset": row.dataset,
                                          "profile": self.profile.name, "seed": self.seed})
        result_files.write_stats(out, name, per_episode)
        result_files.write_predictions(out, name, predictions)
        atomic_write_json(extra, {str(e): {k: s[k] for k in EXTRA_KEYS if k in s} for e, s in per_episode.items()}, indent=2)
        index = read_json(index_path) if index_path.exists() else {}
        index[name] = {"key": key, "episodes": len(per_episode), "seconds": round(seconds, 2), "observations": obs,
                       "machine": machine_label()}  # provenance, not part of the key
        if policy is not None:  # the inputs beside the key: which weights and which export were evaluated
            index[name]["checkpoint"] = keys.tensors_digest(policy.state_dict())
        digest = predictor_weights_digest(predictor)  # "" without a predictor
        if digest:
            index[name]["predictor_weights"] = digest
        atomic_write_json(index_path, index)
        return read_stats_with_extras(out, name)

    def time_episodes(self, row: Row, split: str = "val_unseen", n: int = 10) -> dict[str, float]:
        """Seconds of exact inference (render + encode + act, one episode at a time, one process) per episode id of the
        split's first n episodes; cached in evaluations.json under its key (timings are not rerun while it matches)."""
        times = self.time_rows([row], split, n)
        if row.row not in times:
            raise FileNotFoundError(f"row {row.row}: {self.untimed[row.row]}")
        return times[row.row]

    def time_rows(self, rows: Sequence[Row], split: str = "val_unseen", n: int = 10, retime: bool = False
                  ) -> dict[str, dict[str, float]]:
        """time_episodes of several rows: the rows without a cached timing (every row with retime) are timed in one
        interleaved pass, episode i of every row before episode i + 1, so that a load that comes and goes on a shared
        machine falls on every row alike (the Time claims are paired over episodes). Each entry also keeps the CPU
        seconds of the process per episode, the rows timed with it and the load average (provenance). Observations are
        rendered and encoded at every decision (`timing_world`). A trained row without a valid timing and without its
        checkpoint is left out, with the reason in `self.untimed`."""
        from vlnrepro.training.trainer import evaluate_tasks

        out: dict[str, dict[str, float]] = {}
        todo: list[_Timing] = []
        for row in rows:
            if row.trained:
                self.train(row)
            name = f"time:{row.split_name(split)}:{int(n)}"
            key = timing_key(self._eval_key(row, split, "exact", n))
            index_path = self.run_dir(row) / "evaluations.json"
            cached = (read_json(index_path) if index_path.exists() else {}).get(name, {})
            if cached.get("key") == key and not retime:
                out[row.row] = {str(k): float(v) for k, v in cached["seconds_per_episode"].items()}
                self.untimed.pop(row.row, None)
                continue
            if row.trained and not (self.run_dir(row) / "best.pt").exists():
                self.untimed[row.row] = (f"no timing of {name} without the pose cache, and no {self.run_dir(row) / 'best.pt'} "
                                         "to time (checkpoints are not committed: only runs trained on this machine can be timed)")
                continue
            world = self.timing_world(row.dataset, row.sliding)
            space, policy, agent, tokens, predictor = self.actor(row, self.run_dir(row), world)
            todo.append(_Timing(row, name, key, world, (space, world, policy, predictor, 1, row.dataset, agent, self.seed),
                                list(world.tasks(split, tokens, n))))
        load0 = _loadavg()
        for i in range(max((len(t.tasks) for t in todo), default=0)):
            for t in todo:
                if i < len(t.tasks):
                    t0, c0 = time.perf_counter(), time.process_time()
                    evaluate_tasks([t.tasks[i]], *t.run_args, progress=False)
                    eid = str(t.tasks[i].episode.episode_id)
                    t.wall[eid], t.cpu[eid] = time.perf_counter() - t0, time.process_time() - c0
        for world in {id(t.world): t.world for t in todo if t.row.trained}.values():  # trained agents observe (oracles need not)
            if self._factory is None:
                from vlnrepro.encoders import UncachedFeatureCache

                bypass = world.pose_feature_cache()
                if not isinstance(bypass, UncachedFeatureCache) or not bypass.stats["misses"]:
                    raise RuntimeError("timing: the World's pose cache was not bypassed (World.observe_exact no longer uses "
                                       "pose_feature_cache?); the Times would be partly cache reads")
        together = [t.row.row for t in todo]
        for t in todo:
            index_path = self.run_dir(t.row) / "evaluations.json"
            index_path.parent.mkdir(parents=True, exist_ok=True)
            index = read_json(index_path) if index_path.exists() else {}
            index[t.name] = {"key": t.key, "episodes": len(t.wall), "seconds_per_episode": t.wall,
                             "cpu_seconds_per_episode": t.cpu, "timed_with": together, "loadavg": [load0, _loadavg()],
                             "machine": machine_label()}  # all but the key and seconds: provenance
            atomic_write_json(index_path, index)
            out[t.row.row] = t.wall
            self.untimed.pop(t.row.row, None)
        return out

    def regenerate(self, rows: Sequence[Row], splits: Sequence[str], time_split: str = "", time_episodes: int = 0,
                   retime: bool = False) -> tuple[dict[tuple[str, str], dict[str, Any]], dict[str, dict[str, float]]]:
        """Train (once) and evaluate every row on the splits, and time exact inference of the paper rows when asked
        (controls are not timed; the untimed rows, every one with retime, in one interleaved pass): (evals, times)."""
        evals: dict[tuple[str, str], dict[str, Any]] = {}
        for r in rows:
            t0 = time.perf_counter()
            self.train(r)
            for split in splits:
                evals[(r.row, split)] = self.evaluate(r, split)
            self.timings[f"row {r.row}"] = time.perf_counter() - t0
        timed = [r for r in rows if r.group == "paper"] if time_split and time_episodes > 0 else []
        if not timed:
            return evals, {}
        t0 = time.perf_counter()
        times = self.time_rows(timed, time_split, time_episodes, retime)
        self.timings["timing"] = time.perf_counter() - t0
        return evals, times


@functools.cache
def _loadavg() -> float:
    """The 1-minute load average (NaN where the platform has none)."""
    import os

    try:
        return float(os.getloadavg()[0])
    except (AttributeError, OSError):
        return float("nan")


def pick_rows(rows: Sequence[Row], ids: Sequence[str] | None, table: str) -> tuple[Row, ...]:
    """The rows named by id (None / empty = all), in table order; ValueError naming the table for an unknown id."""
    if not ids:
        return tuple(rows)
    known = {r.row for r in rows}
    unknown = [i for i in ids if str(i) not in known]
    if unknown:
        raise ValueError(f"{table} rows {unknown}: known rows are {[r.row for r in rows]}")
    wanted = {str(i) for i in ids}
    return tuple(r for r in rows if r.row in wanted)


def exported_predictor_exists(cache_dir: str | Path, profile: Profile) -> bool:
    """Whether this machine has the profile's waypoint predictor: pinned for its spec, or exported to the cache."""
    from vlnrepro.predictor.api import agent_predictor_exists, predictor_spec

    return agent_predictor_exists(cache_dir, predictor_spec(profile))


def extra_stats_path(run_dir: str | Path, name: str) -> Path:
    """stats_extra_ckpt_{S}.json beside a split's stats_ep_ckpt_{S}.json: the EXTRA_KEYS per episode id."""
    p = result_files.result_paths(run_dir, name)["stats_ep"]
    return p.with_name(p.name.replace("stats_ep_ckpt_", "stats_extra_ckpt_", 1))


def read_stats_with_extras(run_dir: str | Path, name: str) -> dict[str, dict[str, Any]]:
    """Per-episode stats of a split's result files, with the EXTRA_KEYS merged in when their side file exists."""
    per = result_files.read_stats(run_dir, name)[1]
    path = extra_stats_path(run_dir, name)
    if path.exists():
        extra = read_json(path)
        per = {e: {**s, **extra.get(e, {})} for e, s in per.items()}
    return per


def seconds_stats(times: Mapping[str, float]) -> dict[str, dict[str, float]]:
    """Per-episode timings as stats rows ({id: {"seconds": s}}) for the paired bootstrap."""
    return {k: {"seconds": float(v)} for k, v in times.items()}


def auto_count(profile: Profile, value: int, per: int, minimum: int) -> int:
    """value when > 0, else one val-unseen episode in `per` of the profile's (at least minimum): the default size of
    the exact-observation subsets (timing, exact vs lattice) — smoke 1-2 episodes, full 20-50."""
    return int(value) if value > 0 else max(minimum, int(profile.episodes.r2r_val_unseen) // per)


def row_metrics(stats: Mapping[str, Mapping[str, Any]], columns: Sequence[str]) -> dict[str, float]:
    """Mean of each metric column over the episodes (points for rates, metres for lengths; NaN-safe)."""
    out = {}
    for col in columns:
        key, scale = METRICS[col]
        vals = np.array([float(s[key]) for s in stats.values() if s.get(key) is not None], float)
        vals = vals[np.isfinite(vals)]
        out[col] = float(vals.mean() * scale) if len(vals) else float("nan")
    return out


def agent_table(rows: Sequence[Row], evaluations: Mapping[tuple[str, str], Mapping[str, Mapping[str, Any]]],
                splits: Sequence[str], columns: Sequence[str], extra: Mapping[str, Mapping[str, Any]] | None = None) -> pd.DataFrame:
    """One line per row: row, group, agent, actions, eval_actions, variant, then <prefix>_<metric> and <prefix>_episodes."""
    records = []
    for r in rows:
        rec: dict[str, Any] = {"row": r.row, "group": r.group, "agent": r.label or r.agent, "train_actions": r.actions,
                               "eval_actions": r.evaluated_actions, "variant": r.variant or ""}
        for split in splits:
            stats = evaluations.get((r.row, split), {})
            prefix = SPLIT_PREFIX.get(split, split)
            rec.update({f"{prefix}_{c}": v for c, v in row_metrics(stats, columns).items()})
            rec[f"{prefix}_episodes"] = len(stats)
        rec.update((extra or {}).get(r.row, {}))
        records.append(rec)
    return pd.DataFrame.from_records(records)


def contrast(evals: Mapping[str, Mapping[str, Mapping[str, Any]]], weights: Mapping[str, float], metric: str, seed: int = 0,
             offset: float = 0.0) -> Interval:
    """Paired bootstrap of mean(sum_r weights[r] * metric(row r)) - offset over the episodes every row holds."""
    key, scale = METRICS[metric]
    shared = sorted(set.intersection(*(set(evals[r]) for r in weights)))
    values = []
    for e in shared:
        v = [evals[r][e].get(key) for r in weights]
        if all(x is not None for x in v):
            values.append(sum(w * float(x) for w, x in zip(weights.values(), v)) * scale)
    diffs = np.asarray(values, float)
    diffs = diffs[np.isfinite(diffs)] - offset
    return bootstrap(mean(diffs), len(diffs), seed=seed)


def paired(a: Mapping[str, Mapping[str, Any]], b: Mapping[str, Mapping[str, Any]], metric: str, seed: int = 0,
           offset: float = 0.0) -> Interval:
    """Paired bootstrap of mean(metric(b) - metric(a)) - offset over the shared episode ids (points for rates)."""
    return contrast({"a": a, "b": b}, {"b": 1.0, "a": -1.0}, metric, seed, offset)


def better(evals: Mapping[str, Mapping[str, Mapping[str, Any]]], winner: str, loser: str, metric: str,
           seed: int = 0, offset: float = 0.0) -> Claim:
    """Claim 'row winner > row loser (+ offset) in metric' by paired bootstrap (margin in the metric's units)."""
    iv = contrast(evals, {winner: 1.0, loser: -1.0}, metric, seed, offset)
    shown = f" {-offset:+g}" if offset else ""
    return bootstrap_claim(f"{metric} #{winner} > #{loser}{shown}", iv,
                           f"{iv.estimate:+.2f} [{iv.lo:+.2f}, {iv.hi:+.2f}] over {iv.n_units} episodes")


def within(name: str, evals: Mapping[str, Mapping[str, Mapping[str, Any]]], a: str, b: str, metric: str, tolerance: float,
           seed: int = 0, id: str = "") -> Claim:
    """Closeness: held when the paired 95% interval of metric(b) - metric(a) lies inside +-tolerance, not held when
    it lies wholly outside, inconclusive otherwise. Margin = tolerance - |estimate| and ci95 is the interval of that
    margin (tolerance - the largest / smallest |difference| the difference's interval allows), so held <=> ci95 > 0
    and not held <=> ci95 < 0, as for every other claim; the difference itself is in the detail."""
    iv = paired(evals[a], evals[b], metric, seed)
    if -tolerance < iv.lo and iv.hi < tolerance:
        outcome = HELD
    elif iv.lo > tolerance or iv.hi < -tolerance:
        outcome = NOT_HELD
    else:
        outcome = INCONCLUSIVE
    nearest = 0.0 if iv.lo <= 0.0 <= iv.hi else min(abs(iv.lo), abs(iv.hi))
    margin_ci = (float(tolerance - max(abs(iv.lo), abs(iv.hi))), float(tolerance - nearest))
    return Claim(name, outcome == HELD, float(tolerance - abs(iv.estimate)),
                 f"{metric} #{b} - #{a} = {iv.estimate:+.2f} [{iv.lo:+.2f}, {iv.hi:+.2f}] vs +-{tolerance:g} over {iv.n_units} episodes",
                 outcome, margin_ci, id)


def above(stats: Mapping[str, Mapping[str, Any]], metric: str, threshold: float, seed: int = 0) -> Claim:
    """Claim 'metric > threshold' by bootstrap over the row's episodes (points for rates)."""
    key, scale = METRICS[metric]
    vals = np.array([float(s[key]) * scale for s in stats.values() if s.get(key) is not None], float)
    iv = bootstrap(mean(vals - threshold), len(vals), seed=seed)
    return bootstrap_claim(f"{metric} > {threshold:g}", iv, f"{iv.estimate + threshold:.1f} over {iv.n_units} episodes")


ORACLE_SR = 95.0  # S.oracle: an oracle agent reaches SR >= 95% in its action space (docs/experiments.md §2: ~2% end outside 3 m)
ClaimSpec = tuple[str, str, Sequence[str], Callable[[], list[Claim]]]  # (id, text, rows it needs, its sub-claims)
Part = tuple[Sequence[str], Callable[[], Claim]]  # (rows a sub-claim needs, the sub-claim)
JUDGED_WITHOUT = "judged without them: "  # a not-run claim's note: the sub-claims whose rows have results


@dataclass(frozen=True)
class Parts:
    """A claim's sub-claims, each with the rows it needs. Called, it judges them all (the claim); while a row is
    missing, `judged` gives the sub-claims whose rows have results, shown beside 'not run', never as a verdict."""

    parts: tuple[tuple[tuple[str, ...], Callable[[], Claim]], ...]

    def __call__(self) -> list[Claim]:
        """Every sub-claim (all rows present)."""
        return [judge() for _, judge in self.parts]

    def judged(self, have: set[str]) -> list[Claim]:
        """The sub-claims whose rows all have results."""
        return [judge() for rows, judge in self.parts if set(rows) <= have]


def parts_spec(cid: str, text: str, parts: Sequence[Part], rows: Sequence[str] | None = None) -> ClaimSpec:
    """The spec of a claim made of sub-claims on their own rows (its rows: theirs, in the order of `rows` if given)."""
    needed = list(dict.fromkeys(r for need, _ in parts for r in need))
    if rows is not None:
        if set(rows) != set(needed):
            raise ValueError(f"claim {cid}: rows {list(rows)} are not the rows its parts need, {needed}")
        needed = list(rows)
    return (cid, text, needed, Parts(tuple((tuple(need), judge) for need, judge in parts)))


def not_run_note(cid: str, needed: Sequence[str], have: set[str], parts: Callable[[], list[Claim]]) -> str:
    """'<id> (needs rows ...)', with the sub-claims judged on the rows there are when the spec has Parts."""
    note = f"needs rows {', '.join(n for n in needed if n not in have)}"
    judged = parts.judged(have) if isinstance(parts, Parts) else []
    if judged:
        note += "; " + JUDGED_WITHOUT + "; ".join(part_text(c) for c in judged)
    return f"{cid} ({note})"


def claims_of_rows(specs: Sequence[ClaimSpec], have: set[str]) -> tuple[list[Claim], list[str]]:
    """all_of claims of the specs whose rows all have results; the others listed as not run."""
    claims, missing = [], []
    for cid, text, needed, parts in specs:
        if not set(needed) <= have:
            missing.append(not_run_note(cid, needed, have, parts))
            continue
        claims.append(all_of(f"{cid}: {text}", parts(), id=cid))
    return claims, missing


def better_part(evals: Mapping[str, Mapping[str, Mapping[str, Any]]], winner: str, loser: str, metric: str,
                seed: int = 0, offset: float = 0.0) -> Part:
    """The sub-claim 'row winner > row loser in metric' (better) with the two rows it needs."""
    return ((winner, loser), functools.partial(better, evals, winner, loser, metric, seed, offset))


def beats_spec(cid: str, text: str, evals: Mapping[str, Mapping[str, Mapping[str, Any]]], winner: str, loser: str,
               seed: int = 0, metric: str = "SR") -> ClaimSpec:
    """The spec of 'row winner > row loser in metric' (the sanity claims S.random / S.language)."""
    return (cid, text, [winner, loser], lambda: [better(evals, winner, loser, metric, seed)])


def oracle_spec(cid: str, text: str, evals: Mapping[str, Mapping[str, Mapping[str, Any]]], oracle: str, seed: int = 0) -> ClaimSpec:
    """The spec of S.oracle: the oracle row reaches SR >= ORACLE_SR."""
    return (cid, text, [oracle], lambda: [above(evals[oracle], "SR", ORACLE_SR, seed)])
