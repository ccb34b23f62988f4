"""What goes into each room type, and where: furniture programmes run on a RoomPlanner, then clutter."""

from __future__ import annotations

from typing import Callable

from vlnrepro.scenes.placement import Placed, RoomPlanner

CLUTTER: dict[str, tuple[str, ...]] = {
    "living room": ("plant", "box", "basket", "stool", "lamp"),
    "bedroom": ("basket", "box", "plant", "stool"),
    "kitchen": ("stool", "trash can", "box"),
    "bathroom": ("basket", "trash can"),
    "dining room": ("plant", "stool", "box"),
    "office": ("box", "trash can", "plant", "stool"),
    "hallway": ("plant", "box", "basket"),
    "laundry room": ("basket", "box"),
}
CLUTTER_PER_M2 = 0.08


class _Ctx:
    """A planner plus the house's furniture density (scales the probability of optional pieces)."""

    def __init__(self, plan: RoomPlanner, density: float):
        self.plan, self.density, self.rng = plan, density, plan.rng

    def maybe(self, p: float) -> bool:
        """True with probability min(1, p * density)."""
        return bool(self.rng.random() < min(1.0, p * self.density))

    def wall(self, category: str, where: str = "any", sides: list[int] | None = None) -> Placed | None:
        """Against a random wall (length-weighted), retried."""
        plan = self.plan

        def one() -> Placed | None:
            side = plan.random_side() if sides is None else sides[int(self.rng.integers(len(sides)))]
            return plan.against_wall(category, side, where)

        return plan.retry(one)

    def center(self, category: str, jitter: float = 0.25) -> Placed | None:
        """Free-standing near the room centre, retried with growing jitter."""
        plan = self.plan
        cx, cz = (plan.x0 + plan.x1) / 2, (plan.z0 + plan.z1) / 2
        turns = 0 if plan.x1 - plan.x0 >= plan.z1 - plan.z0 else 1

        def one() -> Placed | None:
            j = jitter * (1 + 3 * self.rng.random())
            return plan.free(category, (cx + self.rng.uniform(-j, j), cz + self.rng.uniform(-j, j)), turns + 2 * int(self.rng.integers(2)))

        return plan.retry(one)


def _bedroom(c: _Ctx) -> None:
    """Bed with nightstands (and lamps), wardrobe, dresser, desk, plant, rug."""
    bed = c.wall("bed" if c.rng.random() < 0.7 else "single bed", "center")
    if bed is not None:
        for _ in range(2):
            if c.maybe(0.7):
                stand = c.plan.beside("nightstand", bed)
                if stand is not None and c.maybe(0.6):
                    c.plan.on_top("table lamp", stand)
        if c.maybe(0.3):
            c.plan.retry(lambda: c.plan.in_front("rug", bed, -0.6, face_base=False))
    for cat, p in (("wardrobe", 0.8), ("dresser", 0.5), ("plant", 0.3), ("lamp", 0.3)):
        if c.maybe(p):
            c.wall(cat, "corner" if cat in ("plant", "lamp") else "any")
    if c.maybe(0.3):
        desk = c.wall("desk")
        if desk is not None:
            c.plan.in_front("office chair", desk, 0.05, face_base=True)


def _living(c: _Ctx) -> None:
    """Sofa facing a TV on a cabinet, coffee table, armchairs, bookshelf, plants, lamp, rug."""
    if c.maybe(0.6):
        c.center("rug", 0.1)
    sofa = c.wall("sofa", "center")
    if sofa is not None:
        if c.maybe(0.8):
            c.plan.retry(lambda: c.plan.in_front("coffee table", sofa, float(c.rng.uniform(0.4, 0.6)), face_base=False))
        stand = c.plan.retry(lambda: c.plan.against_wall("cabinet", (sofa.side + 2) % 4, "center"))
        if stand is not None:
            c.plan.on_top("tv", stand)
    for cat, p in (("armchair", 0.6), ("armchair", 0.3), ("bookshelf", 0.5), ("plant", 0.7), ("plant", 0.3), ("lamp", 0.5)):
        if c.maybe(p):
            c.wall(cat, "corner" if cat in ("plant", "lamp") else "any")


