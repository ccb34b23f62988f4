"""Renderer: analytic depth, view ordering, clipping, shapes, patterns, textures, real glTF, determinism."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image as PILImage

from vlnrepro.config import EnvConfig
from vlnrepro.environment.renderer import Renderer, RenderConfig
from vlnrepro.environment.texture import PATTERN_LEVELS, PATTERN_TEXELS, PATTERN_TILE, PATTERNS, PatternTable, TextureAtlas, evaluate_patterns, pattern_id
from vlnrepro.scenes import load_scene
from vlnrepro.scenes.primitives import box_room
from vlnrepro.scenes.scene import Material, Scene

HABITAT_SCENES = Path("../shared/data/habitat_test_assets/scenes")
CAM_H = 1.25


def _expected_world_dirs(res: int, heading: float, n_views: int = 12, hfov_deg: float = 90.0) -> np.ndarray:
    """(n_views, res*res, 3) ray directions with unit optical-axis component, written from ARCHITECTURE.md."""
    half = math.tan(math.radians(hfov_deg) / 2)
    out = []
    for i in range(n_views):
        h = heading - i * 2 * math.pi / n_views
        fwd = np.array([-math.sin(h), 0.0, -math.cos(h)])
        right = np.array([math.cos(h), 0.0, -math.sin(h)])  # forward turned 90 deg clockwise (seen from above)
        up = np.array([0.0, 1.0, 0.0])
        s = ((np.arange(res) + 0.5) / res * 2 - 1) * half
        cols, rows = np.meshgrid(s, -s)  # row 0 = top
        out.append(fwd + cols.reshape(-1, 1) * right + rows.reshape(-1, 1) * up)
    return np.stack(out)


def _box_interior_depth(cam: np.ndarray, dirs: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Exit parameter t of rays from inside an axis-aligned box (= z-depth for unit-forward rays)."""
    with np.errstate(divide="ignore"):
        t = np.where(dirs > 0, (hi - cam) / dirs, np.where(dirs < 0, (lo - cam) / dirs, np.inf))
    return t.min(axis=-1)


@pytest.mark.parametrize("heading", [0.0, 0.7, -2.0])
def test_depth_equals_analytic_box_interior(heading: float) -> None:
    width, depth, height = 4.0, 6.0, 2.5
    scene = box_room(width, depth, height)
    r = Renderer(scene, RenderConfig(rgb_res=9, depth_res=15, max_depth=50.0))
    pos = np.array([1.5, 0.0, 2.2])
    out = r.render_panorama(pos, heading, CAM_H)
    cam = pos + [0, CAM_H, 0]
    want = _box_interior_depth(cam, _expected_world_dirs(15, heading), np.zeros(3), np.array([width, height, depth]))
    np.testing.assert_allclose(out["depth"].reshape(12, -1), want, rtol=1e-4, atol=1e-4)


def test_centre_pixel_and_fronto_parallel_wall_have_constant_z_depth() -> None:
    scene = box_room(4.0, 4.0, 2.5)
    r = Renderer(scene, RenderConfig(rgb_res=21, depth_res=21))
    view = r.render_view(np.array([2.0, 0.0, 3.0]), 0.0, CAM_H)  # facing -z: wall z=0 is 3 m ahead
    d = view["depth"]
    assert d.shape == (21, 21)
    assert d[10, 10] == pytest.approx(3.0, abs=1e-5)
    # with 90 deg HFOV the wall (x in [0, 4], y in [0, 2.5]) covers the central rows completely
    np.testing.assert_allclose(d[8:13, 4:17], 3.0, atol=1e-5)
    assert (d[-1, :] < 3.0).all()  # bottom row sees the floor in front of the wall
    # shading of the centre pixel: ambient + headlight * cos 0 + sun * (wall normal +z . sun direction)
    cfg = r.cfg
    sun = np.asarray(cfg.sun_dir) / np.linalg.norm(cfg.sun_dir)
    shade = cfg.ambient + cfg.headlight + cfg.sun * max(0.0, sun[2])
    want = 255 * np.asarray(scene.materials[0].color) * shade
    np.testing.assert_allclose(view["rgb"][10, 10].astype(float), want, atol=1.5)


def _obstacle_scene(center_xz: tuple[float, float]) -> Scene:
    """A 10 x 10 m box room with a 0.4 m obstacle centred at center_xz (x, z)."""
    x, z = center_xz
    return box_room(10.0, 10.0, 2.5, obstacles=[((x - 0.2, 0.0, z - 0.2), (x + 0.2, 2.0, z + 0.2))])


