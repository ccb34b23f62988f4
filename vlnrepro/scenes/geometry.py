"""Mesh building blocks in numpy: boxes, cylinders, cones, spheres, and a builder that collects them per material."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Sequence

import numpy as np
import trimesh

from vlnrepro.scenes.scene import Material, Scene

# 8 corners of the unit cube [0,1]^3 (bit 0 = x, bit 1 = y, bit 2 = z) and 12 outward-wound triangles.
_CUBE_V = np.array([[(i >> 0) & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)], dtype=np.float64)
_CUBE_F = np.array(
    [
        [0, 2, 3], [0, 3, 1],  # z = 0 (normal -z)
        [4, 5, 7], [4, 7, 6],  # z = 1 (normal +z)
        [0, 4, 6], [0, 6, 2],  # x = 0 (normal -x)
        [1, 3, 7], [1, 7, 5],  # x = 1 (normal +x)
        [0, 1, 5], [0, 5, 4],  # y = 0 (normal -y)
        [2, 6, 7], [2, 7, 3],  # y = 1 (normal +y)
    ],
    dtype=np.int64,
)


@dataclass
class Part:
    """Triangles (local vertices, faces) with one material key."""

    vertices: np.ndarray
    faces: np.ndarray
    material: int


def box(lo: Sequence[float], hi: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box from corner lo to corner hi (12 outward triangles)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return lo + _CUBE_V * (hi - lo), _CUBE_F.copy()


@lru_cache(maxsize=64)
def _unit_cylinder(sections: int) -> tuple[np.ndarray, np.ndarray]:
    """Cylinder of radius 1 from y=0 to y=1 (trimesh template, y-axis)."""
    m = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=sections)
    v = np.asarray(m.vertices, dtype=np.float64) @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float) + [0, 0.5, 0]  # (x, y, z) -> (x, z, -y)
    return v, np.asarray(m.faces, dtype=np.int64)


@lru_cache(maxsize=16)
def _unit_sphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """Icosphere of radius 1 at the origin."""
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def cylinder(center_xz: Sequence[float], y0: float, y1: float, r: float, sections: int, r_top: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Vertical cylinder (or frustum when r_top is given) with base centre (x, y0, z)."""
    v, f = _unit_cylinder(sections)
    v = v.copy()
    rad = np.where(v[:, 1] > 0.5, r if r_top is None else r_top, r)
    v[:, 0] *= rad
    v[:, 2] *= rad
    v[:, 1] = y0 + v[:, 1] * (y1 - y0)
    v[:, 0] += center_xz[0]
    v[:, 2] += center_xz[1]
    return v, f.copy()


def ellipsoid(center: Sequence[float], radii: Sequence[float], subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """Ellipsoid from a scaled icosphere."""
    v, f = _unit_sphere(subdivisions)
    return v * np.asarray(radii, float) + np.asarray(center, float), f.copy()


def rotation_y(quarter_turns: int) -> np.ndarray:
    """Exact 3x3 rotation about +y by quarter_turns * 90 degrees (counter-clockwise seen from above)."""
    c, s = [(1, 0), (0, 1), (-1, 0), (0, -1)][quarter_turns % 4]
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=np.float64)


@dataclass
class MeshBuilder:
    """Collects parts with materials (deduplicated by name) and emits one Scene."""

    materials: list[Material] = field(default_factory=list)
    _index: dict[str, int] = field(default_factory=dict)
    _verts: list[np.ndarray] = field(default_factory=list)
    _faces: list[np.ndarray] = field(default_factory=list)
    _mats: list[np.ndarray] = field(default_factory=list)
    _n: int = 0

    def material(self, mat: Material) -> int:
        """Index of mat (added on first use; materials are identified by name)."""
        if mat.name not in self._index:
            self._index[mat.name] = len(self.materials)
            self.materials.append(mat)
        return self._index[mat.name]

    def add(self, vertices: np.ndarray, faces: np.ndarray, material: int) -> None:
        """Append triangles in world coordinates."""
        self._verts.append(np.asarray(vertices, np.float64))
        self._faces.append(np.asarray(faces, np.int64) + self._n)
        self._mats.append(np.full(len(faces), material, np.int32))
        self._n += len(vertices)

    def add_parts(self, parts: Sequence[Part], rotation: np.ndarray, translation: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """Append parts transformed by rotation then translation; return the world bbox (min, max)."""
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        t = np.asarray(translation, float)
        for p in parts:
            v = p.vertices @ rotation.T + t
            self.add(v, p.faces, p.material)
            lo, hi = np.minimum(lo, v.min(0)), np.maximum(hi, v.max(0))
        return lo, hi

    @property
    def n_faces(self) -> int:
        """Faces added so far."""
        return int(sum(len(f) for f in self._faces))

    def build(self, scene_id: str, metadata: dict) -> Scene:
        """One Trimesh (process=False, so vertex order is exactly as added) with per-face materials."""
        v = np.concatenate(self._verts) if self._verts else np.zeros((0, 3))
        f = np.concatenate(self._faces) if self._faces else np.zeros((0, 3), np.int64)
        fm = np.concatenate(self._mats) if self._mats else np.zeros(0, np.int32)
        mesh = trimesh.Trimesh(vertices=v, faces=f, process=False)
        return Scene(scene_id, mesh, fm, list(self.materials), metadata)
