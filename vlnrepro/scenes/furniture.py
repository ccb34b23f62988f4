"""Furniture of named categories built from boxes, cylinders and ellipsoids, in a local frame.

Local frame: footprint x in [-w/2, w/2], z in [-d/2, d/2], y from 0 (the object's base) up; the object's front
faces +z (a sofa's seat, a fridge's door), its back is at -z (against a wall).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from vlnrepro.scenes.geometry import Part, box, cylinder, ellipsoid

MatFn = Callable[[str, str], int]  # (colour name, pattern) -> material index


@dataclass(frozen=True)
class Category:
    """Size ranges (w, d, h in metres), colour names to draw from, and whether the agent can walk over it."""

    w: tuple[float, float]
    d: tuple[float, float]
    h: tuple[float, float]
    colors: tuple[str, ...]
    blocks: bool = True


CATEGORIES: dict[str, Category] = {
    "bed": Category((1.4, 1.8), (2.0, 2.1), (0.55, 0.6), ("white", "blue", "red", "beige", "gray", "green", "purple")),
    "single bed": Category((0.9, 1.0), (1.9, 2.0), (0.55, 0.6), ("blue", "red", "pink", "yellow", "green")),
    "sofa": Category((1.6, 2.3), (0.85, 0.95), (0.8, 0.9), ("red", "blue", "gray", "green", "beige", "brown", "black")),
    "armchair": Category((0.8, 0.95), (0.8, 0.9), (0.8, 0.9), ("red", "blue", "gray", "green", "beige", "yellow")),
    "table": Category((1.2, 1.8), (0.8, 1.0), (0.74, 0.76), ("brown", "dark brown", "white", "black")),
    "round table": Category((0.9, 1.1), (0.9, 1.1), (0.74, 0.76), ("brown", "white", "black")),
    "coffee table": Category((0.9, 1.2), (0.5, 0.6), (0.4, 0.45), ("brown", "dark brown", "white", "black")),
    "chair": Category((0.42, 0.48), (0.45, 0.5), (0.85, 0.95), ("brown", "dark brown", "white", "black", "red")),
    "office chair": Category((0.55, 0.6), (0.55, 0.6), (0.95, 1.05), ("black", "gray", "blue", "red")),
    "fridge": Category((0.6, 0.8), (0.62, 0.7), (1.7, 1.9), ("white", "silver", "black")),
    "stove": Category((0.6, 0.6), (0.6, 0.6), (0.9, 0.9), ("white", "silver", "black")),
    "counter": Category((1.2, 2.4), (0.6, 0.62), (0.9, 0.92), ("white", "brown", "gray", "blue", "green", "cream")),
    "sink": Category((0.55, 0.8), (0.45, 0.5), (0.85, 0.9), ("white", "brown", "gray", "blue")),
    "kitchen sink": Category((0.5, 0.6), (0.4, 0.45), (0.25, 0.3), ("silver",)),
    "toilet": Category((0.38, 0.42), (0.65, 0.72), (0.75, 0.8), ("white",)),
    "bathtub": Category((1.5, 1.7), (0.7, 0.8), (0.55, 0.6), ("white", "cream")),
    "washing machine": Category((0.6, 0.6), (0.6, 0.62), (0.85, 0.85), ("white", "silver")),
    "desk": Category((1.0, 1.5), (0.6, 0.75), (0.74, 0.76), ("brown", "white", "black", "dark brown")),
    "bookshelf": Category((0.7, 1.2), (0.3, 0.38), (1.5, 2.0), ("brown", "white", "black", "dark brown")),
    "cabinet": Category((0.7, 1.2), (0.4, 0.5), (0.6, 0.9), ("brown", "white", "black", "gray", "blue")),
    "wardrobe": Category((1.0, 1.7), (0.55, 0.6), (1.9, 2.1), ("brown", "white", "dark brown", "gray")),
    "dresser": Category((0.9, 1.3), (0.45, 0.5), (0.8, 1.0), ("brown", "white", "dark brown", "cream")),
    "nightstand": Category((0.4, 0.5), (0.38, 0.42), (0.5, 0.6), ("brown", "white", "dark brown")),
    "tv": Category((0.9, 1.4), (0.2, 0.22), (0.55, 0.85), ("black",)),
    "lamp": Category((0.35, 0.42), (0.35, 0.42), (1.5, 1.7), ("white", "yellow", "cream", "orange", "black")),
    "table lamp": Category((0.22, 0.26), (0.22, 0.26), (0.4, 0.5), ("white", "yellow", "cream", "orange")),
    "plant": Category((0.4, 0.6), (0.4, 0.6), (0.7, 1.5), ("green",)),
    "rug": Category((1.6, 2.4), (1.2, 1.8), (0.01, 0.01), ("red", "blue", "beige", "gray", "green", "purple"), blocks=False),
    "box": Category((0.3, 0.6), (0.3, 0.5), (0.25, 0.5), ("brown", "beige")),
    "basket": Category((0.35, 0.45), (0.35, 0.45), (0.35, 0.5), ("beige", "brown", "white")),
    "trash can": Category((0.28, 0.35), (0.28, 0.35), (0.4, 0.6), ("gray", "black", "silver", "white")),
    "stool": Category((0.35, 0.4), (0.35, 0.4), (0.45, 0.65), ("brown", "black", "red", "white")),
    "bench": Category((1.0, 1.4), (0.35, 0.4), (0.45, 0.48), ("brown", "dark brown", "white")),
    "coat rack": Category((0.45, 0.5), (0.45, 0.5), (1.7, 1.8), ("dark brown", "black", "silver")),
}

_WOOD = {"brown", "dark brown", "beige", "cream"}


def _surface(color: str) -> str:
    """Pattern of a furniture body: wood grain for wood colours, else plain."""
    return "wood" if color in _WOOD else "plain"


def _legs(x: float, z: float, y1: float, t: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Four square legs of side t at the corners of [-x, x] x [-z, z]."""
    return [box((sx * x - t / 2, 0, sz * z - t / 2), (sx * x + t / 2, y1, sz * z + t / 2)) for sx in (-1, 1) for sz in (-1, 1)]