@pytest.mark.parametrize(
    "heading, obstacle, view",
    [
        (0.0, (5.0, 3.0), 0),  # straight ahead (-z) -> view 0
        (0.0, (7.0, 5.0), 3),  # to the right (+x), 90 deg clockwise -> view 3
        (0.0, (3.0, 5.0), 9),  # to the left -> view 9
        (0.0, (5.0, 7.0), 6),  # behind -> view 6
        (math.pi / 2, (3.0, 5.0), 0),  # heading pi/2 faces -x
        (math.pi / 2, (5.0, 3.0), 3),  # ... and its right is -z
    ],
)
def test_view_ordering_is_clockwise_from_heading(heading: float, obstacle: tuple[float, float], view: int) -> None:
    r = Renderer(_obstacle_scene(obstacle), RenderConfig(rgb_res=11, depth_res=11))
    out = r.render_panorama(np.array([5.0, 0.0, 5.0]), heading, CAM_H)
    centre = out["depth"][:, 5, 5]
    assert np.argmin(centre) == view
    assert centre[view] == pytest.approx(1.8, abs=1e-4)  # near face of the obstacle
    blue = out["rgb"][view, 5, 5].astype(int)
    assert blue[2] > blue[0] + 40  # the obstacle material is blue


def test_max_depth_clipping_and_misses() -> None:
    long_room = box_room(3.0, 30.0, 2.5)
    r = Renderer(long_room, RenderConfig(rgb_res=8, depth_res=8, max_depth=10.0))
    out = r.render_panorama(np.array([1.5, 0.0, 25.0]), 0.0, CAM_H)
    assert out["depth"].max() <= 10.0
    assert out["depth"][0, 3:5, 3:5] == pytest.approx(10.0)  # far wall 25 m ahead is clipped
    # a lone floor quad: every ray above the horizon misses -> max_depth and the background colour
    quad = trimesh.Trimesh([[-50, 0, -50], [50, 0, -50], [50, 0, 50], [-50, 0, 50]], [[0, 2, 1], [0, 3, 2]])
    cfg = RenderConfig(rgb_res=8, depth_res=6, max_depth=7.5, background=(0.2, 0.4, 0.6))
    out = Renderer(Scene("quad", quad, np.zeros(2, np.int32), [Material("floor", (0.5, 0.5, 0.5))]), cfg).render_panorama(
        np.zeros(3), 0.0, CAM_H
    )
    assert (out["depth"][:, :3] == np.float32(7.5)).all()
    np.testing.assert_allclose(out["rgb"][:, :4].reshape(-1, 3).astype(float) / 255, np.tile([0.2, 0.4, 0.6], (12 * 4 * 8, 1)), atol=1 / 255 + 1e-6)
    assert (out["depth"][:, -1] < 7.5).all()  # bottom rows hit the floor


@pytest.mark.parametrize("rgb_res, depth_res", [(8, 12), (16, 16), (5, 3)])
def test_output_shapes_and_dtypes(rgb_res: int, depth_res: int) -> None:
    r = Renderer(box_room(), RenderConfig(rgb_res=rgb_res, depth_res=depth_res))
    out = r.render_panorama(np.array([2.0, 0.0, 2.0]), 0.3, CAM_H)
    assert out["rgb"].shape == (12, rgb_res, rgb_res, 3) and out["rgb"].dtype == np.uint8
    assert out["depth"].shape == (12, depth_res, depth_res) and out["depth"].dtype == np.float32
    view = r.render_view(np.array([2.0, 0.0, 2.0]), 0.3, CAM_H, res=7)
    assert view["rgb"].shape == (7, 7, 3) and view["depth"].shape == (7, 7)


def test_render_config_from_env_and_validation() -> None:
    env = EnvConfig(rgb_res=32, depth_res=48, max_depth=5.0, hfov_deg=90.0, n_views=12)
    cfg = RenderConfig.from_env(env)
    assert (cfg.rgb_res, cfg.depth_res, cfg.max_depth, cfg.n_views) == (32, 48, 5.0, 12)
    with pytest.raises(ValueError, match="max_depth"):
        replace(cfg, max_depth=0.0)
    with pytest.raises(ValueError, match="pattern"):
        Renderer(Scene("bad", box_room().mesh, np.zeros(len(box_room().mesh.faces), np.int32), [Material("m", (1, 1, 1), pattern="zigzag")]))


