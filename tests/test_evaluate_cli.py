"""`python -m vlnrepro evaluate`: R2R-CE-format episodes on a real glTF scene, end to end, and the result files."""

from __future__ import annotations

import gzip
import json
import math
from pathlib import Path

import numpy as np
import pytest

from vlnrepro.__main__ import main
from vlnrepro.io_utils import DataError
from vlnrepro.training.result_files import (
    STAT_KEYS, read_predictions, read_stats, result_paths, split_name, write_predictions, write_stats,
)

ASSETS = Path(__file__).resolve().parents[2] / "shared" / "data" / "habitat_test_assets"
STAGE = ASSETS / "scenes" / "stage_floor1.glb"
needs_stage = pytest.mark.skipif(not STAGE.exists(), reason="../shared/data/habitat_test_assets is absent")
# stage_floor1.glb: 20 x 20 m y-up terrain, flat near the edges, bumps and pits in the middle.
EPISODES = [  # (start, goal, start heading): along the flat south edge, and corner to corner across the bumps
    ((-8.5, 0.0, -8.5), (8.5, 0.0, -8.5), -math.pi / 2),
    ((-8.5, 0.0, -8.5), (8.5, 0.0, 8.5), 0.0),
]


def _dense(a, b, step: float = 0.25) -> list[list[float]]:
    """Points every `step` metres on the segment a -> b, both ends included."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    n = int(np.ceil(np.linalg.norm(b - a) / step))
    return [list(a + (b - a) * t) for t in np.linspace(0.0, 1.0, n + 1)]


def _record(eid: int, start, goal, heading: float, scene_id: str) -> dict:
    """One R2R-CE episode record, as VLN-CE's R2R_VLNCE_v1-2_preprocessed files hold them."""
    return {
        "episode_id": eid, "trajectory_id": 100 + eid, "scene_id": scene_id,
        "start_position": list(start), "start_rotation": [0.0, math.sin(heading / 2), 0.0, math.cos(heading / 2)],
        "info": {"geodesic_distance": float(np.linalg.norm(np.subtract(goal, start)))},
        "goals": [{"position": list(goal), "radius": 3.0}],
        "instruction": {"instruction_text": "Walk to the far corner and stop.", "instruction_tokens": [2, 3, 4, 5, 0, 0]},
        "reference_path": [list(start), list(goal)],
    }


def _write_gz(path: Path, doc: dict) -> Path:
    """Gzipped JSON."""
    path.write_bytes(gzip.compress(json.dumps(doc).encode("utf-8")))
    return path


@pytest.fixture()
def dataset(tmp_path: Path) -> dict[str, Path]:
    """val_unseen.json.gz + val_unseen_gt.json.gz over scenes/stage_floor1.glb (scene ids relative to the assets root)."""
    folder = tmp_path / "R2R_VLNCE_v1-2_preprocessed" / "val_unseen"
    folder.mkdir(parents=True)
    vocab = {"word_list": ["<pad>", "<unk>", "walk", "to", "the", "far"], "word2idx_dict": {"<pad>": 0, "<unk>": 1, "walk": 2, "to": 3, "the": 4, "far": 5},
             "itos": ["<pad>", "<unk>", "walk", "to", "the", "far"], "stoi": {}, "num_vocab": 6, "UNK_INDEX": 1, "PAD_INDEX": 0}
    episodes = [_record(k + 1, s, g, h, "scenes/stage_floor1.glb") for k, (s, g, h) in enumerate(EPISODES)]
    gt = {str(k + 1): {"locations": _dense(s, g), "actions": [1] * len(_dense(s, g)) + [0], "forward_steps": len(_dense(s, g)) - 1}
          for k, (s, g, _) in enumerate(EPISODES)}
    return {"episodes": _write_gz(folder / "val_unseen.json.gz", {"episodes": episodes, "instruction_vocab": vocab}),
            "gt": _write_gz(folder / "val_unseen_gt.json.gz", gt), "out": tmp_path / "run"}


