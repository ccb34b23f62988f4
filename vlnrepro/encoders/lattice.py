"""Feature lattice: per-house view features precomputed on a position x heading lattice, disk-backed and shared.

Exact observations cost a render + an encoder pass per pose (64 px: ~8 ms + ~70 ms on an idle core); the
run grid needs millions. A `FeatureLattice` stores, for every lattice point of a house, the features of
2 * n_views WORLD view directions (12 views: 24 directions, direction d faces world heading d * 15 deg):

- Positions: a world-aligned x-z grid (multiples of `LatticeConfig.spacing`, default 0.25 m) of navigable
  points of the agent's NavMesh, y = floor height; coordinates quantized to cm exactly as FeatureCache does, so
  an exact render at a lattice pose is the same pose. `islands="largest"` (default) keeps the NavMesh's main
  island only: episodes and graph nodes live there (graphs.construction) and the agent never leaves its
  island, while the small islands are table and bed tops; `islands="all"` keeps every island.
- Directions: the panorama at heading 0 gives the even directions (view j faces -30 j deg = direction -2j),
  the panorama at heading 15 deg the odd ones (direction 1 - 2j). By ARCHITECTURE.md view i of an agent at
  heading h faces world heading h - 30 i deg, so at heading index k0 = round(h / 15 deg) view i is direction
  (k0 - 2 i) mod 24 (`view_directions`). The renderer gives bit-identical RGB and depth within 1e-5 m for
  the shared directions (checked for all 24 headings), so a lookup at a lattice pose equals the exact
  render + encode up to float16 storage.
- Lookup: nearest lattice point by x-z distance (scipy cKDTree) among points on the same floor (heights split
  into levels at vertical gaps > `level_gap`; the query joins the level nearest its y), and nearest lattice
  heading. `PoseFeatures` carries the query pose, the lattice pose used and the distance to it.

Storage: `<cache_dir>/<cache_stem(scene_id)>/<key>/{points,rgb,depth}.npy` (float16 features, read as
memory maps) + `meta.json`, each written atomically, meta last (the commit marker: a directory without a
matching meta.json is rebuilt). The key (sha256) covers the scene's render content digest, the encoder
version, the RenderConfig (resolutions, FOV, shading), camera height and agent, the NavMesh config, spacing,
islands and code_version of this module, features.py and renderer.py (their import closures). A killed build
restarts only the house it was building. Batching (`batch_panoramas`) and `level_gap` are not in the key:
batching changes features by < 1e-5, far below float16 rounding.

Observation sources (the same API for both): `ExactObservations` renders + encodes at the exact pose (optionally
through a FeatureCache, i.e. at the cm / 0.1 deg quantized pose); `LatticeObservations` answers from lattices.
`observe` returns `factory(rgb=, depth=, position=, heading=)` (pass `vlnrepro.agents.types.Observation`;
this layer cannot import agents) with the QUERY pose, or the `PoseFeatures` itself when factory is None.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections import OrderedDict
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Protocol

import numpy as np
import torch
from scipy.spatial import cKDTree
from tqdm.auto import tqdm

from vlnrepro.config import EnvConfig
from vlnrepro.encoders.features import FeatureCache, PanoramaEncoder, cached_panorama_features, dequantize_pose, quantize_pose
from vlnrepro.environment.agent import R2R_AGENT, AgentConfig
from vlnrepro.environment.navmesh import NavMesh, NavMeshConfig
from vlnrepro.environment.navmesh_cache import NavMeshCache, scene_content_digest
from vlnrepro.environment.renderer import Renderer, RenderConfig
from vlnrepro.io_utils import DataError, atomic_write, atomic_write_json, log_cache_use, read_json
from vlnrepro.scenes.benchmark import cache_stem
from vlnrepro.scenes.scene import Scene

LATTICE_FORMAT = "vlnrepro.feature_lattice/1"
LATTICE_BEHAVIOUR = 1  # lattice points, headings and islands: bump when a lattice's features change (with FEATURES_BEHAVIOUR)
MODALITIES = ("rgb", "depth")
ISLAND_CHOICES = ("largest", "all")
META_FILE = "meta.json"
Factory = Callable[..., Any]


# ------------------------------------------------------------------------------------------------ configuration
@dataclass(frozen=True)
class LatticeConfig:
    """Lattice layout: point spacing (m), which NavMesh islands, panoramas per encoder call, floor-level gap (m)."""

    spacing: float = 0.25
    islands: str = "largest"  # "largest" (main island) or "all"
    batch_panoramas: int = 8  # panoramas per batched encoder forward pass (not in the key)
    level_gap: float = 0.5  # lookup: point heights further apart than this are different floors (not in the key)

    def __post_init__(self) -> None:
        if not self.spacing >= 0.01:
            raise ValueError(f"LatticeConfig.spacing must be >= 0.01 m, got {self.spacing}")
        if self.islands not in ISLAND_CHOICES:
            raise ValueError(f"LatticeConfig.islands must be one of {ISLAND_CHOICES}, got {self.islands!r}")
        if int(self.batch_panoramas) < 1:
            raise ValueError(f"LatticeConfig.batch_panoramas must be >= 1, got {self.batch_panoramas}")
        if not self.level_gap > 0:
            raise ValueError(f"LatticeConfig.level_gap must be > 0, got {self.level_gap}")


@dataclass(frozen=True)
class LatticeSpec:
    """Everything a lattice's features depend on besides the scene and the encoder."""

    render: RenderConfig = RenderConfig()
    agent: AgentConfig = R2R_AGENT  # camera height, and the NavMesh's cylinder
    navmesh: NavMeshConfig = NavMeshConfig()
    lattice: LatticeConfig = LatticeConfig()

    @classmethod
    def from_env(cls, env_cfg: EnvConfig, agent: AgentConfig = R2R_AGENT, lattice: LatticeConfig = LatticeConfig()) -> "LatticeSpec":
        """The spec of a profile's EnvConfig (render settings, NavMesh cell) for an agent."""
        return cls(RenderConfig.from_env(env_cfg), agent, NavMeshConfig(cell=env_cfg.navmesh_cell), lattice)

    @property
    def n_views(self) -> int:
        """Views per panorama."""
        return self.render.n_views

    @property
    def n_directions(self) -> int:
        """World view directions stored per point (2 * n_views)."""
        return 2 * self.render.n_views

    @property
    def camera_height(self) -> float:
        """Camera height above the floor (the agent's)."""
        return self.agent.camera_height

    def key_dict(self) -> dict[str, Any]:
        """The parts of the spec that enter the lattice key."""
        return {"render": asdict(self.render), "camera_height": self.camera_height, "agent": asdict(self.agent),
                "navmesh": asdict(self.navmesh), "spacing": self.lattice.spacing, "islands": self.lattice.islands}


