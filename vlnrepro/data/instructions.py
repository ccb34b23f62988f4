"""Navigation instructions from a template grammar over a path's turns, distances, rooms, landmarks and stop place.

Two steps. `path_facts` reads what a path does in a house (Scene.metadata of vlnrepro.scenes.house: rooms with
polygons, doors, objects with category / colour / bbox): legs between turns (heading changes between path
segments; positive yaw = LEFT, see ARCHITECTURE.md), the rooms it passes through, objects within
`landmark_radius` of it (with the side they are on) and the stop place (an object, a doorway or a room).
`realize` turns the facts into one instruction with a seeded generator: several templates per act, synonyms,
optional details and varied sentence joins. `style="r2r"` gives short R2R-like instructions (~30 words: a few
acts, one or two landmarks); `style="rxr"` gives long RxR-like ones (~80-120 words: every leg with turn,
distance, rooms, landmarks with sides, and a detailed stop). `generate_instructions` makes n of them per path.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace
from typing import Any, Mapping, Sequence

import numpy as np
from matplotlib.path import Path as PolygonPath


STYLES = ("r2r", "rxr")

ROOM_NAMES: dict[str, tuple[str, ...]] = {
    "hallway": ("hallway", "hall", "corridor"),
    "living room": ("living room", "lounge"),
    "kitchen": ("kitchen",),
    "bedroom": ("bedroom",),
    "bathroom": ("bathroom",),
    "dining room": ("dining room",),
    "office": ("office", "study"),
    "laundry room": ("laundry room",),
}
OBJECT_NAMES: dict[str, tuple[str, ...]] = {
    "sofa": ("sofa", "couch"),
    "fridge": ("fridge", "refrigerator"),
    "tv": ("tv", "television"),
    "trash can": ("trash can", "bin"),
    "plant": ("plant", "potted plant"),
    "bookshelf": ("bookshelf", "bookcase"),
    "counter": ("counter", "kitchen counter"),
}
# How much a category stands out as a landmark (default 1.0).
SALIENCE: dict[str, float] = {
    "bed": 3.0, "single bed": 2.5, "sofa": 3.0, "fridge": 3.0, "bathtub": 3.0, "wardrobe": 2.5, "bookshelf": 2.5,
    "table": 2.5, "round table": 2.5, "tv": 2.0, "desk": 2.0, "toilet": 2.5, "washing machine": 2.0, "stove": 2.0,
    "counter": 2.0, "plant": 2.0, "armchair": 2.0, "coffee table": 1.5, "lamp": 1.5, "rug": 1.5, "dresser": 1.5,
    "sink": 1.5, "bench": 1.5, "coat rack": 1.2, "cabinet": 1.2, "chair": 0.8, "office chair": 1.0,
    "nightstand": 0.8, "stool": 0.7, "table lamp": 0.5, "box": 0.4, "basket": 0.4, "trash can": 0.4,
    "kitchen sink": 0.3,
}  # fmt: skip
NUMBER_WORDS = ("zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten", "eleven",
                "twelve", "thirteen", "fourteen", "fifteen", "sixteen", "seventeen", "eighteen", "nineteen", "twenty")  # fmt: skip


@dataclass(frozen=True)
class InstructionConfig:
    """Thresholds of the path analysis (metres, degrees)."""

    landmark_radius: float = 1.5  # objects whose footprint is this close to the path are landmarks
    stop_object_radius: float = 1.2  # an object this close to the goal names the stop place
    stop_door_radius: float = 0.8  # a door this close to the goal: "wait in the doorway"
    turn_min_deg: float = 25.0  # smaller heading changes are "straight" and merge legs
    slight_max_deg: float = 60.0  # up to here a turn is "slight"
    around_min_deg: float = 140.0  # from here a turn is "around"
    turn_landmark_radius: float = 1.0  # a landmark this close (along the path) to a turn is "at" the turn
    sample_step: float = 0.1  # path resampling for room / landmark look-ups
    min_room_visit: float = 0.4  # shorter passes through a room are ignored
    min_leg: float = 1.0  # shorter legs fold into the next one (their turns add up)
    rxr_min_leg: float = 1.5  # the same for RxR-style (longer paths, fewer and longer legs described)


@dataclass(frozen=True)
class Landmark:
    """An object near the path: where along the path it is closest (s, metres) and on which side."""

    object_id: int
    category: str
    color: str
    room_type: str
    s: float
    distance: float
    side: str  # "left" | "right" | "ahead"
    salience: float


@dataclass(frozen=True)
class RoomVisit:
    """A stay in one room along the path, from arc length s_in to s_out."""

    room_id: int
    room_type: str
    s_in: float
    s_out: float


@dataclass(frozen=True)
class Leg:
    """A nearly straight stretch of the path, entered with a turn."""

    turn: str  # "none" | "straight" | "slight left" | "left" | "around" | "right" | "slight right"
    turn_deg: float  # signed heading change, positive = left
    s0: float
    s1: float

    @property
    def length(self) -> float:
        """Leg length (m)."""
        return self.s1 - self.s0


@dataclass(frozen=True)
class StopPlace:
    """Where the path ends: next to an object, in a doorway, or in a room."""

    kind: str  # "object" | "door" | "room"
    room_type: str
    landmark: Landmark | None = None
    door_room_type: str | None = None  # for "door": the room the doorway belongs to


@dataclass(frozen=True)
class PathFacts:
    """Everything the grammar may say about one path."""

    legs: tuple[Leg, ...]
    rooms: tuple[RoomVisit, ...]
    landmarks: tuple[Landmark, ...]
    stop: StopPlace
    length: float


# ---------------------------------------------------------------- path analysis


def _resample(xz: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points every ~step metres along a polyline, their arc lengths and the index of their segment."""
    seg = np.diff(xz, axis=0)
    lens = np.linalg.norm(seg, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(lens)])
    s = np.linspace(0.0, cum[-1], max(2, int(math.ceil(cum[-1] / step)) + 1))
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    t = np.where(lens[k] > 0, (s - cum[k]) / np.maximum(lens[k], 1e-12), 0.0)
    return xz[k] + seg[k] * t[:, None], s, k


