"""The `train`, benchmark `evaluate`, `inference` and `build-lattices` commands (VLN-CE's run.py --run-type train|eval|inference);
their arguments are defined with every other verb's in vlnrepro/__main__.py."""

from __future__ import annotations

import argparse
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any

from vlnrepro.agents.action_spaces import action_space, capped
from vlnrepro.config import load_profile
from vlnrepro.training import result_files
from vlnrepro.training.provenance import predictor_digest, record_training
from vlnrepro.training.world import World


ACTIVATION_MEMORY_GIB = 4.0  # train --offload-activations: activations held in memory per process before files


def runs_root(profile: str) -> Path:
    """Where a profile's runs live: results/<profile>/runs/."""
    return Path("results") / profile / "runs"


def cache_dir(profile: str) -> Path:
    """A profile's cache folder (as the notebooks use it)."""
    return Path("results") / profile / "cache"


def train_command(args: argparse.Namespace) -> dict[str, Any]:
    """Train one run into results/<profile>/runs/<run_id>/ (`<run_id>-e<N>/` for another --epochs than the profile's;
    under torchrun: one process of a data-parallel group)."""
    from dataclasses import replace

    from vlnrepro.training import distributed
    from vlnrepro.training.trainer import CheckpointEvery, run_spec, run_world, train

    offload = offload_context(args)  # checked before the process group starts
    group = distributed.init_from_env()
    spec = run_spec(args.profile, args.dataset, args.agent, args.actions, args.variant, args.seed)
    profile_epochs = spec.epochs
    if args.epochs is not None:
        spec = replace(spec, epochs=int(args.epochs))
    world = run_world(spec, cache_dir(args.profile))
    out = runs_root(args.profile) / run_folder(spec.run_id, spec.epochs, profile_epochs)
    if group.writer:  # which machine (re)starts this run: provenance, not part of the spec
        record_training(out, spec.key, group.size)
    with offload:
        every = CheckpointEvery(minutes=max(0.0, float(getattr(args, "checkpoint_minutes", 5.0))))
        result = train(spec, out, world, progress=group.writer, checkpoint=every)
    if group.writer:
        print(f"{spec.run_id}: {out} ({result.get('epochs_done')} epochs, best epoch {result.get('best_epoch')})"
              + (f" on {group.size} processes" if group.size > 1 else ""))
    distributed.close(group)
    return result


def run_folder(run_id: str, epochs: int, profile_epochs: int) -> str:
    """A training's folder name: the run id, with `-e<N>` when it trains another number of epochs than its profile."""
    if epochs < 1:
        raise ValueError(f"--epochs must be >= 1, got {epochs}")
    return run_id if epochs == profile_epochs else f"{run_id}-e{epochs}"


def offload_context(args: argparse.Namespace) -> AbstractContextManager[Any]:
    """The trainer's memory strategy: offload_activations under --offload-activations (validated by
    activation_budget), nothing otherwise (also for a Namespace built without the option)."""
    from contextlib import nullcontext

    from vlnrepro.training.offload import offload_activations

    budget = activation_budget(args)
    folder = getattr(args, "offload_activations", None)
    return offload_activations(folder, budget) if folder else nullcontext()


def activation_budget(args: argparse.Namespace) -> int:
    """Bytes of activations a process holds in memory under --offload-activations (ValueError for a negative size, or
    a size without the option)."""
    gib = getattr(args, "activation_memory", None)
    if gib is not None and not getattr(args, "offload_activations", None):
        raise ValueError("--activation-memory needs --offload-activations DIR")
    gib = ACTIVATION_MEMORY_GIB if gib is None else float(gib)
    if not gib >= 0:
        raise ValueError(f"--activation-memory must be >= 0 GiB, got {gib}")
    return int(gib * 2**30)


