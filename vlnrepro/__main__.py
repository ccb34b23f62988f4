"""Command line, every verb's arguments in one place: `python -m vlnrepro reproduce ...` (notebooks), `train ...` (agents), `evaluate ...` (episode rollouts),
`export-benchmark ...` (the benchmark as Habitat / VLN-CE files), `export-predictor` (only the agents' predictor
of notebook 03; `--pin`: also as a committed artifact), `build-lattices` (prebuild the houses' feature lattices in worker
processes), `compare A B` (paired bootstrap of two per-episode result files), `pin-depth-encoder`, `compact-checkpoint`
and `verify-artifacts` (the committed trained artifacts of results/<profile>/artifacts, vlnrepro.artifacts)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Callable, TypeVar

from vlnrepro.config import PROFILES

T = TypeVar("T")


def _guarded(command: str, call: Callable[[], T]) -> tuple[int, T | None]:
    """Run `call`; print an error naming the sub-command and give its exit code: 1 for bad data (DataError, a
    missing file: checked first, as DataError is a ValueError), 2 for bad arguments (ValueError)."""
    from vlnrepro.io_utils import DataError

    try:
        return 0, call()
    except (DataError, FileNotFoundError) as exc:
        print(f"vlnrepro {command}: error: {exc}", file=sys.stderr)
        return 1, None
    except (NotImplementedError, ValueError) as exc:
        print(f"vlnrepro {command}: error: {exc}", file=sys.stderr)
        return 2, None


def _add_reproduce(sub: argparse._SubParsersAction) -> None:
    """The `reproduce` sub-command's arguments."""
    rep = sub.add_parser("reproduce", help="regenerate tables and figures by running the notebooks")
    rep.add_argument("--profile", default="full", choices=PROFILES)
    rep.add_argument("--only", nargs="+", default=[], metavar="NAME", help="notebook stems or prefixes")
    rep.add_argument("--data-root", default="../shared/data")
    rep.add_argument("--seed", type=int, default=None)
    rep.add_argument("--force", action="store_true", help="rerun notebooks even if up to date")
    rep.add_argument("--param", action="append", default=[], metavar="NAME=JSON",
                     help="extra notebook parameter, e.g. --param 'rows=[\"4\", \"no-language:cma\"]' (repeatable)")
    rep.add_argument("--ignore-recorded-params", action="store_true",
                     help="run each notebook with its own defaults, not the extra parameters its executed copy under "
                          "results/<profile>/notebooks/ records (by default those are reused, then --param overrides)")