def _turn_name(delta_deg: float, cfg: InstructionConfig) -> str:
    """Turn class of a signed heading change (positive = left)."""
    a = abs(delta_deg)
    if a < cfg.turn_min_deg:
        return "straight"
    if a >= cfg.around_min_deg:
        return "around"
    side = "left" if delta_deg > 0 else "right"
    return f"slight {side}" if a < cfg.slight_max_deg else side


def _wrap_deg(a: float) -> float:
    """Wrap degrees to [-180, 180)."""
    return (a + 180.0) % 360.0 - 180.0


def _legs(xz: np.ndarray, start_heading: float | None, cfg: InstructionConfig) -> tuple[Leg, ...]:
    """Split the path into legs at heading changes of at least turn_min_deg."""
    seg = np.diff(xz, axis=0)
    lens = np.linalg.norm(seg, axis=1)
    keep = lens > 1e-6
    seg, lens = seg[keep], lens[keep]
    heads = np.degrees(np.arctan2(-seg[:, 0], -seg[:, 1]))  # heading of (dx, dz): 0 faces -z, positive = left
    cum = np.concatenate([[0.0], np.cumsum(lens)])
    legs: list[Leg] = []
    if start_heading is None:
        first_turn, first_delta = "none", 0.0
    else:
        first_delta = _wrap_deg(heads[0] - math.degrees(start_heading))
        first_turn = _turn_name(first_delta, cfg)
    start, turn, delta = 0, first_turn, first_delta
    for k in range(1, len(seg)):
        d = _wrap_deg(heads[k] - heads[k - 1])
        if abs(d) >= cfg.turn_min_deg:
            legs.append(Leg(turn, delta, float(cum[start]), float(cum[k])))
            start, turn, delta = k, _turn_name(d, cfg), d
    legs.append(Leg(turn, delta, float(cum[start]), float(cum[-1])))
    return _merge_short_legs(legs, cfg)


def _merge_short_legs(legs: list[Leg], cfg: InstructionConfig) -> tuple[Leg, ...]:
    """Fold legs shorter than min_leg into the next leg: its turn becomes the sum of both heading changes."""
    out: list[Leg] = []
    pending: Leg | None = None
    for k, leg in enumerate(legs):
        if pending is not None:
            delta = pending.turn_deg + leg.turn_deg
            none = pending.turn == "none" and abs(delta) < cfg.turn_min_deg
            leg = Leg("none" if none else _turn_name(delta, cfg), delta, pending.s0, leg.s1)
            pending = None
        if leg.length < cfg.min_leg and k < len(legs) - 1:
            pending = leg
        elif out and leg.turn == "straight":  # the folded turns cancel: the previous leg just goes on
            out[-1] = Leg(out[-1].turn, out[-1].turn_deg, out[-1].s0, leg.s1)
        else:
            out.append(leg)
    return tuple(out)