def evaluate_benchmark(args: argparse.Namespace) -> dict[str, Path]:
    """Evaluate a trained run or a control agent on a benchmark split; writes the result files (docs/experiments.md §5)."""
    from vlnrepro.training.trainer import action_cap, evaluate_tasks, load_trained_policy, tokens_kind

    profile = load_profile(args.profile)
    policy, agent, dataset = None, args.agent, args.dataset
    observations = getattr(args, "observations", None)
    which = checkpoint_of(args)
    if args.run:
        run_dir = runs_root(args.profile) / args.run
        spec = run_spec_of(run_dir)  # the run's dataset and motion rule build its World (its vocabulary sizes the network)
        world = World(profile, cache_dir(args.profile), 0, spec.dataset, observations, spec.sliding)
        spec, policy = load_trained_policy(run_dir, world, which)
        agent, dataset, train_actions = "network", spec.dataset, spec.actions
        tokens = tokens_kind(spec.agent)
        out = Path(args.out) if args.out else run_dir
    else:
        if agent not in ("oracle", "random"):
            raise ValueError(f"--agent {agent!r}: without --run only the controls oracle | random are evaluated")
        if not args.actions:
            raise ValueError("--actions is required with --agent oracle | random")
        world = World(profile, cache_dir(args.profile), 0, dataset, observations)
        train_actions, tokens = args.actions, "words"
        out = Path(args.out) if args.out else runs_root(args.profile) / result_files.run_id(dataset, agent, args.actions, args.seed)
    eval_actions = args.eval_actions or args.actions or train_actions
    space = capped(action_space(eval_actions), action_cap(profile))
    predictor = world.predictor() if space.needs_predictor else None
    tasks = world.tasks(args.split, tokens, max(0, int(getattr(args, "limit", 0) or 0)))  # 0 = every episode of the split
    permuted = bool(getattr(args, "permute_instructions", False))
    if permuted:
        tasks = permute_instructions(tasks, args.seed)
    per_episode, _, predictions = evaluate_tasks(tasks, space, world, policy, predictor, profile.training.batch_size, dataset,
                                                 "network" if policy is not None else agent, args.seed)
    split = args.split if eval_actions == train_actions else f"{args.split}_{eval_actions}"
    if observations and observations != profile.training.observations:
        split = f"{split}_{observations}"  # e.g. stats_ckpt_val_unseen_exact.json beside the lattice-observation files
    if permuted:
        split = f"{split}_permuted"
    if args.run and which != "best":
        split = f"{split}_{which}"  # e.g. stats_ckpt_val_unseen_last.json: the model-selection check
    if not args.run:
        result_files.write_spec(out, {"agent": agent, "actions": eval_actions, "dataset": dataset, "profile": args.profile,
                                      "seed": args.seed, "split": args.split})
    paths = result_files.write_stats(out, split, per_episode)
    paths["predictions"] = result_files.write_predictions(out, split, predictions)
    paths["provenance"] = record_provenance(out, split, {"predictor_weights": predictor_digest(predictor), "checkpoint": which if args.run else "",
                                                         "permuted": permuted, "seed": int(args.seed), "episodes": len(per_episode)})
    return paths


PROVENANCE = "cli_evaluations.json"  # split name -> what `evaluate` used (the tables keep theirs in evaluations.json)


def record_provenance(out: Path, split: str, record: dict[str, Any]) -> Path:
    """Set `split`'s entry of the run folder's cli_evaluations.json (written atomically; other splits kept)."""
    from vlnrepro.io_utils import DataError, atomic_write_json, read_json

    path = Path(out) / PROVENANCE
    doc = read_json(path) if path.exists() else {}
    if not isinstance(doc, dict):
        raise DataError(path, "<document>", "expected an object keyed by split name")
    return atomic_write_json(path, {**doc, split: record}, indent=2)


def checkpoint_of(args: argparse.Namespace) -> str:
    """Which checkpoint of a run `evaluate` loads: "best" (default) or "last"."""
    which = str(getattr(args, "checkpoint", None) or "best")
    if which not in ("best", "last"):
        raise ValueError(f"--checkpoint {which!r}: best | last")
    return which


def run_spec_of(run_dir: Path) -> Any:
    """The RunSpec of a trained run folder (FileNotFoundError without spec.json, DataError naming it when malformed)."""
    from vlnrepro.io_utils import read_json
    from vlnrepro.training.trainer import RunSpec

    path = Path(run_dir) / "spec.json"
    if not path.exists():
        raise FileNotFoundError(f"{run_dir}: not a run folder (no spec.json); train it with python -m vlnrepro train")
    return RunSpec.from_doc(read_json(path), path)


