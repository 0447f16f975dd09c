"""A floor plan under construction: boxes, rooms, doorways and furniture keep-out zones."""

from __future__ import annotations

from dataclasses import dataclass, field

from rtnav.envs.scenes.config import SceneConfig
from rtnav.envs.scenes.geometry import Rect, normalize_yaw
from rtnav.envs.scenes.scene import COLUMN, FURNITURE, WALL, Landmark, Room


class LayoutError(Exception):
    """A drawn layout broke a rule (box budget, connectivity); the generator draws again."""


@dataclass
class PlanBox:
    """One box of the plan: (cx, cy, hx, hy, yaw, height) metres/radians, kind, label."""

    box: tuple[float, float, float, float, float, float]
    kind: int
    name: str = ""  # landmark name for furniture and columns, "" for walls
    room: str = ""


@dataclass
class Doorway:
    """An opening in a wall: centre on the wall centreline, metres; joins two named regions."""

    x: float
    y: float
    width: float
    horizontal: bool  # True for an opening in a wall running along x
    joins: tuple[str, str]


@dataclass
class PlanBuilder:
    """Accumulates a plan within a box budget; walls first, then furniture."""

    family: str
    seed: int
    max_boxes: int
    cfg: SceneConfig
    boxes: list[PlanBox] = field(default_factory=list)
    rooms: list[Room] = field(default_factory=list)
    doorways: list[Doorway] = field(default_factory=list)
    keepouts: list[Rect] = field(default_factory=list)
    bounds: Rect = (0.0, 0.0, 0.0, 0.0)

    def m(self, q: int) -> float:
        """Lattice units -> metres (exact multiples of the quantum, then rounded once)."""
        return round(q * self.cfg.quantum, 6)

    def remaining(self) -> int:
        return self.max_boxes - len(self.boxes)

    def add_box(
        self,
        cx: float,
        cy: float,
        hx: float,
        hy: float,
        yaw: float,
        height: float,
        kind: int,
        name: str = "",
        room: str = "",
    ) -> None:
        if len(self.boxes) >= self.max_boxes:
            raise LayoutError(f"box budget {self.max_boxes} of family {self.family!r} exceeded")
        hx, hy, yaw = normalize_yaw(hx, hy, yaw)
        self.boxes.append(PlanBox((cx, cy, hx, hy, yaw, height), kind, name, room))

    def wall(
        self,
        horizontal: bool,
        line_q: int,
        a_q: int,
        b_q: int,
        thick_q: int,
        openings: list[tuple[int, int, tuple[str, str]]] = (),
    ) -> None:
        """A straight wall with doorways, all in lattice units.

        horizontal: the wall runs along x at y = line_q (else along y at x = line_q), from a_q
        to b_q along its run. openings: (centre_q, width_q, joins) doorways; width_q even.
        """
        h = self.cfg.wall_height
        t = self.m(thick_q) / 2
        cuts = sorted(openings)
        start = a_q
        for centre, width, joins in cuts:
            lo, hi = centre - width // 2, centre + width // 2
            if lo < a_q or hi > b_q or lo < start:
                raise ValueError(f"doorway at {self.m(centre)} m does not fit its wall")
            self._segment(horizontal, line_q, start, lo, t, h)
            start = hi
            at, along = self.m(line_q), self.m(centre)
            x, y = (along, at) if horizontal else (at, along)
            self.doorways.append(Doorway(x, y, self.m(width), horizontal, joins))
        self._segment(horizontal, line_q, start, b_q, t, h)

    def _segment(self, horizontal: bool, line_q: int, a_q: int, b_q: int, t: float, h: float):
        if b_q <= a_q:
            return
        c, half = self.m(a_q + b_q) / 2, self.m(b_q - a_q) / 2
        line = self.m(line_q)
        if horizontal:
            self.add_box(c, line, half, t, 0.0, h, WALL)
        else:
            self.add_box(line, c, t, half, 0.0, h, WALL)

    def add_room(self, name: str, kind: str, rect: Rect) -> Room:
        if any(r.name == name for r in self.rooms):
            raise ValueError(f"duplicate room name {name!r}")
        room = Room(name, kind, tuple(float(v) for v in rect))
        self.rooms.append(room)
        return room

    def furniture_landmarks(self) -> list[Landmark]:
        return [
            Landmark(b.name, float(b.box[0]), float(b.box[1]), b.room)
            for b in self.boxes
            if b.kind in (FURNITURE, COLUMN) and b.name
        ]

    def doorway_landmarks(self) -> list[Landmark]:
        return [Landmark("doorway", d.x, d.y, "", d.joins) for d in self.doorways]
