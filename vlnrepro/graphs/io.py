"""Connectivity-graph IO: MP3D `<scan>_connectivity.json` and Habitat-MP3D `<scan>.json` <-> networkx.

Conventions (ARCHITECTURE.md): node attribute `position` is an np.ndarray (3,) float64 in Habitat
coordinates (x, y, z; y up, metres) at FLOOR level; edge attribute `weight` is the 3-D Euclidean distance
between the two node positions in metres.

MP3D format: a list of viewpoints {image_id, pose[16] row-major 4x4 (z up), included, visible[N],
unobstructed[N], height}. The pose translation (t_x, t_y, t_z) is the CAMERA centre; its Habitat position
is (t_x, t_z, -t_y) and the floor position subtracts `height` from Habitat y. An edge i-j exists when both
viewpoints are included and unobstructed[i][j] OR unobstructed[j][i] (the convention of R2R's
`load_nav_graphs`, which adds an undirected edge for every listed transition). All 90 real scans have a
symmetric `unobstructed` matrix, so OR and AND give the same graphs there. Non-included viewpoints are
dropped unless `keep_excluded=True` (then they are kept as isolated nodes with included=False).

Habitat-MP3D format (released with the paper): {nodes: {id: [x, y, z]}, edges: {edge_k: {nodes: [a, b],
start_coor, end_coor}}} with Habitat floor-level coordinates.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np

from vlnrepro.io_utils import DataError, atomic_write_json, read_json

MP3D_SUFFIX = "_connectivity.json"
PathLike = str | os.PathLike


# ---------------------------------------------------------------- small validators


def _vector(path: Path, field: str, value: Any, size: int) -> np.ndarray:
    """A finite float vector of the given size, or DataError naming the field."""
    if not isinstance(value, (list, tuple)) or len(value) != size:
        raise DataError(path, field, f"expected a list of {size} numbers, got {_describe(value)}")
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise DataError(path, field, "expected numbers")
    arr = np.asarray(value, dtype=np.float64)
    if not np.isfinite(arr).all():
        raise DataError(path, field, "contains non-finite values")
    return arr


def _describe(value: Any) -> str:
    """Short description of a bad value for an error message."""
    if isinstance(value, (list, tuple)):
        return f"a list of length {len(value)}"
    return f"{type(value).__name__} {str(value)[:40]!r}"


def _bool_list(path: Path, field: str, value: Any, size: int) -> list[bool]:
    """A list of `size` booleans, or DataError."""
    if not isinstance(value, list) or len(value) != size:
        raise DataError(path, field, f"expected a list of {size} booleans (one per viewpoint), got {_describe(value)}")
    if not all(isinstance(v, bool) for v in value):
        raise DataError(path, field, "expected booleans")
    return value


def _scan_of(path: Path) -> str:
    """Scan id from a file name (`<scan>_connectivity.json` or `<scan>.json`)."""
    name = path.name
    if name.endswith(MP3D_SUFFIX):
        return name[: -len(MP3D_SUFFIX)]
    return path.stem


def _add_edge(graph: nx.Graph, a: Any, b: Any) -> None:
    """Add edge a-b weighted by the Euclidean distance of the node positions."""
    pa, pb = graph.nodes[a]["position"], graph.nodes[b]["position"]
    graph.add_edge(a, b, weight=float(np.linalg.norm(pa - pb)))


# ---------------------------------------------------------------- MP3D connectivity


def mp3d_pose_to_habitat(pose: np.ndarray, height: float) -> tuple[np.ndarray, np.ndarray]:
    """(camera, floor) Habitat positions of a row-major 4x4 z-up MP3D pose and camera height."""
    t = np.asarray(pose, dtype=np.float64).reshape(4, 4)[:3, 3]
    camera = np.array([t[0], t[2], -t[1]])
    floor = camera - np.array([0.0, height, 0.0])
    return camera, floor


def _parse_mp3d_viewpoint(path: Path, k: int, item: Any, n: int) -> dict[str, Any]:
    """Validate one viewpoint record; errors name the node by image_id (or index)."""
    if not isinstance(item, dict):
        raise DataError(path, f"[{k}]", f"viewpoint record must be an object, got {_describe(item)}")
    image_id = item.get("image_id")
    if not isinstance(image_id, str) or not image_id:
        raise DataError(path, f"[{k}].image_id", "missing or not a non-empty string")
    node = f"node {image_id}"
    for key in ("pose", "included", "unobstructed", "height"):
        if key not in item:
            raise DataError(path, f"{node}.{key}", "missing")
    pose = _vector(path, f"{node}.pose", item["pose"], 16)
    if not isinstance(item["included"], bool):
        raise DataError(path, f"{node}.included", f"expected a boolean, got {_describe(item['included'])}")
    height = item["height"]
    if not isinstance(height, (int, float)) or isinstance(height, bool) or not math.isfinite(height):
        raise DataError(path, f"{node}.height", f"expected a finite number, got {_describe(height)}")
    unobstructed = _bool_list(path, f"{node}.unobstructed", item["unobstructed"], n)
    if "visible" in item:
        _bool_list(path, f"{node}.visible", item["visible"], n)
    camera, floor = mp3d_pose_to_habitat(pose, float(height))
    return {
        "image_id": image_id,
        "included": item["included"],
        "unobstructed": unobstructed,
        "camera": camera,
        "floor": floor,
        "height": float(height),
        "pose": pose,
    }


def read_mp3d_connectivity(path: PathLike, keep_excluded: bool = False) -> nx.Graph:
    """One scan's MP3D connectivity file as a networkx Graph (see module doc for conventions)."""
    path = Path(path)
    data = read_json(path)
    if not isinstance(data, list):
        raise DataError(path, "<document>", "expected a list of viewpoint records")
    views = [_parse_mp3d_viewpoint(path, k, item, len(data)) for k, item in enumerate(data)]
    ids = [v["image_id"] for v in views]
    if len(set(ids)) != len(ids):
        dup = next(i for i in ids if ids.count(i) > 1)
        raise DataError(path, f"node {dup}.image_id", "duplicate image_id")
    graph = nx.Graph(scan=_scan_of(path), source="mp3d")
    for v in views:
        if v["included"] or keep_excluded:
            graph.add_node(
                v["image_id"],
                position=v["floor"],
                camera_position=v["camera"],
                camera_height=v["height"],
                included=v["included"],
                pose=v["pose"],
            )
    for i, vi in enumerate(views):
        for j in range(i + 1, len(views)):
            vj = views[j]
            if vi["included"] and vj["included"] and (vi["unobstructed"][j] or vj["unobstructed"][i]):
                _add_edge(graph, vi["image_id"], vj["image_id"])
    return graph


