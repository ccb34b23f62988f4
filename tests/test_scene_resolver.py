"""Scene ids resolve safely: benchmark houses by declared id, other ids to mesh files under a root, nothing else."""

from __future__ import annotations

import gzip
import json
import re
from pathlib import Path

import numpy as np
import pytest
import trimesh

from vlnrepro.data.episodes import load_episodes
from vlnrepro.io_utils import DataError, relative_path_problem
from vlnrepro.scenes import (
    HouseConfig, SceneResolver, declared_scene_ids, generate_house, get_scene, is_benchmark_id, scene_seed,
)
from vlnrepro.scenes.benchmark import cache_stem

ASSETS = Path(__file__).resolve().parents[2] / "shared" / "data" / "habitat_test_assets"
SMALL = HouseConfig(min_rooms=3, max_rooms=5)


def _box_glb(path: Path, extents: tuple[float, float, float]) -> Path:
    """Write a box mesh (extents along the file's x, y, z) as .glb."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(trimesh.creation.box(extents=extents).export(file_type="glb"))
    return path


def _stage_config(path: Path, up: list[float], front: list[float]) -> Path:
    """Write a Habitat stage config."""
    path.write_text(json.dumps({"render_asset": path.name.split(".")[0] + ".glb", "up": up, "front": front}))
    return path


def _extents(scene) -> np.ndarray:
    """Axis-aligned extents (x, y, z) of a scene."""
    return np.round(scene.bounds[1] - scene.bounds[0], 6)


def _tree(root: Path) -> list[str]:
    """Every path under root, relative, sorted."""
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


@pytest.mark.parametrize("value, problem", [
    ("mp3d/zsNo4HB9uLZ/zsNo4HB9uLZ.glb", None), ("bench/bench_train_000", None), ("./a.glb", None),
    ("../x", "'..'"), ("a/../../x.glb", "'..'"), ("/etc/passwd", "absolute"), ("~/x.glb", "absolute"),
    ("C:/x.glb", "absolute"), ("a\\..\\x.glb", "backslash"), ("a\x00.glb", "NUL"), ("", "non-empty"), (3, "non-empty"),
])
def test_relative_path_problem(value, problem):
    got = relative_path_problem(value)
    assert (got is None) if problem is None else (problem in got)


@pytest.mark.parametrize("scene_id", ["../outside_dir_file", "../bench_train_000", "bench_train_000/../../x",
                                      "/tmp/outside_dir_file", "..\\outside_dir_file"])
def test_escaping_ids_are_refused_and_write_nothing(tmp_path, scene_id):
    cache = tmp_path / "cache"
    cache.mkdir()
    with pytest.raises(DataError) as err:
        get_scene(scene_id, cache, SMALL)
    assert err.value.field == "scene_id"
    assert _tree(tmp_path) == ["cache"]  # nothing beside the cache, nothing in it


def test_real_dataset_id_is_never_a_procedural_stand_in(tmp_path):
    cache = tmp_path / "cache"
    with pytest.raises(DataError, match="unknown scene id") as err:
        get_scene("mp3d/zsNo4HB9uLZ/zsNo4HB9uLZ.glb", cache, SMALL)
    assert "roots searched: none" in str(err.value) and not cache.exists()
    root = tmp_path / "scene_datasets"
    resolver = SceneResolver.make(root, cache)
    with pytest.raises(DataError) as err:
        resolver.load("mp3d/zsNo4HB9uLZ/zsNo4HB9uLZ.glb", source="val_unseen.json.gz", field="episode 3.scene_id")
    assert err.value.path == "val_unseen.json.gz" and err.value.field == "episode 3.scene_id"
    assert str(root.resolve()) in str(err.value) and "no such file" in str(err.value)
    with pytest.raises(DataError, match="not a scene file"):
        resolver.load("mp3d/zsNo4HB9uLZ/notes.txt")
    with pytest.raises(DataError, match="looks like a benchmark house id but is not among the declared ids"):
        SceneResolver.make(root, declared=frozenset()).load("bench/bench_train_000")
    assert not cache.exists()


def test_benchmark_id_gives_the_same_house_and_a_readable_cache(tmp_path):
    sid = "bench_val_unseen_000"
    fresh = generate_house(scene_seed(sid), SMALL, scene_id=sid)
    a = get_scene(sid, tmp_path, SMALL)
    assert (tmp_path / f"{sid}.npz").exists() and (tmp_path / f"{sid}.json").exists()
    b = get_scene("bench/" + sid, tmp_path, SMALL)  # episode files' form, read from the cache
    for scene in (a, b):
        assert scene.scene_id == sid
        np.testing.assert_array_equal(np.asarray(scene.mesh.vertices), np.asarray(fresh.mesh.vertices))
        np.testing.assert_array_equal(np.asarray(scene.mesh.faces), np.asarray(fresh.mesh.faces))


def test_declared_ids_set_and_pattern(tmp_path):
    assert is_benchmark_id("bench_test_017") and not is_benchmark_id("bench_test_018")
    assert not is_benchmark_id("bench_demo_000")  # a pool the benchmark module does not declare
    pool = declared_scene_ids({"demo": 2})
    assert pool == {"bench_demo_000", "bench_demo_001"} and is_benchmark_id("bench_demo_001", pool)
    assert is_benchmark_id("bench/bench_demo_007", re.compile(r"bench_demo_\d{3}"))
    with pytest.raises(DataError, match="not among the declared ids"):
        get_scene("bench_demo_000", tmp_path, SMALL)
    with pytest.raises(DataError):
        get_scene("bench_train_000", tmp_path, SMALL, declared=pool)  # an explicit set replaces the default
    house = get_scene("bench_demo_001", tmp_path, SMALL, declared=pool)
    assert house.metadata["seed"] == scene_seed("bench_demo_001") and (tmp_path / "bench_demo_001.npz").exists()
    assert re.fullmatch(r"bench-[0-9a-f]{20}", cache_stem("My House")) and cache_stem("bench_demo_001") == "bench_demo_001"


def test_symlinks_out_of_the_root_are_refused(tmp_path):
    root, outside = tmp_path / "root", tmp_path / "outside"
    secret = _box_glb(outside / "secret.glb", (1.0, 1.0, 1.0))
    _box_glb(root / "real.glb", (2.0, 3.0, 1.0))
    (root / "alias.glb").symlink_to(root / "real.glb")
    (root / "evil.glb").symlink_to(secret)
    (root / "mp3d").symlink_to(outside, target_is_directory=True)
    resolver = SceneResolver.make(root)
    assert len(resolver.load("alias.glb").mesh.faces) == 12  # a link inside the root is fine
    for sid in ("evil.glb", "mp3d/secret.glb"):
        with pytest.raises(DataError, match="outside its scenes root") as err:
            resolver.load(sid, source="ep.json.gz")
        assert err.value.path == "ep.json.gz"
    with pytest.raises(DataError, match="'..'"):
        resolver.load("../outside/secret.glb")
    with pytest.raises(DataError, match="absolute"):
        resolver.load(str(secret))


def test_stage_config_and_habitat_layout_set_the_axes(tmp_path):
    root = tmp_path / "root"
    _box_glb(root / "plain/room.glb", (2.0, 3.0, 1.0))
    _box_glb(root / "zup/room.glb", (2.0, 3.0, 1.0))
    _stage_config(root / "zup/room.stage_config.json", [0, 0, 1], [0, 1, 0])
    _box_glb(root / "mp3d/scan/scan.glb", (2.0, 3.0, 1.0))
    _box_glb(root / "mp3d/yup/yup.glb", (2.0, 3.0, 1.0))
    _stage_config(root / "mp3d/yup/yup.stage_config.json", [0, 1, 0], [0, 0, -1])
    resolver = SceneResolver.make(root)
    cases = {"plain/room.glb": ((2, 3, 1), "gltf y-up"), "zup/room.glb": ((2, 1, 3), "stage config"),
             "mp3d/scan/scan.glb": ((2, 1, 3), "Habitat layout mp3d/"), "mp3d/yup/yup.glb": ((2, 3, 1), "stage config")}
    for sid, (extents, how) in cases.items():
        scene = resolver.load(sid)
        np.testing.assert_allclose(_extents(scene), extents, atol=1e-6)
        assert scene.scene_id == sid and scene.metadata["axes_source"].startswith(how)
    _box_glb(root / "bad/room.glb", (1.0, 1.0, 1.0))
    _stage_config(root / "bad/room.stage_config.json", [0, 0, 1], [0, 0, -1])
    with pytest.raises(DataError, match="not perpendicular"):
        resolver.load("bad/room.glb")
    _box_glb(root / "leak/room.glb", (1.0, 1.0, 1.0))
    (root / "leak/room.stage_config.json").symlink_to(_stage_config(tmp_path / "x.stage_config.json", [0, 0, 1], [0, 1, 0]))
    with pytest.raises(DataError, match="outside its scenes root"):
        resolver.load("leak/room.glb")


@pytest.mark.skipif(not (ASSETS / "scenes" / "simple_room.glb").exists(), reason="../shared/data is absent")
def test_habitat_test_scenes_resolve_upright():
    resolver = SceneResolver.make(ASSETS)
    room = resolver.load("scenes/simple_room.glb")  # z-up asset with simple_room.stage_config.json
    assert room.metadata["up"] == [0.0, 0.0, 1.0] and room.metadata["axes_source"].startswith("stage config")
    assert abs(room.bounds[0, 1] + 0.06) < 0.01 and abs(room.bounds[1, 1] - 2.15) < 0.01
    stage = resolver.load("scenes/stage_floor1.glb")  # y-up terrain, no stage config
    assert stage.metadata["axes_source"] == "gltf y-up" and len(stage.mesh.faces) == 2048


def _episode_file(path: Path, scene_id: str) -> Path:
    """A one-episode R2R-CE-format file."""
    ep = {"episode_id": 1, "trajectory_id": 1, "scene_id": scene_id, "start_position": [0, 0, 0],
          "start_rotation": [0, 0, 0, 1], "instruction": {"instruction_text": "go"}}
    path.write_bytes(gzip.compress(json.dumps({"episodes": [ep]}).encode()))
    return path


@pytest.mark.parametrize("scene_id", ["../../../etc/passwd", "/etc/passwd", "mp3d/../../x.glb", "mp3d\\x.glb"])
def test_load_episodes_rejects_escaping_scene_ids(tmp_path, scene_id):
    path = _episode_file(tmp_path / "val_unseen.json.gz", scene_id)
    with pytest.raises(DataError) as err:
        load_episodes(path)
    assert err.value.path == str(path) and err.value.field == "episode 1.scene_id"


def test_load_episodes_keeps_relative_scene_ids(tmp_path):
    for sid in ("mp3d/zsNo4HB9uLZ/zsNo4HB9uLZ.glb", "bench/bench_val_unseen_000"):
        assert load_episodes(_episode_file(tmp_path / "e.json.gz", sid))[0].scene_id == sid
