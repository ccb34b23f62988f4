"""Tiny analytic scenes (box rooms with box obstacles) for tests and examples."""

from __future__ import annotations

from typing import Sequence

import numpy as np
import trimesh

from vlnrepro.scenes.scene import Material, Scene

_WALL = Material("wall", (0.8, 0.8, 0.75))
_FLOOR = Material("floor", (0.55, 0.4, 0.3), pattern="checker", pattern_scale=0.5, color2=(0.45, 0.3, 0.2))
_CEILING = Material("ceiling", (0.95, 0.95, 0.95))
_OBSTACLE = Material("obstacle", (0.2, 0.3, 0.7))


def _box(lo: Sequence[float], hi: Sequence[float]) -> trimesh.Trimesh:
    """Axis-aligned box from corner lo to corner hi."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2))


def box_room(
    width: float = 4.0,
    depth: float = 4.0,
    height: float = 2.5,
    wall: float = 0.1,
    obstacles: Sequence[tuple[Sequence[float], Sequence[float]]] = (),
    scene_id: str = "box_room",
) -> Scene:
    """A closed room with interior [0, width] x [0, depth] (x, z), floor at y=0, plus box obstacles (lo, hi)."""
    parts: list[tuple[trimesh.Trimesh, int]] = [
        (_box((-wall, -wall, -wall), (width + wall, 0.0, depth + wall)), 1),  # floor slab
        (_box((-wall, height, -wall), (width + wall, height + wall, depth + wall)), 2),  # ceiling
        (_box((-wall, 0, -wall), (0, height, depth + wall)), 0),
        (_box((width, 0, -wall), (width + wall, height, depth + wall)), 0),
        (_box((0, 0, -wall), (width, height, 0)), 0),
        (_box((0, 0, depth), (width, height, depth + wall)), 0),
    ]
    parts += [(_box(lo, hi), 3) for lo, hi in obstacles]
    mesh = trimesh.util.concatenate([m for m, _ in parts])
    face_material = np.concatenate([np.full(len(m.faces), k, np.int32) for m, k in parts])
    meta = {
        "rooms": [{"id": 0, "type": "room", "polygon": [[0, 0], [width, 0], [width, depth], [0, depth]], "floor_y": 0.0, "ceiling_y": height}],
        "doors": [],
        "objects": [
            {"id": i, "category": "box", "color_name": "blue", "room_id": 0, "bbox_min": list(map(float, lo)), "bbox_max": list(map(float, hi))}
            for i, (lo, hi) in enumerate(obstacles)
        ],
    }
    return Scene(scene_id, mesh, face_material, [_WALL, _FLOOR, _CEILING, _OBSTACLE], meta)