# ------------------------------------------------------------------------------------------------ heading mapping
def lattice_heading(k: int, n_directions: int = 24) -> float:
    """World heading (radians) of direction / heading index k: k * 360 / n_directions degrees."""
    return float(np.radians((int(k) % n_directions) * 360.0 / n_directions))


def heading_index(heading: float, n_directions: int = 24) -> int:
    """Index in [0, n_directions) of the lattice heading nearest to `heading` (radians, any range)."""
    h = float(heading)
    if not math.isfinite(h):
        raise ValueError(f"heading_index: non-finite heading {heading}")
    return int(np.rint(math.degrees(h) * n_directions / 360.0)) % n_directions


def view_directions(k0: int, n_views: int = 12) -> np.ndarray:
    """(n_views,) world direction index faced by views 0..n-1 of a panorama at heading index k0: (k0 - 2 i) mod 2n."""
    return (int(k0) - 2 * np.arange(n_views)) % (2 * n_views)


def direction_source(d: int, n_views: int = 12) -> tuple[int, int]:
    """(heading index 0 or 1 of the panorama, its view) that faces world direction d when building."""
    parity = int(d) % 2
    return parity, ((parity - int(d)) // 2) % n_views


# ------------------------------------------------------------------------------------------------ lattice points
def _island_ids(navmesh: NavMesh, points: np.ndarray) -> np.ndarray:
    """(P,) island id of the grid cell under each point (-1 off the grid or not navigable)."""
    ij = navmesh.world_to_grid(points)
    i, j = ij[:, 0], ij[:, 1]
    inside = (i >= 0) & (i < navmesh.shape[0]) & (j >= 0) & (j < navmesh.shape[1])
    out = np.full(len(points), -1, np.int64)
    out[inside] = navmesh.islands[i[inside], j[inside]]
    return out


def lattice_points(navmesh: NavMesh, spacing: float = 0.25, islands: str = "largest") -> np.ndarray:
    """(P, 3) navigable points of the world-aligned x-z grid of `spacing`, y = floor, cm-quantized; sorted by (z, x)."""
    if islands not in ISLAND_CHOICES:
        raise ValueError(f"lattice_points: islands must be one of {ISLAND_CHOICES}, got {islands!r}")
    x0, z0 = navmesh.origin
    x1, z1 = x0 + navmesh.shape[1] * navmesh.cell, z0 + navmesh.shape[0] * navmesh.cell
    xs = np.arange(math.ceil(x0 / spacing), math.floor(x1 / spacing) + 1) * spacing
    zs = np.arange(math.ceil(z0 / spacing), math.floor(z1 / spacing) + 1) * spacing
    zz, xx = np.meshgrid(zs, xs, indexing="ij")
    pts = np.stack([xx.ravel(), np.zeros(xx.size), zz.ravel()], axis=1)
    floor = np.asarray(navmesh.floor_height(pts), np.float64)
    pts = pts[np.isfinite(floor)]
    pts[:, 1] = floor[np.isfinite(floor)]
    pts = np.rint(pts * 100.0) / 100.0  # the pose FeatureCache would use (quantize_pose)
    keep = np.asarray(navmesh.is_navigable(pts), bool) & (_island_ids(navmesh, pts) >= 0)
    if islands == "largest":
        keep &= _island_ids(navmesh, pts) == navmesh.largest_island
    return pts[keep]


def floor_levels(heights: np.ndarray, gap: float) -> np.ndarray:
    """(P,) level id of each height: sorted heights are split where consecutive ones differ by more than gap."""
    y = np.asarray(heights, np.float64)
    order = np.argsort(y, kind="stable")
    ids = np.concatenate([[0], np.cumsum(np.diff(y[order]) > gap)]) if len(y) else np.zeros(0, np.int64)
    out = np.empty(len(y), np.int64)
    out[order] = ids
    return out


# ------------------------------------------------------------------------------------------------ features of a pose
@dataclass(frozen=True)
class PoseFeatures:
    """Panorama features answering a query pose; source_* is the pose they were computed at (lattice or quantized)."""

    rgb: np.ndarray  # (n_views, Drgb) float32
    depth: np.ndarray  # (n_views, Ddepth) float32
    position: np.ndarray  # query position (3,)
    heading: float  # query heading (radians)
    source_position: np.ndarray  # (3,) pose the features belong to
    source_heading: float
    index: int = -1  # lattice point index (-1: exact source)

    @property
    def distance(self) -> float:
        """Horizontal (x-z) distance from the query position to the source position (metres)."""
        d = self.position[[0, 2]] - self.source_position[[0, 2]]
        return float(math.hypot(d[0], d[1]))

    @property
    def heading_error(self) -> float:
        """|query heading - source heading| wrapped to [0, pi] (radians)."""
        return abs(float((self.heading - self.source_heading + math.pi) % (2 * math.pi) - math.pi))

    def to(self, factory: Factory | None) -> Any:
        """factory(rgb=, depth=, position=, heading=) with the query pose, or self when factory is None."""
        if factory is None:
            return self
        return factory(rgb=self.rgb, depth=self.depth, position=self.position, heading=self.heading)


def _pose(position: Any, heading: float) -> tuple[np.ndarray, float]:
    """Validated (3,) float64 position copy and float heading."""
    p = np.array(position, dtype=np.float64).reshape(-1)
    if p.shape != (3,) or not np.all(np.isfinite(p)) or not math.isfinite(float(heading)):
        raise ValueError(f"pose must be a finite (3,) position and heading, got {position!r}, {heading!r}")
    return p, float(heading)


# ------------------------------------------------------------------------------------------------ the lattice
def _to_float32(a: np.ndarray) -> np.ndarray:
    """float16 -> float32 through torch (exact, ~4x faster than numpy's half conversion)."""
    return torch.from_numpy(np.ascontiguousarray(a)).float().numpy()


class FeatureLattice:
    """One house's view features on its lattice: points (P, 3), rgb (P, 2n, Drgb), depth (P, 2n, Ddepth) (float16, memmaps)."""

    def __init__(self, scene_id: str, points: np.ndarray, rgb: np.ndarray, depth: np.ndarray, n_views: int = 12,
                 level_gap: float = 0.5, key: str = "", path: Path | None = None, spacing: float | None = None):
        self.scene_id, self.key, self.path, self.n_views = scene_id, key, path, int(n_views)
        self.points = np.asarray(points, np.float64)
        self.rgb, self.depth = rgb, depth
        self._arrays = {"rgb": np.asarray(rgb), "depth": np.asarray(depth)}  # plain ndarray views (no memmap overhead)
        n, d = len(self.points), 2 * self.n_views
        if n == 0 or self.points.shape != (n, 3):
            raise ValueError(f"FeatureLattice {scene_id}: points must be a non-empty (P, 3) array, got {self.points.shape}")
        for name, a in (("rgb", rgb), ("depth", depth)):
            if a.ndim != 3 or a.shape[:2] != (n, d):
                raise ValueError(f"FeatureLattice {scene_id}: {name} has shape {a.shape}, expected ({n}, {d}, D)")
        self.levels = floor_levels(self.points[:, 1], level_gap)
        self._members = [np.flatnonzero(self.levels == lev) for lev in range(int(self.levels.max()) + 1)]
        self._trees = [cKDTree(self.points[m][:, [0, 2]]) for m in self._members]
        self._ranges = np.array([[self.points[m, 1].min(), self.points[m, 1].max()] for m in self._members])
        self.spacing = spacing
        self._grids = [self._grid_index(m) for m in self._members] if spacing else []

    def _grid_index(self, members: np.ndarray) -> tuple[int, int, np.ndarray]:
        """(iz0, ix0, table) of one level: table[iz - iz0, ix - ix0] = point index on that grid node, -1 where none."""
        ij = np.rint(self.points[members][:, [2, 0]] / self.spacing).astype(np.int64)
        lo = ij.min(axis=0)
        table = np.full(tuple(ij.max(axis=0) - lo + 1), -1, np.int64)
        table[ij[:, 0] - lo[0], ij[:, 1] - lo[1]] = members
        return int(lo[0]), int(lo[1]), table

    @property
    def n_points(self) -> int:
        """Number of lattice points."""
        return len(self.points)

    @property
    def n_directions(self) -> int:
        """World view directions per point."""
        return 2 * self.n_views

    @property
    def dims(self) -> dict[str, int]:
        """Feature size per view of each modality."""
        return {"rgb": int(self.rgb.shape[2]), "depth": int(self.depth.shape[2])}

    def level_of(self, y: float) -> int:
        """The floor level whose height range is nearest to y."""
        gap = np.maximum(self._ranges[:, 0] - y, 0.0) + np.maximum(y - self._ranges[:, 1], 0.0)
        return int(np.argmin(gap))

    def nearest(self, position: Any) -> tuple[int, float]:
        """(index of the nearest lattice point on the query's floor, its x-z distance in metres)."""
        p = np.asarray(position, np.float64).reshape(3)
        lev = 0 if len(self._members) == 1 else self.level_of(float(p[1]))
        if self._grids:  # fast path: the nearest grid node, when it is a lattice point, is the nearest lattice point
            iz0, ix0, table = self._grids[lev]
            i, j = round(float(p[2]) / self.spacing) - iz0, round(float(p[0]) / self.spacing) - ix0
            if 0 <= i < table.shape[0] and 0 <= j < table.shape[1] and table[i, j] >= 0:
                k = int(table[i, j])
                return k, math.hypot(float(p[0]) - self.points[k, 0], float(p[2]) - self.points[k, 2])
        dist, k = self._trees[lev].query(p[[0, 2]])
        return int(self._members[lev][k]), float(dist)

    def features(self, index: int, k0: int) -> dict[str, np.ndarray]:
        """float32 (n_views, D) features of the panorama at lattice point `index` and heading index k0."""
        dirs = view_directions(k0, self.n_views)
        return {m: _to_float32(a[index][dirs]) for m, a in self._arrays.items()}

    def lookup(self, position: Any, heading: float) -> PoseFeatures:
        """Features at the nearest lattice point (same floor) and nearest lattice heading to the query pose."""
        p, h = _pose(position, heading)
        index, _ = self.nearest(p)
        k0 = heading_index(h, self.n_directions)
        f = self.features(index, k0)
        return PoseFeatures(f["rgb"], f["depth"], p, h, self.points[index].copy(), lattice_heading(k0, self.n_directions), index)


# ------------------------------------------------------------------------------------------------ disk format
def lattice_code_version() -> str:
    """Behaviour versions of the lattice and of the features it stores (renderer + feature extraction)."""
    from vlnrepro.encoders.features import FEATURES_BEHAVIOUR

    return f"lattice-{LATTICE_BEHAVIOUR}.features-{FEATURES_BEHAVIOUR}"


def lattice_key(scene: Scene, encoder_version: str, spec: LatticeSpec, code: str | None = None) -> str:
    """24-hex-digit key of one house's lattice (scene content, encoder, spec, code version)."""
    doc = {"format": LATTICE_FORMAT, "scene": scene_content_digest(scene), "encoder": encoder_version, **spec.key_dict(),
           "code": lattice_code_version() if code is None else code}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=list).encode()).hexdigest()[:24]