def _add_evaluate(sub: argparse._SubParsersAction) -> None:
    """The `evaluate` sub-command's arguments."""
    ev = sub.add_parser("evaluate", help="run an agent on R2R-CE-format episodes and write the result files (docs/experiments.md §5)")
    ev.add_argument("--dataset-file", type=Path, default=None,
                    help="episodes .json.gz (R2R-CE format); without it, the --profile's benchmark --split is evaluated")
    ev.add_argument("--gt-file", type=Path, default=None, help="dense ground truth _gt.json.gz (default: <stem>_gt.json.gz beside the dataset file)")
    ev.add_argument("--scenes-dir", action="append", type=Path, default=[], metavar="DIR",
                    help="root the scene ids are relative to (Habitat: data/scene_datasets, holding mp3d/{scan}/{scan}.glb); repeatable")
    ev.add_argument("--agent", default=None, help="oracle | random (a trained agent: --run)")
    ev.add_argument("--actions", default=None, help="action space (docs/experiments.md §1); with --dataset-file only lowlevel")
    ev.add_argument("--eval-actions", default=None, help="evaluate a trained run with another action space (e.g. predictor)")
    ev.add_argument("--run", default=None, metavar="RUN_ID", help="a trained run of the --profile (results/<profile>/runs/RUN_ID)")
    ev.add_argument("--dataset", default="r2r", choices=["r2r", "rxr"], help="which agent body (R2R-CE or RxR-CE)")
    ev.add_argument("--split", default=None, help="split name S of the result files (default: the dataset file's stem)")
    ev.add_argument("--out", type=Path, default=None, help="run folder (default results/eval/<run_id>)")
    ev.add_argument("--seed", type=int, default=0)
    ev.add_argument("--max-steps", type=int, default=None, help="low-level action limit per episode (default 500)")
    ev.add_argument("--navmesh-cell", type=float, default=None, help="navigability grid cell, metres (default: the profile's, else 0.05)")
    ev.add_argument("--profile", default=None, choices=PROFILES,
                    help="accept this profile's benchmark house ids (bench/<id>), generated with its house settings")
    ev.add_argument("--cache-dir", type=Path, default=None, help="benchmark house cache (default results/<profile>/cache/scenes)")
    ev.add_argument("--permute-instructions", action="store_true",
                    help="benchmark split: give every episode another path's instruction (seeded by --seed; split S_permuted), "
                         "the wrong-instruction control of a trained run")
    ev.add_argument("--limit", type=int, default=0, metavar="N", help="benchmark split: evaluate its first N episodes only (default 0: all)")
    ev.add_argument("--checkpoint", default="best", choices=["best", "last"],
                    help="--run: the checkpoint to evaluate (default best.pt, the tables' choice; last is written as split S_last)")
    ev.add_argument("--observations", default=None, choices=["lattice", "exact"],
                    help="benchmark observations: feature-lattice lookup or exact render + encode (default: the profile's; "
                         "another than the profile's is written as split S_<observations>)")


def _add_export(sub: argparse._SubParsersAction) -> None:
    """The `export-benchmark` sub-command's arguments."""
    ex = sub.add_parser("export-benchmark", help="write the profile's benchmark for Habitat / VLN-CE: glb houses, R2R-CE/RxR-CE "
                                                 "episodes, graphs (vlnrepro.data.export)")
    ex.add_argument("--profile", default="smoke", choices=PROFILES)
    ex.add_argument("--out", type=Path, required=True, help="output folder (scene_datasets/, datasets/, graphs/, export.json)")
    ex.add_argument("--seed", type=int, default=0, help="seed of the benchmark graphs and episodes")
    ex.add_argument("--cache-dir", type=Path, default=None, help="benchmark cache (default results/<profile>/cache, as the notebooks)")


def _add_compare(sub: argparse._SubParsersAction) -> None:
    """The `compare` sub-command's arguments."""
    cp = sub.add_parser("compare", help="paired bootstrap of metric(B) - metric(A) over the episodes two stats_ep_ckpt_*.json share")
    cp.add_argument("a", type=Path, help="per-episode stats file A (ours or the released DC-VLN / VLN-CE stats_ep_ckpt_*.json)")
    cp.add_argument("b", type=Path, help="per-episode stats file B")
    cp.add_argument("--metric", action="append", default=[], help="result-file key (repeatable; default success, spl, ndtw)")
    cp.add_argument("--seed", type=int, default=0)


def _add_export_predictor(sub: argparse._SubParsersAction) -> None:
    """The `export-predictor` sub-command's arguments."""
    ep = sub.add_parser("export-predictor", help="train and export only the agents' waypoint predictor (notebook 03's Transformer, "
                                                 "first seed, calibrated NMS) to results/<profile>/cache/predictor")
    ep.add_argument("--profile", default="full", choices=PROFILES)
    ep.add_argument("--seed", type=int, default=None, help="default: the profile's seed")
    ep.add_argument("--pin", action="store_true", help="also write the pinned artifact results/<profile>/artifacts/predictor.safetensors "
                                                        "(+ sidecar, manifest entry), which the agents then load on any machine")
    ep.add_argument("--replace", action="store_true", help="with --pin: overwrite a pinned predictor that is already there")


