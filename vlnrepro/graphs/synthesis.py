"""Raw "MP3D-like" connectivity graphs for procedural houses: capture points and camera-height visibility edges.

A raw graph imitates how the MP3D graphs were made (a tripod camera placed by a person, edges between
panoramas that see each other), including their defects that the Habitat-graph construction then repairs:

- capture points: the centre of every room, both sides of every door (`door_offset` from the opening), and
  Poisson-disc points (`spacing` apart) filling each room; placed WITHOUT regard to furniture (only inside
  furniture taller than the camera is impossible for a tripod), so some nodes sit against or inside beds,
  tables, sofas ...;
- edges: pairs of nodes within `max_range` whose cameras (floor + `camera_height`) see each other, ray cast
  with Embree against the scene mesh. Furniture below the camera never blocks the line of sight, so some
  edges pass over low obstacles, as in MP3D;
- redundant edges are pruned so that the degree resembles MP3D's (~4): edge a-b is dropped when a visible node
  c lies "between" them (both a-c and c-b are visible edges shorter than a-b, and
  |a-c| + |c-b| <= `prune_ratio` * |a-b|);
- the largest connected component is kept (MP3D graphs are connected).

Node attributes as the MP3D loader (`vlnrepro.graphs.io`): `position` (Habitat xyz at FLOOR level),
`camera_position`, `camera_height`, `included`=True, plus `room_id`, `kind` ("centre" | "door" | "fill").
Node ids are zero-padded strings "000", "001", ... ; edge attribute `weight` = 3-D distance in metres.
Save a raw graph with `vlnrepro.graphs.save_mp3d_connectivity` (the MP3D connectivity format).
"""

from __future__ import annotations

import zlib
from dataclasses import asdict, dataclass
from typing import Any

import networkx as nx
import numpy as np
from shapely.geometry import Point, Polygon

from vlnrepro.scenes.scene import Scene


