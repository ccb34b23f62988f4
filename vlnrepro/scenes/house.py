"""Deterministic procedural houses: a hallway with rooms of named types, doors, furniture and clutter.

Geometry (Habitat coordinates: y up, metres, single storey, floor at y = 0): every room has a floor slab
(top at y = 0) and a ceiling slab (bottom at y = ceiling_y), both with the room type's material. Walls are
`wall_thickness` thick and centred on the rooms' shared edges; each half of a wall carries the material of the
room it faces, so an interior wall shows its room's colour/pattern on each side. Doors are openings
`door_height` high (wall above them) and 0.8-1.2 m wide, lined by a 2 mm door-frame trim (jambs and head,
protruding 1 cm from the wall faces) with a 5 mm threshold strip on the floor. Furniture never stands in the `door_clearance` zone in
front of a door, and every room keeps one walkable region joining all its doors for an agent of radius
`agent_radius` (see vlnrepro.scenes.placement), so every room is reachable from every other.

Scene.metadata schema (JSON-serialisable):

    {"generator_version": str, "seed": int, "config": {HouseConfig fields},
     "rooms":   [{"id": int, "type": str,            # "hallway", "bedroom", "kitchen", ...
                  "polygon": [[x, z], ...],          # interior, counter-clockwise in (x, z) (positive shoelace area)
                  "floor_y": 0.0, "ceiling_y": float}],
     "doors":   [{"id": int, "rooms": [room_a, room_b],
                  "center": [x, 0.0, z],             # on the floor, in the middle of the opening (wall centre line)
                  "width": float, "height": float,
                  "axis": "x" | "z"}],               # direction of the wall the door is in
     "objects": [{"id": int, "category": str,        # "bed", "sofa", "plant", ... (vlnrepro.scenes.furniture)
                  "color_name": str, "color": [r, g, b],   # the object's main colour, RGB in [0, 1]
                  "room_id": int, "on_object": int | None,  # id of the object it stands on (tv on a cabinet)
                  "blocks": bool,                           # False for flat things the agent walks over (rugs)
                  "bbox_min": [x, y, z], "bbox_max": [x, y, z]}]}
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
import trimesh

from vlnrepro.config import ScenesConfig
from vlnrepro.scenes.furnish import furnish
from vlnrepro.scenes.geometry import MeshBuilder, box, rotation_y
from vlnrepro.scenes.layout import DoorSpec, Layout, RoomRect, generate_layout
from vlnrepro.scenes.palette import CEILING, DOOR_FRAME, EXTERIOR_WALL, NAMED_COLORS, color_material, room_surfaces
from vlnrepro.scenes.placement import Placed, RoomPlanner, Rules
from vlnrepro.scenes.scene import Scene

GENERATOR_VERSION = "house-1"


@dataclass(frozen=True)
class HouseConfig:
    """Size and content of generated houses.

    min_rooms / max_rooms count every room including the hallway. detail is the tessellation level of curved
    parts (cylinder sections = 12 * detail, icosphere subdivisions = detail + 1): detail=1 gives ~5-15k faces;
    detail=4 plus subdivide=1 gives ~200k faces for render benchmarks. subdivide splits every triangle of
    the whole house into 4, `subdivide` times (same shape, more faces).
    """

    min_rooms: int = 4
    max_rooms: int = 8
    furniture_density: float = 1.0
    clutter: float = 1.0
    detail: int = 1
    subdivide: int = 0
    ceiling_range: tuple[float, float] = (2.5, 3.0)
    wall_thickness: float = 0.1
    door_height: float = 2.05
    door_width_range: tuple[float, float] = (0.8, 1.2)
    hall_width_range: tuple[float, float] = (1.1, 1.6)
    door_clearance: float = 1.0
    agent_radius: float = 0.18
    narrow_gap: tuple[float, float] = (0.5, 0.9)

    def __post_init__(self) -> None:
        if not 2 <= self.min_rooms <= self.max_rooms:
            raise ValueError(f"HouseConfig: need 2 <= min_rooms <= max_rooms, got {self.min_rooms}, {self.max_rooms}")
        if self.detail < 1 or self.subdivide < 0:
            raise ValueError(f"HouseConfig: detail must be >= 1 and subdivide >= 0, got {self.detail}, {self.subdivide}")

    @classmethod
    def from_profile(cls, scenes_cfg: ScenesConfig, **overrides: Any) -> "HouseConfig":
        """House settings of a profile's scenes section (plus explicit overrides)."""
        base = dict(min_rooms=scenes_cfg.min_rooms, max_rooms=scenes_cfg.max_rooms,
                    furniture_density=scenes_cfg.furniture_density, clutter=scenes_cfg.clutter,
                    detail=scenes_cfg.detail)
        return cls(**{**base, **overrides})

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict (tuples become lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}


