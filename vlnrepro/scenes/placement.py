"""Furniture placement inside one rectangular room, keeping doors clear and the room walkable for the agent.

Every accepted piece keeps (i) a clear zone in front of each door and (ii) one connected walkable region that
contains every door: walkable = the interior eroded by the agent radius plus a margin, minus each blocking
object's footprint grown by the same amount, on a 5 cm grid (4-connected, so diagonal squeezes do not count).
Pockets larger than `max_pocket_m2` cut off from the doors are rejected too.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy import ndimage

from vlnrepro.scenes.furniture import CATEGORIES, MatFn, build
from vlnrepro.scenes.geometry import Part, rotation_y

# Inward normal (x, z) of the wall on each side; side index == quarter turns that face an object away from it.
SIDE_NORMALS = ((0, 1), (1, 0), (0, -1), (-1, 0))


@dataclass(eq=False)
class Placed:
    """One placed object: its parts (local frame), pose and world bounding box."""

    category: str
    color_name: str
    parts: list[Part]
    turns: int
    origin: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    blocks: bool
    side: int = -1  # wall it stands against, -1 = free-standing
    support: int = -1  # index of the object it stands on, -1 = floor


@dataclass(frozen=True)
class Rules:
    """Geometry of the walkability check and door clearance."""

    agent_radius: float = 0.18
    margin: float = 0.02
    cell: float = 0.05
    door_clearance: float = 1.0
    door_side_margin: float = 0.15
    narrow_gap: tuple[float, float] = (0.5, 0.9)
    max_pocket_m2: float = 0.1
    attempts: int = 16


def _turns_for(direction: tuple[int, int]) -> int:
    """Quarter turns that make an object's front (+z) face the (x, z) direction."""
    return {(0, 1): 0, (1, 0): 1, (0, -1): 2, (-1, 0): 3}[direction]