def _add_artifacts(sub: argparse._SubParsersAction) -> None:
    """The `pin-depth-encoder`, `compact-checkpoint` and `verify-artifacts` sub-commands' arguments."""
    pd = sub.add_parser("pin-depth-encoder", help="pretrain (or take the cached) depth encoder and pin it as "
                                                  "results/<profile>/artifacts/depth_encoder.safetensors (+ sidecar, manifest entry)")
    pd.add_argument("--profile", default="full", choices=PROFILES)
    pd.add_argument("--seed", type=int, default=0, help="encoder seed (default 0: the agents' World and the notebooks use 0)")
    pd.add_argument("--replace", action="store_true", help="overwrite a pinned depth encoder that is already there")
    cc = sub.add_parser("compact-checkpoint", help="write runs' best.pt as committed compact checkpoints "
                                                   "results/<profile>/artifacts/checkpoints/<run>.safetensors (fp16, no optimizer, no frozen parts)")
    cc.add_argument("--profile", default="full", choices=PROFILES)
    cc.add_argument("--run", nargs="+", default=[], metavar="RUN_ID", help="run folders of results/<profile>/runs/")
    cc.add_argument("--all", action="store_true", help="every run folder of the profile with a best.pt")
    cc.add_argument("--dtype", default="float16", choices=["float16", "bfloat16"])
    cc.add_argument("--replace", action="store_true", help="overwrite compact checkpoints that are already there and differ")
    va = sub.add_parser("verify-artifacts", help="check every file of results/<profile>/artifacts/manifest.json (exit 1 on a problem)")
    va.add_argument("--profile", default="full", choices=PROFILES)


def _pin_depth_encoder(args: argparse.Namespace) -> int:
    """Pin the profile's depth encoder; print where."""
    from vlnrepro.config import load_profile
    from vlnrepro.encoders.profile import pin_depth_encoder
    from vlnrepro.training.provenance import machine_info

    profile = load_profile(args.profile)
    cache = Path("results") / profile.name / "cache"
    rc, path = _guarded("pin-depth-encoder", lambda: pin_depth_encoder(profile, cache, args.seed, machine_info(), args.replace))
    if path is not None:
        print(f"depth encoder: {path}")
    return rc


def _compact_checkpoint(args: argparse.Namespace) -> int:
    """Write the chosen runs' compact checkpoints; print one line per run (size, or why it was skipped)."""
    from vlnrepro.training.cli import runs_root

    root = runs_root(args.profile)
    runs = sorted(p.name for p in root.glob("*") if (p / "best.pt").exists()) if args.all else list(args.run)
    if not runs:
        print("vlnrepro compact-checkpoint: error: give --run RUN_ID ... or --all", file=sys.stderr)
        return 2
    worlds: dict = {}
    rc = 0
    for run in runs:
        code, line = _guarded("compact-checkpoint", lambda: _compact_one(root / run, args, worlds))
        rc = rc or code
        if line:
            print(f"{run}: {line}")
    return rc


def _compact_one(run_dir: Path, args: argparse.Namespace, worlds: dict) -> str:
    """One run's compact checkpoint (kept when it is already the one of its best.pt); a line saying what happened."""
    from vlnrepro.artifacts import read_sidecar
    from vlnrepro.io_utils import read_json
    from vlnrepro.training import keys
    from vlnrepro.training.checkpoint import load_checkpoint
    from vlnrepro.training.compact import DTYPES, compact_path, run_artifacts_dir, write_compact
    from vlnrepro.training.provenance import machine_info
    from vlnrepro.training.trainer import RunSpec, run_world

    out = compact_path(run_artifacts_dir(run_dir), run_dir.name)
    doc = read_json(run_dir / "spec.json")
    if out.exists() and not args.replace:
        side = read_sidecar(out)
        current = keys.tensors_digest(load_checkpoint(run_dir / "best.pt", keys.run_key(doc))["model"])
        if side.get("fp32_digest") == current and side.get("run_key") == keys.run_key(doc) and side.get("dtype") == args.dtype:
            return f"{out} is up to date"
    spec = RunSpec.from_doc(doc, run_dir / "spec.json")
    if spec.dataset not in worlds:  # network sizes depend on the dataset's features and vocabulary only
        worlds[spec.dataset] = run_world(spec)
    world = worlds[spec.dataset]
    side = write_compact(run_dir, out, DTYPES[args.dtype], world, machine=machine_info(), replace=args.replace)
    return f"{out} ({side['bytes'] / 1e6:.1f} MB, {side['parameters']['stored']} stored / {side['parameters']['frozen']} frozen values)"