def _p(geoms: list[tuple[np.ndarray, np.ndarray]], material: int) -> list[Part]:
    """Parts of one material."""
    return [Part(v, f, material) for v, f in geoms]


def build(category: str, w: float, d: float, h: float, color: str, mat: MatFn, rng: np.random.Generator, detail: int) -> list[Part]:
    """The parts of one piece of furniture (dispatch on category)."""
    return _BUILDERS[category](w, d, h, color, mat, rng, max(1, int(detail)))


def _bed(w, d, h, color, mat, rng, detail):
    wood, cloth, white = mat("brown", "wood"), mat(color, "plain"), mat("white", "plain")
    x, z = w / 2, d / 2
    parts = _p([box((-x, 0, -z), (x, 0.3, z)), box((-x, 0, -z), (x, 1.0, -z + 0.06))], wood)
    parts += _p([box((-x + 0.03, 0.3, -z + 0.06), (x - 0.03, h - 0.03, z - 0.03))], white)
    parts += _p([box((-x + 0.01, h - 0.05, -z + 0.65), (x - 0.01, h, z - 0.01))], cloth)
    n = 2 if w > 1.2 else 1
    pw = (w - 0.2) / n
    parts += _p([box((-x + 0.1 + i * pw + 0.03, h - 0.03, -z + 0.12), (-x + 0.1 + (i + 1) * pw - 0.03, h + 0.1, -z + 0.5)) for i in range(n)], white)
    return parts


def _sofa(w, d, h, color, mat, rng, detail):
    cloth, dark = mat(color, "plain"), mat("dark brown", "plain")
    x, z, arm = w / 2, d / 2, 0.18
    parts = _p([box((-x, 0.08, -z), (x, 0.42, z)), box((-x, 0.08, -z), (x, h, -z + 0.22))], cloth)
    parts += _p([box((-x, 0.08, -z), (-x + arm, 0.62, z)), box((x - arm, 0.08, -z), (x, 0.62, z))], cloth)
    n = max(1, int(round((w - 2 * arm) / 0.6)))
    cw = (w - 2 * arm) / n
    parts += _p([box((-x + arm + i * cw + 0.01, 0.42, -z + 0.22), (-x + arm + (i + 1) * cw - 0.01, 0.52, z - 0.02)) for i in range(n)], cloth)
    parts += _p(_legs(x - 0.05, z - 0.05, 0.08, 0.05), dark)
    return parts


def _table(w, d, h, color, mat, rng, detail):
    m = mat(color, _surface(color))
    x, z = w / 2, d / 2
    return _p([box((-x, h - 0.04, -z), (x, h, z)), *_legs(x - 0.06, z - 0.06, h - 0.04, 0.06)], m)