def _evaluate(dataset: dict[str, Path], *extra: str) -> int:
    """Run the CLI in-process on the fixture's files (0.1 m navigability grid: fast)."""
    return main(["evaluate", "--dataset-file", str(dataset["episodes"]), "--gt-file", str(dataset["gt"]),
                 "--scenes-dir", str(ASSETS), "--out", str(dataset["out"]), "--navmesh-cell", "0.1", *extra])


@needs_stage
def test_oracle_reaches_the_goal_end_to_end(dataset):
    assert _evaluate(dataset, "--agent", "oracle", "--actions", "lowlevel") == 0
    agg, per = read_stats(dataset["out"], "val_unseen")
    preds = read_predictions(dataset["out"], "val_unseen")
    assert agg["num_episodes"] == 2 and agg["success"] == 1.0 and set(per) == set(preds) == {"1", "2"}
    for k, (start, goal, _) in enumerate(EPISODES):
        stats, steps = per[str(k + 1)], preds[str(k + 1)]
        assert set(stats) == set(STAT_KEYS)
        assert stats["success"] == 1.0 and stats["oracle_success"] == 1.0 and stats["distance_to_goal"] < 0.6
        assert stats["spl"] > 0.95 and stats["ndtw"] > 0.9 and stats["sdtw"] == pytest.approx(stats["ndtw"])
        assert stats["collisions"] == 0 and len(steps) <= stats["steps_taken"] < 500  # start + forwards <= forwards + turns + STOP
        pos = np.array([s["position"] for s in steps])
        np.testing.assert_allclose(pos[0], start, atol=1e-6)  # the start is the first entry
        assert np.all(np.linalg.norm(np.diff(pos[:, [0, 2]], axis=0), axis=1) <= 0.25 + 1e-6)  # one entry per 0.25 m sub-step
        assert stats["path_length"] == pytest.approx(np.linalg.norm(np.diff(pos, axis=0), axis=1).sum())
        assert [s["stop"] for s in steps] == [False] * (len(steps) - 1) + [True]
        assert np.linalg.norm(pos[-1, [0, 2]] - np.asarray(goal)[[0, 2]]) < 0.6
    spec = json.loads((dataset["out"] / "spec.json").read_text())
    assert spec["split"] == "val_unseen" and spec["agent"] == "oracle" and spec["ndtw_reference"] == "gt locations"


@needs_stage
def test_random_agent_is_seeded_and_split_can_be_named(dataset):
    assert _evaluate(dataset, "--agent", "random", "--seed", "7", "--split", "val_unseen_random") == 0
    first = result_paths(dataset["out"], "val_unseen_random")["predictions"].read_bytes()
    agg, per = read_stats(dataset["out"], "val_unseen_random")
    assert agg["num_episodes"] == 2 and all(1 <= s["steps_taken"] <= 500 for s in per.values())
    assert _evaluate(dataset, "--agent", "random", "--seed", "7", "--split", "val_unseen_random") == 0
    assert result_paths(dataset["out"], "val_unseen_random")["predictions"].read_bytes() == first


@pytest.mark.parametrize("args, needle", [
    (["--agent", "cma"], "only the controls"), (["--agent", "vlnbert", "--actions", "fixed:2"], "only the controls"),
    (["--agent", "oracle", "--run", "r2r-cma-lowlevel-s0"], "--profile"),
    (["--agent", "oracle", "--actions", "graph"], "graph action spaces"),
    (["--agent", "oracle", "--actions", "teleport-anywhere"], "action space"),
])
def test_bad_requests_say_why(dataset, capsys, args, needle):
    assert _evaluate(dataset, *args) == 2
    assert needle in capsys.readouterr().err and not dataset["out"].exists()


@needs_stage
def test_oracle_of_a_select_space_on_a_real_mesh(dataset):
    assert _evaluate(dataset, "--agent", "oracle", "--actions", "fixed-select:1") == 0
    agg, per = read_stats(dataset["out"], "val_unseen")
    preds = read_predictions(dataset["out"], "val_unseen")
    # episode 1 (17 m along the flat edge) succeeds; episode 2 (24 m corner to corner) cannot: 20 decisions of 1 m
    assert per["1"]["success"] == 1.0 and per["2"]["path_length"] <= 20.0 + 0.5 and set(per) == {"1", "2"}
    for steps in preds.values():
        pos = np.array([s["position"] for s in steps])
        assert np.all(np.linalg.norm(np.diff(pos[:, [0, 2]], axis=0), axis=1) <= 0.25 + 1e-6)
    assert preds["1"][-1]["stop"]


