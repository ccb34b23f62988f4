"""How a row's failed episodes ended: cut off at the decision cap, a STOP forced by an empty candidate list (the
predictor found no waypoint at the last pose, so STOP was the only action), or a STOP the agent chose among
candidates. It tells an action space that strands its agents (RxR's predictor oracle) from a policy that stops early.

The ending is read from the evaluation's predictions file: a last entry without `stop` is the cap (the engine cuts
an episode off at the space's step limit without a STOP). For a STOP on a select space the candidate list of the
last pose is rebuilt as the engine built it (the World's observation at that pose, the predictor's heatmap of it by
`training.engine._heatmaps`, `agents.candidates.build_candidates`, no augmentation: evaluation is greedy); on a
low-level space every STOP is chosen. Nothing is re-run but that one candidate list per failed STOP, and (select spaces) the list at every
episode's start pose: how many candidates the agent is offered before its first move, and how often none.

The lists are rebuilt with this machine's exported predictor. An evaluation that did not record this export (its
`predictor_weights` in evaluations.json is another digest, or absent: evaluations made before it was recorded; exports
made on different machines differ) is not rebuilt: its failed STOPs are OTHER_EXPORT, its "no candidate" / "chosen
STOP" shares and start candidates are NaN, and only the cap count stands, unless the run folder holds the counts
once rebuilt with the export the evaluation recorded: every rebuild with a predictor is kept there
(`failure_endings_<split name>.json`, keyed by that export and by a digest of the predictions it read), and a machine
with another export reads those counts back instead of dropping them.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd

from vlnrepro.experiments.agent_tables import AgentRunner, Row, predictor_weights_digest
from vlnrepro.io_utils import atomic_write_json, read_json

CAP, EMPTY, CHOSEN = "decision cap", "no candidate", "chosen STOP"
ENDINGS = (CAP, EMPTY, CHOSEN)
OTHER_EXPORT = "STOP, not rebuilt (evaluated with another predictor export)"
SUCCESS = 0.5  # per-episode `success` above this is a success
START_MEAN, START_NONE = "start candidates", "start without candidate %"  # select spaces: at the episodes' start poses
BATCH = 64  # poses whose heatmaps are computed in one predictor pass
STORE = "failure_endings_{split}.json"  # in the run folder: the counts of a rebuild, keyed by export and predictions
STORE_FIELDS = ("predictor_weights", "predictions_digest", "episodes", "failures", "counts", START_MEAN, START_NONE)


def candidates_at_poses(world: Any, space: Any, poses: Sequence[tuple[str, Sequence[float], float]], predictor: Any = None) -> list[int]:
    """Number of non-STOP candidates the engine offers at each (scene id, position, heading) (select spaces)."""
    from vlnrepro.agents.candidates import build_candidates
    from vlnrepro.training.engine import _heatmaps  # the engine's own batched (memoized) heatmap route, not a twin of it

    out: list[int] = []
    for i in range(0, len(poses), BATCH):
        obs, envs = [], []
        for scene_id, position, heading in poses[i:i + BATCH]:
            env = world.env(scene_id)
            env.teleport(np.asarray(position, np.float64), float(heading))
            obs.append(world.observe(scene_id, env))
            envs.append((scene_id, env))
        for (scene_id, env), o, hm in zip(envs, obs, _heatmaps(space, obs, predictor)):
            cands = build_candidates(space, o, graph=world.graph(scene_id, space.graph), navmesh=env.navmesh,
                                     predictor=predictor, heatmap=hm, training=False)
            out.append(cands.k)
    return out


def candidates_at(world: Any, space: Any, scene_id: str, position: Sequence[float], heading: float, predictor: Any = None) -> int:
    """Number of non-STOP candidates the engine offers at a pose of a scene (select spaces)."""
    return candidates_at_poses(world, space, [(scene_id, position, heading)], predictor)[0]


def failure_endings(world: Any, space: Any, stats: Mapping[str, Mapping[str, Any]],
                    predictions: Mapping[str, Sequence[Mapping[str, Any]]], scene_of: Mapping[str, str],
                    predictor: Any = None, rebuild_lists: bool = True) -> dict[str, str]:
    """{episode id: one of ENDINGS} of every failed episode in stats (module doc); KeyError naming a failed episode
    without predictions or scene. rebuild_lists=False: a failed STOP on a select space is OTHER_EXPORT (no list rebuilt)."""
    from vlnrepro.agents.types import SELECT

    out: dict[str, str] = {}
    rebuild: list[str] = []  # failed STOPs on a select space: their last pose's candidate list decides
    for eid, s in stats.items():
        if float(s["success"]) > SUCCESS:
            continue
        if str(eid) not in predictions:
            raise KeyError(f"failed episode {eid}: not in the predictions file")
        last = predictions[str(eid)][-1]
        if not last["stop"]:
            out[str(eid)] = CAP
        elif space.kind != SELECT:
            out[str(eid)] = CHOSEN
        elif not rebuild_lists:
            out[str(eid)] = OTHER_EXPORT
        elif str(eid) not in scene_of:
            raise KeyError(f"failed episode {eid}: not among the split's episodes (no scene id)")
        else:
            rebuild.append(str(eid))
    poses = [(scene_of[e], predictions[e][-1]["position"], predictions[e][-1]["heading"]) for e in rebuild]
    for e, k in zip(rebuild, candidates_at_poses(world, space, poses, predictor)):
        out[e] = EMPTY if k == 0 else CHOSEN
    return {e: out[e] for e in (str(x) for x in stats) if e in out}  # in the stats' order


def start_candidates(world: Any, space: Any, predictions: Mapping[str, Sequence[Mapping[str, Any]]],
                     scene_of: Mapping[str, str], predictor: Any = None) -> dict[str, int]:
    """{episode id: non-STOP candidates at the episode's start pose (its first predictions entry)} (select spaces)."""
    ids = [e for e in predictions if e in scene_of]
    poses = [(scene_of[e], predictions[e][0]["position"], predictions[e][0]["heading"]) for e in ids]
    return dict(zip(ids, candidates_at_poses(world, space, poses, predictor)))


def endings_row(label: str, episodes: int, endings: Mapping[str, str], start_k: Mapping[str, int] | None = None) -> dict[str, Any]:
    """One table line: episodes, failures, per ending its count and % of the failures, and (select spaces) the mean
    number of candidates at the start poses and the % of starts with none."""
    counts = {e: sum(v == e for v in endings.values()) for e in ENDINGS}
    k = np.array(list(start_k.values()), float) if start_k else np.array([])
    line = counts_row(label, episodes, len(endings), counts, float(k.mean()) if len(k) else None,
                      float(100.0 * (k == 0).mean()) if len(k) else None)
    if any(v == OTHER_EXPORT for v in endings.values()):
        for e in (EMPTY, CHOSEN):  # unresolved STOPs: only the cap count stands
            line[e], line[f"{e} %"] = float("nan"), float("nan")
    return line


def counts_row(label: str, episodes: int, failures: int, counts: Mapping[str, int], start_mean: float | None,
               start_none: float | None) -> dict[str, Any]:
    """endings_row from the counts per ending (and the start candidates' mean and % without, None = NaN)."""
    line: dict[str, Any] = {"row": label, "episodes": int(episodes), "failures": int(failures)}
    for e in ENDINGS:
        line[e], line[f"{e} %"] = counts[e], 100.0 * counts[e] / failures if failures else float("nan")
    line[START_MEAN] = float("nan") if start_mean is None else float(start_mean)
    line[START_NONE] = float("nan") if start_none is None else float(start_none)
    return line


def recorded_export(runner: AgentRunner, row: Row, split: str) -> str:
    """The `predictor_weights` a row's evaluation on a split recorded in its evaluations.json ("" when none)."""
    obs = runner.profile.training.observations
    return folder_export(runner.run_dir(row), row.split_name(split, obs, obs))


def folder_export(folder: Path, name: str, indexes: Sequence[str] = ("evaluations.json",)) -> str:
    """The `predictor_weights` the first of a run folder's index files that has one recorded for split name ("" when
    none does): evaluations.json is the tables' record, training.cli.PROVENANCE `evaluate`'s."""
    for index in indexes:
        path = Path(folder) / index
        export = ((read_json(path) if path.exists() else {}).get(name) or {}).get("predictor_weights")
        if export and export != "unrecorded":  # "unrecorded": a migrated evaluation whose export nobody kept
            return str(export)
    return ""


def predictions_digest(predictions: Mapping[str, Sequence[Mapping[str, Any]]]) -> str:
    """First 16 hex of the SHA-256 of a predictions mapping (sorted JSON): the evaluation a stored rebuild read."""
    return hashlib.sha256(json.dumps(predictions, sort_keys=True).encode()).hexdigest()[:16]


def store_path(runner: AgentRunner, row: Row, split: str) -> Path:
    """The run folder's file of the counts rebuilt for a row's evaluation on a split."""
    obs = runner.profile.training.observations
    return runner.run_dir(row) / STORE.format(split=row.split_name(split, obs, obs))


def write_store(path: Path, line: Mapping[str, Any], export: str, digest: str, endings: Mapping[str, str], source: str) -> Path:
    """Keep a rebuilt endings_row (its counts and start candidates, and each failed episode's ending) in path."""
    return atomic_write_json(path, {
        "predictor_weights": export, "predictions_digest": digest, "source": source,
        "episodes": int(line["episodes"]), "failures": int(line["failures"]),
        "counts": {e: int(line[e]) for e in ENDINGS}, START_MEAN: _number_or_none(line[START_MEAN]),
        START_NONE: _number_or_none(line[START_NONE]), "endings": dict(endings)})


def _number_or_none(x: Any) -> float | None:
    """A float, or None for NaN (strict JSON)."""
    return None if x is None or np.isnan(float(x)) else float(x)


def stored_row(path: Path, label: str, export: str, digest: str, unresolved: Mapping[str, Any]) -> dict[str, Any] | None:
    """The endings_row kept in path for this export and these predictions (None when there is none, or it was made
    for another export or evaluation); ValueError naming the file and field when it is malformed or disagrees with
    the evaluation's own failures and cap count (unresolved: the endings_row built without rebuilding)."""
    if not path.exists():
        return None
    kept = read_json(path)
    missing = [f for f in STORE_FIELDS if f not in kept]
    if missing:
        raise ValueError(f"{path}: missing field {missing[0]!r}")
    if kept["predictor_weights"] != export or kept["predictions_digest"] != digest:
        return None
    counts = kept["counts"]
    for e in ENDINGS:
        if not isinstance(counts.get(e), int) or counts[e] < 0:
            raise ValueError(f"{path}: field 'counts.{e}' must be a count, got {counts.get(e)!r}")
    for fld, want in (("episodes", unresolved["episodes"]), ("failures", unresolved["failures"]),
                      ("counts." + CAP, unresolved[CAP])):
        got = counts[CAP] if fld.startswith("counts.") else kept[fld]
        if got != want:
            raise ValueError(f"{path}: field {fld!r} is {got}, but the evaluation it names has {want}")
    if sum(counts.values()) != kept["failures"]:
        raise ValueError(f"{path}: field 'counts' sums to {sum(counts.values())}, not its 'failures' {kept['failures']}")
    return counts_row(label, kept["episodes"], kept["failures"], counts, kept[START_MEAN], kept[START_NONE])


def row_endings(runner: AgentRunner, row: Row, split: str, stats: Mapping[str, Mapping[str, Any]]
                ) -> tuple[dict[str, str], dict[str, int] | None, dict[str, Any]]:
    """(failure_endings, start_candidates or None on a low-level space, info) of a row's evaluation on a split (stats:
    its per-episode stats, from AgentRunner.evaluate); info: {"export": the recorded export, "digest": of the
    predictions ("" without a predictor), "predictor": whether the space needs one, "rebuilt": whether the lists were
    rebuilt}."""
    from vlnrepro.agents.action_spaces import action_space, capped
    from vlnrepro.agents.types import SELECT
    from vlnrepro.training import result_files
    from vlnrepro.training.trainer import action_cap

    obs = runner.profile.training.observations
    world = runner.world(row.dataset, obs, row.sliding)
    space = capped(action_space(row.evaluated_actions), action_cap(runner.profile))
    predictions = result_files.read_predictions(runner.run_dir(row), row.split_name(split, obs, obs))
    evaluated = {str(e) for e in stats}
    scene_of = {str(t.episode.episode_id): t.episode.scene_id for t in world.tasks(split) if str(t.episode.episode_id) in evaluated}
    predictor = world.predictor() if space.needs_predictor else None
    export = recorded_export(runner, row, split)
    same = predictor is None or export == predictor_weights_digest(predictor)
    endings = failure_endings(world, space, stats, predictions, scene_of, predictor, rebuild_lists=same)
    starts = None
    if space.kind == SELECT and same:
        starts = start_candidates(world, space, {e: p for e, p in predictions.items() if e in evaluated}, scene_of, predictor)
    digest = predictions_digest(predictions) if predictor is not None else ""  # only a predictor row is kept (row_line)
    info = {"export": export, "digest": digest, "predictor": predictor is not None, "rebuilt": same}
    return endings, starts, info


def row_line(runner: AgentRunner, row: Row, split: str, stats: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The endings_row of a row's evaluation on a split: rebuilt (and kept in the run folder) when this machine has
    the export the evaluation recorded, else read back from the run folder, else the cap count only (module doc)."""
    endings, starts, info = row_endings(runner, row, split, stats)
    line = endings_row(row.row, len(stats), endings, starts)
    if not info["predictor"]:
        return line
    path = store_path(runner, row, split)
    if info["rebuilt"]:
        write_store(path, line, info["export"], info["digest"], endings, "rebuilt by failures.row_line")
        return line
    return stored_row(path, row.row, info["export"], info["digest"], line) or line


def endings_table(runner: AgentRunner, rows: Sequence[Row], evaluations: Mapping[tuple[str, str], Mapping[str, Any]],
                  split: str = "val_unseen") -> pd.DataFrame:
    """How the failures of each evaluated row end on a split, and its start poses' candidates (rows without an
    evaluation there are skipped)."""
    lines = []
    for r in rows:
        stats = evaluations.get((r.row, split))
        if stats:
            lines.append(row_line(runner, r, split, stats))
    table = pd.DataFrame(lines, columns=["row", "episodes", "failures", *(c for e in ENDINGS for c in (e, f"{e} %")),
                                         START_MEAN, START_NONE])
    return table.astype({c: "Int64" for c in ("episodes", "failures", *ENDINGS)})  # counts stay counts beside NaN


FIGURE_TAGS = {CAP: "cap", EMPTY: "empty", CHOSEN: "chosen"}  # ending -> figures.json key part


def endings_figures(table: pd.DataFrame, prefix: str, split: str = "val_unseen") -> dict[str, float]:
    """figures.json entries of an endings_table: <prefix>_<split tag>_fail_<cap|empty|chosen>_pct_<row> (rows with
    failures; one without has no shares)."""
    tag = split.replace("val_", "")
    return {f"{prefix}_{tag}_fail_{FIGURE_TAGS[e]}_pct_{r['row']}": float(r[f"{e} %"])
            for _, r in table.iterrows() if r["failures"] > 0 for e in ENDINGS if not np.isnan(float(r[f"{e} %"]))}
