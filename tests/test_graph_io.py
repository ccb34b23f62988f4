"""Graph IO (MP3D connectivity, Habitat-MP3D JSON) and graph statistics."""

from __future__ import annotations

import json
from pathlib import Path

import networkx as nx
import numpy as np
import pytest

from vlnrepro.graphs import (
    graph_stats,
    load_habitat_graph,
    load_mp3d_connectivity,
    save_habitat_graph,
    save_mp3d_connectivity,
    stats_table,
)
from vlnrepro.io_utils import DataError

DATA = Path("../shared/data")
needs_data = pytest.mark.skipif(not DATA.exists(), reason="real data (../shared/data) absent")


def _pose(x: float, y: float, z: float) -> list[float]:
    """Row-major 4x4 identity rotation with translation (x, y, z) in MP3D z-up coordinates."""
    return [1, 0, 0, x, 0, 1, 0, y, 0, 0, 1, z, 0, 0, 0, 1]


def _viewpoint(name: str, xyz: tuple[float, float, float], unobstructed: list[bool], height: float = 1.5, included: bool = True) -> dict:
    """One MP3D viewpoint record."""
    return {
        "image_id": name,
        "pose": _pose(*xyz),
        "included": included,
        "visible": list(unobstructed),
        "unobstructed": unobstructed,
        "height": height,
    }


def _write(path: Path, obj: object) -> Path:
    """Write JSON to path."""
    path.write_text(json.dumps(obj))
    return path


@pytest.fixture
def mp3d_file(tmp_path: Path) -> Path:
    """Three viewpoints a-b-c in a line plus an excluded viewpoint d (unobstructed from c)."""
    views = [
        _viewpoint("a", (1.0, 2.0, 1.6), [False, True, False, False], height=1.6),
        _viewpoint("b", (4.0, 2.0, 1.5), [True, False, True, False]),
        _viewpoint("c", (4.0, 6.0, 1.5), [False, True, False, True]),
        _viewpoint("d", (9.0, 9.0, 1.5), [False, False, True, False], included=False),
    ]
    return _write(tmp_path / "scanA_connectivity.json", views)


def test_mp3d_position_convention(mp3d_file: Path) -> None:
    g = load_mp3d_connectivity(mp3d_file)
    # Habitat (x, z, -y) of the camera; floor = camera - height in Habitat y.
    np.testing.assert_allclose(g.nodes["a"]["camera_position"], [1.0, 1.6, -2.0])
    np.testing.assert_allclose(g.nodes["a"]["position"], [1.0, 0.0, -2.0])
    np.testing.assert_allclose(g.nodes["c"]["position"], [4.0, 0.0, -6.0])
    assert g.graph["scan"] == "scanA"


def test_mp3d_edges_need_both_included(mp3d_file: Path) -> None:
    g = load_mp3d_connectivity(mp3d_file)
    assert set(g.nodes) == {"a", "b", "c"}
    assert {frozenset(e) for e in g.edges} == {frozenset("ab"), frozenset("bc")}
    assert g["a"]["b"]["weight"] == pytest.approx(3.0)
    assert g["b"]["c"]["weight"] == pytest.approx(4.0)
    kept = load_mp3d_connectivity(mp3d_file, keep_excluded=True)
    assert "d" in kept and kept.degree("d") == 0 and kept.nodes["d"]["included"] is False


def test_mp3d_one_sided_unobstructed_gives_edge(tmp_path: Path) -> None:
    views = [_viewpoint("a", (0, 0, 1.5), [False, True]), _viewpoint("b", (1, 0, 1.5), [False, False])]
    g = load_mp3d_connectivity(_write(tmp_path / "s_connectivity.json", views))
    assert g.has_edge("a", "b")