def lattice_dir(cache_dir: str | Path, scene_id: str, key: str) -> Path:
    """Folder of one house's lattice (the scene id only through its cache slug)."""
    return Path(cache_dir) / cache_stem(scene_id) / key


def _save_npy(path: Path, array: np.ndarray) -> str:
    """Atomically np.save an array; returns the sha256 of its bytes."""
    a = np.ascontiguousarray(array)

    def write(tmp: str) -> None:
        with open(tmp, "wb") as fh:
            np.save(fh, a, allow_pickle=False)

    atomic_write(path, write)
    return hashlib.sha256(a.tobytes()).hexdigest()


def save_lattice(directory: str | Path, lattice: FeatureLattice, meta: Mapping[str, Any]) -> Path:
    """Write points / rgb / depth .npy atomically, then meta.json (with shapes and sha256 of every file) last."""
    directory = Path(directory)
    files = {}
    for name, a in (("points", lattice.points), ("rgb", lattice.rgb), ("depth", lattice.depth)):
        digest = _save_npy(directory / f"{name}.npy", a)
        files[name] = {"shape": list(a.shape), "dtype": np.dtype(a.dtype).str, "sha256": digest}
    doc = {"format": LATTICE_FORMAT, "key": lattice.key, "scene_id": lattice.scene_id, "n_views": lattice.n_views,
           "n_points": lattice.n_points, "dims": lattice.dims, **dict(meta), "files": files}
    atomic_write_json(directory / META_FILE, doc)
    return directory


