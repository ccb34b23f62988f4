"""Navigability: a top-down grid of walkable floor at the agent's height and radius, its islands and clearance.

Construction (all vectorised, once per scene and agent):
1. Floor: one downward ray per cell centre, with every hit recorded (Embree, repeated casting). A column's
   floor is the LOWEST near-horizontal surface with at least `agent.height` free space above it (the next
   surface more than 1 cm higher). Under a table the table top wins, so table tops form small islands,
   as in Habitat navmeshes.
2. Obstacles: the triangles are sampled on a lattice (spacing cell/2); a sample is an obstacle for an agent
   standing at floor height f if f + step_height < y <= f + height. Floors are grouped into levels of
   step_height/2; for each level, columns without a floor within +-step_height (ledges, holes) are
   obstacles too.
3. Clearance: distance (metres, x-z plane) from each cell centre to the nearest obstacle of its level, made
   conservative by the sampling error, clipped to `max_clearance`. Continuous queries interpolate it
   bilinearly (a distance field is 1-Lipschitz, so this is accurate to a few mm).
4. Navigable = clearance >= agent radius (the cylinder fits); islands = 4-connected components.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from vlnrepro.environment.agent import R2R_AGENT, AgentConfig
from vlnrepro.scenes.scene import Scene


@dataclass(frozen=True)
class NavMeshConfig:
    """Grid construction parameters."""

    cell: float = 0.05  # grid cell (metres)
    max_slope_deg: float = 45.0  # steeper surfaces are never floor
    y_range: tuple[float, float] | None = None  # only floors with y in this range (one storey of a multi-level mesh)
    y_tolerance: float = 0.5  # a point is on the map only within this height of the floor below it
    max_clearance: float = 1.0  # clearance field is clipped here (metres)
    max_hits: int = 64  # surfaces recorded per downward ray


def _embree_scene(triangles: np.ndarray):
    """An Embree scene of (F, 3, 3) triangles."""
    from embreex import rtcore_scene as rtcs
    from embreex.mesh_construction import TriangleMesh

    scene = rtcs.EmbreeScene()
    TriangleMesh(scene, np.ascontiguousarray(triangles, dtype=np.float32))
    return scene


def downward_hits(triangles: np.ndarray, face_normals: np.ndarray, xz: np.ndarray, max_hits: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """All surfaces hit by vertical rays cast down at points xz (N, 2): heights and |normal_y|, (K, N), NaN padded."""
    n = len(xz)
    top = float(triangles[..., 1].max()) + 1.0
    scene = _embree_scene(triangles)
    org_y = np.full(n, top, np.float64)
    active = np.arange(n)
    ys, nys = [], []
    for _ in range(max_hits):
        if active.size == 0:
            break
        org = np.stack([xz[active, 0], org_y[active], xz[active, 1]], axis=1).astype(np.float32)
        dirs = np.tile(np.array([[0.0, -1.0, 0.0]], np.float32), (len(active), 1))
        res = scene.run(org, dirs, output=1)
        hit = res["primID"] >= 0
        y_row = np.full(n, np.nan)
        ny_row = np.full(n, np.nan)
        idx = active[hit]
        prim = res["primID"][hit]
        y_hit = org[hit, 1].astype(np.float64) - res["tfar"][hit].astype(np.float64)
        nrm, v0 = face_normals[prim], triangles[prim, 0]
        flat = np.abs(nrm[:, 1]) > 1e-3  # exact height on the triangle's plane (Embree works in float32)
        x, z = xz[idx, 0], xz[idx, 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            y_plane = v0[:, 1] - (nrm[:, 0] * (x - v0[:, 0]) + nrm[:, 2] * (z - v0[:, 2])) / nrm[:, 1]
        y_hit = np.where(flat & (np.abs(y_plane - y_hit) < 1e-3), y_plane, y_hit)
        y_row[idx] = y_hit
        ny_row[idx] = np.abs(nrm[:, 1])
        ys.append(y_row)
        nys.append(ny_row)
        org_y[idx] = y_hit - 1e-4
        active = idx
    if not ys:
        return np.full((0, n), np.nan), np.full((0, n), np.nan)
    return np.array(ys), np.array(nys)


def select_floor(ys: np.ndarray, nys: np.ndarray, height: float, max_slope_deg: float, y_range: tuple[float, float] | None) -> np.ndarray:
    """Per column, the lowest near-horizontal surface with `height` of free space above it (NaN if none)."""
    k_hits, n = ys.shape
    floor = np.full(n, np.nan)
    cos_slope = math.cos(math.radians(max_slope_deg))
    for k in range(k_hits):
        y = ys[k]
        cand = np.isfinite(y) & (nys[k] >= cos_slope)
        if y_range is not None:
            cand &= (y >= y_range[0]) & (y <= y_range[1])
        if not cand.any():
            continue
        above = ys[:k]
        with np.errstate(invalid="ignore"):
            ceil = np.where(above > y + 0.01, above, np.inf).min(axis=0) if k else np.full(n, np.inf)
        ok = cand & (ceil - y >= height)
        floor[ok] = y[ok]  # later (lower) hits overwrite earlier ones
    return floor


def surface_samples(triangles: np.ndarray, spacing: float) -> np.ndarray:
    """Points covering every triangle: a lattice along its two shorter edges, cells at most `spacing` a side; (P, 3)."""
    if len(triangles) == 0:
        return np.zeros((0, 3))
    tri = np.asarray(triangles, np.float64)
    longest = np.argmax(np.linalg.norm(tri[:, [1, 2, 0]] - tri, axis=2), axis=1)  # edge k joins v_k, v_k+1
    apex = (longest + 2) % 3  # the vertex opposite the longest edge has the largest angle
    rows = np.arange(len(tri))[:, None]
    tri = tri[rows, (apex[:, None] + np.arange(3)[None]) % 3]
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    n1 = np.maximum(1, np.ceil(np.linalg.norm(e1, axis=1) / spacing)).astype(np.int64)
    n2 = np.maximum(1, np.ceil(np.linalg.norm(e2, axis=1) / spacing)).astype(np.int64)
    pairs, inverse = np.unique(np.stack([n1, n2], axis=1), axis=0, return_inverse=True)
    out = []
    for g, (k1, k2) in enumerate(pairs):
        sel = inverse.ravel() == g
        a, b = np.meshgrid(np.arange(k1 + 1) / k1, np.arange(k2 + 1) / k2, indexing="ij")
        keep = a + b <= 1 + 1e-9
        a, b = a[keep], b[keep]
        pts = tri[sel, 0][:, None] + a[None, :, None] * e1[sel][:, None] + b[None, :, None] * e2[sel][:, None]
        out.append(pts.reshape(-1, 3))
    return np.concatenate(out)


def edge_samples(triangles: np.ndarray, spacing: float) -> np.ndarray:
    """Points along every triangle edge, at most `spacing` apart; (P, 3)."""
    if len(triangles) == 0:
        return np.zeros((0, 3))
    tri = np.asarray(triangles, np.float64)
    a = tri.reshape(-1, 3)
    b = tri[:, [1, 2, 0]].reshape(-1, 3)
    n = np.maximum(1, np.ceil(np.linalg.norm(b - a, axis=1) / spacing)).astype(int)
    out = []
    for k in np.unique(n):
        sel = n == k
        t = np.arange(k) / k
        out.append((a[sel, None] + t[None, :, None] * (b[sel] - a[sel])[:, None]).reshape(-1, 3))
    return np.concatenate(out)


def column_bits(points: np.ndarray, resolution: float, y_lo: float, dy: float) -> tuple[np.ndarray, np.ndarray]:
    """Group points into x-z squares of `resolution`: (M, 2) square centres, (M,) uint64 masks of occupied y bins."""
    if len(points) == 0:
        return np.zeros((0, 2)), np.zeros(0, np.uint64)
    kx = np.floor(points[:, 0] / resolution).astype(np.int64)
    kz = np.floor(points[:, 2] / resolution).astype(np.int64)
    yb = np.clip(np.floor((points[:, 1] - y_lo) / dy), 0, 63).astype(np.uint64)
    key = (kx - kx.min()) * (int(kz.max() - kz.min()) + 1) + (kz - kz.min())
    order = np.argsort(key, kind="stable")
    key, yb = key[order], yb[order]
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    bits = np.bitwise_or.reduceat(np.left_shift(np.uint64(1), yb), starts)
    first = order[starts]
    centres = np.stack([(kx[first] + 0.5) * resolution, (kz[first] + 0.5) * resolution], axis=1)
    return centres, bits


def band_mask(lo: float, hi: float, y_lo: float, dy: float) -> np.uint64:
    """uint64 mask of the y bins that intersect (lo, hi]."""
    b0 = int(np.clip(math.floor((lo - y_lo) / dy), 0, 63))
    b1 = int(np.clip(math.floor((hi - y_lo) / dy), 0, 63))
    if hi <= y_lo or lo >= y_lo + 64 * dy:
        return np.uint64(0)
    return np.uint64(sum(1 << k for k in range(b0, b1 + 1)))


class NavMesh:
    """Top-down navigability grid for one scene and one agent. Row i <-> z, column j <-> x."""

    def __init__(self, scene: Scene, agent: AgentConfig = R2R_AGENT, cell: float = 0.05, config: NavMeshConfig | None = None):
        cfg = config if config is not None else NavMeshConfig(cell=cell)
        if config is not None and cell != cfg.cell and cell != 0.05:
            raise ValueError(f"NavMesh: cell={cell} disagrees with config.cell={cfg.cell}")
        self.scene_id, self.agent, self.config = scene.scene_id, agent, cfg
        self.cell = cfg.cell
        lo, hi = scene.bounds
        self.origin = np.array([lo[0] - self.cell, lo[2] - self.cell])  # (x0, z0) of the grid corner
        self.shape = (int(math.ceil((hi[2] - lo[2]) / self.cell)) + 2, int(math.ceil((hi[0] - lo[0]) / self.cell)) + 2)
        triangles = np.asarray(scene.mesh.triangles, np.float64)
        normals = np.asarray(scene.mesh.face_normals, np.float64)
        self.floor = self._build_floor(triangles, normals)
        self.level_bin = max(agent.step_height / 2, 1e-3)
        self.clearance = self._build_clearance(triangles)
        self.navigable = self.clearance >= agent.radius
        self.islands, n_islands = ndimage.label(self.navigable)
        self.islands = self.islands.astype(np.int32) - 1  # -1 = not navigable
        self.island_sizes = np.bincount(self.islands[self.navigable], minlength=n_islands)
        self._snap_index: dict[int | None, np.ndarray] = {}

    # ---------------------------------------------------------------- construction
    def cell_centres(self) -> np.ndarray:
        """(nz, nx, 2) x-z coordinates of all cell centres."""
        zs = self.origin[1] + (np.arange(self.shape[0]) + 0.5) * self.cell
        xs = self.origin[0] + (np.arange(self.shape[1]) + 0.5) * self.cell
        zz, xx = np.meshgrid(zs, xs, indexing="ij")
        return np.stack([xx, zz], axis=-1)

    def _build_floor(self, triangles: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """(nz, nx) floor height per column (NaN: no walkable floor)."""
        xz = self.cell_centres().reshape(-1, 2)
        ys, nys = downward_hits(triangles, normals, xz, self.config.max_hits)
        floor = select_floor(ys, nys, self.agent.height, self.config.max_slope_deg, self.config.y_range)
        return floor.reshape(self.shape)

    def _build_clearance(self, triangles: np.ndarray) -> np.ndarray:
        """(nz, nx) float32 conservative distance from each floor cell to the nearest obstacle of its level."""
        agent, cfg = self.agent, self.config
        has_floor = np.isfinite(self.floor)
        clearance = np.zeros(self.shape, np.float32)
        if not has_floor.any():
            return clearance
        level = np.full(self.shape, np.iinfo(np.int32).min, np.int64)
        level[has_floor] = np.round(self.floor[has_floor] / self.level_bin).astype(np.int64)
        levels = np.unique(level[has_floor])
        y_lo = levels.min() * self.level_bin + agent.step_height - self.level_bin
        y_hi = levels.max() * self.level_bin + agent.height + self.level_bin
        tri_y = triangles[..., 1]
        relevant = triangles[(tri_y.max(axis=1) > y_lo) & (tri_y.min(axis=1) <= y_hi)]
        pts = np.concatenate([edge_samples(relevant, self.cell / 2), surface_samples(relevant, self.cell)])
        pts = pts[(pts[:, 1] > y_lo) & (pts[:, 1] <= y_hi)]
        dy = max(0.02, (y_hi - y_lo) / 63)
        res = self.cell / 4
        cols, bits = column_bits(pts, res, y_lo, dy)
        centres = self.cell_centres()
        # error of a column centre vs. the true surface: column quantisation + along-edge / interior spacing
        surf_err = res / math.sqrt(2) + self.cell / 4
        for lev in levels:
            f = lev * self.level_bin
            cells = level == lev
            q = centres[cells]
            d = np.full(len(q), cfg.max_clearance)
            mask = band_mask(f + agent.step_height, f + agent.height, y_lo, dy)
            reach = cfg.max_clearance + surf_err
            lo_q, hi_q = q.min(axis=0) - reach, q.max(axis=0) + reach
            near = (cols[:, 0] >= lo_q[0]) & (cols[:, 0] <= hi_q[0]) & (cols[:, 1] >= lo_q[1]) & (cols[:, 1] <= hi_q[1])
            obstacles = cols[near & ((bits & mask) != 0)]
            if len(obstacles):
                d_s, _ = cKDTree(obstacles).query(q, distance_upper_bound=cfg.max_clearance + surf_err)
                d = np.minimum(d, d_s - surf_err)
            ok = has_floor & (np.abs(self.floor - f) <= agent.step_height)
            ledge = ~ok & ndimage.binary_dilation(ok, structure=np.ones((3, 3), bool))
            if ledge.any():
                d_l, _ = cKDTree(centres[ledge]).query(q, distance_upper_bound=cfg.max_clearance + self.cell)
                d = np.minimum(d, d_l - self.cell / 2)
            clearance[cells] = np.clip(d, 0.0, cfg.max_clearance)
        return clearance

    # ---------------------------------------------------------------- coordinates
    def world_to_grid(self, p: np.ndarray) -> np.ndarray:
        """Integer (i, j) = (row from z, column from x) of world point(s) (..., 3); may lie outside the grid."""
        p = np.asarray(p, np.float64)
        j = np.floor((p[..., 0] - self.origin[0]) / self.cell).astype(np.int64)
        i = np.floor((p[..., 2] - self.origin[1]) / self.cell).astype(np.int64)
        return np.stack([i, j], axis=-1)

    def grid_to_world(self, ij: np.ndarray) -> np.ndarray:
        """World point(s) (..., 3) at the centre of cell(s) (..., 2), y = floor height (NaN if none)."""
        ij = np.asarray(ij, np.int64)
        i, j = ij[..., 0], ij[..., 1]
        x = self.origin[0] + (j + 0.5) * self.cell
        z = self.origin[1] + (i + 0.5) * self.cell
        inside = (i >= 0) & (i < self.shape[0]) & (j >= 0) & (j < self.shape[1])
        y = np.where(inside, self.floor[np.minimum(np.maximum(i, 0), self.shape[0] - 1), np.minimum(np.maximum(j, 0), self.shape[1] - 1)], np.nan)
        return np.stack([x, y, z], axis=-1)

    def cell_of(self, x: float, z: float) -> tuple[int, int] | None:
        """(i, j) of the cell containing world (x, z), or None outside the grid (scalar fast path)."""
        i = math.floor((z - self.origin[1]) / self.cell)
        j = math.floor((x - self.origin[0]) / self.cell)
        return (i, j) if 0 <= i < self.shape[0] and 0 <= j < self.shape[1] else None

    def _cell_lookup(self, p: np.ndarray, grid: np.ndarray, fill):
        """Value of `grid` at the cell containing each point (fill outside)."""
        p = np.asarray(p, np.float64)
        if p.ndim == 1:
            c = self.cell_of(float(p[0]), float(p[2]))
            return fill if c is None else grid[c]
        ij = self.world_to_grid(p)
        i, j = ij[..., 0], ij[..., 1]
        inside = (i >= 0) & (i < self.shape[0]) & (j >= 0) & (j < self.shape[1])
        return np.where(inside, grid[np.minimum(np.maximum(i, 0), self.shape[0] - 1), np.minimum(np.maximum(j, 0), self.shape[1] - 1)], fill)

    def floor_height(self, p: np.ndarray) -> np.ndarray:
        """Floor height under point(s) (..., 3) (NaN off the map)."""
        return self._cell_lookup(p, self.floor, np.nan)

    # ---------------------------------------------------------------- queries
    @cached_property
    def _clearance_padded(self) -> np.ndarray:
        """Clearance with a 2-cell border of zeros, flattened float64 (for fast bilinear lookups)."""
        return np.pad(self.clearance.astype(np.float64), 2).ravel()

    def clearance_at(self, xz: np.ndarray) -> np.ndarray:
        """Bilinearly interpolated clearance (metres) at x-z point(s) (..., 2); 0 outside the grid."""
        xz = np.asarray(xz, np.float64)
        fx = (xz[..., 0] - self.origin[0]) * (1.0 / self.cell) - 0.5
        fz = (xz[..., 1] - self.origin[1]) * (1.0 / self.cell) - 0.5
        j0, i0 = np.floor(fx), np.floor(fz)
        tx, tz = fx - j0, fz - i0
        nz, nx = self.shape
        w = nx + 4
        idx = (np.clip(i0, -2, nz).astype(np.int64) + 2) * w + np.clip(j0, -2, nx).astype(np.int64) + 2
        c = self._clearance_padded
        top = c[idx] + (c[idx + 1] - c[idx]) * tx
        bottom = c[idx + w] + (c[idx + w + 1] - c[idx + w]) * tx
        return top + (bottom - top) * tz

    def is_navigable(self, p: np.ndarray, radius: float | None = None) -> np.ndarray | bool:
        """Whether the agent cylinder fits at point(s) (..., 3) standing on the floor (within y_tolerance)."""
        p = np.asarray(p, np.float64)
        r = self.agent.radius if radius is None else radius
        ok = self.clearance_at(p[..., [0, 2]]) >= r
        with np.errstate(invalid="ignore"):
            ok &= np.abs(p[..., 1] - self.floor_height(p)) <= self.config.y_tolerance
        return bool(ok) if ok.ndim == 0 else ok

    def island_of(self, p: np.ndarray) -> int:
        """Island id of the cell under p, or -1 when p is not on a navigable cell (height checked)."""
        c = self.cell_of(float(p[0]), float(p[2]))
        if c is None:
            return -1
        isl = int(self.islands[c])
        if isl < 0 or not abs(float(p[1]) - float(self.floor[c])) <= self.config.y_tolerance:
            return -1
        return isl

    @property
    def largest_island(self) -> int:
        """Id of the island with the most cells (-1 if nothing is navigable)."""
        return int(np.argmax(self.island_sizes)) if len(self.island_sizes) else -1

    def island_area(self, island: int | None = None) -> float:
        """Area (m^2) of one island, or of all navigable cells when island is None."""
        n = int(self.navigable.sum()) if island is None else int(self.island_sizes[island])
        return n * self.cell**2

    def _nearest_index(self, island: int | None) -> np.ndarray:
        """(2, nz, nx) index of the nearest navigable cell (of `island`, if given) for every cell."""
        if island not in self._snap_index:
            mask = self.navigable if island is None else self.islands == island
            if not mask.any():
                raise ValueError(f"NavMesh {self.scene_id}: no navigable cell" + ("" if island is None else f" on island {island}"))
            _, idx = ndimage.distance_transform_edt(~mask, return_indices=True)
            self._snap_index[island] = idx
        return self._snap_index[island]

    def snap(self, p: np.ndarray, island: int | None = None) -> np.ndarray:
        """Nearest navigable point to p (p itself, on the floor, if already navigable [on `island`])."""
        p = np.asarray(p, np.float64)
        if self.is_navigable(p) and (island is None or self.island_of(p) == island):
            return np.array([p[0], float(self.floor_height(p)), p[2]])
        ij = np.clip(self.world_to_grid(p), 0, np.array(self.shape) - 1)
        idx = self._nearest_index(island)
        return self.grid_to_world(idx[:, ij[0], ij[1]])

    def sample_navigable(self, rng: np.random.Generator, n: int, island: int | None = None) -> np.ndarray:
        """n random navigable points (n, 3) on `island` (default: the largest island), uniform over its area."""
        isl = self.largest_island if island is None else island
        cells = np.argwhere(self.islands == isl)
        if len(cells) == 0:
            raise ValueError(f"NavMesh {self.scene_id}: island {isl} has no cells")
        pick = cells[rng.integers(0, len(cells), size=n)]
        pts = self.grid_to_world(pick)
        jitter = rng.uniform(-0.5, 0.5, size=(n, 2)) * self.cell
        moved = pts.copy()
        moved[:, [0, 2]] += jitter
        ok = self.is_navigable(moved) & (self._cell_lookup(moved, self.islands, -1) == isl)
        pts[ok] = moved[ok]
        pts[:, 1] = self.floor_height(pts)
        return pts

    def unobstructed(self, a: np.ndarray, b: np.ndarray, radius: float | None = None) -> bool:
        """Whether the agent cylinder can slide straight from a to b (every point, sampled at <= cell/2, fits)."""
        a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
        length = float(np.hypot(b[0] - a[0], b[2] - a[2]))
        n = int(math.ceil(length / (self.cell / 2))) + 1
        t = np.linspace(0.0, 1.0, max(n, 2))[:, None]
        xz = a[[0, 2]] * (1 - t) + b[[0, 2]] * t
        r = self.agent.radius if radius is None else radius
        return bool(np.all(self.clearance_at(xz) >= r))

    def ray_free_distances(self, p: np.ndarray, world_headings: np.ndarray, max_dist: float = 3.25, step: float = 0.25,
                           radius: float | None = None) -> np.ndarray:
        """Per world heading, the largest multiple of `step` (<= max_dist) the agent can travel straight from p.

        step=0 returns the continuous free distance (resolution cell/2). radius=0 tests raw geometry.
        """
        p = np.asarray(p, np.float64)
        h = np.asarray(world_headings, np.float64).reshape(-1)
        ds = self.cell / 2
        n = int(math.ceil(max_dist / ds))
        t = np.linspace(0.0, max_dist, n + 1)
        dirs = np.stack([-np.sin(h), -np.cos(h)], axis=1)
        xz = p[[0, 2]][None, None] + t[None, :, None] * dirs[:, None, :]
        r = self.agent.radius if radius is None else radius
        blocked = self.clearance_at(xz) < max(r, 1e-9)
        first = np.where(blocked.any(axis=1), blocked.argmax(axis=1), n + 1)
        free = np.where(first == 0, 0.0, t[np.clip(first - 1, 0, n)])
        free = np.where(first > n, max_dist, free)
        if step and step > 0:
            free = np.floor(free / step + 1e-9) * step
        return np.minimum(free, max_dist)

    def free_distance(self, p: np.ndarray, heading: float, max_dist: float = 3.25, step: float = 0.0) -> float:
        """Distance the agent can travel from p along world `heading` (multiples of `step` if step > 0)."""
        return float(self.ray_free_distances(p, np.array([heading]), max_dist, step)[0])

    # ---------------------------------------------------------------- plotting
    @property
    def extent(self) -> tuple[float, float, float, float]:
        """imshow extent (x0, x1, z1, z0) for the top-down image with origin='upper' (x right, z down)."""
        x0, z0 = self.origin
        return (x0, x0 + self.shape[1] * self.cell, z0 + self.shape[0] * self.cell, z0)

    def topdown_image(self) -> np.ndarray:
        """(nz, nx, 3) uint8 map: no floor dark, blocked floor grey, largest island white, other islands green."""
        img = np.full(self.shape + (3,), 60, np.uint8)
        img[np.isfinite(self.floor)] = (150, 150, 150)
        img[self.navigable] = (200, 225, 200)
        img[self.islands == self.largest_island] = (240, 240, 240)
        return img

    @cached_property
    def navigable_area(self) -> float:
        """Navigable area of the largest island (m^2)."""
        return self.island_area(self.largest_island) if self.largest_island >= 0 else 0.0