def test_habitat_position_convention_and_edges(tmp_path: Path) -> None:
    doc = {
        "nodes": {"n0": [0.0, 0.1, 0.0], "n1": [3.0, 0.1, 4.0], "n2": [9.0, 9.0, 9.0]},
        "edges": {"edge_0": {"nodes": ["n0", "n1"], "start_coor": [0.0, 0.1, 0.0], "end_coor": [3.0, 0.1, 4.0]}},
    }
    g = load_habitat_graph(_write(tmp_path / "scanB.json", doc))
    np.testing.assert_allclose(g.nodes["n1"]["position"], [3.0, 0.1, 4.0])
    assert g["n0"]["n1"]["weight"] == pytest.approx(5.0)
    assert g.number_of_nodes() == 3 and g.number_of_edges() == 1


def test_habitat_round_trip(tmp_path: Path) -> None:
    g = nx.Graph()
    for k, p in enumerate([[0, 0, 0], [1, 0, 0], [1, 0.5, 2]]):
        g.add_node(f"v{k}", position=np.array(p, float))
    g.add_edge("v0", "v1", weight=1.0)
    g.add_edge("v1", "v2", weight=float(np.hypot(0.5, 2)))
    out = save_habitat_graph(g, tmp_path / "sub" / "scanC.json")
    back = load_habitat_graph(out)
    assert set(back.nodes) == set(g.nodes)
    assert {frozenset(e) for e in back.edges} == {frozenset(e) for e in g.edges}
    for n in g.nodes:
        np.testing.assert_allclose(back.nodes[n]["position"], g.nodes[n]["position"])
    assert not list((tmp_path / "sub").glob(".*.tmp"))


def test_mp3d_round_trip(mp3d_file: Path, tmp_path: Path) -> None:
    g = load_mp3d_connectivity(mp3d_file)
    back = load_mp3d_connectivity(save_mp3d_connectivity(g, tmp_path / "x_connectivity.json"))
    assert {frozenset(e) for e in back.edges} == {frozenset(e) for e in g.edges}
    for n in g.nodes:
        np.testing.assert_allclose(back.nodes[n]["position"], g.nodes[n]["position"], atol=1e-12)
        np.testing.assert_allclose(back.nodes[n]["camera_position"], g.nodes[n]["camera_position"], atol=1e-12)


def test_folder_loading(mp3d_file: Path, tmp_path: Path) -> None:
    graphs = load_mp3d_connectivity(tmp_path)
    assert list(graphs) == ["scanA"]
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(DataError, match="no"):
        load_habitat_graph(empty)


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda v: v[1].update(pose=[1, 2, 3]), "node b.pose"),
        (lambda v: v[2].update(unobstructed=[True]), "node c.unobstructed"),
        (lambda v: v[0].pop("height"), "node a.height"),
        (lambda v: v[0].update(height="tall"), "node a.height"),
        (lambda v: v[1].update(included="yes"), "node b.included"),
        (lambda v: v[2].update(image_id="b"), "node b.image_id"),
        (lambda v: v[0].update(visible=[1, 0, 0, 0]), "node a.visible"),
    ],
)
def test_mp3d_malformed_names_file_node_field(mp3d_file: Path, mutate, field: str) -> None:
    views = json.loads(mp3d_file.read_text())
    mutate(views)
    _write(mp3d_file, views)
    with pytest.raises(DataError) as err:
        load_mp3d_connectivity(mp3d_file)
    assert err.value.field == field
    assert "scanA_connectivity.json" in str(err.value)


@pytest.mark.parametrize(
    "doc, field",
    [
        ({"nodes": {"a": [0, 0]}, "edges": {}}, "nodes.a"),
        ({"nodes": {"a": [0, 0, "x"]}, "edges": {}}, "nodes.a"),
        ({"nodes": {"a": [0, 0, 0]}, "edges": {"edge_0": {"nodes": ["a", "zz"]}}}, "edges.edge_0.nodes"),
        (
            {"nodes": {"a": [0, 0, 0], "b": [1, 0, 0]}, "edges": {"edge_0": {"nodes": ["a", "b"], "end_coor": [5, 0, 0]}}},
            "edges.edge_0.end_coor",
        ),
        ({"nodes": {"a": [0, 0, 0]}}, "edges"),
    ],
)
def test_habitat_malformed_names_file_node_field(tmp_path: Path, doc: dict, field: str) -> None:
    path = _write(tmp_path / "scanZ.json", doc)
    with pytest.raises(DataError) as err:
        load_habitat_graph(path)
    assert err.value.field == field and "scanZ.json" in err.value.path