def room_index(points: np.ndarray, rooms: Sequence[Mapping[str, Any]]) -> np.ndarray:
    """Index into rooms of the room containing each (x, z) point, -1 outside every room (walls, doorways)."""
    out = np.full(len(points), -1, dtype=np.int64)
    for r, room in enumerate(rooms):
        inside = PolygonPath(np.asarray(room["polygon"], float)).contains_points(points, radius=1e-9)
        out[(out < 0) & inside] = r
    return out


def _room_visits(idx: np.ndarray, s: np.ndarray, rooms: Sequence[Mapping[str, Any]], cfg: InstructionConfig) -> tuple[RoomVisit, ...]:
    """Run-length room sequence along the samples (room index per sample); short grazes dropped, gaps bridged."""
    runs: list[list[float]] = []  # [room index, s_in, s_out]
    for k, r in enumerate(idx):
        if r < 0:
            continue
        if runs and runs[-1][0] == r:
            runs[-1][2] = s[k]
        else:
            runs.append([r, s[k], s[k]])
    last = len(runs) - 1
    runs = [run for i, run in enumerate(runs) if run[2] - run[1] >= cfg.min_room_visit or i in (0, last)]
    merged: list[list[float]] = []
    for run in runs:
        if merged and merged[-1][0] == run[0]:
            merged[-1][2] = run[2]
        else:
            merged.append(list(run))
    return tuple(RoomVisit(int(rooms[int(r)]["id"]), str(rooms[int(r)]["type"]), float(a), float(b)) for r, a, b in merged)