@needs_stage
def test_unknown_scene_names_file_field_and_roots(dataset, capsys):
    doc = json.loads(gzip.decompress(dataset["episodes"].read_bytes()))
    doc["episodes"][1]["scene_id"] = "mp3d/zsNo4HB9uLZ/zsNo4HB9uLZ.glb"
    _write_gz(dataset["episodes"], doc)
    assert _evaluate(dataset, "--agent", "oracle") == 1
    err = capsys.readouterr().err
    assert str(dataset["episodes"]) in err and "episode 2.scene_id" in err and str(ASSETS) in err  # the root as it was given
    assert not dataset["out"].exists()


def test_split_names_and_result_file_round_trip(tmp_path):
    assert split_name("data/R2R/val_unseen/val_unseen.json.gz") == "val_unseen" and split_name("x/test.json") == "test"
    assert split_name("val_unseen.json.gz", "val_unseen_predictor") == "val_unseen_predictor"
    for bad in ("../x", "a/b", ""):
        with pytest.raises(ValueError):
            split_name("val_unseen.json.gz", bad)
    stats = {7: dict.fromkeys(STAT_KEYS, 1.0) | {"distance_to_goal": math.inf, "steps_taken": 3},
             8: dict.fromkeys(STAT_KEYS, 0.0) | {"distance_to_goal": 2.0, "steps_taken": 5}}
    write_stats(tmp_path, "val_seen", stats)
    write_predictions(tmp_path, "val_seen", {7: [{"position": np.zeros(3), "heading": 0.5, "stop": True}]})
    agg, per = read_stats(tmp_path, "val_seen")
    assert per["7"]["distance_to_goal"] is None and agg["distance_to_goal"] == 2.0 and agg["steps_taken"] == 4.0
    assert read_predictions(tmp_path, "val_seen") == {"7": [{"position": [0.0, 0.0, 0.0], "heading": 0.5, "stop": True}]}
    bad = json.loads(result_paths(tmp_path, "val_seen")["stats_ep"].read_text())
    del bad["8"]["spl"]
    result_paths(tmp_path, "val_seen")["stats_ep"].write_text(json.dumps(bad))
    with pytest.raises(DataError, match="8.spl"):
        read_stats(tmp_path, "val_seen")


def test_benchmark_houses_need_their_profile(tmp_path, capsys):
    from vlnrepro.config import load_profile
    from vlnrepro.environment import R2R_AGENT, NavMesh
    from vlnrepro.scenes import HouseConfig, get_scene

    cache = tmp_path / "cache"
    house = get_scene("bench_val_unseen_000", cache, HouseConfig.from_profile(load_profile("smoke").scenes))
    nav = NavMesh(house, R2R_AGENT, 0.1)
    pts = nav.sample_navigable(np.random.default_rng(0), 40)
    far = int(np.argmax(np.linalg.norm(pts[1:] - pts[0], axis=1))) + 1
    ep = _record(1, pts[0].tolist(), pts[far].tolist(), 0.0, "bench/bench_val_unseen_000")
    data = {"episodes": _write_gz(tmp_path / "val_unseen.json.gz", {"episodes": [ep]}), "gt": None, "out": tmp_path / "run"}
    args = ["evaluate", "--dataset-file", str(data["episodes"]), "--out", str(data["out"]), "--navmesh-cell", "0.1", "--agent", "oracle"]
    assert main(args) == 1 and "looks like a benchmark house id" in capsys.readouterr().err
    assert main(args + ["--profile", "smoke", "--cache-dir", str(cache)]) == 0
    agg, _ = read_stats(data["out"], "val_unseen")
    assert agg["success"] == 1.0 and json.loads((data["out"] / "spec.json").read_text())["ndtw_reference"] == "reference_path"