def _round_table(w, d, h, color, mat, rng, detail):
    m, s = mat(color, _surface(color)), 12 * detail
    r = min(w, d) / 2
    return _p([cylinder((0, 0), h - 0.04, h, r, s), cylinder((0, 0), 0.04, h - 0.04, 0.06, s), cylinder((0, 0), 0, 0.04, r * 0.5, s)], m)


def _coffee_table(w, d, h, color, mat, rng, detail):
    m = mat(color, _surface(color))
    x, z = w / 2, d / 2
    return _p([box((-x, h - 0.04, -z), (x, h, z)), box((-x + 0.05, 0.12, -z + 0.05), (x - 0.05, 0.15, z - 0.05)), *_legs(x - 0.04, z - 0.04, h - 0.04, 0.05)], m)


def _chair(w, d, h, color, mat, rng, detail):
    m = mat(color, _surface(color))
    x, z, seat = w / 2, d / 2, 0.45
    return _p([box((-x, seat - 0.04, -z), (x, seat, z)), box((-x, seat, -z), (x, h, -z + 0.05)), *_legs(x - 0.03, z - 0.03, seat - 0.04, 0.04)], m)


def _office_chair(w, d, h, color, mat, rng, detail):
    m, metal, s = mat(color, "plain"), mat("black", "plain"), 12 * detail
    x, z = w / 2, d / 2
    parts = _p([cylinder((0, 0), 0, 0.05, min(x, z), s), cylinder((0, 0), 0.05, 0.42, 0.03, s)], metal)
    parts += _p([box((-x + 0.04, 0.42, -z + 0.04), (x - 0.04, 0.5, z - 0.04)), box((-x + 0.06, 0.55, -z + 0.04), (x - 0.06, h, -z + 0.1))], m)
    parts += _p([box((-0.03, 0.42, -z + 0.04), (0.03, 0.58, -z + 0.08))], metal)
    return parts


def _fridge(w, d, h, color, mat, rng, detail):
    body, dark, handle = mat(color, "plain"), mat("black", "plain"), mat("silver" if color != "silver" else "gray", "plain")
    x, z, split = w / 2, d / 2, h * 0.62
    parts = _p([box((-x, 0, -z), (x, split - 0.01, z)), box((-x, split + 0.01, -z), (x, h, z))], body)
    parts += _p([box((-x + 0.01, split - 0.01, -z + 0.02), (x - 0.01, split + 0.01, z - 0.01))], dark)
    parts += _p([box((x - 0.1, split - 0.5, z), (x - 0.07, split - 0.1, z + 0.04)), box((x - 0.1, split + 0.1, z), (x - 0.07, split + 0.35, z + 0.04))], handle)
    return parts


def _stove(w, d, h, color, mat, rng, detail):
    body, black, s = mat(color, "plain"), mat("black", "plain"), 12 * detail
    x, z = w / 2, d / 2
    parts = _p([box((-x, 0, -z), (x, h - 0.02, z))], body)
    parts += _p([box((-x, h - 0.02, -z), (x, h, z)), box((-x + 0.08, 0.15, z), (x - 0.08, h - 0.25, z + 0.01))], black)
    parts += _p([cylinder((sx * w / 4, sz * d / 4), h, h + 0.012, 0.08, s) for sx in (-1, 1) for sz in (-1, 1)], mat("gray", "plain"))
    return parts


def _counter(w, d, h, color, mat, rng, detail):
    body, top, handle = mat(color, _surface(color)), mat("gray", "noise"), mat("silver", "plain")
    x, z = w / 2, d / 2
    parts = _p([box((-x, 0.1, -z), (x, h - 0.04, z)), box((-x, 0, -z), (x, 0.1, z - 0.06))], body)
    parts += _p([box((-x, h - 0.04, -z), (x, h, z + 0.02))], top)
    n = max(1, int(round(w / 0.6)))
    cw = w / n
    parts += _p([box((-x + (i + 0.5) * cw - 0.06, h - 0.16, z), (-x + (i + 0.5) * cw + 0.06, h - 0.14, z + 0.025)) for i in range(n)], handle)
    return parts


