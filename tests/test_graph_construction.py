"""Raw MP3D-like graph synthesis and the paper's Habitat-graph construction (App. A.1) on small scenes."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest

from vlnrepro.environment.agent import R2R_AGENT
from vlnrepro.environment.geodesic import Geodesic
from vlnrepro.environment.navmesh import NavMesh
from vlnrepro.graphs.construction import (
    RINGS,
    ConstructionConfig,
    check_graph,
    construct_habitat_graph,
    densify,
    fit_points,
    merge_pairs,
    ring_offsets,
)
from vlnrepro.graphs.synthesis import RawGraphConfig, door_points, poisson_fill, synthesize_raw_graph
from vlnrepro.scenes import HouseConfig, box_room, generate_house


def _graph(points: list[tuple[float, float]], edges: list[tuple[int, int]], y: float = 0.0) -> nx.Graph:
    """A raw graph with nodes '000', '001', ... at the given (x, z) floor positions."""
    g = nx.Graph(scan="t")
    for k, (x, z) in enumerate(points):
        g.add_node(f"{k:03d}", position=np.array([x, y, z], float))
    g.add_edges_from((f"{a:03d}", f"{b:03d}") for a, b in edges)
    return g


@pytest.fixture(scope="module")
def pillar_room():
    """A 6 x 4 m room with a 1 x 1.6 m box in the middle (from floor to 1 m) and a small stool near a wall."""
    scene = box_room(6.0, 4.0, obstacles=[((2.5, 0.0, 1.2), (3.5, 1.0, 2.8)), ((0.2, 0.0, 0.2), (0.6, 0.5, 0.6))])
    return scene, NavMesh(scene, R2R_AGENT, 0.05)


@pytest.fixture(scope="module")
def house():
    """A small generated house, its navmesh, raw graph and constructed graph."""
    scene = generate_house(7, HouseConfig(min_rooms=3, max_rooms=3))
    nm = NavMesh(scene, R2R_AGENT, 0.05)
    raw = synthesize_raw_graph(scene, RawGraphConfig(), seed=0)
    graph, report = construct_habitat_graph(raw, nm)
    return scene, nm, raw, graph, report


def test_ring_candidates_are_264_on_the_papers_rings():
    offs = ring_offsets(RINGS)
    assert len(offs) == 264
    radii = np.round(np.linalg.norm(offs, axis=1), 6)
    counts = dict(zip(*np.unique(radii, return_counts=True)))
    assert counts == {0.1: 18, 0.15: 30, 0.2: 36, 0.25: 48, 0.3: 60, 0.35: 72}
    on_ring = offs[np.isclose(radii, 0.35)]  # evenly spaced: neighbours 5 degrees apart
    ang = np.sort(np.degrees(np.arctan2(on_ring[:, 1], on_ring[:, 0])) % 360)
    assert np.allclose(np.diff(ang), 5.0)


def test_merge_pairs_finds_close_pairs_on_the_same_floor_only():
    pos = np.array([[0, 0, 0], [0.3, 0, 0], [3, 0, 0], [3.2, 2.5, 0]], float)
    assert [(round(d, 6), i, j) for d, i, j in merge_pairs(pos, 0.5, 0.5)] == [(0.3, 0, 1)]


def test_two_nodes_03m_apart_are_merged_at_their_mean(pillar_room):
    _, nm = pillar_room
    raw = _graph([(1.0, 1.0), (1.3, 1.0), (1.15, 3.0)], [(0, 1), (1, 2), (0, 2)])
    g, rep = construct_habitat_graph(raw, nm)
    assert rep["merged"] == 1 and g.number_of_nodes() == 2
    assert set(g.nodes) == {"000", "002"}
    assert np.allclose(g.nodes["000"]["position"][[0, 2]], [1.15, 1.0], atol=1e-6)
    assert list(g.edges) == [("000", "002")]


def test_blocked_edge_gets_a_detour_and_invalid_node_is_moved(pillar_room):
    _, nm = pillar_room
    # node 1 stands inside the box; the edge 0-2 crosses the box (a low obstacle, like MP3D edges over furniture)
    raw = _graph([(1.5, 2.0), (3.0, 1.3), (4.5, 2.0)], [(0, 2), (0, 1), (1, 2)])
    assert not nm.is_navigable(raw.nodes["001"]["position"])
    g, rep = construct_habitat_graph(raw, nm)
    assert rep["invalid_nodes_before"] == 1 and rep["blocked_edges_before"] >= 1
    assert rep["nodes_added"] >= 1 and rep["invalid_nodes_after"] == 0 and rep["invalid_edges_after"] == 0
    assert check_graph(g, nm) == {"invalid_nodes": 0, "blocked_edges": 0, "short_edges": 0, "invalid_edges": 0, "components": 1}
    assert nx.has_path(g, "000", "002")


def test_no_candidate_node_is_snapped_then_adjusted(pillar_room):
    _, nm = pillar_room
    raw = _graph([(3.0, 2.0), (1.0, 2.0)], [(0, 1)])  # node 0 is 0.5 m deep inside the box
    g, rep = construct_habitat_graph(raw, nm)
    assert rep["snapped"] == 1 and nm.is_navigable(g.nodes["000"]["position"])
    assert check_graph(g, nm)["invalid_edges"] == 0


def test_construction_invariants_on_a_generated_house(house):
    _, nm, raw, graph, report = house
    problems = check_graph(graph, nm)
    assert problems["invalid_nodes"] == 0 and problems["blocked_edges"] == 0 and problems["short_edges"] == 0
    assert nx.is_connected(graph)
    for u, v in graph.edges:
        pu, pv = graph.nodes[u]["position"], graph.nodes[v]["position"]
        assert nm.unobstructed(pu, pv)
        assert np.hypot(*(pu - pv)[[0, 2]]) >= 0.5
        assert graph.edges[u, v]["weight"] == pytest.approx(np.linalg.norm(pu - pv))
    assert all(nm.is_navigable(graph.nodes[n]["position"]) for n in graph.nodes)
    assert report["invalid_nodes_before"] + report["invalid_edges_before"] > 0  # the raw graph has MP3D-like defects
    assert report["invalid_nodes_after"] == 0 and report["invalid_edges_after"] == 0 and report["components_after"] == 1


def test_raw_graph_has_door_and_centre_nodes_and_mp3d_like_attributes(house):
    scene, _, raw, _, _ = house
    kinds = nx.get_node_attributes(raw, "kind")
    assert "centre" in kinds.values() and "door" in kinds.values()
    assert nx.is_connected(raw)
    for n, a in raw.nodes(data=True):
        assert a["position"][1] == 0.0 and 1.4 <= a["camera_height"] <= 1.6
        assert np.allclose(a["camera_position"], a["position"] + [0, a["camera_height"], 0])
    pts = door_points(scene.metadata["doors"], 0.6)
    assert len(pts) == 2 * len(scene.metadata["doors"])
    door = scene.metadata["doors"][0]
    assert np.linalg.norm(pts[0] - pts[1]) == pytest.approx(1.2)
    assert np.allclose((pts[0] + pts[1]) / 2, [door["center"][0], door["center"][2]])


def test_poisson_fill_respects_spacing_and_region():
    from shapely.geometry import Polygon

    region = Polygon([(0, 0), (5, 0), (5, 4), (0, 4)])
    pts = poisson_fill(region, np.array([[2.5, 2.0]]), 1.5, 40, np.random.default_rng(0))
    allp = np.vstack([[2.5, 2.0], pts])
    d = np.linalg.norm(allp[:, None] - allp[None], axis=2) + np.eye(len(allp)) * 9
    assert len(pts) >= 3 and d.min() >= 1.5
    assert ((pts >= 0) & (pts <= [5, 4])).all()


def test_same_seed_gives_the_same_graphs(house):
    scene, nm, raw, graph, _ = house
    raw2 = synthesize_raw_graph(scene, RawGraphConfig(), seed=0)
    assert sorted(raw2.edges) == sorted(raw.edges)
    assert all(np.array_equal(raw2.nodes[n]["position"], raw.nodes[n]["position"]) for n in raw.nodes)
    g2, _ = construct_habitat_graph(raw2, nm)
    assert sorted(g2.edges) == sorted(graph.edges)
    assert all(np.array_equal(g2.nodes[n]["position"], graph.nodes[n]["position"]) for n in graph.nodes)
    raw3 = synthesize_raw_graph(scene, RawGraphConfig(), seed=1)
    assert not all(np.array_equal(raw3.nodes[n]["position"], raw.nodes[n]["position"]) for n in raw.nodes if n in raw3)


def test_fit_points_adds_a_node_only_when_none_within_08m_geodesic(pillar_room):
    _, nm = pillar_room
    base = _graph([(1.0, 1.0), (1.0, 3.0)], [(0, 1)])
    g0, _ = construct_habitat_graph(base, nm)
    geo = Geodesic(nm)
    near = np.array([1.5, 0.0, 1.3])  # ~0.58 m from node 000
    g1, rep1 = fit_points(g0, near[None], nm, geodesic=geo)
    assert rep1["matched"] == 1 and rep1["added"] == 0 and g1.number_of_nodes() == g0.number_of_nodes()
    far = np.array([5.0, 0.0, 2.0])  # behind the box: > 3 m from every node
    g2, rep2 = fit_points(g0, far[None], nm, geodesic=geo)
    assert rep2["added"] == 1
    fitted = [n for n, k in g2.nodes(data="kind") if k == "fit"]
    assert len(fitted) == 1 and np.allclose(g2.nodes[fitted[0]]["position"], far)
    assert nx.is_connected(g2) and check_graph(g2, nm)["invalid_edges"] == 0
    d = min(geo.distance(far, g1.nodes[n]["position"]) for n in g1.nodes)
    assert d > ConstructionConfig().fit_distance


def test_densify_keeps_corners_and_ends():
    path = np.array([[0, 0, 0], [2, 0, 0], [2, 0, 1.2]], float)
    pts = densify(path, 0.5)
    assert np.allclose(pts[0], path[0]) and np.allclose(pts[-1], path[-1])
    assert any(np.allclose(p, path[1]) for p in pts)
    assert np.linalg.norm(np.diff(pts, axis=0), axis=1).max() <= 0.5 + 1e-9


def test_benchmark_graphs_build_cache_and_report_table(tmp_path):
    from vlnrepro.config import profile_from_dict
    from vlnrepro.graphs.benchmark import benchmark_graphs, construction_report_table

    profile = profile_from_dict({"name": "tiny", "scenes": {"n_train": 1, "n_val_unseen": 0, "n_test": 0, "min_rooms": 2, "max_rooms": 2}})
    first = benchmark_graphs(profile, tmp_path, seed=0)
    assert list(first) == ["bench_train_000"]
    files = sorted(p.name for p in tmp_path.glob("graphs/*/*.json"))
    assert files == ["bench_train_000.json", "bench_train_000_connectivity.json", "bench_train_000_report.json"]
    again = benchmark_graphs(profile, tmp_path, seed=0)  # served from the cache
    for key in ("raw", "habitat"):
        a, b = first["bench_train_000"][key], again["bench_train_000"][key]
        assert sorted(a.edges) == sorted(b.edges)
        assert all(np.array_equal(a.nodes[n]["position"], b.nodes[n]["position"]) for n in a.nodes)
    table = construction_report_table(again)
    assert list(table.index) == ["bench_train_000", "overall"]
    assert table.loc["bench_train_000", "invalid_nodes_after"] == 0 and table.loc["bench_train_000", "invalid_edges_after"] == 0
    assert table.loc["overall", "habitat_nodes"] == again["bench_train_000"]["habitat"].number_of_nodes()


def test_scene_without_rooms_is_rejected():
    scene = box_room()
    scene.metadata = {"objects": []}
    with pytest.raises(ValueError, match="rooms"):
        synthesize_raw_graph(scene)