def _local_bbox(parts: list[Part]) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) of all part vertices."""
    v = np.concatenate([p.vertices for p in parts])
    return v.min(0), v.max(0)


@dataclass
class RoomPlanner:
    """Places objects in the interior rectangle [x0, x1] x [z0, z1] of one room."""

    x0: float
    z0: float
    x1: float
    z1: float
    doors: list[tuple[int, float, float]]  # (side, centre along the wall, width)
    rules: Rules
    rng: np.random.Generator
    mat: MatFn
    detail: int
    placed: list[Placed] = field(default_factory=list)

    def __post_init__(self) -> None:
        """Grid, wall erosion, door clear zones and door anchor cells."""
        r, c = self.rules.agent_radius + self.rules.margin, self.rules.cell
        self.xs = np.arange(self.x0 + c / 2, self.x1, c)
        self.zs = np.arange(self.z0 + c / 2, self.z1, c)
        X, Z = np.meshgrid(self.xs, self.zs, indexing="ij")
        self.blocked = (X < self.x0 + r) | (X > self.x1 - r) | (Z < self.z0 + r) | (Z > self.z1 - r)
        self.keepout: list[tuple[float, float, float, float]] = []
        self.anchors: list[tuple[int, int]] = []
        for side, center, width in self.doors:
            half = width / 2 + self.rules.door_side_margin
            self.keepout.append(self._wall_rect(side, center - half, center + half, self.rules.door_clearance))
            ax, az = self._wall_point(side, center, max(0.35, r + self.rules.cell))
            self.anchors.append((int(np.clip(np.searchsorted(self.xs, ax), 0, len(self.xs) - 1)), int(np.clip(np.searchsorted(self.zs, az), 0, len(self.zs) - 1))))

    # --- geometry helpers -------------------------------------------------------------------------------------
    def side_span(self, side: int) -> tuple[float, float]:
        """(lo, hi) of the wall on this side along its own direction."""
        return (self.x0, self.x1) if side % 2 == 0 else (self.z0, self.z1)

    def _wall_coord(self, side: int) -> float:
        """Coordinate of the wall's interior face on its normal axis."""
        return (self.z0, self.x0, self.z1, self.x1)[side]

    def _wall_point(self, side: int, along: float, depth: float) -> tuple[float, float]:
        """(x, z) at `along` on the wall of `side`, `depth` metres into the room."""
        nx, nz = SIDE_NORMALS[side]
        w = self._wall_coord(side)
        return (along, w + nz * depth) if side % 2 == 0 else (w + nx * depth, along)

    def _wall_rect(self, side: int, a: float, b: float, depth: float) -> tuple[float, float, float, float]:
        """(xmin, zmin, xmax, zmax) of a strip along a wall, `depth` into the room."""
        p, q = self._wall_point(side, a, 0.0), self._wall_point(side, b, depth)
        return min(p[0], q[0]), min(p[1], q[1]), max(p[0], q[0]), max(p[1], q[1])

    @property
    def area(self) -> float:
        """Interior floor area (m^2)."""
        return (self.x1 - self.x0) * (self.z1 - self.z0)

    # --- checks -------------------------------------------------------------------------------------------------
    def _fits(self, lo: np.ndarray, hi: np.ndarray, blocks: bool) -> bool:
        """Inside the room, and (for blocking objects) clear of door zones and other blocking objects."""
        eps = 1e-6
        if lo[0] < self.x0 - eps or lo[2] < self.z0 - eps or hi[0] > self.x1 + eps or hi[2] > self.z1 + eps:
            return False
        if not blocks:
            return True
        rects = self.keepout + [(p.lo[0] - 0.02, p.lo[2] - 0.02, p.hi[0] + 0.02, p.hi[2] + 0.02) for p in self.placed if p.blocks and p.support < 0]
        return not any(lo[0] < r[2] and hi[0] > r[0] and lo[2] < r[3] and hi[2] > r[1] for r in rects)

    def _grow(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Grid cells covered by a footprint grown by the agent radius plus margin."""
        r = self.rules.agent_radius + self.rules.margin
        mx = (self.xs > lo[0] - r) & (self.xs < hi[0] + r)
        mz = (self.zs > lo[2] - r) & (self.zs < hi[2] + r)
        return np.outer(mx, mz)

    def _walkable_ok(self, blocked: np.ndarray) -> bool:
        """All door anchors in one free component and no large cut-off pocket."""
        labels, n = ndimage.label(~blocked)
        ids = {int(labels[i, j]) for i, j in self.anchors}
        if 0 in ids or len(ids) != 1:
            return False
        main = ids.pop()
        sizes = np.bincount(labels.ravel(), minlength=n + 1)
        sizes[0], sizes[main] = 0, 0
        return bool(sizes.max(initial=0) * self.rules.cell**2 <= self.rules.max_pocket_m2)

    def try_add(self, category: str, color: str, parts: list[Part], turns: int, origin: np.ndarray, side: int = -1, support: int = -1) -> Placed | None:
        """Add the object at this pose if it fits and keeps the room walkable; return it or None."""
        llo, lhi = _local_bbox(parts)
        corners = np.array([[x, y, z] for x in (llo[0], lhi[0]) for y in (llo[1], lhi[1]) for z in (llo[2], lhi[2])])
        world = corners @ rotation_y(turns).T + origin
        lo, hi = world.min(0), world.max(0)
        blocks = CATEGORIES[category].blocks and support < 0
        if not self._fits(lo, hi, blocks):
            return None
        if blocks:
            trial = self.blocked | self._grow(lo, hi)
            if not self._walkable_ok(trial):
                return None
            self.blocked = trial
        obj = Placed(category, color, parts, turns, origin, lo, hi, CATEGORIES[category].blocks, side, support)
        self.placed.append(obj)
        return obj

    # --- placement rules ----------------------------------------------------------------------------------------
    def make(self, category: str, max_w: float = np.inf) -> tuple[str, list[Part]]:
        """Draw a colour and a size (width at most max_w) and build the object's parts (local frame)."""
        cat = CATEGORIES[category]
        color = cat.colors[int(self.rng.integers(len(cat.colors)))]
        w, d, h = (float(self.rng.uniform(*rng_)) for rng_ in (cat.w, cat.d, cat.h))
        w = min(w, max_w)
        return color, build(category, round(w, 3), round(d, 3), round(h, 3), color, self.mat, self.rng, self.detail)

    def _offsets(self, parts: list[Part], turns: int) -> tuple[np.ndarray, np.ndarray]:
        """World-frame (min, max) offsets of the object's bbox relative to its origin."""
        llo, lhi = _local_bbox(parts)
        corners = np.array([[x, 0, z] for x in (llo[0], lhi[0]) for z in (llo[2], lhi[2])]) @ rotation_y(turns).T
        return corners.min(0), corners.max(0)

    def against_wall(self, category: str, side: int, where: str = "any", gap: float = 0.0, color_parts: tuple[str, list[Part]] | None = None) -> Placed | None:
        """Put an object with its back to the wall on `side`; where = any | center | corner | (along value as str)."""
        color, parts = color_parts or self.make(category)
        omin, omax = self._offsets(parts, side)
        n_axis, u_axis = (2, 0) if side % 2 == 0 else (0, 2)
        lo, hi = self.side_span(side)
        half = (omax[u_axis] - omin[u_axis]) / 2
        if hi - lo < 2 * half:
            return None
        if where == "center":
            a = (lo + hi) / 2 + self.rng.uniform(-0.15, 0.15) * (hi - lo - 2 * half)
        elif where == "corner":
            a = lo + half + 0.02 if self.rng.random() < 0.5 else hi - half - 0.02
        elif where == "any":
            a = self.rng.uniform(lo + half, hi - half)
        else:
            a = float(np.clip(float(where), lo + half, hi - half))
        origin = np.zeros(3)
        wall, sign = self._wall_coord(side), SIDE_NORMALS[side][0] + SIDE_NORMALS[side][1]
        origin[n_axis] = wall + gap - omin[n_axis] if sign > 0 else wall - gap - omax[n_axis]
        origin[u_axis] = a - (omin[u_axis] + omax[u_axis]) / 2
        return self.try_add(category, color, parts, side, origin, side=side)

    def free(self, category: str, center: tuple[float, float], turns: int, color_parts: tuple[str, list[Part]] | None = None) -> Placed | None:
        """Free-standing object whose footprint is centred at (x, z)."""
        color, parts = color_parts or self.make(category)
        omin, omax = self._offsets(parts, turns)
        origin = np.array([center[0] - (omin[0] + omax[0]) / 2, 0.0, center[1] - (omin[2] + omax[2]) / 2])
        return self.try_add(category, color, parts, turns, origin)

    def on_top(self, category: str, base: Placed, along: float = 0.0) -> Placed | None:
        """Object standing on `base` (centred, `along` = offset along base's width), same orientation."""
        blo, bhi = _local_bbox(base.parts)
        color, parts = self.make(category, max_w=float(bhi[0] - blo[0]) - 0.04)
        omin, omax = self._offsets(parts, base.turns)
        cx, cz = (base.lo[0] + base.hi[0]) / 2, (base.lo[2] + base.hi[2]) / 2
        dx, dz = rotation_y(base.turns)[[0, 2], 0] * along
        origin = np.array([cx + dx - (omin[0] + omax[0]) / 2, base.hi[1], cz + dz - (omin[2] + omax[2]) / 2])
        return self.try_add(category, color, parts, base.turns, origin, support=self.placed.index(base))

    def in_front(self, category: str, base: Placed, gap: float, face_base: bool) -> Placed | None:
        """Object in front of `base` (along its facing direction) at `gap`, facing it or facing the same way."""
        color, parts = self.make(category)
        fx, fz = (int(round(v)) for v in rotation_y(base.turns)[[0, 2], 2])
        turns = _turns_for((-fx, -fz)) if face_base else base.turns
        omin, omax = self._offsets(parts, turns)
        cx, cz = (base.lo[0] + base.hi[0]) / 2, (base.lo[2] + base.hi[2]) / 2
        origin = np.zeros(3)
        if fx:
            origin[0] = (base.hi[0] + gap - omin[0]) if fx > 0 else (base.lo[0] - gap - omax[0])
            origin[2] = cz - (omin[2] + omax[2]) / 2
        else:
            origin[2] = (base.hi[2] + gap - omin[2]) if fz > 0 else (base.lo[2] - gap - omax[2])
            origin[0] = cx - (omin[0] + omax[0]) / 2
        return self.try_add(category, color, parts, turns, origin)

    def around(self, category: str, table: Placed, max_n: int) -> list[Placed]:
        """Chairs on the sides of a table, each facing it."""
        out: list[Placed] = []
        color, _ = self.make(category)
        sx, sz = table.hi[0] - table.lo[0], table.hi[2] - table.lo[2]
        spots = []
        for direction, length in (((0, 1), sx), ((0, -1), sx), ((1, 0), sz), ((-1, 0), sz)):
            n = max(1, int(length / 0.6)) if length > 0.7 or direction[1] == 0 else 0
            for i in range(n):
                spots.append((direction, (i + 0.5) / n - 0.5))
        for k in self.rng.permutation(len(spots))[:max_n]:
            (dx, dz), frac = spots[int(k)]
            parts = build(category, 0.45, 0.48, 0.9, color, self.mat, self.rng, self.detail)
            turns = _turns_for((-dx, -dz))
            omin, omax = self._offsets(parts, turns)
            gap = self.rng.uniform(0.02, 0.1)
            origin = np.zeros(3)
            if dx:
                origin[0] = (table.hi[0] + gap - omin[0]) if dx > 0 else (table.lo[0] - gap - omax[0])
                origin[2] = (table.lo[2] + table.hi[2]) / 2 + frac * sz - (omin[2] + omax[2]) / 2
            else:
                origin[2] = (table.hi[2] + gap - omin[2]) if dz > 0 else (table.lo[2] - gap - omax[2])
                origin[0] = (table.lo[0] + table.hi[0]) / 2 + frac * sx - (omin[0] + omax[0]) / 2
            placed = self.try_add(category, color, parts, turns, origin)
            if placed is not None:
                out.append(placed)
        return out

    def beside(self, category: str, base: Placed) -> Placed | None:
        """Object against the same wall as `base`, just to its left or right."""
        if base.side < 0:
            return None
        color, parts = self.make(category)
        omin, omax = self._offsets(parts, base.side)
        u = 0 if base.side % 2 == 0 else 2
        half = (omax[u] - omin[u]) / 2
        for s in self.rng.permutation(2):
            a = base.hi[u] + 0.04 + half if s else base.lo[u] - 0.04 - half
            got = self.against_wall(category, base.side, where=str(a), color_parts=(color, parts))
            if got is not None and (got.lo[u] >= base.hi[u] - 1e-6 or got.hi[u] <= base.lo[u] + 1e-6):
                return got
            if got is not None:
                self.remove(got)
        return None

    def remove(self, obj: Placed) -> None:
        """Undo the last placement (recomputes the walkability grid)."""
        self.placed.remove(obj)
        r = self.rules.agent_radius + self.rules.margin
        X, Z = np.meshgrid(self.xs, self.zs, indexing="ij")
        self.blocked = (X < self.x0 + r) | (X > self.x1 - r) | (Z < self.z0 + r) | (Z > self.z1 - r)
        for p in self.placed:
            if p.blocks and p.support < 0:
                self.blocked |= self._grow(p.lo, p.hi)

    def random_side(self) -> int:
        """A wall side drawn with probability proportional to its length."""
        lens = np.array([self.x1 - self.x0, self.z1 - self.z0] * 2)
        return int(self.rng.choice(4, p=lens / lens.sum()))

    def retry(self, fn: Callable[[], Placed | None]) -> Placed | None:
        """Call fn until it places something (at most rules.attempts times)."""
        for _ in range(self.rules.attempts):
            got = fn()
            if got is not None:
                return got
        return None

    def near_gap(self, category: str) -> Placed | None:
        """Clutter at a narrow gap (rules.narrow_gap) from a placed object or a wall, else anywhere."""
        gap = float(self.rng.uniform(*self.rules.narrow_gap))
        blocking = [p for p in self.placed if p.blocks and p.support < 0]
        if blocking and self.rng.random() < 0.7:
            base = blocking[int(self.rng.integers(len(blocking)))]
            color, parts = self.make(category)
            turns = int(self.rng.integers(4))
            omin, omax = self._offsets(parts, turns)
            d = SIDE_NORMALS[int(self.rng.integers(4))]
            c = np.array([(base.lo[0] + base.hi[0]) / 2, 0.0, (base.lo[2] + base.hi[2]) / 2])
            origin = np.zeros(3)
            for ax, dv in ((0, d[0]), (2, d[1])):
                if dv > 0:
                    origin[ax] = base.hi[ax] + gap - omin[ax]
                elif dv < 0:
                    origin[ax] = base.lo[ax] - gap - omax[ax]
                else:
                    span = base.hi[ax] - base.lo[ax]
                    origin[ax] = c[ax] + self.rng.uniform(-0.5, 0.5) * span - (omin[ax] + omax[ax]) / 2
            return self.try_add(category, color, parts, turns, origin)
        side = self.random_side()
        return self.against_wall(category, side, gap=gap if self.rng.random() < 0.5 else 0.0)

    def anywhere(self, category: str) -> Placed | None:
        """Free-standing object at a uniformly random spot and orientation."""
        return self.free(category, (self.rng.uniform(self.x0, self.x1), self.rng.uniform(self.z0, self.z1)), int(self.rng.integers(4)))
