"""Feature lattice (heading mapping, lookup == exact render + encode, nearest point, disk cache, resume) and the NavMesh cache."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from vlnrepro.agents.types import Observation
from vlnrepro.encoders import FeatureCache, PanoramaEncoder, RGBEncoder, RGBEncoderConfig, make_depth_encoder
from vlnrepro.encoders.depth import DepthEncoderConfig
from vlnrepro.encoders.lattice import (
    ExactObservations,
    FeatureLattice,
    LatticeConfig,
    LatticeObservations,
    LatticeSpec,
    LatticeStore,
    direction_source,
    heading_index,
    lattice_heading,
    lattice_points,
    load_lattice,
    view_directions,
)
from vlnrepro.environment import RXR_AGENT, R2R_AGENT, NavMesh
from vlnrepro.environment.navmesh_cache import NavMeshCache, cached_navmesh, navmesh_cache_path
from vlnrepro.environment.renderer import Renderer, RenderConfig
from vlnrepro.io_utils import DataError
from vlnrepro.scenes.benchmark import cache_stem
from vlnrepro.scenes.primitives import box_room

TINY16 = DepthEncoderConfig(input_size=16, widths=(8, 16, 16, 32), feature_dim=32, n_directions=8, stem_pool=False)
RENDER = RenderConfig(rgb_res=16, depth_res=16)
# irregular sizes: no wall, corner or table edge sits at a 'nice' offset from a lattice point (no ray ties on edges)
TABLE = ((1.83, 0.0, 1.17), (3.07, 0.71, 2.61))


def _room(scene_id: str = "box_lattice", width: float = 3.07, depth: float = 2.61):
    """Small room with a table against one corner (its top is a second navigable level)."""
    return box_room(width, depth, obstacles=[TABLE], scene_id=scene_id)


def _spec(spacing: float = 0.5, islands: str = "all") -> LatticeSpec:
    return LatticeSpec(render=RENDER, lattice=LatticeConfig(spacing=spacing, islands=islands, batch_panoramas=8))


@pytest.fixture(scope="module")
def encoder() -> PanoramaEncoder:
    return PanoramaEncoder(RGBEncoder(RGBEncoderConfig(min_input_size=0)), make_depth_encoder(TINY16, seed=0))


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory, encoder: PanoramaEncoder) -> tuple[LatticeStore, FeatureLattice]:
    old = torch.get_num_threads()  # module fixtures run before conftest's per-test one-thread fixture
    torch.set_num_threads(1)
    try:
        store = LatticeStore(tmp_path_factory.mktemp("lattice"), encoder, _spec(), progress=False)
        return store, store.get(_room())
    finally:
        torch.set_num_threads(old)


class CountingEncoder:
    """Wraps a PanoramaEncoder, counting batched calls; raises after `fail_after` calls when set."""

    def __init__(self, inner: PanoramaEncoder, fail_after: int | None = None):
        self.inner, self.fail_after, self.calls = inner, fail_after, 0
        self.version, self.dims = inner.version, inner.dims

    def encode_batch(self, panoramas):
        self.calls += 1
        if self.fail_after is not None and self.calls > self.fail_after:
            raise KeyboardInterrupt("simulated kill")
        return self.inner.encode_batch(panoramas)


# ---------------------------------------------------------------- heading mapping
def test_heading_index_rounds_and_wraps() -> None:
    deg = math.radians
    assert [heading_index(deg(a)) for a in (0, 7.4, 7.6, 15, 90, 345, 352.4, 352.6, 360, -15, -7.6, 727)] == \
        [0, 0, 1, 1, 6, 23, 23, 0, 0, 23, 23, 0]
    assert lattice_heading(23) == pytest.approx(deg(345)) and lattice_heading(24) == 0.0 and lattice_heading(-1) == pytest.approx(deg(345))
    with pytest.raises(ValueError):
        heading_index(float("nan"))


@pytest.mark.parametrize("k0", [0, 1, 6, 13, 23])
def test_view_directions_follow_the_conventions(k0: int) -> None:
    dirs = view_directions(k0)
    # ARCHITECTURE.md: view i of a panorama at heading h faces world heading h - i * 30 deg
    expected = [(lattice_heading(k0) - math.radians(30 * i)) % (2 * math.pi) for i in range(12)]
    np.testing.assert_allclose([lattice_heading(d) for d in dirs], expected, atol=1e-9)
    for i, d in enumerate(dirs):  # the building panorama (heading 0 or 15 deg) that holds direction d
        parity, j = direction_source(int(d))
        assert view_directions(parity)[j] == d and parity == k0 % 2
        assert view_directions(parity)[j] == (k0 - 2 * i) % 24


def test_renderer_views_match_the_mapping_pixel_for_pixel() -> None:
    renderer = Renderer(_room(), RENDER)
    p = np.array([0.5, 0.0, 1.0])
    base = [renderer.render_panorama(p, lattice_heading(parity), 1.25) for parity in (0, 1)]
    for k0 in (0, 3, 6, 14, 23):
        exact = renderer.render_panorama(p, lattice_heading(k0), 1.25)
        for i, d in enumerate(view_directions(k0)):
            parity, j = direction_source(int(d))
            np.testing.assert_array_equal(exact["rgb"][i], base[parity]["rgb"][j])
            np.testing.assert_allclose(exact["depth"][i], base[parity]["depth"][j], atol=1e-4)


# ---------------------------------------------------------------- lookup vs exact
def test_lookup_at_lattice_poses_equals_exact_render_and_encode(built, encoder: PanoramaEncoder, tmp_path: Path) -> None:
    store, lattice = built
    scene = _room()
    exact = ExactObservations(lambda sid: scene, encoder, RENDER, R2R_AGENT.camera_height)
    cached = ExactObservations.from_spec(lambda sid: scene, encoder, store.spec, FeatureCache(tmp_path, encoder.version, (16, 16), 1.25))
    source = LatticeObservations(lambda sid: lattice)
    assert lattice.rgb.dtype == np.float16 and lattice.rgb.shape[1:] == (24, 1280) and lattice.depth.shape[1:] == (24, 32)
    for index in (0, 5, lattice.n_points - 1):
        for k0 in (0, 1, 6, 13, 23):
            pose = (lattice.points[index], lattice_heading(k0))
            got = source.features("box_lattice", *pose)
            assert got.index == index and got.distance == 0.0 and got.heading_error < 1e-12
            for ref in (exact.features("box_lattice", *pose), cached.features("box_lattice", *pose)):
                np.testing.assert_allclose(ref.source_position, lattice.points[index])
                for m in ("rgb", "depth"):  # float16 storage: relative 2^-11, plus batch-size noise (< 1e-5)
                    np.testing.assert_allclose(getattr(got, m), getattr(ref, m), rtol=1e-3, atol=1e-4)


def test_observe_returns_the_factory_type_with_the_query_pose(built, encoder: PanoramaEncoder) -> None:
    _, lattice = built
    source = LatticeObservations(lambda sid: lattice, factory=Observation)
    q = np.array([1.12, 0.0, 0.61])
    obs = source.observe("box_lattice", q, math.radians(100))
    assert isinstance(obs, Observation) and obs.rgb.shape == (12, 1280) and obs.depth.shape == (12, 32)
    assert obs.rgb.dtype == np.float32 and np.array_equal(obs.position, q) and obs.heading == math.radians(100)
    raw = source.features("box_lattice", q, math.radians(100))
    assert raw.source_heading == pytest.approx(math.radians(105)) and raw.heading_error == pytest.approx(math.radians(5))
    np.testing.assert_array_equal(obs.rgb, lattice.features(raw.index, 7)["rgb"])


# ---------------------------------------------------------------- points and nearest choice
def test_lattice_points_are_navigable_aligned_and_island_filtered(built) -> None:
    store, lattice = built
    nm = NavMesh(_room(), R2R_AGENT, config=store.spec.navmesh)
    pts = lattice.points
    assert np.all(nm.is_navigable(pts))
    np.testing.assert_allclose(pts[:, [0, 2]] / 0.5, np.rint(pts[:, [0, 2]] / 0.5), atol=1e-9)
    assert set(np.round(pts[:, 1], 2)) == {0.0, 0.71}  # floor and table top
    main = lattice_points(nm, 0.5, "largest")
    assert 0 < len(main) < len(pts) and np.all(main[:, 1] == 0.0)
    with pytest.raises(ValueError):
        lattice_points(nm, 0.5, "some")


def test_nearest_point_is_on_the_query_floor(built) -> None:
    _, lattice = built
    pts = lattice.points
    rng = np.random.default_rng(0)
    for index in rng.choice(lattice.n_points, 6, replace=False):
        q = pts[index] + np.array([0.12, 0.0, -0.09])
        got, dist = lattice.nearest(q)
        assert got == index and dist == pytest.approx(0.15)
    queries = np.c_[rng.uniform(-0.2, 3.3, 300), np.zeros(300), rng.uniform(-0.2, 2.8, 300)]
    floor_pts = pts[pts[:, 1] == 0.0]
    assert lattice.spacing == 0.5 and len(lattice._grids) == 2
    for q in queries:  # grid fast path and KD-tree fallback (nearest grid node not navigable) both give the nearest
        got, dist = lattice.nearest(q)
        brute = np.hypot(floor_pts[:, 0] - q[0], floor_pts[:, 2] - q[2])
        assert pts[got, 1] == 0.0 and dist == pytest.approx(brute.min(), abs=1e-12)
    near_table = np.array([2.1, 0.0, 1.6])  # x-z closest to a table-top point, but standing on the floor
    floor_i, _ = lattice.nearest(near_table)
    top_i, _ = lattice.nearest(near_table + [0, 0.71, 0])
    assert pts[floor_i, 1] == 0.0 and pts[top_i, 1] == pytest.approx(0.71)
    assert np.hypot(*(pts[floor_i, [0, 2]] - near_table[[0, 2]])) == pytest.approx(
        np.min(np.hypot(floor_pts[:, 0] - 2.1, floor_pts[:, 2] - 1.6)))


# ---------------------------------------------------------------- disk cache
def test_cache_hit_returns_identical_arrays_without_encoding(built, encoder: PanoramaEncoder) -> None:
    store, lattice = built
    counting = CountingEncoder(encoder)
    again = LatticeStore(store.cache_dir, counting, store.spec, progress=False)
    hit = again.get(_room())
    assert counting.calls == 0 and again.stats["loaded"] == 1 and hit.path == lattice.path
    for name in ("points", "rgb", "depth"):
        assert np.array_equal(getattr(hit, name), getattr(lattice, name))
    assert isinstance(hit.rgb, np.memmap)
    meta = (hit.path / "meta.json").read_text()
    assert "build_seconds" in meta and hit.path.parent.name == cache_stem("box_lattice") != "box_lattice"  # ids only as slugs


def test_changed_key_rebuilds(built, encoder: PanoramaEncoder) -> None:
    store, lattice = built
    counting = CountingEncoder(encoder)
    wider = LatticeStore(store.cache_dir, counting, _spec(spacing=0.75), progress=False)
    other = wider.get(_room())
    assert counting.calls > 0 and wider.stats["built"] == 1 and other.path != lattice.path
    assert other.n_points < lattice.n_points and (lattice.path / "meta.json").exists()
    moved = _room(width=3.31)  # same id, different geometry -> different key
    assert store.key(moved) != store.key(_room())


def test_broken_entry_is_rebuilt(tmp_path: Path, encoder: PanoramaEncoder) -> None:
    store = LatticeStore(tmp_path, encoder, _spec(spacing=1.0), progress=False)
    first = store.get(_room())
    expected = np.array(first.rgb)
    (first.path / "rgb.npy").write_bytes(b"truncated")  # (first.rgb maps the truncated file: not touched again)
    with pytest.raises(DataError, match="rgb"):
        load_lattice(first.path)
    again = store.get(_room())
    assert store.stats["rebuilt_broken"] == 1 and store.stats["built"] == 2
    assert np.array_equal(again.rgb, expected)


def test_killed_build_restarts_only_that_house(tmp_path: Path, encoder: PanoramaEncoder) -> None:
    scenes = {"box_a": _room("box_a"), "box_b": _room("box_b", width=2.93)}
    spec = _spec(spacing=1.0)
    n_calls_a = -(-len(lattice_points(NavMesh(scenes["box_a"], config=spec.navmesh), 1.0, "all")) // 4)
    dying = CountingEncoder(encoder, fail_after=n_calls_a)  # dies in the first batch of box_b
    with pytest.raises(KeyboardInterrupt):
        LatticeStore(tmp_path, dying, spec, progress=False).build_all(["box_a", "box_b"], scenes.__getitem__)
    store_b = LatticeStore(tmp_path, encoder, spec, progress=False)
    assert (store_b.directory(scenes["box_a"]) / "meta.json").exists()
    assert not (store_b.directory(scenes["box_b"]) / "meta.json").exists()
    resumed = CountingEncoder(encoder)
    store = LatticeStore(tmp_path, resumed, spec, progress=False)
    paths = store.build_all(["box_a", "box_b"], scenes.__getitem__)
    assert store.stats == {"loaded": 1, "built": 1, "rebuilt_broken": 0} and set(paths) == {"box_a", "box_b"}


# ---------------------------------------------------------------- NavMesh cache
def test_navmesh_cache_is_equivalent_to_a_fresh_build(tmp_path: Path) -> None:
    scene = box_room(4.13, 3.37, obstacles=[((1.2, 0, 1.1), (1.9, 0.8, 1.7)), ((2.6, 0, 0.0), (2.8, 2.5, 2.2))], scene_id="box_nav")
    fresh = NavMesh(scene, R2R_AGENT, 0.1)
    init_attributes = set(vars(fresh))  # before any lazy (cached_property) member exists
    cache = NavMeshCache(tmp_path)
    first = cache.get(scene, R2R_AGENT, 0.1)
    path = cache.path(scene, R2R_AGENT, 0.1)
    stamp = path.stat().st_mtime_ns
    loaded = cached_navmesh(scene, R2R_AGENT, 0.1, tmp_path)
    assert cache.stats == {"hits": 0, "misses": 1} and path.stat().st_mtime_ns == stamp and first is not loaded
    assert set(vars(loaded)) == init_attributes  # navmesh_from_state sets exactly what NavMesh.__init__ sets
    for name in ("floor", "clearance", "navigable", "islands", "island_sizes", "origin"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(fresh, name))
    assert loaded.shape == fresh.shape and loaded.level_bin == fresh.level_bin and loaded.scene_id == "box_nav"
    rng = np.random.default_rng(1)
    a, b = rng.uniform([0, 0, 0], [4.13, 0, 3.37], (40, 3)), rng.uniform([0, 0, 0], [4.13, 0, 3.37], (40, 3))
    assert [loaded.unobstructed(p, q) for p, q in zip(a, b)] == [fresh.unobstructed(p, q) for p, q in zip(a, b)]
    assert np.array_equal(loaded.sample_navigable(np.random.default_rng(3), 20), fresh.sample_navigable(np.random.default_rng(3), 20))
    assert all(np.array_equal(loaded.snap(p), fresh.snap(p)) for p in a[:10])
    headings = np.linspace(0, 6, 12)
    np.testing.assert_array_equal(loaded.ray_free_distances(a[0], headings), fresh.ray_free_distances(a[0], headings))
    assert loaded.navigable_area == fresh.navigable_area and loaded.largest_island == fresh.largest_island
    # other agent / cell -> other entries; a broken entry is rebuilt
    assert cache.path(scene, RXR_AGENT, 0.1) != path and cache.path(scene, R2R_AGENT, 0.05) != path
    assert path == navmesh_cache_path(tmp_path, "box_nav", path.stem.split("-")[-1])
    path.write_bytes(b"broken")
    rebuilt = cache.get(scene, R2R_AGENT, 0.1)
    assert cache.stats["misses"] == 2 and np.array_equal(rebuilt.clearance, fresh.clearance)
