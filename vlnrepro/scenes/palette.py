"""Named colours and the per-room-type floor / wall / ceiling materials of generated houses."""

from __future__ import annotations

import numpy as np

from vlnrepro.scenes.scene import Material

NAMED_COLORS: dict[str, tuple[float, float, float]] = {
    "white": (0.92, 0.92, 0.90),
    "black": (0.08, 0.08, 0.09),
    "gray": (0.50, 0.50, 0.52),
    "silver": (0.72, 0.74, 0.77),
    "red": (0.75, 0.12, 0.10),
    "blue": (0.15, 0.30, 0.75),
    "light blue": (0.55, 0.72, 0.90),
    "green": (0.20, 0.55, 0.22),
    "yellow": (0.92, 0.80, 0.20),
    "orange": (0.90, 0.50, 0.12),
    "purple": (0.48, 0.22, 0.60),
    "pink": (0.92, 0.58, 0.68),
    "brown": (0.45, 0.28, 0.14),
    "dark brown": (0.27, 0.16, 0.08),
    "beige": (0.85, 0.78, 0.62),
    "teal": (0.10, 0.50, 0.50),
    "cream": (0.95, 0.92, 0.80),
}


def shade(color: tuple[float, float, float], factor: float) -> tuple[float, float, float]:
    """Colour scaled by factor, clipped to [0, 1]."""
    return tuple(float(min(1.0, max(0.0, c * factor))) for c in color)  # type: ignore[return-value]


def color_material(color_name: str, pattern: str = "plain", scale: float = 0.5) -> Material:
    """A furniture material of a named colour (wood gets a darker grain colour)."""
    base = NAMED_COLORS[color_name]
    color2 = shade(base, 0.7) if pattern != "plain" else None
    name = color_name if pattern == "plain" else f"{color_name} {pattern}"
    return Material(name, base, pattern=pattern, pattern_scale=scale, color2=color2)


# Per room type: candidate (pattern, scale, colour name, second colour name) for floors, and wall colours.
FLOOR_STYLES: dict[str, list[tuple[str, float, str, str]]] = {
    "living room": [("wood", 0.6, "brown", "dark brown"), ("wood", 0.5, "beige", "brown")],
    "bedroom": [("noise", 0.3, "beige", "cream"), ("wood", 0.5, "beige", "brown"), ("noise", 0.3, "light blue", "gray")],
    "kitchen": [("tiles", 0.4, "white", "gray"), ("checker", 0.4, "black", "white")],
    "bathroom": [("tiles", 0.2, "light blue", "white"), ("tiles", 0.25, "white", "teal")],
    "dining room": [("wood", 0.4, "dark brown", "brown"), ("checker", 0.6, "beige", "brown")],
    "office": [("noise", 0.25, "gray", "silver"), ("stripes", 0.3, "gray", "blue")],
    "hallway": [("stripes", 0.5, "brown", "beige"), ("tiles", 0.5, "beige", "cream")],
    "laundry room": [("tiles", 0.3, "gray", "white")],
}
WALL_STYLES: dict[str, list[tuple[str, float, str, str]]] = {
    "living room": [("plain", 1.0, "cream", "cream"), ("stripes", 0.4, "beige", "cream")],
    "bedroom": [("plain", 1.0, "light blue", "light blue"), ("plain", 1.0, "pink", "pink"), ("noise", 0.5, "cream", "beige")],
    "kitchen": [("tiles", 0.15, "white", "silver"), ("plain", 1.0, "yellow", "yellow")],
    "bathroom": [("tiles", 0.2, "white", "light blue"), ("tiles", 0.15, "teal", "white")],
    "dining room": [("stripes", 0.3, "orange", "cream"), ("plain", 1.0, "beige", "beige")],
    "office": [("plain", 1.0, "gray", "gray"), ("noise", 0.5, "green", "gray")],
    "hallway": [("plain", 1.0, "white", "white"), ("stripes", 0.6, "cream", "white")],
    "laundry room": [("plain", 1.0, "silver", "silver")],
}


def _surface(kind: str, room_type: str, style: tuple[str, float, str, str]) -> Material:
    """A floor / wall material named after its room type."""
    pattern, scale, c1, c2 = style
    color2 = NAMED_COLORS[c2] if pattern != "plain" else None
    return Material(f"{room_type} {kind} {pattern} {c1}", NAMED_COLORS[c1], pattern=pattern, pattern_scale=scale, color2=color2)


def room_surfaces(room_type: str, rng: np.random.Generator) -> tuple[Material, Material]:
    """(floor, wall) materials of a room of this type (one style drawn per house and type)."""
    floors, walls = FLOOR_STYLES[room_type], WALL_STYLES[room_type]
    return (
        _surface("floor", room_type, floors[int(rng.integers(len(floors)))]),
        _surface("wall", room_type, walls[int(rng.integers(len(walls)))]),
    )


CEILING = Material("ceiling", (0.96, 0.96, 0.94))
EXTERIOR_WALL = Material("exterior wall", (0.62, 0.60, 0.56), pattern="noise", pattern_scale=0.5, color2=(0.55, 0.53, 0.5))
DOOR_FRAME = Material("door frame", NAMED_COLORS["white"])