def read_lattice_meta(directory: str | Path) -> dict[str, Any]:
    """The meta.json of a lattice folder (DataError naming the file and field when malformed)."""
    path = Path(directory) / META_FILE
    meta = read_json(path)
    if not isinstance(meta, dict):
        raise DataError(path, "<document>", "expected a JSON object")
    if meta.get("format") != LATTICE_FORMAT:
        raise DataError(path, "format", f"expected {LATTICE_FORMAT!r}, got {meta.get('format')!r}")
    for name, kind in (("key", str), ("scene_id", str), ("n_views", int), ("n_points", int), ("files", dict)):
        if not isinstance(meta.get(name), kind):
            raise DataError(path, name, f"missing or not a {kind.__name__}")
    return meta


def load_lattice(directory: str | Path, key: str | None = None, level_gap: float = 0.5, mmap: bool = True,
                 verify: bool = False) -> FeatureLattice:
    """The lattice stored in a folder (memory-mapped); DataError naming the file and field if it is not the one asked for."""
    directory = Path(directory)
    meta = read_lattice_meta(directory)
    meta_path = directory / META_FILE
    if key is not None and meta["key"] != key:
        raise DataError(meta_path, "key", f"lattice is {meta['key']!r}, expected {key!r}")
    arrays = {}
    for name in ("points", "rgb", "depth"):
        info = meta["files"].get(name)
        path = directory / f"{name}.npy"
        if not isinstance(info, dict):
            raise DataError(meta_path, f"files.{name}", "missing")
        try:
            a = np.load(path, mmap_mode="r" if mmap else None, allow_pickle=False)
        except (OSError, ValueError, EOFError) as exc:
            raise DataError(path, name, f"unreadable: {exc}") from None
        if list(a.shape) != info.get("shape") or np.dtype(a.dtype).str != info.get("dtype"):
            raise DataError(path, name, f"{a.dtype} {a.shape} does not match meta.json {info.get('dtype')} {info.get('shape')}")
        if verify and hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest() != info.get("sha256"):
            raise DataError(path, name, "sha256 does not match meta.json")
        arrays[name] = a
    try:
        spacing = meta.get("spec", {}).get("spacing") if isinstance(meta.get("spec"), dict) else None
        if spacing is not None and not (isinstance(spacing, (int, float)) and spacing > 0):
            raise DataError(meta_path, "spec.spacing", f"expected a positive number, got {spacing!r}")
        return FeatureLattice(meta["scene_id"], np.array(arrays["points"]), arrays["rgb"], arrays["depth"], meta["n_views"],
                              level_gap, meta["key"], directory, spacing)
    except ValueError as exc:
        raise DataError(meta_path, "files", str(exc)) from None