def _interior(room: RoomRect, t: float) -> tuple[float, float, float, float]:
    """Interior rectangle (x0, z0, x1, z1): the centreline rectangle shrunk by half a wall."""
    return room.x0 + t / 2, room.z0 + t / 2, room.x1 - t / 2, room.z1 - t / 2


def _edges(room: RoomRect) -> list[tuple[int, str, float, float, float]]:
    """(side, axis, line, lo, hi) of the 4 edges; side as in placement.SIDE_NORMALS (0: z0, 1: x0, 2: z1, 3: x1)."""
    return [(0, "x", room.z0, room.x0, room.x1), (1, "z", room.x0, room.z0, room.z1),
            (2, "x", room.z1, room.x0, room.x1), (3, "z", room.x1, room.z0, room.z1)]


def _subtract(lo: float, hi: float, holes: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Interval [lo, hi] minus a list of intervals."""
    out, cur = [], lo
    for a, b in sorted(holes):
        if a > cur:
            out.append((cur, min(a, hi)))
        cur = max(cur, b)
    if cur < hi:
        out.append((cur, hi))
    return [(a, b) for a, b in out if b - a > 1e-6]


def _slab(axis: str, line: float, a: float, b: float, d0: float, d1: float, y0: float, y1: float) -> tuple[np.ndarray, np.ndarray]:
    """Box spanning [a, b] along the wall, [line + d0, line + d1] across it, [y0, y1] in height."""
    if axis == "x":
        return box((a, y0, line + min(d0, d1)), (b, y1, line + max(d0, d1)))
    return box((line + min(d0, d1), y0, a), (line + max(d0, d1), y1, b))


def _build_shell(mb: MeshBuilder, layout: Layout, cfg: HouseConfig, height: float, surfaces: dict[int, tuple[int, int]]) -> None:
    """Floors, ceilings, interior half-walls with door openings and exterior walls."""
    t = cfg.wall_thickness
    ceiling, exterior = mb.material(CEILING), mb.material(EXTERIOR_WALL)
    for room in layout.rooms:
        floor_m, wall_m = surfaces[room.id]
        mb.add(*box((room.x0, -0.05, room.z0), (room.x1, 0.0, room.z1)), floor_m)
        mb.add(*box((room.x0, height, room.z0), (room.x1, height + 0.05, room.z1)), ceiling)
        for side, axis, line, lo, hi in _edges(room):
            inward = 1.0 if side in (0, 1) else -1.0
            doors = [d for d in layout.doors if room.id in d.rooms and d.axis == axis and abs(d.line - line) < 1e-9]
            holes = [(d.center - d.width / 2, d.center + d.width / 2) for d in doors]
            for a, b in _subtract(lo, hi, holes):
                mb.add(*_slab(axis, line, a, b, 0.0, inward * t / 2, 0.0, height), wall_m)
            for a, b in holes:
                mb.add(*_slab(axis, line, a, b, 0.0, inward * t / 2, cfg.door_height, height), wall_m)
            covered = []
            for other in layout.rooms:
                for s2, ax2, line2, lo2, hi2 in _edges(other):
                    if other.id != room.id and ax2 == axis and abs(line2 - line) < 1e-9 and (s2 - side) % 4 == 2:
                        covered.append((lo2, hi2))
            for a, b in _subtract(lo, hi, covered):
                ext = t / 2 - 1e-3  # close the outer corners, staying 1 mm behind any neighbour's interior face
                mb.add(*_slab(axis, line, a - ext, b + ext, 0.0, -inward * t / 2, -0.05, height + 0.05), exterior)
    frame = mb.material(DOOR_FRAME)
    for d in layout.doors:
        _door_frame(mb, d, cfg, frame)


def _door_frame(mb: MeshBuilder, d: DoorSpec, cfg: HouseConfig, material: int) -> None:
    """Jambs and head trim around a door opening (lining it by 2 mm) and a 5 mm threshold over the floor seam."""
    t, h, lo, hi = cfg.wall_thickness, cfg.door_height, d.center - d.width / 2, d.center + d.width / 2
    w, out, inset = 0.05, t / 2 + 0.01, 0.002
    mb.add(*_slab(d.axis, d.line, lo - w, lo + inset, -out, out, 0.0, h + w), material)
    mb.add(*_slab(d.axis, d.line, hi - inset, hi + w, -out, out, 0.0, h + w), material)
    mb.add(*_slab(d.axis, d.line, lo - w, hi + w, -out, out, h - inset, h + w), material)
    mb.add(*_slab(d.axis, d.line, lo + inset, hi - inset, -t / 2, t / 2, 0.0, 0.005), material)


def _door_sides(room: RoomRect, doors: tuple[DoorSpec, ...]) -> list[tuple[int, float, float]]:
    """(side, centre, width) of each door of a room, for the planner."""
    out = []
    for side, axis, line, _, _ in _edges(room):
        out += [(side, d.center, d.width) for d in doors if room.id in d.rooms and d.axis == axis and abs(d.line - line) < 1e-9]
    return out


def _object_record(obj_id: int, obj: Placed, room_id: int, support_id: int | None) -> dict[str, Any]:
    """Metadata entry of one placed object."""
    return {"id": obj_id, "category": obj.category, "color_name": obj.color_name,
            "color": [round(c, 4) for c in NAMED_COLORS[obj.color_name]], "room_id": room_id,
            "on_object": support_id, "blocks": obj.blocks,
            "bbox_min": [round(float(v), 4) for v in obj.lo], "bbox_max": [round(float(v), 4) for v in obj.hi]}


def _subdivide(scene: Scene, times: int) -> Scene:
    """Split each triangle into 4 (midpoints), `times` times; materials follow their faces."""
    v, f, fm = np.asarray(scene.mesh.vertices), np.asarray(scene.mesh.faces), scene.face_material
    for _ in range(times):
        a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        ab, bc, ca = (a + b) / 2, (b + c) / 2, (c + a) / 2
        tris = np.stack([np.stack(t, 1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))], 1)  # (F, 4, 3, 3)
        v = tris.reshape(-1, 3)
        f = np.arange(len(v)).reshape(-1, 3)
        fm = np.repeat(fm, 4)
    return Scene(scene.scene_id, trimesh.Trimesh(v, f, process=False), fm, scene.materials, scene.metadata)


def generate_house(seed: int, config: HouseConfig = HouseConfig(), scene_id: str | None = None) -> Scene:
    """The house of this seed and config (same inputs -> identical mesh and metadata)."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5CE7E]))
    n_rooms = int(rng.integers(config.min_rooms, config.max_rooms + 1))
    layout = generate_layout(rng, n_rooms, config.hall_width_range, config.door_width_range)
    height = round(float(rng.uniform(*config.ceiling_range)), 2)
    mb = MeshBuilder()
    styles = {t: room_surfaces(t, rng) for t in sorted({r.type for r in layout.rooms})}
    surfaces = {r.id: (mb.material(styles[r.type][0]), mb.material(styles[r.type][1])) for r in layout.rooms}
    _build_shell(mb, layout, config, height, surfaces)
    rules = Rules(agent_radius=config.agent_radius, door_clearance=config.door_clearance, narrow_gap=config.narrow_gap)
    mat = lambda color, pattern: mb.material(color_material(color, pattern))  # noqa: E731
    t = config.wall_thickness
    rooms_meta, objects = [], []
    for room in layout.rooms:
        x0, z0, x1, z1 = _interior(room, t)
        rooms_meta.append({"id": room.id, "type": room.type, "polygon": [[x0, z0], [x1, z0], [x1, z1], [x0, z1]],
                           "floor_y": 0.0, "ceiling_y": height})
        plan = RoomPlanner(x0, z0, x1, z1, _door_sides(room, layout.doors), rules, rng, mat, config.detail)
        placed = furnish(plan, room.type, config.furniture_density, config.clutter)
        first = len(objects)
        for k, obj in enumerate(placed):
            mb.add_parts(obj.parts, rotation_y(obj.turns), obj.origin)
            objects.append(_object_record(first + k, obj, room.id, None if obj.support < 0 else first + obj.support))
    doors_meta = [{"id": d.id, "rooms": list(d.rooms), "center": [d.xz()[0], 0.0, d.xz()[1]], "width": d.width,
                   "height": config.door_height, "axis": d.axis} for d in layout.doors]
    meta = {"generator_version": GENERATOR_VERSION, "seed": int(seed), "config": config.to_dict(),
            "rooms": rooms_meta, "doors": doors_meta, "objects": objects}
    scene = mb.build(scene_id or f"house_{seed}", meta)
    return _subdivide(scene, config.subdivide) if config.subdivide else scene
