"""`python -m vlnrepro export-benchmark`: the smoke benchmark as Habitat / VLN-CE files, read back by plain tools and ours."""

from __future__ import annotations

import gzip
import io
import json
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

from vlnrepro.__main__ import main
from vlnrepro.config import load_profile
from vlnrepro.data.episodes import load_episode_file, load_gt
from vlnrepro.data.export import DATASET_DIRS, export_benchmark, house_glb, scene_rel_path
from vlnrepro.environment import R2R_AGENT, RXR_AGENT, Geodesic, NavMesh, quaternion_to_heading
from vlnrepro.environment.renderer import RenderConfig, Renderer
from vlnrepro.graphs import load_habitat_graph, load_mp3d_connectivity
from vlnrepro.graphs.benchmark import benchmark_graphs
from vlnrepro.io_utils import relative_path_problem
from vlnrepro.scenes import HouseConfig, SceneResolver, benchmark_scene_ids, get_scene

ROOT = Path(__file__).resolve().parents[1]
SMOKE_CACHE = ROOT / "results" / "smoke" / "cache"
R2R_KEYS = {"episode_id", "trajectory_id", "scene_id", "start_position", "start_rotation", "info", "goals", "instruction", "reference_path"}


@pytest.fixture(scope="module")
def profile():
    """The smoke profile, unchanged (so a copy of its cache is reused)."""
    return load_profile("smoke")


@pytest.fixture(scope="module")
def exported(profile, tmp_path_factory) -> dict:
    """The CLI's smoke export, once; the cache is a copy of results/smoke/cache when there is one (else built cold)."""
    tmp = tmp_path_factory.mktemp("export")
    cache = tmp / "cache"
    for name in ("scenes", "graphs", "episodes"):
        if (SMOKE_CACHE / name).is_dir():
            shutil.copytree(SMOKE_CACHE / name, cache / name)
    t0 = time.perf_counter()
    rc = main(["export-benchmark", "--profile", "smoke", "--out", str(tmp / "out"), "--cache-dir", str(cache)])
    return {"rc": rc, "seconds": time.perf_counter() - t0, "out": tmp / "out", "cache": cache,
            "manifest": json.loads((tmp / "out" / "export.json").read_text())}


def _house(profile, cache: Path, scene: str):
    """The original benchmark house."""
    return get_scene(scene, cache / "scenes", HouseConfig.from_profile(profile.scenes))


def _gz(path: Path):
    """A .json.gz read with plain gzip + json."""
    with gzip.open(path, "rt", encoding="utf-8") as fh:
        return json.load(fh)


def _split_files(out: Path) -> list[tuple[str, str, Path]]:
    """(style, split, episodes file) of every exported split."""
    return [(style, p.parent.name, p) for style, d in DATASET_DIRS.items()
            for p in sorted((out / "datasets" / d).glob("*/*.json.gz")) if p.name == f"{p.parent.name}.json.gz"]


def _glb_mesh(source) -> trimesh.Trimesh:
    """All geometry of a glb (path or bytes) as one mesh, loaded with plain trimesh."""
    loaded = trimesh.load(source, file_type="glb") if not isinstance(source, Path) else trimesh.load(str(source))
    assert isinstance(loaded, trimesh.Scene)
    return loaded.to_geometry()


def _triangle_rows(mesh: trimesh.Trimesh) -> np.ndarray:
    """(F, 9) float32 corner coordinates of every triangle, rows sorted (order-free comparison of two meshes)."""
    rows = np.float32(mesh.triangles).reshape(-1, 9)
    return rows[np.lexsort(rows.T[::-1])]


def test_cli_exports_the_layout(exported, profile) -> None:
    assert exported["rc"] == 0
    print(f"export-benchmark --profile smoke: {exported['seconds']:.1f} s")  # timed in REPRODUCE.md, not asserted
    out, manifest = exported["out"], exported["manifest"]
    houses = {s for ids in benchmark_scene_ids(profile.scenes).values() for s in ids}
    assert set(manifest["scenes"]) == houses
    for scene in houses:
        folder = out / "scene_datasets" / "vlnrepro" / scene
        assert (folder / f"{scene}.glb").is_file()
        assert json.loads((folder / f"{scene}.stage_config.json").read_text())["up"] == [0.0, 1.0, 0.0]
        for kind, name in (("habitat", f"{scene}.json"), ("mp3d", f"{scene}.json"), ("connectivity", f"{scene}_connectivity.json")):
            assert (out / "graphs" / kind / name).is_file()
    splits = {(style, split) for style, split, _ in _split_files(out)}
    assert splits == {(d, s) for d in ("r2r", "rxr") for s in ("train", "val_seen", "val_unseen", "test")}
    assert manifest["datasets"]["r2r"]["train"]["n_episodes"] == profile.episodes.r2r_train