def mp3d_connectivity_records(graph: nx.Graph, default_height: float = 1.5) -> list[dict[str, Any]]:
    """The MP3D connectivity records of a graph (inverse of read_mp3d_connectivity for included nodes).

    The pose rotation is the node's `pose` attribute when present, else identity; the camera centre is the
    floor position raised by `camera_height` (default `default_height`). `visible` is set equal to
    `unobstructed` (the graph holds no separate visibility).
    """
    nodes = list(graph.nodes)
    index = {n: k for k, n in enumerate(nodes)}
    records = []
    for n in nodes:
        attrs = graph.nodes[n]
        height = float(attrs.get("camera_height", default_height))
        floor = np.asarray(attrs["position"], dtype=np.float64)
        cam = floor + np.array([0.0, height, 0.0])
        pose = np.array(attrs["pose"], dtype=np.float64).reshape(4, 4) if "pose" in attrs else np.eye(4)
        pose[:3, 3] = [cam[0], -cam[2], cam[1]]
        row = [False] * len(nodes)
        for m in graph.neighbors(n):
            row[index[m]] = True
        records.append(
            {
                "image_id": str(n),
                "pose": pose.reshape(-1).tolist(),
                "included": bool(attrs.get("included", True)),
                "visible": list(row),
                "unobstructed": row,
                "height": height,
            }
        )
    return records


def save_mp3d_connectivity(graph: nx.Graph, path: PathLike, default_height: float = 1.5) -> Path:
    """Atomically write a graph in the MP3D connectivity format."""
    return atomic_write_json(path, mp3d_connectivity_records(graph, default_height), indent=None)