def permute_instructions(tasks: list[Any], seed: int = 0) -> list[Any]:
    """The tasks with every episode given the instruction of another path's episode (a seeded permutation, repaired so
    that no episode keeps an instruction of its own trajectory): the wrong-instruction control of a trained agent."""
    from dataclasses import replace

    import numpy as np

    traj = [t.episode.trajectory_id for t in tasks]
    if len(set(traj)) < 2:
        raise ValueError("permute_instructions: needs episodes of at least two trajectories")
    donor = np.random.default_rng([int(seed), 13]).permutation(len(tasks))
    for i in range(len(tasks)):
        j = 0
        while traj[donor[i]] == traj[i]:  # swap with a later (else earlier) slot whose donor suits both episodes
            k = (i + 1 + j) % len(tasks)
            if traj[donor[k]] != traj[i] and traj[donor[i]] != traj[k]:
                donor[i], donor[k] = donor[k], donor[i]
            j += 1
            if j > len(tasks):
                raise ValueError("permute_instructions: no derangement found")
    return [replace(t, tokens=tasks[int(d)].tokens) for t, d in zip(tasks, donor)]


def evaluate_episode_file(args: argparse.Namespace) -> dict[str, Path]:
    """Evaluate a control agent (any non-graph action space) or a trained run (--run, of --profile) on an episode file."""
    from dataclasses import replace

    from vlnrepro.data.episodes import load_episodes, load_gt
    from vlnrepro.training import evaluate as ev
    from vlnrepro.training.trainer import evaluate_tasks, load_trained_policy
    from vlnrepro.training.world import EpisodeFileWorld

    space = action_space(args.eval_actions or args.actions)
    if space.needs_graph:
        raise ValueError(f"{args.dataset_file}: graph action spaces need the benchmark's graphs; episode files have none")
    profile = load_profile(args.profile or "paper")
    if args.navmesh_cell is not None:
        profile = replace(profile, env=replace(profile.env, navmesh_cell=float(args.navmesh_cell)))
    gt_path = Path(args.gt_file) if args.gt_file is not None else ev.default_gt_file(args.dataset_file)
    episodes = load_episodes(args.dataset_file)
    gt = load_gt(gt_path) if gt_path is not None else None
    resolver = ev.make_resolver(args.scenes_dir, args.profile, args.cache_dir)
    world = EpisodeFileWorld(profile, cache_dir(profile.name), episodes, gt, resolver, args.dataset_file, args.seed, args.dataset)
    policy, agent = None, args.agent
    if args.run:
        if args.profile is None:
            raise ValueError("--run needs the --profile it was trained in")
        _, policy = load_trained_policy(runs_root(args.profile) / args.run, world)
        agent = "network"
    elif agent not in ("oracle", "random"):
        raise ValueError(f"--agent {agent!r}: without --run only the controls oracle | random are evaluated")
    predictor = world.predictor() if space.needs_predictor else None
    split = result_files.split_name(args.dataset_file, args.split)
    per_episode, _, predictions = evaluate_tasks(world.tasks(), space, world, policy, predictor, 4, args.dataset, agent, args.seed)
    out = Path(args.out) if args.out else Path("results") / "eval" / result_files.run_id(args.dataset, args.run or agent, space.name, args.seed)
    paths = result_files.write_stats(out, split, per_episode)
    paths["predictions"] = result_files.write_predictions(out, split, predictions)
    paths["spec"] = result_files.write_spec(out, {"agent": agent, "run": args.run, "actions": space.name, "dataset": args.dataset,
                                                  "dataset_file": str(args.dataset_file), "seed": args.seed, "split": split})
    return paths