# ------------------------------------------------------------------------------------------------ building
def encode_lattice(points: np.ndarray, renderer: Renderer, encoder: PanoramaEncoder, spec: LatticeSpec,
                   progress: bool = True, desc: str = "lattice") -> dict[str, np.ndarray]:
    """float16 (P, 2n, D) features of every world direction at every point (2 panoramas / point, batched)."""
    n_views, n_dir = spec.n_views, spec.n_directions
    dims = encoder.dims
    out = {m: np.zeros((len(points), n_dir, dims[m]), np.float16) for m in MODALITIES}
    headings = [(parity, lattice_heading(parity, n_dir), view_directions(parity, n_views)) for parity in (0, 1)]
    batch = int(spec.lattice.batch_panoramas)
    per_call = max(1, batch // 2)  # points per encoder call (2 panoramas each)
    with tqdm(total=len(points), desc=desc, unit="pt", disable=not progress, leave=False) as bar:
        for start in range(0, len(points), per_call):
            chunk = points[start:start + per_call]
            panos = [renderer.render_panorama(p, h, spec.camera_height) for p in chunk for _, h, _ in headings]
            feats = encoder.encode_batch(panos)
            for n in range(len(chunk)):
                for parity, _, dirs in headings:
                    f = feats[2 * n + parity]
                    for m in MODALITIES:
                        out[m][start + n, dirs] = f[m]
            bar.update(len(chunk))
    for m in MODALITIES:
        if not np.all(np.isfinite(out[m])):
            raise ValueError(f"encode_lattice {desc}: {m} features overflow float16 (|x| > 65504) or are not finite")
    return out


class LatticeStore:
    """The lattices of one cache folder for one encoder and spec: loaded when stored, else built (resumable per house)."""

    def __init__(self, cache_dir: str | Path, encoder: PanoramaEncoder, spec: LatticeSpec = LatticeSpec(),
                 navmesh_cache_dir: str | Path | None = None, progress: bool = True):
        self.cache_dir = Path(cache_dir)
        self.encoder, self.spec, self.progress = encoder, spec, progress
        self.navmeshes = NavMeshCache(navmesh_cache_dir) if navmesh_cache_dir is not None else None
        self.code = lattice_code_version()
        self.stats = {"loaded": 0, "built": 0, "rebuilt_broken": 0}

    def key(self, scene: Scene) -> str:
        """Key of a house's lattice under this store's encoder and spec."""
        return lattice_key(scene, self.encoder.version, self.spec, self.code)

    def directory(self, scene: Scene) -> Path:
        """Folder a house's lattice lives in."""
        return lattice_dir(self.cache_dir, scene.scene_id, self.key(scene))

    def navmesh(self, scene: Scene) -> NavMesh:
        """The spec's NavMesh of a scene (through the NavMesh cache when the store has one)."""
        if self.navmeshes is not None:
            return self.navmeshes.get(scene, self.spec.agent, config=self.spec.navmesh)
        return NavMesh(scene, self.spec.agent, config=self.spec.navmesh)

    def load(self, scene: Scene) -> FeatureLattice | None:
        """The stored lattice of a house, or None (absent, incomplete or broken)."""
        directory = self.directory(scene)
        if not (directory / META_FILE).exists():
            return None
        try:
            return load_lattice(directory, directory.name, self.spec.lattice.level_gap)
        except DataError:
            self.stats["rebuilt_broken"] += 1
            return None

    def build(self, scene: Scene, navmesh: NavMesh | None = None) -> FeatureLattice:
        """Build, store and return a house's lattice (overwrites whatever is in its folder)."""
        t0 = time.perf_counter()
        key = self.key(scene)
        directory = lattice_dir(self.cache_dir, scene.scene_id, key)
        nm = navmesh if navmesh is not None else self.navmesh(scene)
        points = lattice_points(nm, self.spec.lattice.spacing, self.spec.lattice.islands)
        if len(points) == 0:
            raise ValueError(f"lattice {scene.scene_id}: no navigable lattice point at spacing {self.spec.lattice.spacing} m")
        for stale in directory.glob(".*.tmp"):  # temp files of a killed build of this house
            stale.unlink(missing_ok=True)
        renderer = Renderer(scene, self.spec.render)
        feats = encode_lattice(points, renderer, self.encoder, self.spec, self.progress, desc=f"lattice {scene.scene_id}")
        lattice = FeatureLattice(scene.scene_id, points, feats["rgb"], feats["depth"], self.spec.n_views, self.spec.lattice.level_gap, key)
        meta = {"encoder_version": self.encoder.version, "spec": self.spec.key_dict(), "code_version": self.code,
                "build_seconds": round(time.perf_counter() - t0, 3)}
        save_lattice(directory, lattice, meta)
        self.stats["built"] += 1
        return load_lattice(directory, key, self.spec.lattice.level_gap)

    def get(self, scene: Scene) -> FeatureLattice:
        """The house's lattice: from disk when stored under the current key, else built now."""
        found = self.load(scene)
        log_cache_use(self.cache_dir, "feature_lattice", f"{cache_stem(scene.scene_id)}/{self.key(scene)}", found is not None)
        if found is not None:
            self.stats["loaded"] += 1
            return found
        return self.build(scene)

    def build_all(self, scene_ids: Iterable[str], scenes: Callable[[str], Scene]) -> dict[str, Path]:
        """Ensure every house has its lattice (houses already stored are skipped); {scene_id: folder}."""
        ids = list(scene_ids)
        out = {}
        for sid in tqdm(ids, desc="feature lattices", unit="house", disable=not self.progress):
            out[sid] = self.get(scenes(sid)).path  # type: ignore[assignment]
        return out


# ------------------------------------------------------------------------------------------------ observation sources
class ObservationSource(Protocol):
    """Panorama features of an agent pose in a scene."""

    def features(self, scene_id: str, position: Any, heading: float) -> PoseFeatures:
        """PoseFeatures answering the pose."""
        ...

    def observe(self, scene_id: str, position: Any, heading: float) -> Any:
        """factory(rgb=, depth=, position=, heading=) of the pose (PoseFeatures when the source has no factory)."""
        ...


class ExactObservations:
    """Render + encode at the pose (through a FeatureCache when given: the cm / 0.1 deg quantized pose)."""

    def __init__(self, scenes: Callable[[str], Scene], encoder: PanoramaEncoder, render: RenderConfig = RenderConfig(),
                 camera_height: float = R2R_AGENT.camera_height, cache: FeatureCache | None = None, factory: Factory | None = None,
                 max_renderers: int = 1):
        self.scenes, self.encoder, self.render_cfg, self.camera_height = scenes, encoder, render, float(camera_height)
        self.cache, self.factory, self.max_renderers = cache, factory, max(1, int(max_renderers))
        self._renderers: OrderedDict[str, Renderer] = OrderedDict()

    @classmethod
    def from_spec(cls, scenes: Callable[[str], Scene], encoder: PanoramaEncoder, spec: LatticeSpec, cache: FeatureCache | None = None,
                  factory: Factory | None = None) -> "ExactObservations":
        """The exact source with a lattice spec's render settings and camera height."""
        return cls(scenes, encoder, spec.render, spec.camera_height, cache, factory)

    def renderer(self, scene_id: str) -> Renderer:
        """The Renderer of a scene (the latest max_renderers kept)."""
        if scene_id not in self._renderers:
            self._renderers[scene_id] = Renderer(self.scenes(scene_id), self.render_cfg)
            while len(self._renderers) > self.max_renderers:
                self._renderers.popitem(last=False)
        self._renderers.move_to_end(scene_id)
        return self._renderers[scene_id]

    def features(self, scene_id: str, position: Any, heading: float) -> PoseFeatures:
        """Exact features of the pose."""
        p, h = _pose(position, heading)
        renderer = self.renderer(scene_id)
        render = lambda pos, hd: renderer.render_panorama(pos, hd, self.camera_height)  # noqa: E731
        if self.cache is None:
            f, sp, sh = self.encoder.encode(render(p, h)), p.copy(), h
        else:
            f = cached_panorama_features(self.cache, self.encoder, render, cache_stem(scene_id), p, h)
            sp, sh = dequantize_pose(*quantize_pose(p, h))
        return PoseFeatures(np.asarray(f["rgb"], np.float32), np.asarray(f["depth"], np.float32), p, h, sp, sh)

    def observe(self, scene_id: str, position: Any, heading: float) -> Any:
        """The observation (factory) of the pose."""
        return self.features(scene_id, position, heading).to(self.factory)


class LatticeObservations:
    """Nearest-lattice-pose features from per-house FeatureLattices (the latest max_houses kept open)."""

    def __init__(self, lattices: Callable[[str], FeatureLattice], factory: Factory | None = None, max_houses: int = 8):
        self.lattices, self.factory, self.max_houses = lattices, factory, max(1, int(max_houses))
        self._open: OrderedDict[str, FeatureLattice] = OrderedDict()

    @classmethod
    def from_store(cls, store: LatticeStore, scenes: Callable[[str], Scene], factory: Factory | None = None,
                   max_houses: int = 8) -> "LatticeObservations":
        """Lattices of a store, loaded (or built) on first use of each house."""
        return cls(lambda sid: store.get(scenes(sid)), factory, max_houses)

    def lattice(self, scene_id: str) -> FeatureLattice:
        """The lattice of a house."""
        if scene_id not in self._open:
            self._open[scene_id] = self.lattices(scene_id)
            while len(self._open) > self.max_houses:
                self._open.popitem(last=False)
        self._open.move_to_end(scene_id)
        return self._open[scene_id]

    def features(self, scene_id: str, position: Any, heading: float) -> PoseFeatures:
        """Lattice features of the pose (source_* = the lattice pose used)."""
        return self.lattice(scene_id).lookup(position, heading)

    def observe(self, scene_id: str, position: Any, heading: float) -> Any:
        """The observation (factory) of the pose."""
        return self.features(scene_id, position, heading).to(self.factory)
