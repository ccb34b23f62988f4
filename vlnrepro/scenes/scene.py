"""The Scene: one triangle mesh (Habitat y-up, metres) with per-face materials, optional textures, metadata."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import trimesh


@dataclass(frozen=True)
class Material:
    """A flat material: base colour, procedural pattern and its parameters (RGB in [0, 1])."""

    name: str
    color: tuple[float, float, float]
    pattern: str = "plain"  # plain | checker | stripes | noise | wood | tiles
    pattern_scale: float = 0.5  # metres per pattern period
    color2: tuple[float, float, float] | None = None  # second colour of the pattern
    texture: int = -1  # index into Scene.textures for textured meshes (UV lookup), -1 = none


@dataclass
class Scene:
    """A static 3-D scene: a single trimesh, the material of each face, optional UV textures, metadata.

    mesh:           trimesh.Trimesh in Habitat coordinates (y up, metres).
    face_material:  (F,) int32 index into `materials` for each face of `mesh`.
    materials:      list of Material.
    face_uv:        optional (F, 3, 2) float32 texture coordinates per face corner (textured meshes).
    textures:       list of (H, W, 3) uint8 images referenced by Material.texture.
    metadata:       JSON-serialisable dict: {"rooms": [...], "doors": [...], "objects": [...], ...}
                    (see vlnrepro.scenes.house for the schema of generated houses).
    """

    scene_id: str
    mesh: trimesh.Trimesh
    face_material: np.ndarray
    materials: list[Material]
    metadata: dict[str, Any] = field(default_factory=dict)
    face_uv: np.ndarray | None = None
    textures: list[np.ndarray] = field(default_factory=list)

    def __post_init__(self) -> None:
        n = len(self.mesh.faces)
        self.face_material = np.asarray(self.face_material, dtype=np.int32)
        if self.face_material.shape != (n,):
            raise ValueError(f"scene {self.scene_id}: face_material has shape {self.face_material.shape}, mesh has {n} faces")
        if n and (self.face_material.min() < 0 or self.face_material.max() >= len(self.materials)):
            raise ValueError(f"scene {self.scene_id}: face_material indexes outside materials (0..{len(self.materials) - 1})")
        if self.face_uv is not None and self.face_uv.shape != (n, 3, 2):
            raise ValueError(f"scene {self.scene_id}: face_uv has shape {self.face_uv.shape}, expected ({n}, 3, 2)")

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) axis-aligned bounds of the mesh."""
        return np.asarray(self.mesh.bounds)

    def face_colors(self) -> np.ndarray:
        """(F, 3) float base colour of every face (no pattern, no texture)."""
        palette = np.array([m.color for m in self.materials], dtype=np.float32).reshape(-1, 3)
        return palette[self.face_material]
