"""What a trained run's and an evaluation's numbers depend on: behaviour versions bumped on purpose, input values.

A run folder is reused while its key matches (vlnrepro.training.trainer). The key is a digest of `spec.json` without
its provenance keys (PROVENANCE): the run spec (every training setting), the trainer's behaviour version
(TRAINER_BEHAVIOUR) and `inputs`, the values of everything upstream of the run that its numbers depend on, read from
the profile *by value* (not its name) with the behaviour versions of the code that builds them (run_inputs):

| input | profile settings | behaviour version |
|---|---|---|
| houses | `scenes` | `scenes.house.GENERATOR_VERSION` |
| graphs, episodes | `episodes`, `env.navmesh_cell` | `graphs.benchmark.GRAPHS_BEHAVIOUR`, `data.benchmark_episodes.VERSION` |
| simulator, renders | `env` | `encoders.features.FEATURES_BEHAVIOUR` (renderer + feature extraction) |
| depth encoder | `encoders` | `encoders.depth_pretrain.BEHAVIOUR` |
| lattice | `training.lattice_spacing` (in the spec) | `encoders.lattice.LATTICE_BEHAVIOUR` |
| waypoint predictor (predictor spaces) | `predictor` (not `workers`) | `table3.PIPELINE_VERSION`, `table3_jobs` DATA / TRAIN |
| network sizes | `training.network` | TRAINER_BEHAVIOUR |

The source digest of the trainer's import closure (`code`) stays in spec.json as provenance only. An evaluation's key
(evaluation_key) adds EVALUATION_BEHAVIOUR, the run's key, the split, the episodes file's content digest and the
observation settings; the checkpoint's tensors and the predictor export it used are recorded beside it
(`checkpoint`, `predictor_weights`) and compared wherever those files exist (vlnrepro.experiments.agent_tables: a
recorded evaluation stays the result of record; one under other inputs is a new entry, made on request).
Bump a version whenever its code changes numbers (the golden tests, tests/golden/, fail until you do).
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any, Mapping

from vlnrepro.config import Profile
from vlnrepro.training import result_files

TRAINER_BEHAVIOUR = 1  # training: engine, teacher, networks, candidates, execution, schedule sampling, model selection
EVALUATION_BEHAVIOUR = 1  # greedy evaluation: engine, metrics, result files
PROVENANCE = ("code", "migration")  # spec.json keys that record where a run came from, outside its key
# behaviour 1 of the trainer is the code that trained the v1 grid: code_version(*TRAINER_CODE) == V1_TRAINER_CODE
V1_TRAINER_CODE = "62f9a4b7c7cf"
V1_EVALUATION_CODE = "8f56be895804"  # code_version(*agent_tables.EVAL_CODE) of the v1 evaluations (commit bd366c7)


def upstream_versions(needs_predictor: bool) -> dict[str, Any]:
    """Behaviour versions of the code that builds a run's inputs."""
    from vlnrepro.data.benchmark_episodes import VERSION as EPISODES_VERSION
    from vlnrepro.encoders.depth_pretrain import BEHAVIOUR as DEPTH_BEHAVIOUR
    from vlnrepro.encoders.features import FEATURES_BEHAVIOUR
    from vlnrepro.encoders.lattice import LATTICE_BEHAVIOUR
    from vlnrepro.graphs.benchmark import GRAPHS_BEHAVIOUR
    from vlnrepro.scenes.house import GENERATOR_VERSION

    out: dict[str, Any] = {"houses": GENERATOR_VERSION, "graphs": GRAPHS_BEHAVIOUR, "episodes": EPISODES_VERSION,
                           "features": FEATURES_BEHAVIOUR, "depth_encoder": DEPTH_BEHAVIOUR, "lattice": LATTICE_BEHAVIOUR}
    if needs_predictor:
        from vlnrepro.predictor.api import EXPORT_BEHAVIOUR

        out["predictor"] = EXPORT_BEHAVIOUR
    return out


def run_inputs(profile: Profile, needs_predictor: bool, network: bool = True) -> dict[str, Any]:
    """The profile values (and upstream behaviour versions) a run's numbers depend on; `network=False` for controls."""
    inputs: dict[str, Any] = {"scenes": asdict(profile.scenes), "env": asdict(profile.env), "episodes": asdict(profile.episodes),
                              "encoders": asdict(profile.encoders), "versions": upstream_versions(needs_predictor)}
    if needs_predictor:
        inputs["predictor"] = {k: v for k, v in asdict(profile.predictor).items() if k != "workers"}  # workers: same numbers
    if network:
        inputs["network"] = asdict(profile.training.network)
    return inputs


def keyed(doc: Mapping[str, Any]) -> dict[str, Any]:
    """A spec document without its provenance keys: what the key hashes."""
    return {k: v for k, v in doc.items() if k not in PROVENANCE}


def run_key(doc: Mapping[str, Any]) -> str:
    """16-hex key of a run from its spec document (spec.json or asdict(RunSpec)); provenance keys do not count."""
    return result_files.spec_digest(keyed(doc))


def evaluation_key(doc: Mapping[str, Any]) -> str:
    """16-hex key of an evaluation from the document of what its numbers depend on (EVALUATION_BEHAVIOUR added)."""
    return result_files.spec_digest({"behaviour": EVALUATION_BEHAVIOUR, **dict(doc)})


def tensors_digest(state: Mapping[str, Any]) -> str:
    """First 16 hex of artifacts.tensors_sha256 (a state dict's tensors by name, dtype, shape and bytes; not the file)."""
    from vlnrepro.artifacts import tensors_sha256

    return tensors_sha256(state)[:16]
