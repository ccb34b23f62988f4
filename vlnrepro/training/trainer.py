"""Imitation learning of an agent on a profile's benchmark, resumable, with model selection on val_seen.

Per epoch: the train episodes in a seeded order, in batches run side by side (vlnrepro.training.engine.run_batch),
cross-entropy to the oracle over active episode-steps, AdamW, gradient clipping; schedule sampling executes the
oracle's action with probability ratio ** (epoch // decay_every + 1) (CMA 0.75, VLN-BERT 0.5, RxR VLN-BERT 0.75).
After every epoch: greedy evaluation on (a subset of) val_seen, `train_log.csv`, `last.pt` (atomically; resuming
from it continues the same run bit for bit) and `best.pt` when val_seen SR (then SPL) improves. A finished run
writes `result.json` and is never repeated. Run folders: `<results>/<profile>/runs/<run_id>/` (docs/experiments.md §5);
`spec.json` there holds the run's key (vlnrepro.training.keys: the spec, the trainer's behaviour version and the
profile values of its inputs), so a run of other settings or another behaviour version is refused; the trainer's
source digest (`code`) is recorded there as provenance only.
Under torchrun the batches are split by house over the processes (vlnrepro.training.distributed); one process
trains exactly as before.
"""

from __future__ import annotations

import csv
import io
import math
import time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch
from tqdm.auto import tqdm

from vlnrepro.agents.action_spaces import HIGH_LEVEL_MAX_DECISIONS, action_space, capped
from vlnrepro.agents.networks import PolicyConfig, build_policy
from vlnrepro.code_version import code_version
from vlnrepro.config import Profile, load_profile
from vlnrepro.io_utils import DataError, atomic_write_json, atomic_write_text, read_json
from vlnrepro.training import distributed, keys, result_files
from vlnrepro.training.checkpoint import load_checkpoint, numpy_state, restore_numpy, save_checkpoint
from vlnrepro.training.engine import BatchConfig, run_batch
from vlnrepro.training.world import World, agent_of, check_dataset

AGENTS = ("cma", "vlnbert")
VARIANTS = ("", "no-language", "sliding")  # sliding: an agent without sliding (RxR) trained and run with it (Table A2)
TRAINER_CODE = ("vlnrepro.training.trainer", "vlnrepro.training.engine", "vlnrepro.training.distributed", "vlnrepro.agents.networks", "vlnrepro.agents.cma",
                "vlnrepro.agents.vlnbert", "vlnrepro.agents.candidates", "vlnrepro.agents.execution", "vlnrepro.agents.oracles")