def _box_distance(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Distance in the x-z plane from each point to an axis-aligned footprint [lo, hi]."""
    d = np.maximum(np.maximum(lo - points, points - hi), 0.0)
    return np.linalg.norm(d, axis=1)


def _landmarks(pts: np.ndarray, s: np.ndarray, seg_k: np.ndarray, xz: np.ndarray, room_idx: np.ndarray,
               metadata: Mapping[str, Any], room_types: Mapping[int, str], cfg: InstructionConfig) -> tuple[Landmark, ...]:
    """Objects within landmark_radius of the path (seen from their own room), ordered by where the path passes them."""
    seg = np.diff(xz, axis=0)
    room_ids = np.array([int(r["id"]) for r in metadata.get("rooms", [])] + [-1])[room_idx]
    out = []
    for obj in metadata.get("objects", []):
        lo = np.asarray(obj["bbox_min"], float)[[0, 2]]
        hi = np.asarray(obj["bbox_max"], float)[[0, 2]]
        dist = _box_distance(pts, lo, hi)
        room = obj.get("room_id")
        if room is not None and len(room_ids):  # only seen from its own room (or a doorway into it)
            dist = np.where((room_ids == int(room)) | (room_ids < 0), dist, np.inf)
        k = int(np.argmin(dist))
        if dist[k] > cfg.landmark_radius:
            continue
        fwd = seg[seg_k[k]] / max(np.linalg.norm(seg[seg_k[k]]), 1e-9)
        v = (lo + hi) / 2 - pts[k]
        lateral = float(v @ np.array([fwd[1], -fwd[0]]))  # > 0: left (left vector = (f_z, -f_x))
        side = "ahead" if abs(lateral) < 0.25 and float(v @ fwd) > 0 else ("left" if lateral > 0 else "right")
        cat = str(obj["category"])
        out.append(Landmark(int(obj.get("id", len(out))), cat, str(obj.get("color_name", "")),
                            room_types.get(int(obj.get("room_id", -1)), ""), float(s[k]), float(dist[k]), side,
                            SALIENCE.get(cat, 1.0)))
    return tuple(sorted(out, key=lambda lm: (lm.s, lm.object_id)))


def _stop_place(goal_xz: np.ndarray, rooms: tuple[RoomVisit, ...], landmarks: tuple[Landmark, ...], length: float,
                metadata: Mapping[str, Any], room_types: Mapping[int, str], cfg: InstructionConfig) -> StopPlace:
    """The best description of the goal: a salient object next to it, else a doorway, else the room."""
    room_type = rooms[-1].room_type if rooms else ""
    near = [lm for lm in landmarks if lm.distance <= cfg.stop_object_radius and length - lm.s <= 1.5 * cfg.stop_object_radius]
    near = [lm for lm in near if _box_distance(goal_xz[None], *_footprint(metadata, lm.object_id))[0] <= cfg.stop_object_radius]
    if near:
        best = max(near, key=lambda lm: (lm.salience - 0.5 * lm.distance, -lm.object_id))
        if best.salience >= 0.8:
            return StopPlace("object", room_type, landmark=best)
    for door in metadata.get("doors", []):
        c = np.asarray(door["center"], float)[[0, 2]]
        if np.linalg.norm(c - goal_xz) <= cfg.stop_door_radius:
            ids = [int(r) for r in door["rooms"]]
            here = rooms[-1].room_id if rooms else -1
            # the doorway of the room ahead (the one the goal is not in), unless that is the hallway
            order = [r for r in ids if r != here] + [r for r in ids if r == here]
            named = [room_types.get(r, "") for r in order if room_types.get(r, "") not in ("", "hallway")]
            return StopPlace("door", room_type, door_room_type=(named or [room_types.get(order[0], "")])[0])
    return StopPlace("room", room_type)


def _footprint(metadata: Mapping[str, Any], object_id: int) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) x-z footprint of an object by id."""
    for k, obj in enumerate(metadata.get("objects", [])):
        if int(obj.get("id", k)) == object_id:
            return np.asarray(obj["bbox_min"], float)[[0, 2]], np.asarray(obj["bbox_max"], float)[[0, 2]]
    raise KeyError(f"object {object_id} not in metadata")


def path_facts(positions: np.ndarray, metadata: Mapping[str, Any], start_heading: float | None = None,
               config: InstructionConfig = InstructionConfig()) -> PathFacts:
    """Analyse a path ((N, 3) Habitat positions) in a house: legs, rooms, landmarks and stop place."""
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] != 3 or len(positions) < 2:
        raise ValueError(f"path_facts: expected (N >= 2, 3) positions, got shape {positions.shape}")
    xz = positions[:, [0, 2]]
    keep = np.concatenate([[True], np.linalg.norm(np.diff(xz, axis=0), axis=1) > 1e-6])
    xz = xz[keep]
    if len(xz) < 2:
        raise ValueError("path_facts: the path has zero length")
    rooms_meta = metadata.get("rooms", [])
    room_types = {int(r["id"]): str(r["type"]) for r in rooms_meta}
    pts, s, seg_k = _resample(xz, config.sample_step)
    legs = _legs(xz, start_heading, config)
    room_idx = room_index(pts, rooms_meta)
    visits = _room_visits(room_idx, s, rooms_meta, config)
    landmarks = _landmarks(pts, s, seg_k, xz, room_idx, metadata, room_types, config)
    length = float(s[-1])
    stop = _stop_place(xz[-1], visits, landmarks, length, metadata, room_types, config)
    return PathFacts(legs, visits, landmarks, stop, length)


# ---------------------------------------------------------------- realization helpers


def _pick(rng: np.random.Generator, options: Sequence[str]) -> str:
    """One option, uniformly."""
    return options[int(rng.integers(len(options)))]


def room_name(room_type: str, rng: np.random.Generator) -> str:
    """A name (synonym) of a room type."""
    return _pick(rng, ROOM_NAMES.get(room_type, (room_type or "room",)))


def object_name(lm: Landmark, rng: np.random.Generator, p_color: float) -> str:
    """'the red sofa' / 'the couch': a noun phrase for a landmark, with its colour with probability p_color."""
    noun = _pick(rng, OBJECT_NAMES.get(lm.category, (lm.category,)))
    color = f"{lm.color} " if lm.color and rng.random() < p_color else ""
    return f"the {color}{noun}"