def inference_command(args: argparse.Namespace) -> Path:
    """Greedy trajectories of a trained run on a split, written in the chosen format (atomically)."""
    from vlnrepro.io_utils import atomic_write_text
    from vlnrepro.training.trainer import evaluate_tasks, load_trained_policy, tokens_kind

    profile = load_profile(args.profile)
    run_dir = runs_root(args.profile) / args.run
    spec_doc = result_files.read_json(run_dir / "spec.json") if (run_dir / "spec.json").exists() else {}
    world = World(profile, cache_dir(args.profile), 0, spec_doc.get("dataset", "r2r"), sliding=True if spec_doc.get("variant") == "sliding" else None)
    spec, policy = load_trained_policy(run_dir, world)
    space = capped(action_space(spec.actions), spec.max_actions)
    predictor = world.predictor() if space.needs_predictor else None
    tasks = world.tasks(args.split, tokens_kind(spec.agent))
    _, _, predictions = evaluate_tasks(tasks, space, world, policy, predictor, profile.training.batch_size, spec.dataset)
    # RxR-CE: instruction_id = the episode's (our episodes: its id)
    ids = {t.episode.episode_id: t.episode.instruction_extra.get("instruction_id", t.episode.episode_id) for t in tasks}
    return atomic_write_text(args.out, result_files.leaderboard_text(predictions, args.format, ids))


def lattice_scenes(world: World, splits: list[str] | tuple[str, ...]) -> list[str]:
    """The sorted scene ids of the houses the splits' episodes are in."""
    from vlnrepro.data.episodes import load_episodes

    files = world.episode_files()
    missing = [sp for sp in splits if sp not in files]
    if missing:
        raise ValueError(f"--splits {missing}: the profile has episode files only for {sorted(files)}")
    return sorted({e.scene_id for sp in splits for e in load_episodes(files[sp])})


def _build_share(profile: str, cache: str, dataset: str, scene_ids: list[str]) -> dict[str, str]:
    """One worker's share: load or build each house's lattice (in this process, on one thread)."""
    import torch

    torch.set_num_threads(1)
    source = World(load_profile(profile), cache, 0, dataset, "lattice").lattice_source()
    return {sid: str(source.lattice(sid).path) for sid in scene_ids}


def deal(items: list[str], workers: int) -> list[list[str]]:
    """Round-robin shares of the items for up to `workers` processes (no empty share)."""
    if workers < 1:
        raise ValueError(f"--workers {workers}: must be >= 1")
    return [items[k::workers] for k in range(workers) if items[k::workers]]


def run_single_threaded(fn: Any, calls: list[tuple[Any, ...]]) -> list[Any]:
    """fn(*call) for each call, each in its own spawned process with OMP / MKL / OpenBLAS held to one thread (two
    lattice builders with torch's default threads on two cores ran ~2.4x slower); the caller's environment is restored."""
    import multiprocessing as mp
    import os

    names = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
    saved = {n: os.environ.get(n) for n in names}
    os.environ.update({n: "1" for n in names})  # inherited by the spawned workers before they import numpy / torch
    try:
        with mp.get_context("spawn").Pool(len(calls)) as pool:
            return pool.starmap(fn, calls)
    finally:
        for n, v in saved.items():
            if v is None:
                os.environ.pop(n, None)
            else:
                os.environ[n] = v


def build_lattices_command(args: argparse.Namespace) -> dict[str, Path]:
    """Load or build the lattice of every house of the splits; {scene id: lattice folder}. The episodes and the encoder
    are made once here, then the houses are dealt round-robin to `--workers` single-threaded processes."""
    cache = Path(args.cache_dir) if args.cache_dir is not None else cache_dir(args.profile)
    shares_of = int(args.workers)
    deal([], shares_of)  # validates --workers before any work
    world = World(load_profile(args.profile), cache, 0, args.dataset, "lattice")
    scenes = lattice_scenes(world, args.splits)
    world.encoder()  # train or load the depth encoder before the workers share its cache entry
    calls = [(args.profile, str(cache), args.dataset, share) for share in deal(scenes, shares_of)]
    parts = [_build_share(*calls[0])] if len(calls) == 1 else run_single_threaded(_build_share, calls)
    built = {sid: path for part in parts for sid, path in part.items()}
    return {sid: Path(built[sid]) for sid in scenes}