def _sink(w, d, h, color, mat, rng, detail):
    body, white, metal, s = mat(color, _surface(color)), mat("white", "plain"), mat("silver", "plain"), 12 * detail
    x, z = w / 2, d / 2
    parts = _p([box((-x, 0, -z), (x, h - 0.12, z))], body)
    parts += _p([box((-x, h - 0.12, -z), (x, h, -z + 0.04)), box((-x, h - 0.12, z - 0.04), (x, h, z)),
                 box((-x, h - 0.12, -z), (-x + 0.04, h, z)), box((x - 0.04, h - 0.12, -z), (x, h, z))], white)
    parts += _p([box((-x + 0.04, h - 0.14, -z + 0.04), (x - 0.04, h - 0.1, z - 0.04))], white)
    parts += _p([cylinder((0, -z + 0.06), h, h + 0.18, 0.015, s), box((-0.015, h + 0.15, -z + 0.06), (0.015, h + 0.18, -z + 0.2))], metal)
    return parts


def _kitchen_sink(w, d, h, color, mat, rng, detail):
    metal, s = mat("silver", "plain"), 12 * detail
    x, z = w / 2, d / 2
    parts = _p([box((-x, 0, -z), (x, 0.015, -z + 0.03)), box((-x, 0, z - 0.03), (x, 0.015, z)),
                box((-x, 0, -z), (-x + 0.03, 0.015, z)), box((x - 0.03, 0, -z), (x, 0.015, z))], metal)
    parts += _p([cylinder((0, -z + 0.015), 0.015, h, 0.015, s), box((-0.015, h - 0.03, -z + 0.015), (0.015, h, -z + 0.2))], metal)
    return parts


def _toilet(w, d, h, color, mat, rng, detail):
    m, s = mat(color, "plain"), 12 * detail
    x, z = w / 2, d / 2
    r = x * 0.95
    parts = _p([box((-x, 0.35, -z), (x, h, -z + 0.2)), box((-x * 0.6, 0, -z + 0.05), (x * 0.6, 0.35, -z + 0.35))], m)
    parts += _p([cylinder((0, z - r - 0.02), 0, 0.38, r * 0.7, s, r_top=r), cylinder((0, z - r - 0.02), 0.38, 0.41, r, s)], m)
    return parts


def _bathtub(w, d, h, color, mat, rng, detail):
    m, metal, s = mat(color, "plain"), mat("silver", "plain"), 12 * detail
    x, z, t = w / 2, d / 2, 0.08
    parts = _p([box((-x, 0, -z), (x, 0.12, z)), box((-x, 0, -z), (x, h, -z + t)), box((-x, 0, z - t), (x, h, z)),
                box((-x, 0, -z), (-x + t, h, z)), box((x - t, 0, -z), (x, h, z))], m)
    parts += _p([cylinder((-x + 0.04, 0), h, h + 0.2, 0.015, s)], metal)
    return parts


def _washing_machine(w, d, h, color, mat, rng, detail):
    m, dark, s = mat(color, "plain"), mat("black", "plain"), 12 * detail
    x, z = w / 2, d / 2
    return _p([box((-x, 0, -z), (x, h, z))], m) + _p([box((-0.18, 0.2, z), (0.18, 0.56, z + 0.02)), box((-x + 0.05, h - 0.1, z), (-x + 0.25, h - 0.04, z + 0.01))], dark)


def _desk(w, d, h, color, mat, rng, detail):
    m, handle = mat(color, _surface(color)), mat("silver", "plain")
    x, z = w / 2, d / 2
    parts = _p([box((-x, h - 0.03, -z), (x, h, z)), box((-x, 0, -z), (-x + 0.03, h - 0.03, z)), box((x - 0.4, 0, -z), (x, h - 0.03, z))], m)
    parts += _p([box((-x + 0.03, h - 0.5, -z), (x - 0.4, h - 0.03, -z + 0.02))], m)
    parts += _p([box((x - 0.25, y, z), (x - 0.15, y + 0.02, z + 0.02)) for y in (0.2, 0.45, 0.62)], handle)
    return parts


def _bookshelf(w, d, h, color, mat, rng, detail):
    m = mat(color, _surface(color))
    x, z, t = w / 2, d / 2, 0.02
    n_shelves = max(3, int(h / 0.38))
    parts = _p([box((-x, 0, -z), (-x + t, h, z)), box((x - t, 0, -z), (x, h, z)), box((-x, 0, -z), (x, h, -z + t))], m)
    gap = (h - t) / n_shelves
    parts += _p([box((-x + t, i * gap, -z + t), (x - t, i * gap + t, z)) for i in range(n_shelves + 1)], m)
    book_colors = ("red", "blue", "green", "yellow", "black", "white", "orange", "purple", "teal")
    for i in range(n_shelves):
        y0, xb = i * gap + t, -x + t
        while True:
            bw, bh = rng.uniform(0.02, 0.05), rng.uniform(0.6, 0.9) * (gap - t)
            if xb + bw > x - t or rng.random() < 0.03:
                break
            if rng.random() < 0.85:
                parts += _p([box((xb, y0, -z + t + 0.01), (xb + bw, y0 + bh, z - rng.uniform(0.02, 0.06)))], mat(book_colors[int(rng.integers(len(book_colors)))], "plain"))
            xb += bw + 0.002
    return parts