def _verify_artifacts(args: argparse.Namespace) -> int:
    """Print every problem of the profile's artifacts folder; exit 1 if there is one."""
    from vlnrepro.artifacts import read_manifest, verify_manifest

    folder = Path("results") / args.profile / "artifacts"
    problems = verify_manifest(folder)
    for line in problems:
        print(f"vlnrepro verify-artifacts: {line}", file=sys.stderr)
    if not problems:
        print(f"{folder}: {len(read_manifest(folder))} artifacts, all as the manifest lists them")
    return 1 if problems else 0


def _add_runs(sub: argparse._SubParsersAction) -> None:
    """The `runs` sub-command's arguments."""
    rn = sub.add_parser("runs", help="where the agent grid stands: every trained run of the agent tables, done / in training / "
                                     "interrupted (no last.pt here) / "
                                     "not started, with its epochs, epoch time and evaluated splits (vlnrepro.experiments.grid)")
    rn.add_argument("--profile", default="full", choices=PROFILES)
    rn.add_argument("--ready", metavar="NOTEBOOK", default="",
                    help="instead, print the JSON list of the notebook's row ids that need no training (for --param rows=...)")
    rn.add_argument("--seed", type=int, default=0)


def _runs(args: argparse.Namespace) -> int:
    """Print the grid's status table, or one notebook's ready rows as JSON."""
    from vlnrepro.config import load_profile
    from vlnrepro.experiments import grid
    from vlnrepro.training.cli import runs_root

    runs_dir = runs_root(args.profile)
    if args.ready:
        rc, rows = _guarded("runs", lambda: grid.ready_rows(args.ready, runs_dir, args.seed))
        if rows is not None:
            print(json.dumps(rows))
        return rc
    epochs = load_profile(args.profile).training.epochs
    rc, runs = _guarded("runs", lambda: grid.grid_status(runs_dir, epochs, seed=args.seed))
    if runs is not None:
        print(grid.status_markdown(runs, grid.outside_grid(runs_dir, epochs, seed=args.seed)))
    return rc


def _add_migrate_runs(sub: argparse._SubParsersAction) -> None:
    """The `migrate-runs` sub-command's arguments."""
    mr = sub.add_parser("migrate-runs", help="re-key a profile's v1 run folders (source-digest keys) to behaviour keys without "
                                             "retraining, verifying each recorded key first (vlnrepro.experiments.migrate)")
    mr.add_argument("--profile", default="full", choices=PROFILES)
    mr.add_argument("--dry-run", action="store_true", help="report what would be migrated, write nothing")


def _migrate_runs(args: argparse.Namespace) -> int:
    """Migrate the profile's run folders; print one line per folder and exit 1 when an entry could not be verified."""
    from vlnrepro.config import load_profile
    from vlnrepro.experiments.migrate import migrate_runs

    rc, report = _guarded("migrate-runs", lambda: migrate_runs(load_profile(args.profile), Path("results") / args.profile, args.dry_run))
    for run, r in (report or {}).items():
        print(f"{run}: spec {r['spec']}; evaluations migrated {len(r['migrated'])}, already current {len(r['current'])}"
              + (f", NOT verified {r['unverified']}" if r["unverified"] else ""))
    unverified = sum(len(r["unverified"]) for r in (report or {}).values())
    return rc or (1 if unverified else 0)