@dataclass(frozen=True)
class RawGraphConfig:
    """Capture-point placement and visibility parameters (calibrated against the real MP3D graph statistics)."""

    spacing: float = 1.75  # Poisson-disc minimum distance between capture points (metres)
    wall_margin: float = 0.3  # capture points stay this far inside the room polygon
    door_offset: float = 0.6  # door capture points this far on each side of the opening
    fill_attempts: int = 40  # Poisson-disc dart throws per square metre of room
    camera_height: float = 1.5  # tripod camera height above the floor
    camera_height_jitter: float = 0.05  # uniform +- jitter of the camera height per node
    max_range: float = 5.0  # longest edge considered (metres, horizontal)
    prune_ratio: float = 1.03  # detour ratio below which an edge with a node "between" its ends is redundant
    tall_object: float = 0.1  # no tripod inside objects whose top is above camera_height - tall_object
    keep_largest_component: bool = True

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of the fields."""
        return asdict(self)


def scene_seed(seed: int, scene_id: str) -> int:
    """A deterministic per-scene seed from a global seed and a scene id."""
    return int(np.random.SeedSequence([int(seed), zlib.crc32(scene_id.encode())]).generate_state(1)[0])


# ---------------------------------------------------------------- capture points


def _room_polygons(scene: Scene) -> list[tuple[int, Polygon, float]]:
    """(room id, shapely polygon in x-z, floor height) of every room in the scene metadata."""
    rooms = scene.metadata.get("rooms")
    if not rooms:
        raise ValueError(f"scene {scene.scene_id}: metadata has no 'rooms' (needed to place capture points)")
    return [(int(r["id"]), Polygon(r["polygon"]), float(r.get("floor_y", 0.0))) for r in rooms]


def _tall_footprints(scene: Scene, min_top: float) -> list[Polygon]:
    """Floor-plan rectangles of blocking objects whose top is above `min_top` (relative to y = 0)."""
    out = []
    for obj in scene.metadata.get("objects", []):
        lo, hi = obj["bbox_min"], obj["bbox_max"]
        if obj.get("blocks", True) and hi[1] > min_top:
            out.append(Polygon([(lo[0], lo[2]), (hi[0], lo[2]), (hi[0], hi[2]), (lo[0], hi[2])]))
    return out


def door_points(doors: list[dict[str, Any]], offset: float) -> list[np.ndarray]:
    """x-z points `offset` in front of and behind each door opening (2 per door)."""
    pts = []
    for door in doors:
        cx, cz = float(door["center"][0]), float(door["center"][2])
        nx_, nz_ = (0.0, 1.0) if door["axis"] == "x" else (1.0, 0.0)  # normal of the wall the door is in
        pts += [np.array([cx + s * offset * nx_, cz + s * offset * nz_]) for s in (-1.0, 1.0)]
    return pts


def poisson_fill(region: Polygon, existing: np.ndarray, spacing: float, attempts: int, rng: np.random.Generator) -> np.ndarray:
    """Dart-throwing Poisson-disc points inside `region`, at least `spacing` from each other and from `existing`."""
    if region.is_empty or region.area <= 0:
        return np.zeros((0, 2))
    x0, z0, x1, z1 = region.bounds
    pts = [p for p in np.asarray(existing, float).reshape(-1, 2)]
    new: list[np.ndarray] = []
    for _ in range(max(1, int(attempts * region.area))):
        c = np.array([rng.uniform(x0, x1), rng.uniform(z0, z1)])
        if pts and np.min(np.linalg.norm(np.asarray(pts) - c, axis=1)) < spacing:
            continue
        if region.contains(Point(c)):
            pts.append(c)
            new.append(c)
    return np.array(new).reshape(-1, 2)


def capture_points(scene: Scene, cfg: RawGraphConfig, rng: np.random.Generator) -> list[dict[str, Any]]:
    """Capture points [{xz, floor_y, room_id, kind}] of a house: room centres, door sides, Poisson fill."""
    rooms = _room_polygons(scene)
    tall = _tall_footprints(scene, cfg.camera_height - cfg.tall_object)

    def room_of(xz: np.ndarray) -> tuple[int, float] | None:
        p = Point(xz)
        for rid, poly, fy in rooms:
            if poly.contains(p):
                return rid, fy
        return None

    def free(xz: np.ndarray) -> bool:
        p = Point(xz)
        return not any(t.contains(p) for t in tall)

    out: list[dict[str, Any]] = []
    for xz in door_points(scene.metadata.get("doors", []), cfg.door_offset):
        hit = room_of(xz)
        if hit is not None and free(xz):
            out.append({"xz": xz, "floor_y": hit[1], "room_id": hit[0], "kind": "door"})
    for rid, poly, fy in rooms:
        inner = poly.buffer(-cfg.wall_margin)
        c = np.array(poly.centroid.coords[0])
        existing = np.array([p["xz"] for p in out]).reshape(-1, 2)
        if free(c) and (len(existing) == 0 or np.min(np.linalg.norm(existing - c, axis=1)) >= cfg.spacing / 2):
            out.append({"xz": c, "floor_y": fy, "room_id": rid, "kind": "centre"})
        existing = np.array([p["xz"] for p in out]).reshape(-1, 2)
        for xz in poisson_fill(inner, existing, cfg.spacing, cfg.fill_attempts, rng):
            if free(xz):
                out.append({"xz": xz, "floor_y": fy, "room_id": rid, "kind": "fill"})
    return out


# ---------------------------------------------------------------- visibility


def segments_clear(mesh_triangles: np.ndarray, a: np.ndarray, b: np.ndarray, eps: float = 1e-3) -> np.ndarray:
    """(N,) bool: the 3-D segments a[k] -> b[k] hit no triangle (Embree ray casts in both directions)."""
    from embreex import rtcore_scene as rtcs
    from embreex.mesh_construction import TriangleMesh

    a, b = np.asarray(a, np.float64).reshape(-1, 3), np.asarray(b, np.float64).reshape(-1, 3)
    if len(a) == 0:
        return np.zeros(0, bool)
    scene = rtcs.EmbreeScene()
    TriangleMesh(scene, np.ascontiguousarray(mesh_triangles, dtype=np.float32))
    d = b - a
    length = np.linalg.norm(d, axis=1)
    unit = d / np.maximum(length, 1e-12)[:, None]
    clear = np.ones(len(a), bool)
    for org, direction in ((a, unit), (b, -unit)):
        res = scene.run(org.astype(np.float32), direction.astype(np.float32), output=1)
        clear &= ~((res["primID"] >= 0) & (res["tfar"] < length - eps))
    return clear


def _prune_redundant(dist: np.ndarray, visible: np.ndarray, ratio: float) -> np.ndarray:
    """Visible-edge matrix without edges that have a visible node roughly between their ends."""
    n = len(dist)
    keep = visible.copy()
    for i in range(n):
        for j in range(i + 1, n):
            if not visible[i, j]:
                continue
            via = visible[i] & visible[j] & (dist[i] < dist[i, j]) & (dist[j] < dist[i, j])
            if np.any(via & (dist[i] + dist[j] <= ratio * dist[i, j])):
                keep[i, j] = keep[j, i] = False
    return keep


# ---------------------------------------------------------------- the raw graph


def synthesize_raw_graph(scene: Scene, cfg: RawGraphConfig = RawGraphConfig(), seed: int = 0) -> nx.Graph:
    """The raw MP3D-like graph of a house (deterministic for a scene, config and seed; see module doc)."""
    rng = np.random.default_rng(scene_seed(seed, scene.scene_id))
    pts = capture_points(scene, cfg, rng)
    if not pts:
        raise ValueError(f"scene {scene.scene_id}: no capture point could be placed")
    heights = cfg.camera_height + rng.uniform(-cfg.camera_height_jitter, cfg.camera_height_jitter, len(pts))
    floor = np.array([[p["xz"][0], p["floor_y"], p["xz"][1]] for p in pts])
    camera = floor + np.stack([np.zeros(len(pts)), heights, np.zeros(len(pts))], axis=1)
    dist = np.linalg.norm(floor[:, None, [0, 2]] - floor[None, :, [0, 2]], axis=2)
    ii, jj = np.nonzero(np.triu(dist <= cfg.max_range, k=1))
    clear = segments_clear(np.asarray(scene.mesh.triangles), camera[ii], camera[jj])
    visible = np.zeros_like(dist, bool)
    visible[ii[clear], jj[clear]] = visible[jj[clear], ii[clear]] = True
    keep = _prune_redundant(dist, visible, cfg.prune_ratio)
    graph = nx.Graph(scan=scene.scene_id, source="raw", config=cfg.to_dict(), seed=int(seed))
    for k, p in enumerate(pts):
        graph.add_node(f"{k:03d}", position=floor[k], camera_position=camera[k], camera_height=float(heights[k]),
                       included=True, room_id=p["room_id"], kind=p["kind"])
    for i, j in zip(*np.nonzero(np.triu(keep, k=1))):
        graph.add_edge(f"{i:03d}", f"{j:03d}", weight=float(np.linalg.norm(floor[i] - floor[j])))
    graph.graph["n_capture_points"] = len(pts)
    if cfg.keep_largest_component and graph.number_of_nodes():
        largest = max(nx.connected_components(graph), key=lambda c: (len(c), min(c)))
        graph.remove_nodes_from([n for n in list(graph.nodes) if n not in largest])
    graph.graph["n_dropped_nodes"] = len(pts) - graph.number_of_nodes()
    return graph