def _kitchen(c: _Ctx) -> None:
    """Counter with a sink, stove and fridge beside it, maybe a small table with chairs."""
    counter = c.wall("counter", "corner")
    if counter is not None:
        c.plan.on_top("kitchen sink", counter, float(c.rng.uniform(-0.3, 0.3)))
        stove = c.plan.beside("stove", counter)
        fridge = c.plan.beside("fridge", stove if stove is not None else counter)
        if fridge is None:
            c.wall("fridge", "corner")
    else:
        c.wall("fridge", "corner")
    if c.maybe(0.3):
        c.wall("counter")
    if c.maybe(0.5):
        table = c.center("round table" if c.rng.random() < 0.5 else "table", 0.3)
        if table is not None:
            c.plan.around("chair", table, int(c.rng.integers(2, 5)))
    if c.maybe(0.5):
        c.wall("trash can", "corner")


def _bathroom(c: _Ctx) -> None:
    """Toilet, sink, bathtub, maybe a cabinet or washing machine."""
    c.wall("bathtub", "corner")
    c.wall("toilet")
    c.wall("sink")
    for cat, p in (("cabinet", 0.2), ("washing machine", 0.2), ("trash can", 0.5)):
        if c.maybe(p):
            c.wall(cat)


def _dining(c: _Ctx) -> None:
    """Dining table with chairs, sideboard, plant, lamp."""
    if c.maybe(0.3):
        c.center("rug", 0.1)
    table = c.center("table" if c.rng.random() < 0.7 else "round table", 0.2)
    if table is not None:
        c.plan.around("chair", table, int(c.rng.integers(4, 7)))
    for cat, p in (("cabinet", 0.7), ("plant", 0.5), ("lamp", 0.3), ("bookshelf", 0.2)):
        if c.maybe(p):
            c.wall(cat, "corner" if cat in ("plant", "lamp") else "any")


def _office(c: _Ctx) -> None:
    """Desk with an office chair, bookshelves, cabinet, plant, lamp."""
    desk = c.wall("desk")
    if desk is not None:
        c.plan.in_front("office chair", desk, 0.05, face_base=True)
        if c.maybe(0.4):
            c.plan.on_top("table lamp", desk, float(c.rng.uniform(-0.3, 0.3)))
    for cat, p in (("bookshelf", 0.8), ("bookshelf", 0.4), ("cabinet", 0.5), ("plant", 0.5), ("lamp", 0.4), ("armchair", 0.2)):
        if c.maybe(p):
            c.wall(cat, "corner" if cat in ("plant", "lamp") else "any")


def _hallway(c: _Ctx) -> None:
    """Bench, narrow cabinet, coat rack, plants."""
    for cat, p in (("bench", 0.4), ("cabinet", 0.3), ("coat rack", 0.4), ("plant", 0.5)):
        if c.maybe(p):
            c.wall(cat, "corner" if cat in ("plant", "coat rack") else "any")


def _laundry(c: _Ctx) -> None:
    """Washing machines, cabinet, basket."""
    machine = c.wall("washing machine", "corner")
    if machine is not None and c.maybe(0.5):
        c.plan.beside("washing machine", machine)
    for cat, p in (("cabinet", 0.7), ("counter", 0.3), ("basket", 0.8)):
        if c.maybe(p):
            c.wall(cat)


PROGRAMMES: dict[str, Callable[[_Ctx], None]] = {
    "bedroom": _bedroom, "living room": _living, "kitchen": _kitchen, "bathroom": _bathroom,
    "dining room": _dining, "office": _office, "hallway": _hallway, "laundry room": _laundry,
}


def furnish(plan: RoomPlanner, room_type: str, density: float, clutter: float) -> list[Placed]:
    """Run the room type's programme, then add clutter (about CLUTTER_PER_M2 * clutter items per m^2)."""
    ctx = _Ctx(plan, density)
    if density > 0:
        PROGRAMMES[room_type](ctx)
    n = int(plan.rng.poisson(CLUTTER_PER_M2 * clutter * plan.area)) if clutter > 0 else 0
    choices = CLUTTER[room_type]
    for _ in range(n):
        cat = choices[int(plan.rng.integers(len(choices)))]
        plan.retry(lambda: plan.near_gap(cat))
    return plan.placed