def _export_predictor(args: argparse.Namespace) -> int:
    """Train (or load from the run cache) the agents' predictor and export it; print where."""
    from vlnrepro.config import load_profile
    from vlnrepro.experiments.table3 import agent_predictor

    profile = load_profile(args.profile)
    if args.pin:
        from vlnrepro.artifacts import refuse_overwrite
        from vlnrepro.predictor.api import pinned_predictor_path

        rc, _ = _guarded("export-predictor", lambda: refuse_overwrite(pinned_predictor_path(Path("results") / profile.name / "cache"), args.replace))
        if rc:
            return rc
    path = agent_predictor(profile, Path("results") / profile.name, profile.seed if args.seed is None else args.seed)
    print(f"predictor: {path}")
    return _pin_predictor(profile, Path(path), args.replace) if args.pin else 0


def _pin_predictor(profile, export: Path, replace: bool) -> int:
    """Pin the export in `export` as the profile's predictor artifact; print where."""
    from vlnrepro.predictor.api import pin_predictor, pinned_predictor_path, predictor_spec
    from vlnrepro.training.provenance import machine_info

    out = pinned_predictor_path(Path("results") / profile.name / "cache")
    rc, pinned = _guarded("export-predictor", lambda: pin_predictor(export, out, predictor_spec(profile), machine_info(), replace))
    if pinned is not None:
        print(f"pinned predictor: {pinned}")
    return rc


def _compare(args: argparse.Namespace) -> int:
    """Print B - A with its 95% interval and the verdict of 'B > A' per metric; errors are printed."""
    from vlnrepro.experiments.agent_tables import METRICS
    from vlnrepro.training.compare import compare_episode_files

    rates = {key for key, scale in METRICS.values() if scale == 100.0}  # fractions printed in points, as the tables do
    for metric in args.metric or ["success", "spl", "ndtw"]:
        rc, res = _guarded("compare", lambda: compare_episode_files(args.a, args.b, metric, seed=args.seed))
        if res is None:
            return rc
        iv, scale = res.interval, 100.0 if metric in rates else 1.0
        print(f"{metric}: B - A = {iv.estimate * scale:+.2f} [{iv.lo * scale:+.2f}, {iv.hi * scale:+.2f}] "
              f"({'points' if scale == 100.0 else 'units'}, 95%, {res.shared} shared episodes; only A {res.only_a}, only B {res.only_b}); "
              f"B > A: {res.verdict}")
    return 0


def _reproduce(args: argparse.Namespace) -> int:
    """Run the notebooks."""
    from vlnrepro.experiments.regenerate import report, reproduce

    import json

    params = {}
    for item in args.param:
        name, sep, value = item.partition("=")
        if not sep or not name.isidentifier():
            raise SystemExit(f"--param {item!r}: expected NAME=JSON")
        try:
            params[name] = json.loads(value)
        except json.JSONDecodeError as exc:
            raise SystemExit(f"--param {name}: {value!r} is not JSON ({exc})") from None
    results = reproduce(args.profile, args.only, args.data_root, args.seed, force=args.force, params=params or None,
                        recorded=not args.ignore_recorded_params)
    print(report(results))
    return 1 if any(r.status == "failed" for r in results) else 0


def _evaluate(args: argparse.Namespace) -> int:
    """Evaluate an agent on a dataset file or a benchmark split; errors are printed (2: bad arguments, 1: bad data)."""
    from vlnrepro.training import evaluate as ev
    from vlnrepro.training.result_files import run_id

    if args.dataset_file is None:
        return _evaluate_benchmark(args)
    args.actions = args.actions or "lowlevel"
    if args.run is not None or args.actions != "lowlevel":
        return _evaluate_file_engine(args)
    if args.agent is None:
        print("vlnrepro evaluate: error: --agent oracle | random is required with --dataset-file", file=sys.stderr)
        return 2

    def spec() -> "ev.EvalSpec":
        ev.check_supported(args.agent, args.actions, args.run)
        cell = args.navmesh_cell
        if cell is None:
            from vlnrepro.config import load_profile

            cell = load_profile(args.profile).env.navmesh_cell if args.profile else 0.05
        return ev.EvalSpec(args.agent, args.actions, args.dataset, args.seed,
                           args.max_steps if args.max_steps is not None else ev.LOWLEVEL_MAX_STEPS, cell)

    rc, eval_spec = _guarded("evaluate", spec)
    if eval_spec is None:
        return rc
    out = args.out if args.out is not None else Path("results") / "eval" / run_id(args.dataset, args.agent, args.actions, args.seed)
    rc, paths = _guarded("evaluate", lambda: ev.run_evaluation(args.dataset_file, out, ev.make_resolver(args.scenes_dir, args.profile, args.cache_dir),
                                                               eval_spec, args.gt_file, args.split))
    return _print_evaluation(paths) if paths is not None else rc


