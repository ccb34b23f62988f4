"""Geodesic distance by fast marching on the navigability grid (cached per goal) and shortest paths."""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import skfmm

from vlnrepro.environment.navmesh import NavMesh

_NEIGHBOURS = [(-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)]


@dataclass(frozen=True)
class GeodesicConfig:
    """Field cache and snapping tolerances."""

    cache_size: int = 64  # distance fields kept (LRU)
    goal_quantum: float = 0.01  # goals are rounded to this (metres) for caching
    snap_distance: float = 0.5  # off-map points are snapped onto the map if at most this far (else: inf)
    fmm_order: int = 2


class DistanceField:
    """Geodesic distance (metres) to one goal, over the bounding box of the goal's island; inf elsewhere."""

    def __init__(self, navmesh: NavMesh, goal: np.ndarray, goal_cell: tuple[int, int], island: int, order: int = 2):
        self.navmesh, self.goal, self.island = navmesh, np.asarray(goal, np.float64), island
        rows, cols = np.nonzero(navmesh.islands == island)
        self.i0, self.j0 = max(int(rows.min()) - 1, 0), max(int(cols.min()) - 1, 0)
        i1, j1 = min(int(rows.max()) + 2, navmesh.shape[0]), min(int(cols.max()) + 2, navmesh.shape[1])
        on_island = navmesh.islands[self.i0:i1, self.j0:j1] == island
        centres = navmesh.cell_centres()[self.i0:i1, self.j0:j1]
        euclid = np.hypot(centres[..., 0] - goal[0], centres[..., 1] - goal[2])
        gi, gj = goal_cell[0] - self.i0, goal_cell[1] - self.j0
        r0 = float(euclid[gi, gj]) + 0.5 * navmesh.cell
        phi = np.ma.MaskedArray(euclid - r0, mask=~on_island)
        try:
            dist = np.ma.filled(skfmm.distance(phi, dx=navmesh.cell, order=order), np.inf) + r0
        except ValueError:  # a tiny island (e.g. one cell) has no zero contour: straight-line distances there
            dist = euclid
        self.values = np.where(on_island, dist, np.inf)
        self.values[~np.isfinite(self.values)] = np.inf
        self.goal_cell = (gi, gj)
        self._next: np.ndarray | None = None

    def at(self, x: float, z: float) -> float:
        """Bilinear interpolation over the reachable cells around (x, z); NaN if none is reachable."""
        nm = self.navmesh
        fx = (x - nm.origin[0]) / nm.cell - 0.5 - self.j0
        fz = (z - nm.origin[1]) / nm.cell - 0.5 - self.i0
        j, i = math.floor(fx), math.floor(fz)
        tx, tz = fx - j, fz - i
        v = self.values
        h, w = v.shape
        num = den = 0.0
        for di, dj, wt in ((0, 0, (1 - tx) * (1 - tz)), (0, 1, tx * (1 - tz)), (1, 0, (1 - tx) * tz), (1, 1, tx * tz)):
            ii, jj = i + di, j + dj
            if 0 <= ii < h and 0 <= jj < w and wt > 0:
                val = v[ii, jj]
                if val != math.inf:
                    num += wt * val
                    den += wt
        return num / den if den > 0 else math.nan

    def next_cell(self) -> np.ndarray:
        """(h, w) flat index of each cell's steepest-descent 8-neighbour (itself at a minimum), no corner cutting."""
        if self._next is None:
            v = self.values
            h, w = v.shape
            pad = np.pad(v, 1, constant_values=np.inf)
            best = v.copy()
            idx = np.arange(h * w).reshape(h, w)
            nxt = idx.copy()
            for di, dj in _NEIGHBOURS:
                cand = pad[1 + di:1 + di + h, 1 + dj:1 + dj + w].copy()
                if di and dj:  # diagonal: both axis neighbours must be reachable
                    blocked = ~np.isfinite(pad[1 + di:1 + di + h, 1:1 + w]) | ~np.isfinite(pad[1:1 + h, 1 + dj:1 + dj + w])
                    cand[blocked] = np.inf
                better = cand < best - 1e-12
                best = np.where(better, cand, best)
                nxt = np.where(better, idx + di * w + dj, nxt)
            self._next = nxt
        return self._next

    def descend(self, i: int, j: int, max_cells: int | None = None) -> np.ndarray:
        """Cells (N, 2) in full-grid indices from cell (i, j) (crop-local) down to the field's minimum."""
        nxt = self.next_cell().ravel()
        w = self.values.shape[1]
        cur, out = i * w + j, [i * w + j]
        for _ in range(nxt.size if max_cells is None else max_cells - 1):
            n = int(nxt[cur])
            if n == cur:
                break
            out.append(n)
            cur = n
        flat = np.array(out)
        return np.stack([flat // w + self.i0, flat % w + self.j0], axis=1)


class Geodesic:
    """Geodesic distances and shortest paths on one NavMesh, with an LRU cache of distance fields per goal."""

    def __init__(self, navmesh: NavMesh, config: GeodesicConfig = GeodesicConfig()):
        self.navmesh, self.config = navmesh, config
        self._cache: OrderedDict[tuple, DistanceField | None] = OrderedDict()

    def _locate(self, p: np.ndarray) -> tuple[np.ndarray, int] | None:
        """(point on the map, island) for p, snapping when p is off the map by <= snap_distance; None otherwise."""
        nm = self.navmesh
        isl = nm.island_of(p)
        if isl >= 0:
            return p, isl
        s = nm.snap(p)
        if math.hypot(s[0] - p[0], s[2] - p[2]) > self.config.snap_distance or not abs(s[1] - p[1]) <= nm.config.y_tolerance:
            return None
        return s, nm.island_of(s)

    def field(self, goal: np.ndarray) -> DistanceField | None:
        """Cached distance field to `goal` (None when the goal is off the map)."""
        q = self.config.goal_quantum
        key = (self.navmesh.scene_id, round(float(goal[0]) / q), round(float(goal[1]) / q), round(float(goal[2]) / q))
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        g = np.array(key[1:], np.float64) * q
        loc = self._locate(g)
        fld = None
        if loc is not None:
            p, isl = loc
            cell = self.navmesh.world_to_grid(p)
            if self.navmesh.islands[cell[0], cell[1]] != isl:
                cell = self.navmesh.world_to_grid(self.navmesh.snap(p, island=isl))
            fld = DistanceField(self.navmesh, p, (int(cell[0]), int(cell[1])), isl, self.config.fmm_order)
        self._cache[key] = fld
        if len(self._cache) > self.config.cache_size:
            self._cache.popitem(last=False)
        return fld

    def distance(self, a: np.ndarray, b: np.ndarray) -> float:
        """Geodesic distance (metres) from a to b; inf when unreachable or off the map."""
        fld = self.field(b)
        if fld is None:
            return math.inf
        return self.distance_to_field(a, fld)

    def distance_to_field(self, a: np.ndarray, fld: DistanceField) -> float:
        """Distance from a to the goal of a cached field (inf when unreachable)."""
        a = np.asarray(a, np.float64)
        nm = self.navmesh
        if nm.island_of(a) == fld.island:
            v = fld.at(a[0], a[2])
            if v == v:
                return v
        loc = self._locate(a)
        if loc is None or loc[1] != fld.island:
            return math.inf
        p = nm.snap(loc[0], island=fld.island)
        v = fld.at(p[0], p[2])
        return v if v == v else math.inf

    def distances(self, points: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Geodesic distances from many points (N, 3) to b."""
        fld = self.field(b)
        if fld is None:
            return np.full(len(points), np.inf)
        return np.array([self.distance_to_field(p, fld) for p in np.asarray(points, np.float64)])

    def shortest_path(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Shortest path polyline (N, 3) from a to b (snapped onto the map); empty (0, 3) when unreachable."""
        fld = self.field(b)
        a = np.asarray(a, np.float64)
        if fld is None or not math.isfinite(self.distance_to_field(a, fld)):
            return np.zeros((0, 3))
        nm = self.navmesh
        start = a if nm.island_of(a) == fld.island and nm.is_navigable(a) else nm.snap(a, island=fld.island)
        start = np.array([start[0], float(nm.floor_height(start)), start[2]])
        cell = nm.world_to_grid(start)
        if nm.islands[cell[0], cell[1]] != fld.island:
            cell = nm.world_to_grid(nm.snap(start, island=fld.island))
        cells = fld.descend(int(cell[0]) - fld.i0, int(cell[1]) - fld.j0)
        pts = np.concatenate([start[None], nm.grid_to_world(cells), fld.goal[None]])
        pts[-1, 1] = nm.floor_height(pts[-1])
        return self.string_pull(pts)

    def string_pull(self, pts: np.ndarray) -> np.ndarray:
        """Drop polyline vertices while the straight segment stays unobstructed (greedy forward scan)."""
        nm = self.navmesh
        out = [pts[0]]
        anchor, n = 0, len(pts)
        while anchor < n - 1:
            k = anchor + 1
            step = 1
            best = k
            while k < n:  # grow the look-ahead geometrically, then fall back to the last visible vertex
                if nm.unobstructed(pts[anchor], pts[k]):
                    best = k
                    k += step
                    step *= 2
                else:
                    break
            lo, hi = best, min(k, n - 1)
            while hi - lo > 1:  # refine between the last visible and the first hidden vertex
                mid = (lo + hi) // 2
                if nm.unobstructed(pts[anchor], pts[mid]):
                    lo = mid
                else:
                    hi = mid
            if hi != lo and hi < n and nm.unobstructed(pts[anchor], pts[hi]):
                lo = hi
            out.append(pts[lo])
            anchor = lo
        path = np.array(out)
        keep = np.ones(len(path), bool)
        keep[1:] = np.linalg.norm(np.diff(path, axis=0), axis=1) > 1e-9
        return path[keep]


def path_length(path: np.ndarray) -> float:
    """Length of a polyline (N, 3)."""
    return float(np.linalg.norm(np.diff(np.asarray(path), axis=0), axis=1).sum()) if len(path) > 1 else 0.0