@dataclass(frozen=True)
class RunSpec:
    """Everything a training run's numbers depend on (written as spec.json; keys.run_key hashes all but `code`)."""

    profile: str
    dataset: str
    agent: str
    actions: str
    variant: str = ""
    seed: int = 0
    epochs: int = 1
    batch_size: int = 4
    lr: float = 2.5e-4
    grad_clip: float = 5.0
    weight_decay: float = 0.0
    ratio: float = 0.75
    decay_every: int = 5
    max_train_episodes: int = 0  # 0 = all
    max_eval_episodes: int = 0  # val_seen episodes for model selection (0 = all)
    max_actions: int = 0  # step cap of long spaces (agents.action_spaces.capped; 0 = none)
    observations: str = "lattice"  # observation source of training and model selection (vlnrepro.training.world)
    lattice_spacing: float = 0.25
    code: str = ""  # provenance: code_version(*TRAINER_CODE) of the trainer that wrote the spec (not in the key)
    behaviour: int = keys.TRAINER_BEHAVIOUR
    inputs: Mapping[str, Any] = field(default_factory=dict, hash=False)  # keys.run_inputs: upstream profile values

    def __post_init__(self) -> None:
        """Validate names (errors list the valid ones)."""
        check_dataset(self.dataset)
        if self.agent not in AGENTS:
            raise ValueError(f"agent {self.agent!r}: trainable agents are {AGENTS}")
        if self.variant not in VARIANTS:
            raise ValueError(f"variant {self.variant!r}: expected one of {VARIANTS[1:]} or none")
        if self.variant == "sliding" and check_dataset(self.dataset).allow_sliding:
            raise ValueError(f"variant 'sliding': the {self.dataset} agent slides already")
        action_space(self.actions)

    @property
    def sliding(self) -> bool | None:
        """The motion rule the run's World must use: True for the sliding variant, else the dataset's (None)."""
        return True if self.variant == "sliding" else None

    @property
    def run_id(self) -> str:
        """`{dataset}-{agent}-{actions}[-{variant}]-s{seed}` (docs/experiments.md §5)."""
        return result_files.run_id(self.dataset, self.agent, self.actions, self.seed, self.variant or None)

    @property
    def key(self) -> str:
        """The run's key (keys.run_key of its spec document)."""
        return keys.run_key(asdict(self))

    @classmethod
    def from_doc(cls, doc: Mapping[str, Any], path: Path | str = "spec.json") -> "RunSpec":
        """The spec of a spec.json document (provenance keys beside the spec ignored; DataError naming the field)."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(doc) - names - set(keys.PROVENANCE))
        if unknown:
            raise DataError(path, unknown[0], f"not a field of a run spec (known: {sorted(names)})")
        try:
            return cls(**{k: v for k, v in doc.items() if k in names})
        except (TypeError, ValueError) as exc:
            raise DataError(path, "<spec>", str(exc)) from exc


@dataclass(frozen=True)
class CheckpointEvery:
    """When the trainer writes `last.pt` inside an epoch: after every `batches` batches (0: never by count) or once
    `minutes` have passed since the last checkpoint (0: never by time). Not part of a run: the numbers do not change."""

    batches: int = 0
    minutes: float = 5.0


def oracle_ratio(base: float, epoch: int, decay_every: int = 5) -> float:
    """Probability of executing the oracle's action in an epoch: base ** (epoch // decay_every + 1)."""
    return float(base) ** (epoch // decay_every + 1)


def run_spec(profile: Profile | str, dataset: str, agent: str, actions: str, variant: str = "", seed: int = 0) -> RunSpec:
    """The spec of a run from the profile's training section (CMA / VLN-BERT learning rates and ratios)."""
    prof = load_profile(profile) if isinstance(profile, str) else profile
    t = prof.training
    lr = t.lr_cma if agent == "cma" else t.lr_vlnbert
    space = action_space(actions)
    return RunSpec(prof.name, dataset, agent, actions, variant, seed, t.epochs, t.batch_size, lr,
                   ratio=t.ratio(dataset, agent), max_train_episodes=t.max_episodes_train,
                   max_eval_episodes=t.max_episodes_eval, max_actions=action_cap(prof), observations=t.observations, lattice_spacing=t.lattice_spacing,
                   code=code_version(*TRAINER_CODE), inputs=keys.run_inputs(prof, space.needs_predictor))


def run_world(spec: RunSpec, cache_dir: str | Path | None = None) -> World:
    """The World a run trains and is evaluated in: its profile's benchmark, with the observation source, lattice spacing
    and motion rule of its spec (`cache_dir` defaults to results/<profile>/cache)."""
    cache = Path("results") / spec.profile / "cache" if cache_dir is None else Path(cache_dir)
    return World(load_profile(spec.profile), cache, 0, spec.dataset, spec.observations, spec.sliding, spec.lattice_spacing)


def action_cap(profile: Profile) -> int:
    """Step cap of long action spaces (low-level, short steps): none (0) when the profile allows the paper's 20
    decisions; a profile allowing fewer (smoke: 10, for CI time) caps them at 8 steps per allowed decision."""
    t = int(profile.training.max_steps)
    return 0 if t >= HIGH_LEVEL_MAX_DECISIONS else 8 * t


def policy_config(spec: RunSpec, world: World) -> PolicyConfig:
    """Network sizes for a run (the profile's `training.network` recorded in the spec's inputs, else the defaults), sized
    to the world's features and vocabulary."""
    dims = world.feature_dims
    vocab = _vocab_size(world)
    base = PolicyConfig(vocab_size=vocab, rgb_dim=dims["rgb"], depth_dim=dims["depth"], no_language=spec.variant == "no-language")
    sizes = {k: v for k, v in dict(spec.inputs.get("network") or {}).items() if v is not None}
    return replace(base, **sizes)


def _vocab_size(world: World) -> int:
    """Size of the word vocabulary of the dataset's episode files."""
    from vlnrepro.data.episodes import load_instruction_vocab

    vocab = load_instruction_vocab(world.episode_files()["train"]) or {}
    return int(vocab.get("num_vocab") or len(vocab.get("word_list", [])) or 1)


def tokens_kind(agent: str) -> str:
    """Which instruction ids an agent reads: word ids (CMA) or WordPiece ids (VLN-BERT)."""
    return "bert" if agent == "vlnbert" else "words"


def build_run_policy(spec: RunSpec, world: World) -> torch.nn.Module:
    """The run's freshly initialized network (seeded)."""
    torch.manual_seed(spec.seed)
    return build_policy(spec.agent, action_space(spec.actions).kind, policy_config(spec, world))


def _log_csv(rows: list[dict[str, Any]]) -> str:
    """train_log.csv text."""
    buf = io.StringIO()
    if rows:
        w = csv.DictWriter(buf, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return buf.getvalue()


def train(spec: RunSpec, run_dir: str | Path, world: World | None = None, progress: bool = True,
          stop_after: int | None = None, checkpoint: CheckpointEvery | None = None, stop_after_batches: int | None = None
          ) -> dict[str, Any]:
    """Train (or resume, or return the finished) run into run_dir; returns result.json's content.

    `last.pt` is written after every epoch and inside one (`checkpoint`: every N batches or M minutes, default
    CheckpointEvery()), holding the position in the epoch's episode order, the losses so far and every process's
    generators, so a run killed anywhere resumes bit for bit. stop_after: stop once this many epochs are done in
    total; stop_after_batches: stop after this many batches of this call, right after a checkpoint (interruptions, for
    tests). Under an initialized process group (torchrun) every process calls this; rank 0 writes the files."""
    group = distributed.current()
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    spec_doc = asdict(spec)
    spec_hash = keys.run_key(spec_doc)
    if group.writer:
        _check_spec(run_dir, spec_doc, spec_hash)
    if group.size > 1:
        distributed.gather(None, group)  # the others wait for rank 0's spec.json, then check it too
        _check_spec(run_dir, spec_doc, spec_hash, write=False)
    if (run_dir / "result.json").exists():
        return read_json(run_dir / "result.json")
    world = world or run_world(spec)
    _check_world(spec, world)
    space = capped(action_space(spec.actions), spec.max_actions)
    policy = build_run_policy(spec, world)
    opt = torch.optim.AdamW([p for p in policy.parameters() if p.requires_grad], lr=spec.lr, weight_decay=spec.weight_decay)
    # the episode order comes from a generator every process of a group shares; schedule sampling and dropout
    # from the process's own (a single process is rank 0): N processes walk the batches one process walks
    rng = np.random.default_rng([spec.seed, 7])
    roll = np.random.default_rng([spec.seed, 7, 1 + group.rank])
    torch.manual_seed(spec.seed * 1009 + 1 + group.rank)
    log: list[dict[str, Any]] = []
    epoch0, best, resume = 0, None, None
    last = run_dir / "last.pt"
    if last.exists():
        ckpt = load_checkpoint(last, spec_hash)
        policy.load_state_dict(ckpt["model"])
        opt.load_state_dict(ckpt["optimizer"])
        torch.set_rng_state(ckpt["torch_rng"])
        rng, log, epoch0 = restore_numpy(ckpt["numpy_rng"]), list(ckpt["log"]), int(ckpt["epoch"])
        best = ckpt.get("extra", {}).get("best")
        resume = ckpt.get("extra", {}).get("in_epoch")  # None: written after a whole epoch
        roll = _restore_rank(last, ckpt, group)
    predictor = world.predictor() if space.needs_predictor else None
    tasks = world.tasks("train", tokens_kind(spec.agent), spec.max_train_episodes)
    val = world.tasks("val_seen", tokens_kind(spec.agent), spec.max_eval_episodes)
    owners = distributed.house_owners([t.episode.scene_id for t in tasks + val], group.size)
    val_mine = distributed.mine(val, owners, group)
    end = spec.epochs if stop_after is None else min(spec.epochs, stop_after)
    every = checkpoint or CheckpointEvery()
    batches_run, since = 0, time.perf_counter()

    def save_last(epoch: int, in_epoch: dict[str, Any] | None) -> None:
        """last.pt after `epoch` whole epochs (+ the position inside the next one); every process's generators."""
        extra = {"best": best, "ranks": distributed.gather({"numpy": numpy_state(roll), "torch": torch.get_rng_state()}, group)}
        if in_epoch is not None:
            extra["in_epoch"] = in_epoch
        if group.writer:
            save_checkpoint(last, spec_hash=spec_hash, epoch=epoch, model=policy, optimizer=opt, rng=rng, log=log, extra=extra)

    for epoch in range(epoch0, end):
        t0 = time.perf_counter()
        ratio = oracle_ratio(spec.ratio, epoch, spec.decay_every)
        if resume is not None:  # inside this epoch: its order, position, losses and time so far
            order, first, losses = np.asarray(resume["order"], np.int64), int(resume["next"]), list(resume["losses"])
            t0 -= float(resume["seconds"])
            resume = None
        else:
            order, first, losses = rng.permutation(len(tasks)), 0, []
        policy.train()
        bar = tqdm(range(first, len(order), spec.batch_size), desc=f"{spec.run_id} epoch {epoch}", leave=False,
                   disable=not (progress and group.writer))
        for s in bar:
            batch = distributed.mine([tasks[i] for i in order[s: s + spec.batch_size]], owners, group)
            loss, outcomes = run_batch(batch, space, world, BatchConfig("network", True, ratio, spec.dataset), roll, policy,
                                       predictor) if batch else (None, [])
            # the loss is a mean over this process's terms (one per live episode and decision); a group re-weights
            # it by its share of the whole batch's terms and sums the gradients
            n = sum(o.stats["decisions"] for o in outcomes) if loss is not None else 0
            total = distributed.sum_scalar(n, group)
            batches_run += 1
            if total > 0:
                opt.zero_grad(set_to_none=True)
                if loss is not None:
                    (loss if n == total else loss * (n / total)).backward()
                distributed.all_reduce_gradients(policy.parameters(), group)
                value = float(loss.detach()) if group.size == 1 else distributed.sum_scalar(float(loss.detach()) * n / total if loss is not None else 0.0, group)
                torch.nn.utils.clip_grad_norm_(policy.parameters(), spec.grad_clip)
                opt.step()
                losses.append(value)
                bar.set_postfix(loss=f"{np.mean(losses):.3f}")
            stopping = stop_after_batches is not None and batches_run >= stop_after_batches
            if s + spec.batch_size < len(order) and (stopping or _checkpoint_due(every, batches_run, since, group)):
                save_last(epoch, {"order": order.tolist(), "next": s + spec.batch_size, "losses": losses,
                                  "seconds": round(time.perf_counter() - t0, 3)})
                since = time.perf_counter()
                if stopping:
                    return {"complete": False, "epochs_done": len(log), "in_epoch": epoch}
        stats = _select_stats(val, val_mine, space, world, policy, predictor, spec, group)
        row = {"epoch": epoch, "loss": float(np.mean(losses)) if losses else math.nan, "oracle_ratio": ratio,
               "val_seen_sr": stats["success"], "val_seen_spl": stats["spl"], "seconds": round(time.perf_counter() - t0, 3)}
        log.append(row)
        score = (stats["success"] or 0.0, stats["spl"] or 0.0)
        improved = best is None or score > tuple(best["score"])
        if improved:
            best = {"epoch": epoch, "score": list(score)}
        if group.writer and improved:
            save_checkpoint(run_dir / "best.pt", spec_hash=spec_hash, epoch=epoch + 1, model=policy, optimizer=opt, rng=rng, log=log)
        save_last(epoch + 1, None)
        since = time.perf_counter()
        if group.writer:
            atomic_write_text(run_dir / "train_log.csv", _log_csv(log))
        if stop_after_batches is not None and batches_run >= stop_after_batches:
            return {"complete": False, "epochs_done": len(log)}
    if len(log) < spec.epochs:
        return {"complete": False, "epochs_done": len(log)}
    result = {"complete": True, "run_id": spec.run_id, "epochs_done": len(log), "best_epoch": best["epoch"] if best else None,
              "log": log, "spec_hash": spec_hash}
    if group.writer:
        atomic_write_json(run_dir / "result.json", result)
    return result


def _checkpoint_due(every: CheckpointEvery, batches: int, since: float, group: distributed.Group) -> bool:
    """Whether to write a checkpoint inside the epoch now (by batch count, or by rank 0's clock, shared with the group)."""
    if every.batches > 0 and batches % every.batches == 0:
        return True
    if every.minutes <= 0:
        return False
    due = float(time.perf_counter() - since >= 60.0 * every.minutes)
    return bool(due if group.size == 1 else distributed.sum_scalar(due if group.writer else 0.0, group))


def _select_stats(val: list[Any], val_mine: list[Any], space: Any, world: World, policy: torch.nn.Module, predictor: Any,
                  spec: RunSpec, group: distributed.Group) -> dict[str, Any]:
    """Aggregate greedy val_seen stats for model selection (a group evaluates its houses each and pools them)."""
    if group.size == 1:
        return evaluate_tasks(val, space, world, policy, predictor, spec.batch_size, spec.dataset, progress=False)[1]
    per_episode = evaluate_tasks(val_mine, space, world, policy, predictor, spec.batch_size, spec.dataset, progress=False)[0]
    pooled: dict[Any, Any] = {}
    for part in distributed.gather(per_episode, group):
        pooled.update(part)
    return result_files.aggregate_stats({t.episode.episode_id: pooled[t.episode.episode_id] for t in val})


def _restore_rank(path: Path, ckpt: dict[str, Any], group: distributed.Group) -> np.random.Generator:
    """This process's schedule-sampling generator (and its torch RNG) from a checkpoint written by as many
    processes; DataError when the field is missing or another number of processes wrote it."""
    ranks = ckpt.get("extra", {}).get("ranks")
    if not isinstance(ranks, list):
        raise DataError(path, "extra.ranks", "missing (a checkpoint of an older trainer): remove the run folder to retrain")
    if len(ranks) != group.size:
        raise DataError(path, "extra.ranks", f"written by {len(ranks)} training process(es): resume it with as many, not {group.size}")
    torch.set_rng_state(ranks[group.rank]["torch"])
    return restore_numpy(ranks[group.rank]["numpy"])


def _check_world(spec: RunSpec, world: World) -> None:
    """A run trains on the observation source and agent its spec names (ValueError otherwise; stand-in worlds
    without them pass)."""
    agent = getattr(world, "agent", None)
    if agent is not None and agent.allow_sliding != agent_of(spec.dataset, spec.sliding).allow_sliding:
        raise ValueError(f"{spec.run_id}: the spec's agent has allow_sliding={not agent.allow_sliding}, the world's {agent.allow_sliding}")
    if not hasattr(world, "observations"):
        return
    spacing = getattr(world, "lattice_spacing", spec.lattice_spacing)
    if world.observations != spec.observations or (spec.observations == "lattice" and spacing != spec.lattice_spacing):
        raise ValueError(f"{spec.run_id}: the spec trains on {spec.observations} observations (spacing {spec.lattice_spacing} m) "
                         f"but the world gives {world.observations} (spacing {spacing} m)")


def _check_spec(run_dir: Path, spec_doc: dict[str, Any], spec_hash: str, write: bool = True) -> None:
    """Write spec.json, or refuse a run folder that holds another run (other settings, inputs or behaviour version;
    the provenance keys, e.g. the source digest `code`, do not count)."""
    path = run_dir / "spec.json"
    if path.exists() or not write:
        old = read_json(path)
        if keys.run_key(old) != spec_hash:
            changed = _changed_fields(keys.keyed(old), keys.keyed(spec_doc))
            raise DataError(path, changed[0] if changed else "<spec>",
                            f"this run folder holds another run (differs in {changed}); remove it or use another folder")
        return
    result_files.write_spec(run_dir, spec_doc)


def _changed_fields(old: Mapping[str, Any], new: Mapping[str, Any], prefix: str = "") -> list[str]:
    """Dotted names of the fields two spec documents differ in (nested mappings, e.g. `inputs.scenes.n_train`)."""
    out: list[str] = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k), new.get(k)
        if isinstance(a, Mapping) and isinstance(b, Mapping):
            out += _changed_fields(a, b, f"{prefix}{k}.")
        elif a != b:
            out.append(f"{prefix}{k}")
    return out


def load_trained_policy(run_dir: str | Path, world: World, which: str = "best") -> tuple[RunSpec, torch.nn.Module]:
    """(spec, network in eval mode) of a trained run folder (`best.pt` or `last.pt`, weights_only); without `best.pt`,
    the compact checkpoint the profile's artifacts manifest lists for the run (vlnrepro.training.compact)."""
    run_dir = Path(run_dir)
    spec_path = run_dir / "spec.json"
    if not spec_path.exists():
        raise FileNotFoundError(f"{run_dir}: not a run folder (no spec.json); train it with python -m vlnrepro train")
    doc = read_json(spec_path)
    spec = RunSpec.from_doc(doc, spec_path)
    if which == "best" and not (run_dir / "best.pt").exists():
        committed = _committed_policy(run_dir, doc, spec, world)
        if committed is not None:
            return spec, committed.eval()
    ckpt = load_checkpoint(run_dir / f"{which}.pt", keys.run_key(doc))
    policy = build_run_policy(spec, world)
    try:
        policy.load_state_dict(ckpt["model"])
    except RuntimeError as exc:
        raise DataError(run_dir / f"{which}.pt", "model", f"does not fit the run's network: {exc}") from exc
    return spec, policy.eval()


def _committed_policy(run_dir: Path, doc: Mapping[str, Any], spec: RunSpec, world: World) -> torch.nn.Module | None:
    """The run's network from its committed compact checkpoint (manifest entry and digests checked), None without one."""
    from vlnrepro.training.compact import committed_compact, load_compact

    found = committed_compact(run_dir)
    if found is None:
        return None
    policy = build_run_policy(spec, world)
    load_compact(found[1], policy, keys.run_key(doc), listed_in=found[0])
    return policy


def evaluate_tasks(tasks: list[Any], space: Any, world: World, policy: torch.nn.Module | None, predictor: Any, batch_size: int,
                   dataset: str, agent: str = "network", seed: int = 0, progress: bool = True) -> tuple[dict[Any, Any], dict[str, Any], dict[Any, Any]]:
    """Greedy rollouts of tasks: (per-episode stats, aggregate stats, predictions) — the result files' content."""
    rng = np.random.default_rng([seed, 11])
    per_episode, predictions = {}, {}
    was_training = policy.training if policy is not None else False
    if policy is not None:
        policy.eval()
    bar = tqdm(range(0, len(tasks), batch_size), desc=f"evaluate {space.name}", leave=False, disable=not progress)
    with torch.no_grad():
        for s in bar:
            _, outcomes = run_batch(tasks[s: s + batch_size], space, world, BatchConfig(agent, False, 0.0, dataset), rng, policy, predictor)
            for o in outcomes:
                per_episode[o.episode_id] = o.stats
                predictions[o.episode_id] = o.trajectory
            bar.set_postfix(SR=f"{np.mean([v['success'] for v in per_episode.values()]):.2f}")
    if policy is not None and was_training:
        policy.train()
    return per_episode, result_files.aggregate_stats(per_episode), predictions
