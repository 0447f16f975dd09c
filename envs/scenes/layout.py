"""Band layouts: the floor as columns (room bands or full-height halls) crossed by strips.

All coordinates here are integers in lattice quanta (SceneConfig.quantum, 0.05 m). The plan
spans x in [0, width_q] and y in [0, height_q] between outer-wall centrelines.

- Strips run along x, south to north; each is a band of rooms or a corridor.
- Columns run along y, west to east; a "bands" column carries the strips, cut into rooms
  by partitions; a "lobby" or "corridor" column is one full-height hall that the corridor
  strips open into (no wall where a corridor meets it).
- Each room (Cell) lists its doorways by side (S/N/W/E); the region on the other side is found
  by looking, so a doorway into a wall with nothing behind it is a layout error.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rtnav.envs.scenes.floor_plan import PlanBuilder
from rtnav.envs.scenes.scene import Room

RectQ = tuple[int, int, int, int]  # (x0, y0, x1, y1) in quanta


@dataclass
class DoorSpec:
    """A doorway in one side of a room: centre along that side and width, quanta (width even)."""

    side: str  # "S", "N", "W" or "E"
    centre_q: int
    width_q: int


@dataclass
class Cell:
    """A room of a bands column, between wall centrelines x0_q..x1_q of one strip."""

    name: str
    program: str  # furnishing program, e.g. "office", "kitchen"
    strip: int
    col: int
    x0_q: int
    x1_q: int
    doors: list[DoorSpec] = field(default_factory=list)


@dataclass
class Column:
    kind: str  # "bands", "lobby" (a hall that is a room) or "corridor" (a hall that is one)
    x0_q: int
    x1_q: int
    name: str = ""  # halls only
    program: str = ""  # halls only


@dataclass
class Strip:
    kind: str  # "rooms" or "corridor"
    y0_q: int
    y1_q: int
    name: str = ""  # corridors only


@dataclass
class BandLayout:
    columns: list[Column]
    strips: list[Strip]
    x_thick: list[int]  # wall thickness of each column boundary, quanta (outer walls at ends)
    y_thick: list[int]  # wall thickness of each strip boundary, quanta
    part_q: int  # thickness of partitions between rooms, quanta
    cells: list[Cell] = field(default_factory=list)

    @property
    def width_q(self) -> int:
        return self.columns[-1].x1_q

    @property
    def height_q(self) -> int:
        return self.strips[-1].y1_q


def split_run(rng: np.random.Generator, total_q: int, lo_q: int, hi_q: int) -> list[int]:
    """Random lengths in [lo_q, hi_q] that sum to total_q (raises if impossible)."""
    n_min, n_max = -(-total_q // hi_q), total_q // lo_q
    if n_min > n_max:
        raise ValueError(f"cannot split {total_q} quanta into parts of {lo_q}-{hi_q}")
    n = int(rng.integers(n_min, n_max + 1))
    extra = total_q - n * lo_q
    parts = [lo_q + int(s) for s in rng.multinomial(extra, np.full(n, 1.0 / n))]
    # Move any excess over hi_q to the shortest parts (keeps the sum, converges quickly).
    while max(parts) > hi_q:
        i, j = int(np.argmax(parts)), int(np.argmin(parts))
        move = min(parts[i] - hi_q, hi_q - parts[j])
        parts[i] -= move
        parts[j] += move
    return parts


def q_of(plan: PlanBuilder, metres: float) -> int:
    """Metres -> nearest whole number of quanta."""
    return int(round(metres / plan.cfg.quantum))


def even_q(plan: PlanBuilder, rng: np.random.Generator, lo: float, hi: float) -> int:
    """Random even number of quanta in [lo, hi] metres (even keeps half-widths on the lattice)."""
    return 2 * int(rng.integers(q_of(plan, lo) // 2, q_of(plan, hi) // 2 + 1))


def split_evenly(rng: np.random.Generator, total: int, n: int) -> list[int]:
    """n lengths summing to total, each within 20 % of total / n."""
    if n == 1:
        return [total]
    first = int(round(total / n * rng.uniform(0.8, 1.2)))
    return [first] + split_evenly(rng, total - first, n - 1)


def door_centre(
    rng: np.random.Generator, lo_q: int, hi_q: int, width_q: int, jamb_q: int
) -> int | None:
    """Random doorway centre so the doorway sits within [lo_q, hi_q] leaving jamb_q each side."""
    a, b = lo_q + jamb_q + width_q // 2, hi_q - jamb_q - width_q // 2
    if a > b:
        return None
    return int(rng.integers(a, b + 1))


def cell_rect(lay: BandLayout, cell: Cell) -> RectQ:
    """Free interior of a room (wall faces), quanta."""
    col = lay.columns[cell.col]
    tl = lay.x_thick[cell.col] if cell.x0_q == col.x0_q else lay.part_q
    tr = lay.x_thick[cell.col + 1] if cell.x1_q == col.x1_q else lay.part_q
    s = lay.strips[cell.strip]
    return (
        cell.x0_q + tl // 2,
        s.y0_q + lay.y_thick[cell.strip] // 2,
        cell.x1_q - tr // 2,
        s.y1_q - lay.y_thick[cell.strip + 1] // 2,
    )


def hall_rect(lay: BandLayout, c: int) -> RectQ:
    col = lay.columns[c]
    return (
        col.x0_q + lay.x_thick[c] // 2,
        lay.y_thick[0] // 2,
        col.x1_q - lay.x_thick[c + 1] // 2,
        lay.height_q - lay.y_thick[-1] // 2,
    )


def corridor_rect(lay: BandLayout, k: int) -> RectQ:
    """A corridor strip spans every column but lobbies (it crosses corridor halls)."""
    s = lay.strips[k]
    inner = [c for c, col in enumerate(lay.columns) if col.kind != "lobby"]
    c0, c1 = inner[0], inner[-1]
    return (
        lay.columns[c0].x0_q + lay.x_thick[c0] // 2,
        s.y0_q + lay.y_thick[k] // 2,
        lay.columns[c1].x1_q - lay.x_thick[c1 + 1] // 2,
        s.y1_q - lay.y_thick[k + 1] // 2,
    )


@dataclass
class BuiltRoom:
    room: Room
    program: str
    rect_q: RectQ


def _region_at(built: list[BuiltRoom], x_q: int, y_q: int) -> str:
    for b in built:
        x0, y0, x1, y1 = b.rect_q
        if x0 <= x_q <= x1 and y0 <= y_q <= y1:
            return b.room.name
    return ""


def build(lay: BandLayout, plan: PlanBuilder) -> list[BuiltRoom]:
    """Walls, doorways, rooms and doorway keep-outs of lay into plan; returns the regions."""
    w, h = lay.width_q, lay.height_q
    built: list[BuiltRoom] = []

    def add(name: str, kind: str, program: str, r: RectQ) -> None:
        rect = tuple(plan.m(v) for v in r)
        built.append(BuiltRoom(plan.add_room(name, kind, rect), program, r))

    for cell in lay.cells:
        add(cell.name, "room", cell.program, cell_rect(lay, cell))
    for c, col in enumerate(lay.columns):
        if col.kind != "bands":
            kind = "room" if col.kind == "lobby" else "corridor"
            add(col.name, kind, col.program, hall_rect(lay, c))
    for k, s in enumerate(lay.strips):
        if s.kind == "corridor":
            add(s.name, "corridor", "corridor", corridor_rect(lay, k))

    def opening(cell: Cell, d: DoorSpec, line_q: int, horizontal: bool, t_q: int):
        out = 1 if d.side in "NE" else -1
        probe = line_q + out * (t_q // 2 + 1)
        ends = (d.centre_q - d.width_q // 2 + 1, d.centre_q + d.width_q // 2 - 1)
        names = {
            _region_at(built, e, probe) if horizontal else _region_at(built, probe, e) for e in ends
        }
        if len(names) != 1 or "" in names:
            raise ValueError(f"doorway of {cell.name!r} on side {d.side} leads nowhere")
        return (d.centre_q, d.width_q, (cell.name, names.pop()))

    # Outer walls.
    to = lay.x_thick[0]
    plan.bounds = (
        plan.m(-to // 2),
        plan.m(-lay.y_thick[0] // 2),
        plan.m(w + lay.x_thick[-1] // 2),
        plan.m(h + lay.y_thick[-1] // 2),
    )
    plan.wall(True, 0, -to // 2, w + to // 2, lay.y_thick[0])
    plan.wall(True, h, -to // 2, w + to // 2, lay.y_thick[-1])
    plan.wall(False, 0, 0, h, lay.x_thick[0])
    plan.wall(False, w, 0, h, lay.x_thick[-1])

    # Walls between strips inside each bands column.
    for k in range(1, len(lay.strips)):
        if lay.strips[k - 1].kind == lay.strips[k].kind == "corridor":
            raise ValueError("two corridor strips may not touch")
        y, t = lay.strips[k].y0_q, lay.y_thick[k]
        for c, col in enumerate(lay.columns):
            if col.kind != "bands":
                continue
            cuts = [
                opening(cell, d, y, True, t)
                for cell in lay.cells
                if cell.col == c
                for d in cell.doors
                if (cell.strip == k and d.side == "S") or (cell.strip == k - 1 and d.side == "N")
            ]
            a, b = col.x0_q - lay.x_thick[c] // 2, col.x1_q + lay.x_thick[c + 1] // 2
            plan.wall(True, y, a, b, t, cuts)

    # Walls along column boundaries (room strips only: corridors run through).
    for c in range(1, len(lay.columns)):
        x, t = lay.columns[c].x0_q, lay.x_thick[c]
        for k, s in enumerate(lay.strips):
            if s.kind != "rooms":
                continue
            cuts = [
                opening(cell, d, x, False, t)
                for cell in lay.cells
                if cell.strip == k
                for d in cell.doors
                if (cell.col == c - 1 and d.side == "E" and cell.x1_q == x)
                or (cell.col == c and d.side == "W" and cell.x0_q == x)
            ]
            a, b = s.y0_q - lay.y_thick[k] // 2, s.y1_q + lay.y_thick[k + 1] // 2
            plan.wall(False, x, a, b, t, cuts)

    # Partitions between neighbouring rooms of a strip.
    for c in range(len(lay.columns)):
        for k, s in enumerate(lay.strips):
            row = sorted(
                (cell for cell in lay.cells if cell.col == c and cell.strip == k),
                key=lambda cl: cl.x0_q,
            )
            for left, right in zip(row, row[1:], strict=False):
                x = left.x1_q
                if right.x0_q != x:
                    raise ValueError(f"rooms {left.name!r} and {right.name!r} do not meet")
                cuts = [opening(left, d, x, False, lay.part_q) for d in left.doors if d.side == "E"]
                cuts += [
                    opening(right, d, x, False, lay.part_q) for d in right.doors if d.side == "W"
                ]
                # The same doorway may be listed by both rooms.
                cuts = list({cut[0]: cut for cut in cuts}.values())
                a, b = s.y0_q - lay.y_thick[k] // 2, s.y1_q + lay.y_thick[k + 1] // 2
                plan.wall(False, x, a, b, lay.part_q, cuts)

    _keepouts(lay, plan)
    return built


def _keepouts(lay: BandLayout, plan: PlanBuilder) -> None:
    cfg = plan.cfg
    depth, margin = cfg.door_keepout_depth, cfg.door_keepout_margin
    for d in plan.doorways:
        half = d.width / 2 + margin
        if d.horizontal:
            plan.keepouts.append((d.x - half, d.y - depth, d.x + half, d.y + depth))
        else:
            plan.keepouts.append((d.x - depth, d.y - half, d.x + depth, d.y + half))
    # Where a corridor meets a hall, keep its mouth clear on both sides.
    mouth = 1.5
    for s in lay.strips:
        if s.kind != "corridor":
            continue
        y0, y1 = plan.m(s.y0_q) - margin, plan.m(s.y1_q) + margin
        for c in range(1, len(lay.columns)):
            kinds = {lay.columns[c - 1].kind, lay.columns[c].kind}
            if kinds != {"bands"}:
                x = plan.m(lay.columns[c].x0_q)
                plan.keepouts.append((x - mouth, y0, x + mouth, y1))
