"""Disk cache of NavMesh grids: one atomic .npz per (scene content, agent, grid config, navmesh code).

A NavMesh build costs 1-3 s per house (ray casting + clearance field); every run of the agent grid needs the
same ones. `NavMeshCache(cache_dir).get(scene, agent, cell)` (or the one-shot `cached_navmesh(scene, agent, cell,
cache_dir)`, which also computes the code version, ~0.1-0.3 s) returns the NavMesh rebuilt from its stored state
arrays (`navmesh_state` / `navmesh_from_state`: floor, clearance, navigable, islands, island sizes, origin,
shape, level bin: every attribute NavMesh.__init__ sets), equal in behaviour to a fresh build: the navmesh on disk,
a module of its own beside the navmesh it stores.

Key (sha256, 20 hex digits, also in the file name): the scene's geometry digest (vertices, faces and face
normals: all the build reads), the AgentConfig, the NavMeshConfig, and code_version("vlnrepro.environment.navmesh")
(a cheap cache keeps a source-digest key: a code change costs a few seconds per house).
File: `<cache_dir>/<cache_stem(scene_id)>-<key>.npz` (the scene id only through its slug, never raw).
An unreadable, truncated or mismatched entry is rebuilt and rewritten; hits and misses are logged with
`io_utils.log_cache_use` (what = "navmesh").
"""

from __future__ import annotations

import hashlib
import json
import zipfile
from dataclasses import asdict
from pathlib import Path
from typing import Mapping

import numpy as np

from vlnrepro.code_version import code_version
from vlnrepro.environment.agent import R2R_AGENT, AgentConfig
from vlnrepro.environment.navmesh import NavMesh, NavMeshConfig
from vlnrepro.io_utils import atomic_save_npz, log_cache_use
from vlnrepro.scenes.benchmark import cache_stem
from vlnrepro.scenes.scene import Scene

NAVMESH_CACHE_FORMAT = "vlnrepro.navmesh_cache/1"


