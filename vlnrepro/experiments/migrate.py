"""Migration of run folders keyed by source digests (v1) to behaviour keys (vlnrepro.training.keys), without retraining.

A v1 trained run's spec.json names its profile and the trainer's source digest `code`; its evaluations.json entries
are keyed by a digest that held that spec, the evaluation code's source digest and the episodes file's content. A run
is migrated only when its `code` is keys.V1_TRAINER_CODE, the source digest that behaviour version 1 of the trainer
designates; its new spec gets behaviour 1 and the inputs the profile gives *now* (the `full` profile's values are
unchanged since its runs were trained: its file changed only in its description after 2026-12-18, the runs started
on 2026-12-20 or later). An evaluation entry is migrated only when its v1 key is recomputed exactly from the old
spec, this machine's episodes file and keys.V1_EVALUATION_CODE (which verifies the episodes too); its checkpoint is
`unrecorded` (none was kept) and its predictor export the one it recorded, else `unrecorded`. What cannot be verified
is left as it was and reported (it will not be reused). Each migrated file keeps what it had under `migration`.
"""

from __future__ import annotations

import hashlib
import itertools
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any, Iterator, Mapping

from vlnrepro.config import Profile
from vlnrepro.experiments.agent_tables import TRAINED_AGENTS, Row, evaluation_doc, timing_key
from vlnrepro.io_utils import atomic_write_json, read_json
from vlnrepro.training import keys, result_files

SPLITS = ("val_seen", "val_unseen", "test")
OBSERVATIONS = ("lattice", "exact")
UNRECORDED = "unrecorded"


def v1_evaluation_key(profile: Profile, row: Row, split: str, observations: str, limit: int, seed: int,
                      run_doc: Mapping[str, Any], episodes_sha256: str) -> str:
    """The key a v1 evaluation entry has (agent_tables._eval_key at commit bd366c7)."""
    doc = {"row": asdict(row) | {"row": "", "label": "", "group": ""}, "split": split, "observations": observations,
           "lattice_spacing": profile.training.lattice_spacing, "limit": int(limit), "seed": int(seed),
           "run_spec": dict(run_doc), "episodes": episodes_sha256, "code": keys.V1_EVALUATION_CODE,
           "profile_env": asdict(profile.env)}
    return result_files.spec_digest(doc)


def parse_folder(name: str) -> dict[str, Any] | None:
    """{dataset, agent, actions, variant, seed} of a run folder name `{dataset}-{agent}-{actions}[-{variant}]-s{seed}`."""
    head, _, seed = name.rpartition("-s")
    if not seed.isdigit():
        return None
    dataset, _, rest = head.partition("-")
    agent, _, rest = rest.partition("-")
    variant = ""
    for v in ("no-language", "sliding"):
        if rest.endswith(f"-{v}"):
            rest, variant = rest[: -len(v) - 1], v
    return {"dataset": dataset, "agent": agent, "actions": rest, "variant": variant, "seed": int(seed)}


def _entry_candidates(name: str, base: Mapping[str, Any], episodes: int) -> Iterator[tuple[Row, str, str, int]]:
    """(row, split, observations, limit) an evaluations.json entry name can stand for."""
    if name.startswith("time:"):
        _, split_name, n = name.split(":")
        for row, split, _obs, _limit in _entry_candidates(split_name, base, 0):
            yield row, split, "exact", int(n)
        return
    split = next((s for s in SPLITS if name == s or name.startswith(s + "_")), None)
    if split is None:
        return
    rest = name[len(split) + 1:]
    parts = [rest] if rest else []
    if rest.endswith("_exact") or rest == "exact":
        parts.append(rest[: -len("exact")].rstrip("_"))
    for eval_actions, obs, limit in itertools.product(set(parts) | {"", base["actions"]}, OBSERVATIONS, {0, int(episodes)}):
        row = Row("", base["agent"], base["actions"], eval_actions, base["variant"], base["dataset"])
        if row.split_name(split, obs) == name:
            yield row, split, obs, limit


