"""Procedural houses, scene IO and the benchmark's scene ids."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from trimesh.ray.ray_pyembree import RayMeshIntersector
from scipy import ndimage
from shapely.geometry import Polygon, box as sbox

from vlnrepro.config import load_profile
from vlnrepro.io_utils import DataError
from vlnrepro.scenes import (
    HouseConfig, Material, Scene, benchmark_scene_ids, box_room, export_glb, generate_house, get_scene, load_scene,
    save_scene, scene_hash, scene_seed,
)
from vlnrepro.scenes.furniture import CATEGORIES
from vlnrepro.scenes.palette import NAMED_COLORS

DATA = Path("../shared/data")
ASSETS = DATA / "habitat_test_assets"
SMALL = HouseConfig(min_rooms=3, max_rooms=5)
SEEDS = (0, 1, 2, 3, 7, 11)


@pytest.fixture(scope="module")
def houses() -> list[Scene]:
    """A few default-size houses."""
    return [generate_house(s) for s in SEEDS]


def test_same_seed_same_mesh_different_seed_differs():
    a, b, c = generate_house(5, SMALL), generate_house(5, SMALL), generate_house(6, SMALL)
    assert scene_hash(a) == scene_hash(b)
    assert np.array_equal(a.face_material, b.face_material) and a.materials == b.materials and a.metadata == b.metadata
    assert scene_hash(a) != scene_hash(c)


def test_generation_does_not_depend_on_python_hash_seed():
    code = "from vlnrepro.scenes import generate_house, scene_hash, HouseConfig; print(scene_hash(generate_house(5, HouseConfig(min_rooms=3, max_rooms=5))))"
    out = subprocess.run([sys.executable, "-c", code], env={**os.environ, "PYTHONHASHSEED": "12345"}, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == scene_hash(generate_house(5, SMALL))


def _rect(poly: list[list[float]]) -> tuple[float, float, float, float]:
    """(x0, z0, x1, z1) of an axis-aligned polygon."""
    p = np.asarray(poly)
    return p[:, 0].min(), p[:, 1].min(), p[:, 0].max(), p[:, 1].max()


def test_metadata_schema(houses):
    for scene in houses:
        meta = json.loads(json.dumps(scene.metadata))  # JSON-serialisable
        assert meta == scene.metadata
        assert set(meta) >= {"generator_version", "seed", "rooms", "doors", "objects"}
        rooms = {r["id"]: r for r in meta["rooms"]}
        assert 4 <= len(rooms) <= 8 and sum(r["type"] == "hallway" for r in rooms.values()) == 1
        for r in rooms.values():
            poly = np.asarray(r["polygon"])
            area = 0.5 * np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
            assert area > 2.0, "polygon must be counter-clockwise with a real area"
            assert r["floor_y"] == 0.0 and 2.5 <= r["ceiling_y"] <= 3.0
        polys = [Polygon(r["polygon"]) for r in rooms.values()]
        for i in range(len(polys)):
            for j in range(i + 1, len(polys)):
                assert polys[i].intersection(polys[j]).area < 1e-9
        t = scene.metadata["config"]["wall_thickness"]
        for d in meta["doors"]:
            assert 0.8 - 1e-9 <= d["width"] <= 1.2 + 1e-9 and d["center"][1] == 0.0 and d["axis"] in ("x", "z")
            x, _, z = d["center"]
            line, along = (z, x) if d["axis"] == "x" else (x, z)
            for rid in d["rooms"]:
                x0, z0, x1, z1 = _rect(rooms[rid]["polygon"])
                lo_n, hi_n, lo_a, hi_a = (z0, z1, x0, x1) if d["axis"] == "x" else (x0, x1, z0, z1)
                assert min(abs(line - (lo_n - t / 2)), abs(line - (hi_n + t / 2))) < 1e-6, "door not on this room's wall"
                assert lo_a - 1e-6 <= along - d["width"] / 2 and along + d["width"] / 2 <= hi_a + 1e-6
        for o in meta["objects"]:
            assert o["category"] in CATEGORIES and o["color_name"] in NAMED_COLORS
            assert np.allclose(o["color"], NAMED_COLORS[o["color_name"]], atol=1e-4)
            x0, z0, x1, z1 = _rect(rooms[o["room_id"]]["polygon"])
            lo, hi = o["bbox_min"], o["bbox_max"]
            assert x0 - 1e-6 <= lo[0] < hi[0] <= x1 + 1e-6 and z0 - 1e-6 <= lo[2] < hi[2] <= z1 + 1e-6
            assert lo[1] >= -1e-9


def test_objects_have_variety_and_mesh_bounds_match(houses):
    cats = {o["category"] for s in houses for o in s.metadata["objects"]}
    assert {"bed", "sofa", "toilet", "fridge", "plant", "chair"} <= cats
    for s in houses:
        v = np.asarray(s.mesh.vertices)
        assert abs(v[:, 1].min() + 0.05) < 1e-9  # floor slab below y = 0
        assert 2000 < len(s.mesh.faces) < 60000
        pats = {m.pattern for m in s.materials}
        assert {"wood", "tiles"} & pats and len(s.materials) > 10


def test_doors_are_open_and_have_wall_above(houses):
    for s in houses:
        ri = RayMeshIntersector(s.mesh)
        ceiling = s.metadata["rooms"][0]["ceiling_y"]
        for d in s.metadata["doors"]:
            c = np.asarray(d["center"], float)
            n = np.array([0.0, 0.0, 1.0]) if d["axis"] == "x" else np.array([1.0, 0.0, 0.0])
            for y, should_hit in ((0.3, False), (1.0, False), (1.9, False), ((d["height"] + ceiling) / 2, True)):
                origin = c - 0.6 * n + [0, y, 0]
                locs, _, _ = ri.intersects_location([origin], [n])
                hit = bool(len(locs)) and np.min(np.linalg.norm(locs - origin, axis=1)) < 1.2
                assert hit == should_hit, f"{s.scene_id} door {d['id']} at y={y}"


def _walkable_components(scene: Scene, radius: float, cell: float = 0.05) -> tuple[np.ndarray, np.ndarray, tuple]:
    """Label the free floor (room interiors + door gaps, minus blocking floor objects) eroded by radius."""
    meta, t = scene.metadata, scene.metadata["config"]["wall_thickness"]
    lo, hi = scene.bounds[0], scene.bounds[1]
    xs, zs = np.arange(lo[0], hi[0], cell) + cell / 2, np.arange(lo[2], hi[2], cell) + cell / 2
    X, Z = np.meshgrid(xs, zs, indexing="ij")
    free = np.zeros(X.shape, bool)
    for r in meta["rooms"]:
        x0, z0, x1, z1 = _rect(r["polygon"])
        free |= (X >= x0) & (X <= x1) & (Z >= z0) & (Z <= z1)
    for d in meta["doors"]:
        x, _, z = d["center"]
        h = d["width"] / 2
        dx, dz = (h, t) if d["axis"] == "x" else (t, h)
        free |= (np.abs(X - x) <= dx) & (np.abs(Z - z) <= dz)
    for o in meta["objects"]:
        if o["blocks"] and o["on_object"] is None:
            a, b = o["bbox_min"], o["bbox_max"]
            free &= ~((X >= a[0]) & (X <= b[0]) & (Z >= a[2]) & (Z <= b[2]))
    clearance = ndimage.distance_transform_edt(free) * cell
    walk = clearance > radius
    labels, _ = ndimage.label(walk)
    return labels, walk, (X, Z)


def test_every_room_reachable_for_rxr_agent(houses):
    for s in houses + [generate_house(99, HouseConfig(clutter=2.0, furniture_density=1.5))]:
        labels, walk, (X, Z) = _walkable_components(s, radius=0.18)
        room_labels = []
        for r in s.metadata["rooms"]:
            x0, z0, x1, z1 = _rect(r["polygon"])
            inside = (X >= x0) & (X <= x1) & (Z >= z0) & (Z <= z1) & walk
            assert inside.sum() > 20, f"{s.scene_id} room {r['id']} has no walkable floor"
            room_labels.append(np.bincount(labels[inside]).argmax())
        assert len(set(room_labels)) == 1, f"{s.scene_id}: rooms in different walkable components {room_labels}"


def test_furniture_keeps_door_zones_clear(houses):
    for s in houses:
        zones = []
        for d in s.metadata["doors"]:
            x, _, z = d["center"]
            h = d["width"] / 2
            zones.append(sbox(x - h, z - 0.9, x + h, z + 0.9) if d["axis"] == "x" else sbox(x - 0.9, z - h, x + 0.9, z + h))
        for o in s.metadata["objects"]:
            if o["blocks"]:
                fp = sbox(o["bbox_min"][0], o["bbox_min"][2], o["bbox_max"][0], o["bbox_max"][2])
                assert all(fp.intersection(zn).area < 1e-9 for zn in zones), f"{s.scene_id}: {o['category']} blocks a door"


def test_narrow_passages_exist():
    gaps = []
    for seed in range(4):
        objs = [o for o in generate_house(seed).metadata["objects"] if o["blocks"] and o["on_object"] is None]
        for i, a in enumerate(objs):
            for b in objs[i + 1:]:
                if a["room_id"] != b["room_id"]:
                    continue
                dx = max(a["bbox_min"][0] - b["bbox_max"][0], b["bbox_min"][0] - a["bbox_max"][0])
                dz = max(a["bbox_min"][2] - b["bbox_max"][2], b["bbox_min"][2] - a["bbox_max"][2])
                gaps.append(max(dx, dz))
    assert sum(0.5 <= g <= 0.9 for g in gaps) >= 5


def test_config_from_profile_and_detail():
    cfg = HouseConfig.from_profile(load_profile("smoke").scenes)
    assert (cfg.min_rooms, cfg.max_rooms) == (3, 4)
    for seed in range(3):
        assert 3 <= len(generate_house(seed, cfg).metadata["rooms"]) <= 4
    low, high = generate_house(1, SMALL), generate_house(1, HouseConfig(min_rooms=3, max_rooms=5, detail=3))
    assert len(high.mesh.faces) > 2 * len(low.mesh.faces) and high.metadata["rooms"] == low.metadata["rooms"]
    sub = generate_house(1, HouseConfig(min_rooms=3, max_rooms=5, subdivide=1))
    assert len(sub.mesh.faces) == 4 * len(low.mesh.faces)
    assert np.allclose(sub.bounds, low.bounds)
    with pytest.raises(ValueError):
        HouseConfig(min_rooms=5, max_rooms=4)


def _textured_scene() -> Scene:
    """Two triangles with a texture and UVs, plus a plain material."""
    mesh = trimesh.Trimesh(np.array([[0, 0, 0], [1, 0, 0], [0, 0, 1], [1, 0, 1]], float), np.array([[0, 2, 1], [1, 2, 3]]), process=False)
    tex = np.arange(4 * 5 * 3, dtype=np.uint8).reshape(4, 5, 3)
    uv = np.array([[[0, 0], [0, 1], [1, 0]], [[1, 0], [0, 1], [1, 1]]], np.float32)
    mats = [Material("tex", (0.5, 0.5, 0.5), texture=0), Material("red", (1.0, 0.0, 0.0), pattern="stripes", color2=(0.0, 0.0, 1.0))]
    return Scene("textured", mesh, np.array([0, 1]), mats, {"rooms": []}, face_uv=uv, textures=[tex])


def test_save_load_round_trip_is_lossless(tmp_path):
    for scene in (generate_house(4, SMALL), _textured_scene(), box_room(obstacles=[((1, 0, 1), (2, 1, 2))])):
        path = save_scene(scene, tmp_path)
        assert path == tmp_path / f"{scene.scene_id}.npz" and path.with_suffix(".glb").exists()
        back = load_scene(path)
        assert back.scene_id == scene.scene_id and scene_hash(back) == scene_hash(scene)
        assert np.array_equal(back.mesh.vertices, scene.mesh.vertices) and np.array_equal(back.face_material, scene.face_material)
        assert back.materials == scene.materials and back.metadata == scene.metadata
        assert (back.face_uv is None) == (scene.face_uv is None) and len(back.textures) == len(scene.textures)
        if scene.face_uv is not None:
            assert np.array_equal(back.face_uv, scene.face_uv) and np.array_equal(back.textures[0], scene.textures[0])
        assert load_scene(path.with_suffix(".json")).metadata == scene.metadata


def test_glb_export_import(tmp_path):
    scene = generate_house(2, SMALL)
    (tmp_path / "h.glb").write_bytes(export_glb(scene))
    back = load_scene(tmp_path / "h.glb")
    assert len(back.mesh.faces) == len(scene.mesh.faces)
    assert np.allclose(back.bounds, scene.bounds, atol=1e-5)
    # per-material face counts survive (colours quantised to 1/255)
    def counts(s: Scene) -> dict:
        q = np.round(s.face_colors() * 255).astype(int)
        keys, n = np.unique(q, axis=0, return_counts=True)
        return {tuple(k): int(c) for k, c in zip(keys.tolist(), n)}
    assert counts(back) == counts(scene)
    tex = _textured_scene()
    (tmp_path / "t.glb").write_bytes(export_glb(tex))
    tback = load_scene(tmp_path / "t.glb")
    assert len(tback.textures) == 1 and np.array_equal(tback.textures[0], tex.textures[0])
    assert tback.face_uv is not None and tback.face_uv.shape == (2, 3, 2)


def test_missing_and_corrupt_files_raise_data_error(tmp_path):
    for name in ("nothing.npz", "nothing.glb", "nothing.obj"):
        with pytest.raises(DataError, match=name):
            load_scene(tmp_path / name)
    (tmp_path / "bad.glb").write_bytes(b"glTF\x02\x00\x00\x00garbage" * 3)
    (tmp_path / "bad.ply").write_bytes(b"ply\nformat nonsense\n")
    for name in ("bad.glb", "bad.ply"):
        with pytest.raises(DataError, match=name):
            load_scene(tmp_path / name)
    path = save_scene(generate_house(0, SMALL), tmp_path, glb=False)
    path.write_bytes(b"not a zip file")
    with pytest.raises(DataError, match=path.name):
        load_scene(path)
    with pytest.raises(DataError, match="unsupported"):
        load_scene(tmp_path / "x.fbx")


@pytest.mark.skipif(not ASSETS.exists(), reason="../shared/data is absent")
def test_habitat_test_scenes_load():
    room = load_scene(ASSETS / "scenes" / "simple_room.glb")
    assert len(room.mesh.faces) == 84
    assert room.metadata["up"] == [0.0, 0.0, 1.0]  # from simple_room.stage_config.json: z-up asset -> y-up
    assert abs(room.bounds[0, 1] + 0.06) < 0.01 and abs(room.bounds[1, 1] - 2.15) < 0.01
    stage = load_scene(ASSETS / "scenes" / "stage_floor1.glb")
    assert len(stage.mesh.faces) == 2048 and stage.bounds[1, 0] > 9.9
    assert len(load_scene(ASSETS / "scenes" / "receptacle_mesh_simple_room_table.ply").mesh.faces) == 2
    chair = load_scene(ASSETS / "objects" / "chair.glb")
    assert len(chair.textures) == 1 and chair.textures[0].dtype == np.uint8 and chair.textures[0].ndim == 3
    assert chair.face_uv.shape == (len(chair.mesh.faces), 3, 2) and chair.materials[0].texture == 0
    boxes = load_scene(ASSETS / "objects" / "transform_box.glb")
    assert len(boxes.materials) == 3  # three base colours


def test_benchmark_ids_and_seeds():
    ids = benchmark_scene_ids()
    assert {k: len(v) for k, v in ids.items()} == {"train": 61, "val_unseen": 11, "test": 18}
    flat = sum(ids.values(), [])
    assert len(set(flat)) == 90 and ids["train"][0] == "bench_train_000" and ids["test"][-1] == "bench_test_017"
    assert benchmark_scene_ids() == ids
    smoke = benchmark_scene_ids(load_profile("smoke").scenes)
    assert all(smoke[k] == ids[k][: len(smoke[k])] for k in ids) and len(smoke["train"]) == 3
    assert scene_seed("bench_train_000") == 195140453  # sha256-based: stable across runs and machines
    assert len({scene_seed(i) for i in flat}) == 90


def test_get_scene_caches(tmp_path):
    a = get_scene("bench_val_unseen_000", tmp_path, SMALL)
    assert (tmp_path / "bench_val_unseen_000.npz").exists() and a.metadata["seed"] == scene_seed("bench_val_unseen_000")
    mtime = (tmp_path / "bench_val_unseen_000.npz").stat().st_mtime_ns
    b = get_scene("bench_val_unseen_000", tmp_path, SMALL)
    assert scene_hash(a) == scene_hash(b) and (tmp_path / "bench_val_unseen_000.npz").stat().st_mtime_ns == mtime
    c = get_scene("bench_val_unseen_000", tmp_path, HouseConfig(min_rooms=3, max_rooms=5, detail=2))
    assert scene_hash(c) != scene_hash(a) and scene_hash(get_scene("bench_val_unseen_000", None, SMALL)) == scene_hash(a)


def test_draw_topdown():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vlnrepro.scenes.plot import draw_topdown

    scene = generate_house(3, SMALL)
    fig, ax = plt.subplots()
    draw_topdown(scene, ax)
    m = scene.metadata
    assert len(ax.patches) == len(m["rooms"]) + len(m["objects"]) and len(ax.lines) == len(m["doors"])
    plt.close(fig)