def _print_evaluation(paths: dict[str, Path]) -> int:
    """Print an evaluation's files and its aggregate metrics; exit code 0."""
    for name, path in paths.items():
        print(f"{name}: {path}")
    agg = json.loads(paths["stats"].read_text(encoding="utf-8"))
    print(" ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}" for k, v in agg.items()))
    return 0


def _evaluate_benchmark(args: argparse.Namespace) -> int:
    """Evaluate on the profile's benchmark split (trained run or control agent)."""
    from vlnrepro.training.cli import evaluate_benchmark

    if args.profile is None or args.split is None:
        print("vlnrepro evaluate: error: give --dataset-file, or --profile and --split for the benchmark", file=sys.stderr)
        return 2
    if args.run is None and args.agent is None:
        print("vlnrepro evaluate: error: give --run RUN_ID or --agent oracle | random", file=sys.stderr)
        return 2
    rc, paths = _guarded("evaluate", lambda: evaluate_benchmark(args))
    return _print_evaluation(paths) if paths is not None else rc


def _evaluate_file_engine(args: argparse.Namespace) -> int:
    """Any action space / a trained run on an episode file over real meshes (vlnrepro.training.cli)."""
    from vlnrepro.training.cli import evaluate_episode_file

    rc, paths = _guarded("evaluate", lambda: evaluate_episode_file(args))
    for name, path in (paths or {}).items():
        print(f"{name}: {path}")
    return rc


def _inference(args: argparse.Namespace) -> int:
    """Write a trained run's trajectories in a leaderboard format; errors are printed."""
    from vlnrepro.training.cli import inference_command

    rc, path = _guarded("inference", lambda: inference_command(args))
    if rc == 0:
        print(path)
    return rc


def _export_benchmark(args: argparse.Namespace) -> int:
    """Export the profile's benchmark; errors are printed (2: bad arguments, 1: bad data)."""
    from vlnrepro.config import load_profile
    from vlnrepro.data.export import export_benchmark

    rc, manifest = _guarded("export-benchmark", lambda: export_benchmark(load_profile(args.profile), args.out, args.seed, args.cache_dir))
    if manifest is None:
        return rc
    counts = ", ".join(f"{style} {split} {d['n_episodes']}" for style, splits in manifest["datasets"].items() for split, d in splits.items())
    print(f"{len(manifest['scenes'])} houses, episodes: {counts}")
    print(f"export: {Path(args.out) / 'export.json'}")
    return 0


def _train(args: argparse.Namespace) -> int:
    """Train a run; errors are printed."""
    from vlnrepro.training.cli import train_command

    return _guarded("train", lambda: train_command(args))[0]


def _build_lattices(args: argparse.Namespace) -> int:
    """Prebuild feature lattices; print each house's folder, errors are printed."""
    from vlnrepro.training.cli import build_lattices_command

    rc, built = _guarded("build-lattices", lambda: build_lattices_command(args))
    for sid, path in (built or {}).items():
        print(f"{sid}: {path}")
    return rc