@pytest.mark.parametrize("pattern", [p for p in PATTERNS if p != "plain"])
def test_patterned_floor_is_not_constant(pattern: str) -> None:
    base = box_room(6.0, 6.0, 2.5)
    mats = list(base.materials)
    mats[1] = Material("floor", (0.7, 0.5, 0.3), pattern=pattern, pattern_scale=0.5, color2=(0.3, 0.2, 0.1))
    r = Renderer(Scene("patterned", base.mesh, base.face_material, mats), RenderConfig(rgb_res=48, depth_res=48))
    rgb = r.render_view(np.array([3.0, 0.0, 5.0]), 0.0, CAM_H)["rgb"]
    floor = rgb[36:].astype(float)  # bottom quarter sees only the floor
    assert floor.reshape(-1, 3).std(axis=0).max() > 5.0
    assert len(np.unique(floor.reshape(-1, 3), axis=0)) > 8
    mats[1] = Material("floor", (0.7, 0.5, 0.3))
    plain = Renderer(Scene("plain", base.mesh, base.face_material, mats), RenderConfig(rgb_res=48, depth_res=48))
    flat = plain.render_view(np.array([3.0, 0.0, 5.0]), 0.0, CAM_H)["rgb"][36:].astype(float)
    assert np.abs(np.diff(flat, axis=1)).max() <= 2.0  # plain floor: only smooth headlight falloff
    assert (np.abs(floor - flat).max(axis=-1) > 20).mean() > 0.05  # the pattern changes the colours


def test_pattern_values_in_unit_interval() -> None:
    rng = np.random.default_rng(0)
    a, b = (rng.uniform(-50, 50, 5000).astype(np.float32) for _ in range(2))
    for name in PATTERNS[1:]:
        p = evaluate_patterns(np.full(5000, pattern_id(name), np.int8), a, b)
        assert p.dtype == np.float32 and p.min() >= 0.0 and p.max() <= 1.0 and p.std() > 0.05, name


def test_pattern_table_matches_exact_patterns_and_tiles() -> None:
    rng = np.random.default_rng(1)
    n = 4000
    kind = rng.integers(1, len(PATTERNS), n).astype(np.int8)
    # texel centres far from the origin (negative too): the table is exact there, given periodicity
    ia, ib = rng.integers(-5000, 5000, n), rng.integers(-5000, 5000, n)
    a = ((ia + 0.5) / PATTERN_TEXELS).astype(np.float32)
    b = ((ib + 0.5) / PATTERN_TEXELS).astype(np.float32)
    table = PatternTable().lookup(kind, a, b) / (PATTERN_LEVELS - 1)
    exact = evaluate_patterns(kind, a, b)
    assert np.mean(np.abs(table - exact) <= 0.5 / (PATTERN_LEVELS - 1) + 1e-3) > 0.99
    # the analytic patterns repeat after PATTERN_TILE periods (what makes one tile enough)
    a2, b2 = rng.uniform(0, 4, n).astype(np.float32), rng.uniform(0, 4, n).astype(np.float32)
    shifted = evaluate_patterns(kind, a2 + PATTERN_TILE, b2 - 2 * PATTERN_TILE)
    assert np.mean(np.abs(evaluate_patterns(kind, a2, b2) - shifted) < 1e-3) > 0.99


def _textured_wall() -> Scene:
    """A 4 x 2.5 m wall at z = 0 facing +z with a 2 x 2 texture: top red|green, bottom blue|white."""
    verts = np.array([[0, 0, 0], [4, 0, 0], [4, 2.5, 0], [0, 2.5, 0]], float)
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    uv_of_vertex = verts[:, :2] / [4.0, 2.5]  # u = x / 4, v = y / 2.5 (v = 0 at the bottom)
    tex = np.array([[[255, 0, 0], [0, 255, 0]], [[0, 0, 255], [255, 255, 255]]], np.uint8)
    mesh = trimesh.Trimesh(verts, faces, process=False)
    return Scene("tex", mesh, np.zeros(2, np.int32), [Material("t", (1, 1, 1), texture=0)], face_uv=uv_of_vertex[faces].astype(np.float32), textures=[tex])


def test_uv_texture_lookup_orientation() -> None:
    r = Renderer(_textured_wall(), RenderConfig(rgb_res=20, depth_res=20))
    rgb = r.render_view(np.array([2.0, 0.0, 2.0]), 0.0, CAM_H)["rgb"].astype(int)
    assert [_colour_name(rgb[7, 7]), _colour_name(rgb[7, 12]), _colour_name(rgb[12, 7]), _colour_name(rgb[12, 12])] == ["red", "green", "blue", "white"]
    smooth = Renderer(_textured_wall(), RenderConfig(rgb_res=20, depth_res=20, bilinear=True))
    mid = smooth.render_view(np.array([2.0, 0.0, 2.0]), 0.0, CAM_H)["rgb"].astype(int)
    assert len(np.unique(mid.reshape(-1, 3), axis=0)) > len(np.unique(rgb.reshape(-1, 3), axis=0))


def _colour_name(px: np.ndarray) -> str:
    """'red' | 'green' | 'blue' | 'white' of a shaded pixel of the 2 x 2 test texture."""
    px = px.astype(int)
    return "white" if px.max() - px.min() < 50 else ("red", "green", "blue")[int(np.argmax(px))]