def test_help_lists_the_command(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0 and "export-benchmark" in capsys.readouterr().out


def test_glb_loads_with_plain_trimesh(exported, profile) -> None:
    for scene in exported["manifest"]["scenes"]:
        ref = _house(profile, exported["cache"], scene).mesh
        mesh = _glb_mesh(exported["out"] / "scene_datasets" / scene_rel_path(scene))
        assert len(mesh.faces) == len(ref.faces)
        assert np.abs(mesh.bounds - ref.bounds).max() < 1e-4
        # one UV per glTF vertex: vertices on several pattern planes are split; positions (float32) and triangles are the same
        assert len(mesh.vertices) >= len(ref.vertices)
        np.testing.assert_array_equal(np.unique(np.float32(mesh.vertices), axis=0), np.unique(np.float32(ref.vertices), axis=0))
        np.testing.assert_array_equal(_triangle_rows(mesh), _triangle_rows(ref))
    house = _house(profile, exported["cache"], "bench_train_000")
    flat = _glb_mesh(io.BytesIO(house_glb(house, bake_patterns=False)))  # base colours only: the house's own vertices
    assert len(flat.vertices) == len(house.mesh.vertices) and len(flat.faces) == len(house.mesh.faces)
    assert np.abs(flat.bounds - house.mesh.bounds).max() < 1e-4


def test_episode_files_are_r2r_ce(exported) -> None:
    out = exported["out"]
    for style, split, path in _split_files(out):
        for variant in ("", "_bertidx"):
            doc = _gz(path.with_name(f"{split}{variant}.json.gz"))
            assert doc["episodes"] and "instruction_vocab" in doc
            for ep in doc["episodes"]:
                assert R2R_KEYS <= set(ep), f"{style} {split}: {sorted(R2R_KEYS - set(ep))}"
                assert ep["info"]["geodesic_distance"] > 0 and ep["goals"][0]["radius"] == 3.0 and len(ep["goals"][0]["position"]) == 3
                assert ep["instruction"]["instruction_text"] and ep["instruction"]["instruction_tokens"]
                assert len(ep["reference_path"]) >= 2 and len(ep["start_rotation"]) == 4
                assert relative_path_problem(ep["scene_id"]) is None and ep["scene_id"].startswith("vlnrepro/")
                assert (out / "scene_datasets" / ep["scene_id"]).is_file()
        gt = _gz(path.with_name(f"{split}_gt.json.gz"))
        assert set(gt) == {str(ep["episode_id"]) for ep in doc["episodes"]}
        for rec in gt.values():
            assert {"locations", "forward_steps", "actions"} <= set(rec)
            assert rec["forward_steps"] == len(rec["locations"]) - 1 and rec["actions"][-1] == 0


def test_episodes_read_back_unchanged(exported) -> None:
    for style, split, path in _split_files(exported["out"]):
        src = exported["cache"] / "episodes" / style / split / f"{split}.json.gz"
        (new, new_vocab), (old, old_vocab) = load_episode_file(path), load_episode_file(src)
        assert new_vocab == old_vocab and [e.episode_id for e in new] == [e.episode_id for e in old]
        for a, b in zip(new, old):
            assert a.scene_id == scene_rel_path(b.scan) and a.scan == b.scan
            assert a.trajectory_id == b.trajectory_id and a.instruction_text == b.instruction_text
            np.testing.assert_array_equal(a.start_position, b.start_position)
            np.testing.assert_array_equal(a.start_rotation, b.start_rotation)
            np.testing.assert_array_equal(a.goal_position, b.goal_position)
            np.testing.assert_array_equal(a.reference_path, b.reference_path)
            np.testing.assert_array_equal(a.instruction_tokens, b.instruction_tokens)
            assert a.goals[0][1] == b.goals[0][1] and a.geodesic_distance == b.geodesic_distance
        gt_new, gt_old = load_gt(path.with_name(f"{split}_gt.json.gz")), load_gt(src.with_name(f"{split}_gt.json.gz"))
        assert gt_new.keys() == gt_old.keys()
        for k in gt_old:
            np.testing.assert_array_equal(gt_new[k]["locations"], gt_old[k]["locations"])
            np.testing.assert_array_equal(gt_new[k]["actions"], gt_old[k]["actions"])


def test_geodesics_and_renders_on_the_reloaded_glb(exported, profile) -> None:
    """Our loader (scene ids resolved under scene_datasets/) gives the same geodesics and panoramas as the house."""
    out = exported["out"]
    resolver = SceneResolver.make(out / "scene_datasets", declared=frozenset())  # files only: no procedural fallback
    cfg = RenderConfig.from_env(profile.env, rgb_res=96, depth_res=96)  # larger than smoke's 32 px: patterns resolved
    checked = set()
    for style, split, path in _split_files(out):
        agent = RXR_AGENT if style == "rxr" else R2R_AGENT
        episodes, _ = load_episode_file(path)
        for scene_id in sorted({e.scene_id for e in episodes}):
            if (style, scene_id) in checked:
                continue
            checked.add((style, scene_id))
            reloaded = resolver.load(scene_id, path)
            geo = Geodesic(NavMesh(reloaded, agent, profile.env.navmesh_cell))
            eps = [e for e in episodes if e.scene_id == scene_id][:3]
            for ep in eps:
                assert abs(geo.distance(ep.start_position, ep.goal_position) - ep.geodesic_distance) < 0.05
            if style == "r2r":
                house = _house(profile, exported["cache"], eps[0].scan)
                pose = (eps[0].start_position, quaternion_to_heading(eps[0].start_rotation))
                a, b = Renderer(house, cfg).render_panorama(*pose), Renderer(reloaded, cfg).render_panorama(*pose)
                assert np.abs(a["depth"] - b["depth"]).max() < 1e-3
                diff = np.abs(a["rgb"].astype(int) - b["rgb"].astype(int))
                # uint8 rounding of colours and shading (mean ~0.2, max ~1-3), rare pattern-texel boundary flips (float32 UVs)
                assert diff.mean() < 1.0 and (diff.max(-1) > 2).mean() < 1e-3, (scene_id, diff.mean(), diff.max())
    assert len(checked) >= 6


def test_graphs_read_back_equal(exported, profile) -> None:
    graphs = benchmark_graphs(profile, exported["cache"], 0)
    root = exported["out"] / "graphs"
    files = {"habitat": load_habitat_graph(root / "habitat"), "mp3d": load_habitat_graph(root / "mp3d"),
             "connectivity": load_mp3d_connectivity(root / "connectivity")}
    for kind, loaded in files.items():
        assert set(loaded) == set(graphs)
        for scene, g in loaded.items():
            ref = graphs[scene]["habitat" if kind == "habitat" else "raw"]
            assert set(g.nodes) == set(ref.nodes)
            assert {frozenset(e) for e in g.edges} == {frozenset(e) for e in ref.edges}
            for n in ref.nodes:
                np.testing.assert_allclose(g.nodes[n]["position"], ref.nodes[n]["position"], atol=1e-9)
            if kind == "connectivity":
                assert all(abs(g.nodes[n]["camera_height"] - ref.nodes[n]["camera_height"]) < 1e-9 for n in ref.nodes)


def test_oracle_evaluates_on_the_export(exported, tmp_path, capsys) -> None:
    """A user's run: `evaluate --dataset-file <export> --scenes-dir <export>/scene_datasets` follows every path."""
    ds = exported["out"] / "datasets" / "R2R_bench" / "val_unseen" / "val_unseen.json.gz"
    rc = main(["evaluate", "--dataset-file", str(ds), "--scenes-dir", str(exported["out"] / "scene_datasets"),
               "--agent", "oracle", "--out", str(tmp_path / "eval")])
    assert rc == 0, capsys.readouterr().err
    stats = json.loads(next((tmp_path / "eval").glob("stats_ckpt_*.json")).read_text())
    assert stats["success"] == 1.0


def test_subset_of_houses(exported, profile, tmp_path) -> None:
    manifest = export_benchmark(profile, tmp_path / "sub", cache_dir=exported["cache"], styles=("r2r",), houses=["bench/bench_val_unseen_000"])
    assert list(manifest["scenes"]) == ["bench_val_unseen_000"] and set(manifest["datasets"]) == {"r2r"}
    assert manifest["datasets"]["r2r"]["val_unseen"]["n_episodes"] == profile.episodes.r2r_val_unseen
    assert manifest["datasets"]["r2r"]["train"]["n_episodes"] == 0
    assert [p.name for p in (tmp_path / "sub" / "graphs" / "habitat").iterdir()] == ["bench_val_unseen_000.json"]
    with pytest.raises(ValueError, match="bench_train_099"):
        export_benchmark(profile, tmp_path / "bad", cache_dir=exported["cache"], houses=["bench_train_099"])