def distance_phrase(d: float, rng: np.random.Generator) -> str:
    """A rough distance: 'a few steps', 'a couple of meters', 'about three meters'."""
    if d < 1.25:
        return _pick(rng, ("a few steps", "a step or two", "a little"))
    if d < 2.25:
        return _pick(rng, ("a couple of meters", "about two meters", "a few steps", "two meters"))
    n = int(round(d))
    num = NUMBER_WORDS[n] if n < len(NUMBER_WORDS) and rng.random() < 0.7 else str(n)
    return f"{_pick(rng, ('about ', 'roughly ', 'around ', ''))}{num} meters"


def turn_phrase(turn: str, rng: np.random.Generator) -> str:
    """'turn left', 'bear right', 'turn around', ... for a turn class."""
    if turn == "around":
        return _pick(rng, ("turn around", "turn all the way around", "turn back around"))
    if turn.startswith("slight"):
        side = turn.split()[1]
        return _pick(rng, (f"turn slightly {side}", f"bear {side}", f"veer {side}", f"turn slightly to the {side}"))
    return _pick(rng, (f"turn {turn}", f"take a {turn}", f"make a {turn}", f"turn to the {turn}", f"go {turn}"))


def _walk(rng: np.random.Generator) -> str:
    """A motion verb phrase."""
    return _pick(rng, ("walk", "go", "head", "move"))


def _forward(rng: np.random.Generator, d: float) -> str:
    """'walk forward about three meters'."""
    return f"{_walk(rng)} {_pick(rng, ('forward', 'straight', 'ahead', 'straight ahead'))} {distance_phrase(d, rng)}"


def _pass(lm: Landmark, rng: np.random.Generator, p_color: float, with_side: bool) -> str:
    """'walk past the red sofa' (optionally 'on your left')."""
    name = object_name(lm, rng, p_color)
    if lm.category == "rug" and lm.distance < 0.05:
        return f"{_pick(rng, ('walk across', 'cross', 'walk over'))} {name}"
    side = f" on your {lm.side}" if with_side and lm.side in ("left", "right") else ""
    return f"{_pick(rng, ('walk past', 'go past', 'pass', 'continue past', 'pass by'))} {name}{side}"


def _transition(prev: RoomVisit | None, visits: Sequence[RoomVisit], rng: np.random.Generator, brief: bool = False) -> str:
    """'exit the bedroom, walk down the hallway and enter the kitchen' for the rooms entered on a leg."""
    parts: list[str] = []
    if prev is not None and prev.room_type != "hallway" and (not visits or visits[0].room_type != prev.room_type):
        parts.append(f"{_pick(rng, ('exit', 'leave', 'walk out of', 'go out of'))} the {room_name(prev.room_type, rng)}")
    for k, v in enumerate(visits):
        name = room_name(v.room_type, rng)
        last = k == len(visits) - 1
        if v.room_type == "hallway":
            parts.append(_pick(rng, (f"walk down the {name}", f"go along the {name}", f"head down the {name}", f"go into the {name}")))
        elif last:
            parts.append(_pick(rng, (f"go into the {name}", f"enter the {name}", f"walk into the {name}", f"step into the {name}")))
        else:
            parts.append(_pick(rng, (f"go through the {name}", f"walk through the {name}", f"cross the {name}")))
    if not parts:
        return ""
    if brief and len(parts) >= 3 and rng.random() < 0.5:
        parts = [parts[0], parts[-1]]  # "exit the bedroom and enter the kitchen"
    elif brief and len(parts) == 2 and rng.random() < 0.25:
        parts = parts[-1:]
    return parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " and " + parts[-1]


def _stop_phrase(stop: StopPlace, rng: np.random.Generator, p_color: float, detailed: bool, just_entered: bool = False) -> str:
    """'stop next to the bed', 'wait in the doorway of the bathroom', 'stop in the kitchen'."""
    verb = _pick(rng, ("stop", "wait", "stop", "come to a stop"))
    if stop.kind == "object" and stop.landmark is not None:
        name = object_name(stop.landmark, rng, p_color)
        where = _pick(rng, ("next to", "by", "beside", "in front of", "near"))
        text = _pick(rng, (f"{verb} {where} {name}", f"{verb} once you reach {name}", f"{verb} when you get to {name}"))
        if detailed and stop.room_type:
            text += f" in the {room_name(stop.room_type, rng)}"
        return text
    if stop.kind == "door":
        name = room_name(stop.door_room_type or "", rng)
        return _pick(rng, (f"{verb} in the doorway of the {name}", f"{verb} at the {name} door", f"{verb} in the doorway to the {name}"))
    if just_entered:
        return _pick(rng, (f"{verb} there", f"{verb} just inside", f"{verb} inside the room", f"{verb} once you are inside"))
    name = room_name(stop.room_type, rng)
    return _pick(rng, (f"{verb} in the {name}", f"{verb} inside the {name}", f"{verb} in the middle of the {name}"))


