"""Furnishing programs: what each kind of room holds and where it stands.

A program takes a Furnisher (one room, its box cap) and the scene's generator. Placement
failures are normal (a small room takes fewer pieces); the Furnisher's rules keep the room
passable whatever lands.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from rtnav.envs.scenes import catalog as cat
from rtnav.envs.scenes.furnish import Furnisher

Program = Callable[[Furnisher, np.random.Generator], None]


def _long_yaw(f: Furnisher) -> float:
    """Yaw that lines a group's long side up with the room's long side."""
    return 0.0 if f.width >= f.depth else math.pi / 2


def office(f: Furnisher, rng: np.random.Generator) -> None:
    f.against_wall(cat.desk_with_chair(rng))
    if rng.random() < 0.6 and f.width * f.depth > 16:
        f.against_wall(cat.desk_with_chair(rng))
    f.against_wall(cat.bookshelf(rng) if rng.random() < 0.6 else cat.cabinet(rng))
    if rng.random() < 0.5:
        f.against_wall(cat.cabinet(rng) if rng.random() < 0.5 else cat.bookshelf(rng))
    if rng.random() < 0.3:
        f.free(cat.armchair(rng))
    if rng.random() < 0.5:
        f.against_wall(cat.plant(rng), corner=True)


def meeting_room(f: Furnisher, rng: np.random.Generator) -> None:
    long_side = max(f.width, f.depth) - 2 * f.gap - 1.2
    length = float(np.clip(long_side, 1.6, 3.2))
    chairs = max(0, min(6, f.cap - 1))  # a tight box budget seats fewer
    # Smaller rooms (or budgets) take a shorter table with fewer chairs.
    for n, tl in ((chairs, length), (min(chairs, 2), 1.6), (0, 1.6)):
        if f.centre(cat.meeting_table(rng, n, tl), yaw=_long_yaw(f)):
            break
    if rng.random() < 0.6:
        f.against_wall(cat.cabinet(rng))
    if rng.random() < 0.5:
        f.against_wall(cat.plant(rng), corner=True)


def kitchen(f: Furnisher, rng: np.random.Generator) -> None:
    if not f.against_wall(cat.counter_with_fridge(rng), corner=True):
        f.against_wall(cat.counter_with_fridge(rng))
    if not f.free(cat.dining_table(rng, int(rng.integers(3, 5))), yaw=0.0):
        f.free(cat.dining_table(rng, 2), yaw=0.0)
    if rng.random() < 0.5:
        f.against_wall(cat.water_cooler(rng))


def storage(f: Furnisher, rng: np.random.Generator) -> None:
    for _ in range(int(rng.integers(2, 5))):
        f.against_wall(cat.shelving(rng))
    for _ in range(int(rng.integers(1, 3))):
        f.against_wall(cat.crates(rng, int(rng.integers(1, 4))), corner=rng.random() < 0.5)


def copy_room(f: Furnisher, rng: np.random.Generator) -> None:
    f.against_wall(cat.printer(rng))
    f.against_wall(cat.cabinet(rng))
    if rng.random() < 0.6:
        f.against_wall(cat.shelving(rng))


def break_room(f: Furnisher, rng: np.random.Generator) -> None:
    if not f.against_wall(cat.lounge(rng, int(rng.integers(1, 3)))):
        f.against_wall(cat.lounge(rng, 0))
    f.against_wall(cat.plant(rng), corner=True)
    if rng.random() < 0.6:
        f.against_wall(cat.water_cooler(rng))


def _extent(g, yaw: float) -> tuple[float, float]:
    """Full world-axis extent (x, y) of a group turned by yaw, metres."""
    c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
    return 2 * (c * g.hx + s * g.hy), 2 * (s * g.hx + c * g.hy)


def open_office(f: Furnisher, rng: np.random.Generator) -> None:
    yaw = _long_yaw(f)
    size = _extent(cat.desk_block(rng, 4), yaw)
    big = (size[0] + 0.1, size[1] + 0.1)
    pitch = (big[0] + f.gap + 0.1, big[1] + f.gap + 0.1)
    f.lattice(lambda: cat.desk_block(rng, 4), pitch, big, lambda: yaw, jitter=0.05)
    for _ in range(2):
        f.against_wall(cat.cabinet(rng) if rng.random() < 0.5 else cat.bookshelf(rng))
    f.against_wall(cat.plant(rng), corner=True)


def lobby(f: Furnisher, rng: np.random.Generator) -> None:
    """Entrance hall: columns down its middle if it is wide, reception, seating, plants."""
    narrow = min(f.width, f.depth)
    if narrow >= 5.5 and rng.random() < 0.8:
        size = float(rng.choice([0.4, 0.5]))
        lines = 2 if narrow >= 8.0 else 1
        spacing = narrow / (lines + 1)
        pitch = float(rng.uniform(4.0, 6.0))
        run = max(f.width, f.depth)
        n = max(1, int((run - 4.0) // pitch) + 1)
        cx, cy = (f.rect[0] + f.rect[2]) / 2, (f.rect[1] + f.rect[3]) / 2
        for a in range(lines):
            across = (a + 1) * spacing - narrow / 2
            for k in range(n):
                along = (k - (n - 1) / 2) * pitch
                wide = f.width >= f.depth
                x, y = (cx + along, cy + across) if wide else (cx + across, cy + along)
                f.at(cat.column(size, f.plan.cfg.wall_height), x, y, 0.0)
    if not f.against_wall(cat.reception_desk(rng), tries=32):
        f.free(cat.reception_desk(rng), yaw=_long_yaw(f))
    g = cat.lounge(rng, int(rng.integers(1, 3)))
    if rng.random() < 0.5 or not f.free(g, yaw=float(rng.uniform(-0.6, 0.6)), tries=40):
        f.against_wall(g, tries=32)
    if rng.random() < 0.6:
        f.free(cat.screen(rng))
    for _ in range(int(rng.integers(2, 4))):
        f.against_wall(cat.plant(rng), corner=rng.random() < 0.6)
    if rng.random() < 0.6:
        f.against_wall(cat.bench(rng))
    if rng.random() < 0.4:
        f.free(cat.armchair(rng))


def library(f: Furnisher, rng: np.random.Generator) -> None:
    """Parallel rows of double-sided shelves with reading tables where rows leave space."""
    along_x = f.width >= f.depth
    run = (f.width if along_x else f.depth) - 2 * f.gap
    across = f.depth if along_x else f.width
    length = float(min(run, rng.uniform(3.0, 5.0)))
    aisle = float(rng.uniform(f.gap + 0.1, 1.3))
    pitch = 0.6 + aisle
    yaw = 0.0 if along_x else math.pi / 2
    n = int((across - 2 * f.gap - 0.6) // pitch) + 1
    if length >= 1.5:
        for k in range(max(0, n)):
            off = (k - (n - 1) / 2) * pitch
            cx, cy = (f.rect[0] + f.rect[2]) / 2, (f.rect[1] + f.rect[3]) / 2
            shift = float(rng.uniform(-0.3, 0.3))
            x, y = (cx + shift, cy + off) if along_x else (cx + off, cy + shift)
            f.at(cat.single("bookshelf", length, 0.6, float(rng.uniform(1.8, 2.0))), x, y, yaw)
    for _ in range(3):
        f.against_wall(cat.bookshelf(rng))
    f.free(cat.dining_table(rng, 2), yaw=0.0)
    f.against_wall(cat.plant(rng), corner=True)


def cafeteria(f: Furnisher, rng: np.random.Generator) -> None:
    """Serving counter along a wall and many small tables at loose angles."""
    f.against_wall(cat.counter_with_fridge(rng), corner=True)
    t = cat.dining_table(rng, 4)
    size = 2 * max(t.hx, t.hy) + 0.1
    pitch = size + f.gap + 0.1
    f.lattice(
        lambda: cat.dining_table(rng, int(rng.integers(2, 5))),
        (pitch, pitch),
        (size, size),
        lambda: float(rng.uniform(-0.3, 0.3)),
        jitter=0.15,
    )
    f.against_wall(cat.water_cooler(rng))
    f.against_wall(cat.plant(rng), corner=True)


def warehouse(f: Furnisher, rng: np.random.Generator) -> None:
    """Rows of free-standing shelving with wide aisles, crates along the walls."""
    along_x = f.width >= f.depth
    run = (f.width if along_x else f.depth) - 2 * (f.gap + 0.4)
    across = f.depth if along_x else f.width
    seg = float(rng.uniform(2.0, 4.0))
    gap_along = f.gap + 0.3
    depth = float(rng.uniform(0.8, 1.2))
    pitch_across = depth + float(rng.uniform(f.gap + 0.3, 1.6))
    pitch_along = seg + gap_along
    yaw = 0.0 if along_x else math.pi / 2
    px, py = (pitch_along, pitch_across) if along_x else (pitch_across, pitch_along)
    size = (seg, depth) if along_x else (depth, seg)
    if run >= seg and across >= depth + 2 * f.gap:
        h = float(rng.uniform(1.8, 2.0))
        f.lattice(lambda: cat.single("shelf", seg, depth, h), (px, py), size, lambda: yaw, 0.0)
    for _ in range(int(rng.integers(2, 4))):
        f.against_wall(cat.crates(rng, int(rng.integers(1, 4))), corner=rng.random() < 0.5)


def lab(f: Furnisher, rng: np.random.Generator) -> None:
    """Workbenches in rows, cabinets and shelves along the walls."""
    b = cat.workbench(rng)
    yaw = _long_yaw(f)
    size = _extent(b, yaw)
    along, across = 2 * b.hx + f.gap + 0.4, 2 * b.hy + f.gap + 0.5
    pitch = (along, across) if yaw == 0.0 else (across, along)
    f.lattice(lambda: cat.workbench(rng), pitch, size, lambda: yaw, jitter=0.1)
    for _ in range(3):
        f.against_wall(cat.cabinet(rng) if rng.random() < 0.5 else cat.shelving(rng))


def corridor(f: Furnisher, rng: np.random.Generator) -> None:
    """A few pieces along one corridor wall, only where the corridor stays wide enough.

    One wall only: pieces facing each other across the corridor would narrow it twice.
    """
    narrow = min(f.width, f.depth)
    long_sides = ("SN" if f.width >= f.depth else "WE")[int(rng.integers(2))]
    for make in (cat.bench, cat.plant, cat.water_cooler):
        g = make(rng)
        if narrow - 2 * g.hy - 0.02 >= f.plan.cfg.corridor_clear and rng.random() < 0.5:
            f.against_wall(g, sides=long_sides)


def nothing(f: Furnisher, rng: np.random.Generator) -> None:
    """Featureless on purpose (degenerate corridors)."""


PROGRAMS: dict[str, Program] = {
    "office": office,
    "meeting room": meeting_room,
    "kitchen": kitchen,
    "storage": storage,
    "copy room": copy_room,
    "break room": break_room,
    "open office": open_office,
    "lobby": lobby,
    "library": library,
    "cafeteria": cafeteria,
    "warehouse": warehouse,
    "lab": lab,
    "corridor": corridor,
    "nothing": nothing,
}


def furnish_rooms(
    plan, built, rng: np.random.Generator, gap: float | None = None, extra: Program | None = None
) -> None:
    """Run each region's program, sharing the remaining box budget by floor area.

    built: layout.BuiltRoom list. Halls go first (lobbies are the most distinctive places),
    then rooms, corridors last with a small cap. Each room may take its area's share of what
    is left when its turn comes, so boxes an early room leaves unused pass to later ones.
    gap: furniture clearance (default cfg.furniture_gap); extra: a second program run in
    every room after its own (clutter).
    """
    order = sorted(
        (b for b in built if b.program in PROGRAMS),
        key=lambda b: (b.program == "corridor", b.program != "lobby"),
    )
    left_area = sum(_area(b.room.rect) for b in order if b.program != "corridor")
    for b in order:
        if b.program == "corridor":
            cap = min(3, plan.remaining())
        else:
            area = _area(b.room.rect)
            cap = math.ceil(plan.remaining() * area / max(left_area, 1e-9))
            left_area -= area
        f = Furnisher(plan, b.room, rng, cap, gap)
        PROGRAMS[b.program](f, rng)
        if extra is not None and b.program != "corridor":
            extra(f, rng)


def _area(rect: tuple[float, float, float, float]) -> float:
    return (rect[2] - rect[0]) * (rect[3] - rect[1])