def _hash_arrays(h: "hashlib._Hash", named: dict[str, np.ndarray]) -> None:
    """Feed name, dtype, shape and bytes of each array into h."""
    for name, a in named.items():
        a = np.ascontiguousarray(a)
        h.update(f"|{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())


def scene_geometry_digest(scene: Scene) -> str:
    """sha256 of the mesh geometry a NavMesh reads: vertices, faces, face normals (float64 / int64)."""
    mesh = scene.mesh
    h = hashlib.sha256(b"geometry")
    _hash_arrays(h, {"vertices": np.asarray(mesh.vertices, np.float64), "faces": np.asarray(mesh.faces, np.int64),
                     "normals": np.asarray(mesh.face_normals, np.float64)})
    return h.hexdigest()


def scene_content_digest(scene: Scene) -> str:
    """sha256 of everything a render reads: geometry, face materials, materials, UVs and textures."""
    h = hashlib.sha256(scene_geometry_digest(scene).encode())
    h.update(json.dumps([asdict(m) for m in scene.materials], sort_keys=True).encode())
    arrays = {"face_material": np.asarray(scene.face_material, np.int64)}
    if scene.face_uv is not None:
        arrays["face_uv"] = np.asarray(scene.face_uv, np.float32)
    arrays.update({f"texture{i}": np.asarray(t) for i, t in enumerate(scene.textures)})
    _hash_arrays(h, arrays)
    return h.hexdigest()


def navmesh_state(navmesh: NavMesh) -> dict[str, np.ndarray]:
    """Every array a NavMesh's behaviour depends on (the inverse of `navmesh_from_state`)."""
    return {"origin": np.asarray(navmesh.origin, np.float64), "shape": np.array(navmesh.shape, np.int64),
            "level_bin": np.array(navmesh.level_bin, np.float64), "floor": navmesh.floor, "clearance": navmesh.clearance,
            "navigable": navmesh.navigable, "islands": navmesh.islands, "island_sizes": navmesh.island_sizes}


def navmesh_from_state(scene_id: str, agent: AgentConfig, config: NavMeshConfig, arrays: Mapping[str, np.ndarray]) -> NavMesh:
    """A NavMesh set up from `navmesh_state` arrays without recomputation (the attributes NavMesh.__init__ sets).

    ValueError naming the array when one is missing or inconsistent. Lazy members (cached properties, snap
    indices) are computed on first use exactly as on a fresh build.
    """
    nm = NavMesh.__new__(NavMesh)
    nm.scene_id, nm.agent, nm.config, nm.cell = scene_id, agent, config, config.cell
    shape = tuple(int(v) for v in np.asarray(arrays["shape"]).reshape(-1))
    if len(shape) != 2 or min(shape) < 1:
        raise ValueError(f"navmesh_from_state: array 'shape' is {shape}")
    nm.shape = shape  # type: ignore[assignment]
    nm.origin = np.asarray(arrays["origin"], np.float64).reshape(2)
    nm.level_bin = float(np.asarray(arrays["level_bin"]))
    for name, dtype in (("floor", np.float64), ("clearance", np.float32), ("navigable", np.bool_), ("islands", np.int32)):
        a = np.asarray(arrays[name])
        if a.shape != shape or a.dtype != dtype:
            raise ValueError(f"navmesh_from_state: array {name!r} is {a.dtype} {a.shape}, expected {np.dtype(dtype)} {shape}")
        setattr(nm, name, a)
    nm.island_sizes = np.asarray(arrays["island_sizes"]).reshape(-1)
    if nm.islands.max(initial=-1) >= len(nm.island_sizes):
        raise ValueError("navmesh_from_state: array 'islands' names more islands than 'island_sizes' holds")
    nm._snap_index = {}
    return nm


def navmesh_config_of(cell: float = 0.05, config: NavMeshConfig | None = None) -> NavMeshConfig:
    """The NavMeshConfig NavMesh(scene, agent, cell, config) builds with (same rule as NavMesh.__init__)."""
    cfg = config if config is not None else NavMeshConfig(cell=cell)
    if config is not None and cell != cfg.cell and cell != 0.05:
        raise ValueError(f"cached_navmesh: cell={cell} disagrees with config.cell={cfg.cell}")
    return cfg


def navmesh_cache_key(scene: Scene, agent: AgentConfig, config: NavMeshConfig, code: str | None = None) -> str:
    """20-hex-digit key of a NavMesh: scene geometry, agent, grid config, navmesh code version (computed if None)."""
    spec = {"format": NAVMESH_CACHE_FORMAT, "geometry": scene_geometry_digest(scene), "agent": asdict(agent),
            "config": asdict(config), "code": navmesh_code_version() if code is None else code}
    return hashlib.sha256(json.dumps(spec, sort_keys=True, default=list).encode()).hexdigest()[:20]


def navmesh_code_version() -> str:
    """code_version of vlnrepro.environment.navmesh (~0.1-0.3 s: NavMeshCache computes it once)."""
    return code_version("vlnrepro.environment.navmesh")


def navmesh_cache_path(cache_dir: str | Path, scene_id: str, key: str) -> Path:
    """File of one cached NavMesh (scene id only through its slug)."""
    return Path(cache_dir) / f"{cache_stem(scene_id)}-{key}.npz"


def save_navmesh(navmesh: NavMesh, path: str | Path, key: str) -> Path:
    """Atomically write a NavMesh's state arrays and its key."""
    return atomic_save_npz(path, __key__=np.array(key), **navmesh_state(navmesh))


def load_navmesh(path: str | Path, key: str, scene_id: str, agent: AgentConfig, config: NavMeshConfig) -> NavMesh | None:
    """The cached NavMesh at path if it exists, reads back and carries this key; else None."""
    path = Path(path)
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        if str(arrays.pop("__key__")) != key:
            return None
        return navmesh_from_state(scene_id, agent, config, arrays)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None


class NavMeshCache:
    """NavMeshes of one cache folder; the navmesh code version is computed once per instance."""

    def __init__(self, cache_dir: str | Path):
        self.cache_dir = Path(cache_dir)
        self.code = navmesh_code_version()
        self.stats = {"hits": 0, "misses": 0}

    def key(self, scene: Scene, agent: AgentConfig, config: NavMeshConfig) -> str:
        """Cache key of one (scene, agent, config)."""
        return navmesh_cache_key(scene, agent, config, self.code)

    def path(self, scene: Scene, agent: AgentConfig = R2R_AGENT, cell: float = 0.05, config: NavMeshConfig | None = None) -> Path:
        """File the NavMesh of (scene, agent, cell / config) is stored in."""
        cfg = navmesh_config_of(cell, config)
        return navmesh_cache_path(self.cache_dir, scene.scene_id, self.key(scene, agent, cfg))

    def get(self, scene: Scene, agent: AgentConfig = R2R_AGENT, cell: float = 0.05, config: NavMeshConfig | None = None) -> NavMesh:
        """NavMesh(scene, agent, cell, config) from the cache, or built and stored."""
        cfg = navmesh_config_of(cell, config)
        key = self.key(scene, agent, cfg)
        path = navmesh_cache_path(self.cache_dir, scene.scene_id, key)
        found = load_navmesh(path, key, scene.scene_id, agent, cfg)
        log_cache_use(self.cache_dir, "navmesh", key, found is not None)
        self.stats["hits" if found is not None else "misses"] += 1
        if found is not None:
            return found
        built = NavMesh(scene, agent, config=cfg)
        save_navmesh(built, path, key)
        return built


def cached_navmesh(scene: Scene, agent: AgentConfig = R2R_AGENT, cell: float = 0.05, cache_dir: str | Path | None = None,
                   config: NavMeshConfig | None = None) -> NavMesh:
    """NavMesh(scene, agent, cell, config), loaded from cache_dir when stored there, else built and stored (None: no cache)."""
    if cache_dir is None:
        return NavMesh(scene, agent, config=navmesh_config_of(cell, config))
    return NavMeshCache(cache_dir).get(scene, agent, cell, config)