_DESCRIPTIVE = ("you ", "there ", "now ", "that ", "this ", "keep ")


def _join(clauses: Sequence[str], rng: np.random.Generator) -> str:
    """Join clauses into sentences with varied connectives, capitalised and full-stopped."""
    sentences: list[list[str]] = []
    for k, clause in enumerate(clauses):
        if sentences and len(sentences[-1]) < 3 and rng.random() < 0.55:
            sentences[-1].append(clause)
        else:
            sentences.append([clause])
    out = []
    for k, sent in enumerate(sentences):
        text = sent[0]
        for c in sent[1:]:
            text += _pick(rng, (" and ", ", ", ", and ") if c.startswith(_DESCRIPTIVE) else (" and ", ", then ", " and then ", ", ", ", and "))
            text += c
        if k > 0 and rng.random() < 0.4 and not text.startswith(_DESCRIPTIVE):
            text = _pick(rng, ("then ", "next, ", "after that, ", "now ")) + text
        out.append(text[0].upper() + text[1:] + ".")
    return " ".join(out)


# ---------------------------------------------------------------- styles


def _leg_visits(facts: PathFacts, leg: Leg) -> tuple[RoomVisit | None, list[RoomVisit]]:
    """The room the leg starts in and the rooms entered during it."""
    entered = [v for v in facts.rooms[1:] if leg.s0 < v.s_in <= leg.s1 + 1e-9]
    before = [v for v in facts.rooms if v.s_in <= leg.s0 + 1e-9]
    return (before[-1] if before else (facts.rooms[0] if facts.rooms else None)), entered


def _turn_clause(leg: Leg, lm: Landmark | None, rng: np.random.Generator, p_color: float) -> str:
    """'turn left' (maybe 'at the white fridge'), '' for straight / no turn."""
    if leg.turn in ("none", "straight"):
        return ""
    text = turn_phrase(leg.turn, rng)
    if lm is not None and leg.turn != "around":
        at = object_name(lm, rng, p_color)
        text = _pick(rng, (f"{text} at {at}", f"at {at}, {text}", f"{text} when you reach {at}"))
    return text


def _turn_landmark(facts: PathFacts, leg: Leg, used: set[int], cfg: InstructionConfig) -> Landmark | None:
    """The most salient unused landmark at the start of a leg."""
    cands = [lm for lm in facts.landmarks if abs(lm.s - leg.s0) <= cfg.turn_landmark_radius and lm.object_id not in used
             and lm.distance <= cfg.landmark_radius and lm.salience >= 1.0]
    return max(cands, key=lambda lm: (lm.salience, -lm.object_id)) if cands else None


def _leg_landmarks(facts: PathFacts, leg: Leg, used: set[int], exclude: set[int]) -> list[Landmark]:
    """Unused landmarks passed during a leg, most salient first."""
    cands = [lm for lm in facts.landmarks if leg.s0 < lm.s <= leg.s1 and lm.object_id not in used | exclude]
    return sorted(cands, key=lambda lm: (-lm.salience, lm.distance, lm.object_id))