def migrate_spec(profile: Profile, folder: Path, dry_run: bool = False) -> tuple[dict[str, Any], dict[str, Any]] | None:
    """(old spec.json, new spec.json) of a v1 trained run folder (written unless dry_run); None when not a v1 run."""
    from vlnrepro.agents.action_spaces import action_space
    from vlnrepro.training.trainer import RunSpec

    path = folder / "spec.json"
    old = read_json(path)
    if "behaviour" in old or old.get("agent") not in TRAINED_AGENTS:
        return None
    if old.get("code") != keys.V1_TRAINER_CODE:
        raise ValueError(f"{path}: trained by trainer code {old.get('code')!r}, not {keys.V1_TRAINER_CODE} (behaviour 1): retrain it")
    if old.get("profile") != profile.name:
        raise ValueError(f"{path}: a run of profile {old.get('profile')!r}, not {profile.name!r}")
    spec = replace(RunSpec.from_doc(old, path), behaviour=1, inputs=keys.run_inputs(profile, action_space(old["actions"]).needs_predictor))
    new = asdict(spec) | {"migration": {"from": "v1 source-digest key", "spec_digest_before": result_files.spec_digest(old),
                                        "trained_with_code": old["code"], "inputs": f"the {profile.name} profile's values (unchanged since training)"}}
    if not dry_run:
        atomic_write_json(path, new)
        result_path = folder / "result.json"
        if result_path.exists():
            result = read_json(result_path)
            if result.get("spec_hash") != spec.key:
                atomic_write_json(result_path, result | {"spec_hash": spec.key, "migration": {"spec_hash_before": result.get("spec_hash")}})
    return old, new


def migrate_evaluations(profile: Profile, folder: Path, old_spec: Mapping[str, Any], new_spec: Mapping[str, Any],
                        episodes: Mapping[tuple[str, str], str], dry_run: bool = False) -> dict[str, list[str]]:
    """Re-key a run folder's evaluations.json entries whose v1 key verifies; {"migrated": [...], "unverified": [...]}."""
    path = folder / "evaluations.json"
    report: dict[str, list[str]] = {"migrated": [], "unverified": [], "current": []}
    if not path.exists():
        return report
    base = parse_folder(folder.name)
    if base is None:
        return report
    index = read_json(path)
    trained = base["agent"] in TRAINED_AGENTS
    for name, entry in list(index.items()):
        if "migration" in entry:
            report["current"].append(name)
            continue
        found = None
        for row, split, obs, limit in _entry_candidates(name, base, int(entry.get("episodes", 0))):
            sha = episodes.get((row.dataset, split))
            if sha is None:
                continue
            old = v1_evaluation_key(profile, row, split, obs, limit, base["seed"], old_spec if trained else {}, sha)
            old = timing_key(old) if name.startswith("time:") else old
            if old == entry.get("key"):
                found = (row, split, obs, limit, sha)
                break
        if found is None:
            report["unverified"].append(name)
            continue
        row, split, obs, limit, sha = found
        key = keys.evaluation_key(evaluation_doc(profile, row, split, obs, limit, base["seed"], new_spec if trained else {}, sha))
        entry = dict(entry) | {"key": timing_key(key) if name.startswith("time:") else key,
                               "migration": {"key_before": entry.get("key"), "verified": f"v1 key recomputed (code {keys.V1_EVALUATION_CODE})"}}
        if trained:
            entry.setdefault("checkpoint", UNRECORDED)
        from vlnrepro.agents.action_spaces import action_space

        if action_space(row.evaluated_actions).needs_predictor and not name.startswith("time:"):
            entry.setdefault("predictor_weights", UNRECORDED)
        index[name] = entry
        report["migrated"].append(name)
    if report["migrated"] and not dry_run:
        atomic_write_json(path, index, indent=2)
    return report


def episode_digests(profile: Profile, cache_dir: Path) -> dict[tuple[str, str], str]:
    """{(dataset, split): sha256 of its episodes file} of the profile's benchmark (built when missing)."""
    from vlnrepro.training.world import World

    out = {}
    for dataset in ("r2r", "rxr"):
        for split, file in World(profile, cache_dir, 0, dataset).episode_files().items():
            out[(dataset, split)] = hashlib.sha256(Path(file).read_bytes()).hexdigest()
    return out


def migrate_runs(profile: Profile, results_dir: Path, dry_run: bool = False) -> dict[str, Any]:
    """Migrate every v1 run folder of a profile's results (specs, results, evaluations); a report per folder."""
    episodes = episode_digests(profile, results_dir / "cache")
    report: dict[str, Any] = {}
    for folder in sorted(p for p in (results_dir / "runs").iterdir() if (p / "spec.json").exists()):
        if ".stale-" in folder.name or folder.name.startswith("walkthrough-"):
            continue
        specs = migrate_spec(profile, folder, dry_run)
        doc = read_json(folder / "spec.json")
        old, new = specs if specs is not None else (doc, doc)
        if specs is None and doc.get("agent") in TRAINED_AGENTS:
            old = {k: v for k, v in doc.items() if k not in ("behaviour", "inputs", "migration")}  # already migrated
        report[folder.name] = {"spec": "migrated" if specs is not None else "unchanged",
                               **migrate_evaluations(profile, folder, old, new, episodes, dry_run)}
    return report