# ---------------------------------------------------------------- Habitat-MP3D graphs


def read_habitat_graph(path: PathLike) -> nx.Graph:
    """One scan's Habitat-MP3D graph JSON as a networkx Graph (node ids are the file's string keys)."""
    path = Path(path)
    data = read_json(path)
    if not isinstance(data, dict):
        raise DataError(path, "<document>", "expected an object with 'nodes' and 'edges'")
    for key in ("nodes", "edges"):
        if not isinstance(data.get(key), dict):
            raise DataError(path, key, "missing or not an object")
    graph = nx.Graph(scan=_scan_of(path), source="habitat")
    for node, pos in data["nodes"].items():
        graph.add_node(node, position=_vector(path, f"nodes.{node}", pos, 3))
    for name, edge in data["edges"].items():
        if not isinstance(edge, dict):
            raise DataError(path, f"edges.{name}", "expected an object")
        ends = edge.get("nodes")
        if not isinstance(ends, list) or len(ends) != 2:
            raise DataError(path, f"edges.{name}.nodes", f"expected two node ids, got {_describe(ends)}")
        for end in ends:
            if end not in data["nodes"]:
                raise DataError(path, f"edges.{name}.nodes", f"node {end!r} is not in 'nodes'")
        if ends[0] == ends[1]:
            raise DataError(path, f"edges.{name}.nodes", f"self-loop on node {ends[0]!r}")
        for key, end in (("start_coor", ends[0]), ("end_coor", ends[1])):
            if key in edge:
                coor = _vector(path, f"edges.{name}.{key}", edge[key], 3)
                if np.abs(coor - graph.nodes[end]["position"]).max() > 1e-4:
                    raise DataError(path, f"edges.{name}.{key}", f"does not match the position of node {end!r}")
        _add_edge(graph, ends[0], ends[1])
    return graph


def habitat_graph_document(graph: nx.Graph) -> dict[str, Any]:
    """The Habitat-MP3D JSON document of a graph (node ids written as strings)."""
    pos = {n: [float(v) for v in np.asarray(graph.nodes[n]["position"], dtype=np.float64)] for n in graph.nodes}
    edges = {}
    for k, (a, b) in enumerate(graph.edges):
        edges[f"edge_{k}"] = {"nodes": [str(a), str(b)], "start_coor": pos[a], "end_coor": pos[b]}
    return {"nodes": {str(n): p for n, p in pos.items()}, "edges": edges}


def save_habitat_graph(graph: nx.Graph, path: PathLike) -> Path:
    """Atomically write a graph in the Habitat-MP3D JSON format."""
    return atomic_write_json(path, habitat_graph_document(graph), indent=None)


# ---------------------------------------------------------------- public loaders (file or folder)


def _load_folder(folder: Path, suffix: str, reader: Any) -> dict[str, nx.Graph]:
    """All scans in a folder whose file names end with suffix, keyed by scan id (sorted)."""
    files = sorted(p for p in folder.iterdir() if p.name.endswith(suffix) and not p.name.startswith("."))
    if not files:
        raise DataError(folder, "<folder>", f"no '*{suffix}' graph files")
    return {_scan_of(p): reader(p) for p in files}


def load_mp3d_connectivity(path: PathLike, keep_excluded: bool = False) -> nx.Graph | dict[str, nx.Graph]:
    """MP3D connectivity graph of one `<scan>_connectivity.json`, or {scan: Graph} for a folder."""
    path = Path(path)
    if path.is_dir():
        return _load_folder(path, MP3D_SUFFIX, lambda p: read_mp3d_connectivity(p, keep_excluded))
    return read_mp3d_connectivity(path, keep_excluded)


def load_habitat_graph(path: PathLike) -> nx.Graph | dict[str, nx.Graph]:
    """Habitat-MP3D graph of one `<scan>.json`, or {scan: Graph} for a folder."""
    path = Path(path)
    if path.is_dir():
        return _load_folder(path, ".json", read_habitat_graph)
    return read_habitat_graph(path)