def _realize_r2r(facts: PathFacts, rng: np.random.Generator, cfg: InstructionConfig) -> str:
    """A short R2R-like instruction: the main turns, room changes, one or two landmarks, the stop."""
    stop_id = {facts.stop.landmark.object_id} if facts.stop.landmark else set()
    used: set[int] = set(stop_id)
    cats: set[str] = {facts.stop.landmark.category} if facts.stop.landmark else set()
    verbosity = int(rng.choice(3, p=[0.4, 0.45, 0.15]))  # terse / normal / wordy annotator
    max_landmarks = (0, 1, 2)[verbosity]
    clauses: list[str] = []
    carry = 0.0  # heading change of turn-only legs folded into the next described turn
    moved = False
    for i, leg in enumerate(facts.legs):
        prev, entered = _leg_visits(facts, leg)
        trans = _transition(prev, entered, rng, brief=True) if entered else ""
        if carry:
            leg = Leg(_turn_name(leg.turn_deg + carry, cfg), leg.turn_deg + carry, leg.s0, leg.s1)
            carry = 0.0
        say_turn = leg.turn in ("left", "right", "around") or (leg.turn.startswith("slight") and rng.random() < 0.35)
        if not (say_turn or trans) and (i > 0 or leg.length < 2.0) and leg.length < 3.0:
            continue  # a minor leg: R2R annotators skip it
        lms = [lm for lm in _leg_landmarks(facts, leg, used, set()) if lm.category not in cats and lm.salience >= 1.0]
        move = ""
        if trans and rng.random() < 0.9:
            move = trans
        elif lms and len(cats) - len(stop_id) < max_landmarks and rng.random() < 0.65:
            lm = lms[0] if rng.random() < 0.7 else lms[int(rng.integers(len(lms)))]
            used.add(lm.object_id)
            cats.add(lm.category)
            move = _pass(lm, rng, 0.7, with_side=False)
        elif not say_turn or (leg.length >= 2.0 and rng.random() < 0.5):
            move = _forward(rng, leg.length) if rng.random() < 0.7 else _pick(rng, ("walk straight", "go straight ahead", "keep going"))
        if say_turn and not move and i < len(facts.legs) - 1:
            carry = leg.turn_deg  # "turn left, turn right" with nothing between: say the net turn once
            continue
        turn_lm = _turn_landmark(facts, leg, used, cfg) if say_turn and verbosity and rng.random() < 0.4 else None
        if turn_lm is not None and turn_lm.category not in cats:
            used.add(turn_lm.object_id)
            cats.add(turn_lm.category)
        else:
            turn_lm = None
        turn = _turn_clause(leg, turn_lm, rng, 0.7) if say_turn else ""
        clause = " and ".join(c for c in (turn, move) if c)
        if clause:
            clauses.append(clause)
        moved = moved or bool(move)
    if not moved:  # every leg was a bare turn: say how far to go
        clauses.append(_forward(rng, max(leg.length for leg in facts.legs)))
    just_entered = bool(facts.legs) and bool(_leg_visits(facts, facts.legs[-1])[1])
    clauses.append(_stop_phrase(facts.stop, rng, 0.8, detailed=verbosity == 2, just_entered=just_entered))
    extra = [lm for lm in facts.landmarks if facts.length - lm.s < 1.5 and lm.object_id not in used and lm.salience >= 1.5]
    if verbosity == 2 and extra:
        clauses.append(_side_sentence(max(extra, key=lambda x: (x.salience, -x.object_id)), rng))
    return _join(clauses, rng)


def _side_sentence(lm: Landmark, rng: np.random.Generator) -> str:
    """'there is a red sofa on your left' style sentence for a passed landmark."""
    noun = _pick(rng, OBJECT_NAMES.get(lm.category, (lm.category,)))
    color = f"{lm.color} " if lm.color else ""
    article = "an" if (color or noun)[0] in "aeiou" else "a"
    if lm.side in ("left", "right"):
        return _pick(rng, (f"you will pass {article} {color}{noun} on your {lm.side}",
                           f"there is {article} {color}{noun} on your {lm.side}",
                           f"keep the {color}{noun} on your {lm.side}",
                           f"you should see {article} {color}{noun} to your {lm.side}"))
    return _pick(rng, (f"you will see {article} {color}{noun} in front of you", f"head towards the {color}{noun}"))