def _cabinet(w, d, h, color, mat, rng, detail):
    m, dark, handle = mat(color, _surface(color)), mat("dark brown" if color != "dark brown" else "black", "plain"), mat("silver", "plain")
    x, z = w / 2, d / 2
    n = max(1, int(round(w / 0.5)))
    cw = w / n
    parts = _p([box((-x, 0.05, -z), (x, h, z)), box((-x + 0.03, 0, -z + 0.03), (x - 0.03, 0.05, z - 0.03))], m)
    parts += _p([box((-x + i * cw - 0.005, 0.08, z), (-x + i * cw + 0.005, h - 0.03, z + 0.005)) for i in range(1, n)], dark)
    parts += _p([box((-x + (i + 0.5) * cw - 0.015, h - 0.2, z), (-x + (i + 0.5) * cw + 0.015, h - 0.08, z + 0.025)) for i in range(n)], handle)
    return parts


def _wardrobe(w, d, h, color, mat, rng, detail):
    m, dark, handle = mat(color, _surface(color)), mat("black", "plain"), mat("silver", "plain")
    x, z = w / 2, d / 2
    parts = _p([box((-x, 0, -z), (x, h, z))], m)
    parts += _p([box((-0.005, 0.05, z), (0.005, h - 0.05, z + 0.005))], dark)
    parts += _p([box((s * 0.04 - 0.012, h * 0.45, z), (s * 0.04 + 0.012, h * 0.6, z + 0.03)) for s in (-1, 1)], handle)
    return parts


def _dresser(w, d, h, color, mat, rng, detail):
    m, dark, handle = mat(color, _surface(color)), mat("black", "plain"), mat("silver", "plain")
    x, z = w / 2, d / 2
    n = 3 if h < 0.9 else 4
    dh = (h - 0.08) / n
    parts = _p([box((-x, 0.04, -z), (x, h, z)), *_legs(x - 0.03, z - 0.03, 0.04, 0.04)], m)
    parts += _p([box((-x + 0.02, 0.04 + i * dh - 0.004, z), (x - 0.02, 0.04 + i * dh + 0.004, z + 0.004)) for i in range(1, n)], dark)
    parts += _p([box((-0.08, 0.04 + (i + 0.5) * dh - 0.01, z), (0.08, 0.04 + (i + 0.5) * dh + 0.01, z + 0.02)) for i in range(n)], handle)
    return parts


def _nightstand(w, d, h, color, mat, rng, detail):
    return _dresser(w, d, h, color, mat, rng, detail)


def _tv(w, d, h, color, mat, rng, detail):
    black, screen = mat("black", "plain"), mat("gray", "plain")
    x, z = w / 2, d / 2
    parts = _p([box((-0.18, 0, -z), (0.18, 0.02, z)), box((-0.03, 0.02, -0.02), (0.03, 0.1, 0.02)), box((-x, 0.08, -0.03), (x, h, 0.03))], black)
    parts += _p([box((-x + 0.02, 0.1, 0.03), (x - 0.02, h - 0.02, 0.035))], screen)
    return parts


def _lamp(w, d, h, color, mat, rng, detail):
    shade, metal, s = mat(color, "plain"), mat("black" if color != "black" else "silver", "plain"), 12 * detail
    r = min(w, d) / 2
    sh = 0.2 * h if h < 1.0 else 0.3
    parts = _p([cylinder((0, 0), 0, 0.03, r * 0.7, s), cylinder((0, 0), 0.03, h - sh * 0.8, 0.015, s)], metal)
    parts += _p([cylinder((0, 0), h - sh, h, r, s, r_top=r * 0.6)], shade)
    return parts


