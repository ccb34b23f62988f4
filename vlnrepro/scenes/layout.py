"""2-D house layouts: a hallway spine with rooms on both sides (and maybe one at its end), door openings in shared walls.

Rooms are axis-aligned rectangles in wall-centreline coordinates (x, z) that never overlap; the interior of a room
is its rectangle shrunk by half a wall thickness. A door sits on the centreline of a wall shared by two rooms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# (width range along the hallway, depth range away from it), metres
ROOM_SIZES: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {
    "living room": ((4.0, 6.0), (4.0, 5.5)),
    "kitchen": ((3.0, 4.5), (3.0, 4.2)),
    "bedroom": ((3.0, 4.5), (3.2, 4.5)),
    "bathroom": ((2.2, 3.0), (2.3, 3.0)),
    "dining room": ((3.2, 4.5), (3.2, 4.5)),
    "office": ((2.8, 3.6), (3.0, 4.0)),
    "laundry room": ((2.2, 2.8), (2.3, 3.0)),
}
# Room types in the order a house acquires them as it grows.
TYPE_ORDER = ("living room", "kitchen", "bedroom", "bathroom", "dining room", "office", "bedroom", "laundry room", "bedroom", "bathroom", "office")
# Probability of an extra door between two neighbouring rooms, by unordered type pair.
EXTRA_DOOR_P = {
    frozenset(("living room", "dining room")): 0.9,
    frozenset(("kitchen", "dining room")): 0.9,
    frozenset(("living room", "kitchen")): 0.5,
    frozenset(("bedroom", "bathroom")): 0.4,
    frozenset(("office", "living room")): 0.3,
}
EXTRA_DOOR_DEFAULT_P = 0.1
DOOR_MARGIN = 0.15  # metres between a door opening and the end of its shared wall


@dataclass(frozen=True)
class RoomRect:
    """A room: id, type and its wall-centreline rectangle [x0, x1] x [z0, z1]."""

    id: int
    type: str
    x0: float
    z0: float
    x1: float
    z1: float


@dataclass(frozen=True)
class DoorSpec:
    """An opening in the wall at `line` (z = line for axis "x", x = line for axis "z"), centred at `center` along it."""

    id: int
    rooms: tuple[int, int]
    axis: str
    line: float
    center: float
    width: float

    def xz(self) -> tuple[float, float]:
        """(x, z) of the door centre."""
        return (self.center, self.line) if self.axis == "x" else (self.line, self.center)


@dataclass(frozen=True)
class Layout:
    """Rooms (room 0 is the hallway) and doors of one house."""

    rooms: tuple[RoomRect, ...]
    doors: tuple[DoorSpec, ...]


def _r(x: float) -> float:
    """Round to centimetres (keeps layouts readable and exactly reproducible)."""
    return float(round(x, 2))


def _uniform(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    """A centimetre-rounded uniform sample."""
    return _r(rng.uniform(*lo_hi))


def shared_edge(a: RoomRect, b: RoomRect) -> tuple[str, float, float, float] | None:
    """(axis, line, lo, hi) of the wall segment two rooms share, or None."""
    for line, ok in ((a.z1, b.z0 == a.z1), (a.z0, b.z1 == a.z0)):
        lo, hi = max(a.x0, b.x0), min(a.x1, b.x1)
        if ok and hi - lo > 1e-9:
            return "x", line, lo, hi
    for line, ok in ((a.x1, b.x0 == a.x1), (a.x0, b.x1 == a.x0)):
        lo, hi = max(a.z0, b.z0), min(a.z1, b.z1)
        if ok and hi - lo > 1e-9:
            return "z", line, lo, hi
    return None


def _door(rng: np.random.Generator, door_id: int, a: RoomRect, b: RoomRect, width_range: tuple[float, float]) -> DoorSpec | None:
    """A door of random width and position in the wall shared by a and b (None if the wall is too short)."""
    edge = shared_edge(a, b)
    if edge is None:
        return None
    axis, line, lo, hi = edge
    room_for = hi - lo - 2 * DOOR_MARGIN
    if room_for < width_range[0] - 0.1:
        return None
    width = min(_uniform(rng, width_range), _r(room_for - 0.005))
    c_lo, c_hi = lo + DOOR_MARGIN + width / 2, hi - DOOR_MARGIN - width / 2
    return DoorSpec(door_id, (a.id, b.id), axis, line, _r(rng.uniform(c_lo, c_hi)) if c_hi > c_lo else _r((c_lo + c_hi) / 2), width)


def _side_rooms(rng: np.random.Generator, types: list[str], first_id: int, south: bool, hall_w: float, start: float) -> list[RoomRect]:
    """A row of rooms along one side of the hallway, starting at x = start."""
    rooms, x = [], start
    for k, t in enumerate(types):
        (wr, dr) = ROOM_SIZES[t]
        w, d = _uniform(rng, wr), _uniform(rng, dr)
        z0, z1 = (-d, 0.0) if south else (hall_w, _r(hall_w + d))
        rooms.append(RoomRect(first_id + k, t, _r(x), z0, _r(x + w), z1))
        x += w
    return rooms


def room_types(n: int, rng: np.random.Generator) -> list[str]:
    """The n non-hallway room types of a house (the first n of TYPE_ORDER, cycling), shuffled."""
    types = [TYPE_ORDER[i % len(TYPE_ORDER)] for i in range(n)]
    return [types[i] for i in rng.permutation(n)]


def generate_layout(
    rng: np.random.Generator,
    n_rooms: int,
    hall_width_range: tuple[float, float] = (1.1, 1.6),
    door_width_range: tuple[float, float] = (0.8, 1.2),
) -> Layout:
    """A hallway (room 0) with n_rooms - 1 rooms on its sides and maybe one at its east end, each with a door to it."""
    if n_rooms < 2:
        raise ValueError(f"a house needs at least 2 rooms (hallway + 1), got {n_rooms}")
    types = room_types(n_rooms - 1, rng)
    end_type = None
    if len(types) >= 3 and rng.random() < 0.6:
        big = [t for t in types if t in ("living room", "dining room", "kitchen")] or types
        end_type = big[0]
        types.remove(end_type)
    south_t, north_t = types[0::2], types[1::2]
    hall_w = _uniform(rng, hall_width_range)
    south = _side_rooms(rng, south_t, 1, True, hall_w, 0.0)
    north = _side_rooms(rng, north_t, 1 + len(south), False, hall_w, 0.0)
    length = max(south[-1].x1 if south else 0.0, north[-1].x1 if north else 0.0, 2.0)
    for row in (south, north):  # the shorter row starts at the west end or is pushed to the east end
        if row and row[-1].x1 < length and rng.random() < 0.5:
            shift = length - row[-1].x1
            row[:] = [RoomRect(r.id, r.type, _r(r.x0 + shift), r.z0, _r(r.x1 + shift), r.z1) for r in row]
    rooms = [RoomRect(0, "hallway", 0.0, 0.0, _r(length), hall_w), *south, *north]
    if end_type is not None:
        (wr, dr) = ROOM_SIZES[end_type]
        w, depth = _uniform(rng, wr), max(_uniform(rng, dr), hall_w + 1.0)
        z0 = _r(-(depth - hall_w) * rng.uniform())
        rooms.append(RoomRect(len(rooms), end_type, _r(length), z0, _r(length + w), _r(z0 + depth)))
    doors: list[DoorSpec] = []
    for room in rooms[1:]:
        door = _door(rng, len(doors), room, rooms[0], door_width_range)
        if door is None:
            raise AssertionError(f"room {room} has no wall to the hallway")  # cannot happen: every room touches it
        doors.append(door)
    for i, a in enumerate(rooms[1:], 1):
        for b in rooms[i + 1 :]:
            p = EXTRA_DOOR_P.get(frozenset((a.type, b.type)), EXTRA_DOOR_DEFAULT_P)
            if shared_edge(a, b) is not None and rng.random() < p:
                door = _door(rng, len(doors), a, b, door_width_range)
                if door is not None:
                    doors.append(door)
    return Layout(tuple(rooms), tuple(doors))