def _add_train(sub: argparse._SubParsersAction) -> None:
    """`train` arguments."""
    from vlnrepro.training.cli import ACTIVATION_MEMORY_GIB

    tr = sub.add_parser("train", help="train an agent by imitation learning (resumable; docs/experiments.md §4)")
    tr.add_argument("--profile", default="smoke", choices=PROFILES)
    tr.add_argument("--dataset", default="r2r", choices=["r2r", "rxr"])
    tr.add_argument("--agent", required=True, choices=["cma", "vlnbert"])
    tr.add_argument("--actions", required=True, help="action space (docs/experiments.md §1)")
    tr.add_argument("--variant", default="", choices=["", "no-language", "sliding"],
                    help="no-language: instruction-blind; sliding: the RxR agent with sliding on (Table A2)")
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--epochs", type=int, default=None,
                    help="override the profile's epochs; another number than the profile's trains into <run_id>-e<N>/, "
                         "outside the grid, so the grid's run of the profile's spec is left alone")
    tr.add_argument("--checkpoint-minutes", type=float, default=5.0, metavar="M",
                    help="write last.pt inside an epoch every M minutes (default 5; 0: only after each epoch); a run killed "
                         "anywhere resumes from it bit for bit")
    tr.add_argument("--offload-activations", default=None, metavar="DIR",
                    help="keep large activations saved for backward in files under DIR instead of memory (the same numbers, "
                         "bit for bit; for long unrolls that do not fit: vlnrepro.training.offload)")
    tr.add_argument("--activation-memory", type=float, default=None, metavar="GIB",
                    help=f"with --offload-activations: activations up to this many GiB per process stay in memory (default {ACTIVATION_MEMORY_GIB:g})")


def _add_inference(sub: argparse._SubParsersAction) -> None:
    """`inference` arguments."""
    inf = sub.add_parser("inference", help="a trained run's trajectories on a split, in VLN-CE's leaderboard formats")
    inf.add_argument("--profile", default="smoke", choices=PROFILES)
    inf.add_argument("--run", required=True, metavar="RUN_ID")
    inf.add_argument("--split", default="test")
    inf.add_argument("--format", default="r2r", choices=["r2r", "rxr"],
                     help="r2r: {episode_id: [{position, heading, stop}]} JSON; rxr: JSON lines {instruction_id, path}")
    inf.add_argument("--out", required=True, type=Path)


def _add_build_lattices(sub: argparse._SubParsersAction) -> None:
    """`build-lattices` arguments."""
    from vlnrepro.training.world import SPLITS

    bl = sub.add_parser("build-lattices", help="prebuild the feature lattices of the houses of some splits (what train / evaluate "
                                               "would build on first use), one share of the houses per worker process")
    bl.add_argument("--profile", default="smoke", choices=PROFILES)
    bl.add_argument("--dataset", default="r2r", choices=["r2r", "rxr"])
    bl.add_argument("--splits", nargs="+", default=list(SPLITS), choices=list(SPLITS))
    bl.add_argument("--workers", type=int, default=2, help="processes, each with one torch / BLAS thread (default 2)")
    bl.add_argument("--cache-dir", type=Path, default=None, help="default: results/<profile>/cache")


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit code."""
    parser = argparse.ArgumentParser(prog="vlnrepro")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_reproduce(sub)
    _add_evaluate(sub)
    _add_export(sub)
    _add_compare(sub)
    _add_export_predictor(sub)
    _add_runs(sub)
    _add_migrate_runs(sub)
    _add_artifacts(sub)
    _add_train(sub)
    _add_inference(sub)
    _add_build_lattices(sub)
    args = parser.parse_args(argv)
    return {"reproduce": _reproduce, "evaluate": _evaluate, "train": _train, "inference": _inference,
            "export-benchmark": _export_benchmark, "compare": _compare,
            "export-predictor": _export_predictor, "runs": _runs, "build-lattices": _build_lattices,
            "migrate-runs": _migrate_runs, "pin-depth-encoder": _pin_depth_encoder, "compact-checkpoint": _compact_checkpoint,
            "verify-artifacts": _verify_artifacts}[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