def test_not_json_names_file(tmp_path: Path) -> None:
    path = tmp_path / "bad_connectivity.json"
    path.write_text("[{")
    with pytest.raises(DataError, match="bad_connectivity.json"):
        load_mp3d_connectivity(path)


def _square_with_tail() -> dict[str, nx.Graph]:
    """Hand-made graph: unit square a-b-c-d-a plus tail c-e of length 2 (horizontal) and an isolated node."""
    g = nx.Graph()
    pts = {"a": [0, 0, 0], "b": [1, 0, 0], "c": [1, 0, 1], "d": [0, 0, 1], "e": [1, 0, 3], "iso": [5, 0, 5]}
    for n, p in pts.items():
        g.add_node(n, position=np.array(p, float))
    for u, v in ["ab", "bc", "cd", "da", "ce"]:
        g.add_edge(u, v, weight=float(np.linalg.norm(g.nodes[u]["position"] - g.nodes[v]["position"])))
    h = nx.Graph()
    h.add_node(0, position=np.array([0.0, 0.0, 0.0]))
    h.add_node(1, position=np.array([3.0, 4.0, 0.0]))  # 3 m horizontal, 5 m in 3-D
    h.add_edge(0, 1, weight=5.0)
    return {"sq": g, "stairs": h}


def test_graph_stats_hand_computed() -> None:
    s = graph_stats(_square_with_tail()["sq"])
    assert s["n_nodes"] == 6 and s["n_connected_nodes"] == 5 and s["n_isolated_nodes"] == 1
    assert s["n_edges"] == 5
    assert s["mean_degree"] == pytest.approx(2 * 5 / 5)
    assert s["mean_degree_all_nodes"] == pytest.approx(2 * 5 / 6)
    assert s["mean_edge_length_m"] == pytest.approx((4 * 1 + 2) / 5)
    assert s["max_edge_length_m"] == pytest.approx(2.0)
    assert s["n_components"] == 1


def test_stats_table_overall_pools_scans() -> None:
    df = stats_table(_square_with_tail())
    assert list(df.index) == ["sq", "stairs", "overall"]
    ov = df.loc["overall"]
    assert ov["n_connected_nodes"] == 7 and ov["n_edges"] == 6
    assert ov["mean_degree"] == pytest.approx(12 / 7)
    assert ov["mean_edge_length_m"] == pytest.approx((6 + 3) / 6)  # horizontal: stairs edge counts 3 m
    assert ov["mean_edge_length_3d_m"] == pytest.approx((6 + 5) / 6)


@needs_data
def test_real_graphs_all_scans_and_paper_statistics() -> None:
    mp3d = load_mp3d_connectivity(DATA / "mp3d_connectivity")
    hab = load_habitat_graph(DATA / "habitat_mp3d_connectivity_graphs")
    assert len(mp3d) == 90 and len(hab) == 90 and set(mp3d) == set(hab)
    m, h = stats_table(mp3d).loc["overall"], stats_table(hab).loc["overall"]
    # Paper Sec. 4.2: 10,559 / 13,358 nodes, degree 4.07 / 3.31, edge 2.26 / 1.87 m.
    assert m["n_connected_nodes"] == 10559 and h["n_connected_nodes"] == 13358
    assert round(m["mean_degree"], 2) == 4.07 and round(h["mean_degree"], 2) == 3.31
    assert round(m["mean_edge_length_m"], 2) == 2.26 and round(h["mean_edge_length_m"], 2) == 1.87
    # The (x, z, -y) camera -> floor convention puts MP3D nodes where the paper's Habitat graphs put them.
    offsets = np.array(
        [hab[s].nodes[n]["position"] - mp3d[s].nodes[n]["position"] for s in mp3d for n in mp3d[s] if n in hab[s]]
    )
    assert len(offsets) > 8000
    assert np.median(np.linalg.norm(offsets[:, [0, 2]], axis=1)) < 0.3
    assert np.median(np.abs(offsets[:, 1])) < 0.2