def _plant(w, d, h, color, mat, rng, detail):
    pot_color = ("brown", "white", "black", "orange", "gray", "blue")[int(rng.integers(6))]
    pot, leaf, stem, s = mat(pot_color, "plain"), mat(color, "noise"), mat("dark brown", "plain"), 12 * detail
    r = min(w, d) / 2
    ph = min(0.35, 0.3 * h)
    parts = _p([cylinder((0, 0), 0, ph, r * 0.55, s, r_top=r * 0.7)], pot)
    parts += _p([cylinder((0, 0), ph, ph + 0.3 * (h - ph), 0.02, s)], stem)
    fh = h - ph
    blobs = [((0, ph + 0.6 * fh, 0), (r * 0.8, 0.4 * fh, r * 0.8))]
    for _ in range(int(rng.integers(1, 3))):
        a = rng.uniform(0, 2 * np.pi)
        blobs.append(((0.3 * r * np.cos(a), ph + rng.uniform(0.35, 0.55) * fh, 0.3 * r * np.sin(a)), (r * 0.65, 0.3 * fh, r * 0.65)))
    parts += _p([ellipsoid(c, rr, detail + 1) for c, rr in blobs], leaf)
    return parts


def _rug(w, d, h, color, mat, rng, detail):
    pattern = ("stripes", "checker", "noise")[int(rng.integers(3))]
    return _p([box((-w / 2, 0, -d / 2), (w / 2, h, d / 2))], mat(color, pattern))


def _box(w, d, h, color, mat, rng, detail):
    m, tape = mat(color, "noise"), mat("beige" if color != "beige" else "brown", "plain")
    x, z = w / 2, d / 2
    return _p([box((-x, 0, -z), (x, h, z))], m) + _p([box((-0.03, h, -z), (0.03, h + 0.002, z))], tape)


def _basket(w, d, h, color, mat, rng, detail):
    r = min(w, d) / 2
    return _p([cylinder((0, 0), 0, h, r * 0.8, 12 * detail, r_top=r)], mat(color, "noise"))


def _trash_can(w, d, h, color, mat, rng, detail):
    r, s = min(w, d) / 2, 12 * detail
    return _p([cylinder((0, 0), 0, h, r * 0.9, s, r_top=r), cylinder((0, 0), h, h + 0.02, r * 1.02, s)], mat(color, "plain"))


def _stool(w, d, h, color, mat, rng, detail):
    m, s = mat(color, _surface(color)), 12 * detail
    r = min(w, d) / 2
    return _p([cylinder((0, 0), h - 0.04, h, r, s), cylinder((0, 0), 0, 0.03, r * 0.8, s), cylinder((0, 0), 0.03, h - 0.04, 0.03, s)], m)


def _bench(w, d, h, color, mat, rng, detail):
    m = mat(color, _surface(color))
    x, z = w / 2, d / 2
    return _p([box((-x, h - 0.05, -z), (x, h, z)), box((-x, 0, -z), (-x + 0.05, h - 0.05, z)), box((x - 0.05, 0, -z), (x, h - 0.05, z))], m)


def _coat_rack(w, d, h, color, mat, rng, detail):
    m, s = mat(color, "plain"), 12 * detail
    r = min(w, d) / 2
    parts = _p([cylinder((0, 0), 0, 0.03, r * 0.8, s), cylinder((0, 0), 0.03, h, 0.02, s)], m)
    parts += _p([box((-0.15, h - 0.15, -0.01), (0.15, h - 0.13, 0.01)), box((-0.01, h - 0.25, -0.15), (0.01, h - 0.23, 0.15))], m)
    return parts


_BUILDERS = {
    "bed": _bed, "single bed": _bed, "sofa": _sofa, "armchair": _sofa, "table": _table, "round table": _round_table,
    "coffee table": _coffee_table, "chair": _chair, "office chair": _office_chair, "fridge": _fridge, "stove": _stove,
    "counter": _counter, "sink": _sink, "kitchen sink": _kitchen_sink, "toilet": _toilet, "bathtub": _bathtub,
    "washing machine": _washing_machine, "desk": _desk, "bookshelf": _bookshelf, "cabinet": _cabinet, "wardrobe": _wardrobe,
    "dresser": _dresser, "nightstand": _nightstand, "tv": _tv, "lamp": _lamp, "table lamp": _lamp, "plant": _plant,
    "rug": _rug, "box": _box, "basket": _basket, "trash can": _trash_can, "stool": _stool, "bench": _bench, "coat rack": _coat_rack,
}
assert set(_BUILDERS) == set(CATEGORIES), "every category needs a builder"