def test_textured_gltf_round_trip_keeps_uv_orientation(tmp_path: Path) -> None:
    wall = _textured_wall()
    mesh = trimesh.Trimesh(
        wall.mesh.vertices, wall.mesh.faces, process=False,
        visual=trimesh.visual.TextureVisuals(uv=wall.mesh.vertices[:, :2] / [4.0, 2.5], image=PILImage.fromarray(wall.textures[0])),
    )
    path = tmp_path / "wall.glb"
    path.write_bytes(mesh.export(file_type="glb"))
    scene = load_scene(path)
    rgb = Renderer(scene, RenderConfig(rgb_res=20, depth_res=20)).render_view(np.array([2.0, 0.0, 2.0]), 0.0, CAM_H)["rgb"]
    assert [_colour_name(rgb[7, 7]), _colour_name(rgb[7, 12]), _colour_name(rgb[12, 7]), _colour_name(rgb[12, 12])] == ["red", "green", "blue", "white"]


def test_texture_atlas_wraps_and_validates() -> None:
    atlas = TextureAtlas([np.array([[[10, 20, 30], [40, 50, 60]]], np.uint8), np.full((3, 3), 7, np.uint8)])
    got = atlas.sample(np.array([0, 0, 1]), np.array([0.25, 1.75, -0.5]), np.array([0.5, 0.5, 3.5]))
    np.testing.assert_allclose(got * 255, [[10, 20, 30], [40, 50, 60], [7, 7, 7]], atol=1e-3)
    with pytest.raises(ValueError, match="texture 0"):
        TextureAtlas([np.zeros((2, 2, 3), np.float32)])


@pytest.mark.skipif(not (HABITAT_SCENES / "stage_floor1.glb").exists(), reason="habitat test assets absent")
def test_habitat_gltf_renders_with_material_colours() -> None:
    """stage_floor1.glb (terrain, base colour factor only: the habitat test assets carry no images)."""
    scene = load_scene(HABITAT_SCENES / "stage_floor1.glb")
    r = Renderer(scene, RenderConfig(rgb_res=24, depth_res=24))
    top = float(scene.bounds[1, 1])
    out = r.render_panorama(np.array([0.0, top, 0.0]), 0.0, 1.0)
    hit = out["depth"] < r.cfg.max_depth
    assert hit.mean() > 0.2
    px = out["rgb"][hit].astype(float)
    # the terrain's base colour is (108, 204, 135): shaded pixels keep its hue
    assert (px[:, 1] > px[:, 0]).mean() > 0.95 and (px[:, 1] > px[:, 2]).mean() > 0.95
    ratio = np.median(px[:, 0] / np.maximum(px[:, 1], 1))
    assert ratio == pytest.approx(108 / 204, abs=0.05)


def test_determinism_and_ray_cast() -> None:
    scene = box_room(5.0, 5.0, 2.5, obstacles=[((1, 0, 1), (2, 1, 2))])
    floor = Material("floor", (0.6, 0.5, 0.4), pattern="noise", color2=(0.2, 0.2, 0.2))
    scene = Scene("det", scene.mesh, scene.face_material, [scene.materials[0], floor, *scene.materials[2:]])
    cfg = RenderConfig(rgb_res=12, depth_res=10)
    a = Renderer(scene, cfg).render_panorama(np.array([3.0, 0.0, 3.0]), 1.1, CAM_H)
    r = Renderer(scene, cfg)
    b = r.render_panorama(np.array([3.0, 0.0, 3.0]), 1.1, CAM_H)
    c = r.render_panorama(np.array([3.0, 0.0, 3.0]), 1.1, CAM_H)
    for k in ("rgb", "depth"):
        assert np.array_equal(a[k], b[k]) and np.array_equal(b[k], c[k])
    # a later render (elsewhere) must not modify arrays returned earlier (embreex reuses its dists buffer)
    kept = {k: v.copy() for k, v in b.items()}
    r.render_panorama(np.array([0.5, 0.0, 0.5]), 0.0, CAM_H)
    for k in ("rgb", "depth"):
        assert np.array_equal(b[k], kept[k])
    tfar, prim = r.ray_cast(np.array([[3.0, 1.0, 3.0], [3.0, 1.0, 3.0]]), np.array([[0.0, -1.0, 0.0], [0.0, -0.5, 0.0]]))
    np.testing.assert_allclose(tfar, [1.0, 2.0], atol=1e-5)
    assert (scene.face_material[prim] == 1).all()
    tfar, prim = r.ray_cast(np.array([[3.0, 10.0, 3.0]]), np.array([[0.0, 1.0, 0.0]]))
    assert np.isinf(tfar[0]) and prim[0] == -1