def _realize_rxr(facts: PathFacts, rng: np.random.Generator, cfg: InstructionConfig) -> str:
    """A long RxR-like instruction: start room, every leg with turn, distance, rooms and landmarks, a detailed stop."""
    stop_id = {facts.stop.landmark.object_id} if facts.stop.landmark else set()
    used: set[int] = set(stop_id)
    clauses: list[str] = []
    if facts.rooms and rng.random() < 0.8:
        here = [lm for lm in facts.landmarks if lm.s <= 1.0 and lm.object_id not in used and lm.salience >= 1.0]
        text = _pick(rng, ("you are starting in the", "you begin in the", "you are standing in the", "you start in the"))
        text += f" {room_name(facts.rooms[0].room_type, rng)}"
        if here:
            lm = max(here, key=lambda x: (x.salience, -x.object_id))
            used.add(lm.object_id)
            text += f" {_pick(rng, ('next to', 'near', 'close to'))} {object_name(lm, rng, 1.0)}"
        clauses.append(text)
    entered_stop_room = False
    max_landmarks = 4
    for i, leg in enumerate(facts.legs):
        turn_lm = _turn_landmark(facts, leg, used, cfg) if rng.random() < 0.4 else None
        if turn_lm is not None:
            used.add(turn_lm.object_id)
        turn = _turn_clause(leg, turn_lm, rng, 0.9)
        if i == 0 and leg.turn in ("none", "straight"):
            turn = _pick(rng, ("face forward", "look straight ahead", "stay facing forward", "do not turn"))
        elif leg.turn == "straight":
            turn = _pick(rng, ("keep going straight", "continue straight", "carry on straight ahead"))
        if (leg.turn.startswith("slight") and leg.length < 2.0) or (leg.length < 1.5 and leg.turn not in ("none", "straight")):
            clauses.append(turn)  # a small correction or a short leg: no distance
        elif i == 0 and leg.turn in ("none", "straight") and rng.random() < 0.5:
            clauses.append(_forward(rng, leg.length))
        else:
            clauses.append(f"{turn} and {_forward(rng, leg.length)}")
        events: list[tuple[float, list[str]]] = []
        n_lm = int(rng.random() < 0.35) + int(leg.length > 4.0 and rng.random() < 0.3)
        n_lm = min(n_lm, max_landmarks - len(used - stop_id))
        for lm in [lm for lm in _leg_landmarks(facts, leg, used, set()) if lm.salience >= 1.0][:n_lm]:
            used.add(lm.object_id)
            events.append((lm.s, [_side_sentence(lm, rng)]))
        prev, entered = _leg_visits(facts, leg)
        if entered:
            sent = [_transition(prev, entered, rng, brief=rng.random() < 0.5)]
            if rng.random() < 0.25:
                sent.append(_pick(rng, ("you are now in the", "now you are in the", "you should now be in the"))
                            + f" {room_name(entered[-1].room_type, rng)}")
            events.append((entered[0].s_in, sent))
            entered_stop_room = i == len(facts.legs) - 1
        for _, sent in sorted(events, key=lambda e: e[0]):
            clauses += sent
    clauses.append(_stop_phrase(facts.stop, rng, 1.0, detailed=True, just_entered=entered_stop_room))
    extra = [lm for lm in facts.landmarks if facts.length - lm.s < 2.0 and lm.object_id not in used and lm.salience >= 1.0]
    if extra and rng.random() < 0.3:
        lm = max(extra, key=lambda x: (x.salience, -x.object_id))
        clauses.append(_side_sentence(lm, rng))
    if rng.random() < 0.5:
        clauses.append(_pick(rng, ("that is your goal", "this is your destination", "you have arrived", "that is where you should stop")))
    return _join(clauses, rng)


def realize(facts: PathFacts, rng: np.random.Generator, style: str = "r2r", config: InstructionConfig = InstructionConfig()) -> str:
    """One instruction for the path facts in the given style."""
    if style == "r2r":
        return _realize_r2r(facts, rng, config)
    if style == "rxr":
        return _realize_rxr(facts, rng, config)
    raise ValueError(f"realize: unknown style {style!r} (known: {', '.join(STYLES)})")


def generate_instructions(positions: np.ndarray, metadata: Mapping[str, Any], seed: int, n: int = 3, style: str = "r2r",
                          start_heading: float | None = None, config: InstructionConfig = InstructionConfig()) -> list[str]:
    """n different instructions for a path (same seed -> same texts); start_heading lets the first turn be named."""
    facts = path_facts(positions, metadata, start_heading, replace(config, min_leg=config.rxr_min_leg) if style == "rxr" else config)
    texts: list[str] = []
    for k in range(n):
        for attempt in range(8):  # avoid exact duplicates among the n instructions
            text = realize(facts, np.random.default_rng([int(seed), k, attempt]), style, config)
            if text not in texts:
                break
        texts.append(text)
    return texts


def word_count(text: str) -> int:
    """Number of words (alphanumeric runs, as in R2R length statistics)."""
    return len(re.findall(r"[A-Za-z0-9']+", text))
