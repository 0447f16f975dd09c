"""Placing furniture groups in a room without cutting its free space apart.

Rules that keep every room connected for the 0.30 m robot: a group either stands attached to
a wall (closer than `attach_dist`, so its inflated outline merges with the wall's) or keeps
`furniture_gap` from it, is never attached to two opposite walls, keeps `furniture_gap` from
every other group (groups attached to a common wall may stand closer instead), and stays out
of the keep-out zones in front of doorways and corridor mouths. Those rules keep clearances
realistic; groups are not convex (chairs round a table), so each placement is also checked
on the room's own patch of the occupancy grid: the room's free cells at the robot's
inflation must stay one 4-connected piece.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from rtnav.envs.scenes.connectivity import inflated_free
from rtnav.envs.scenes.floor_plan import PlanBuilder
from rtnav.envs.scenes.geometry import Obb, aabb, corners, obb_overlap, rect_obb
from rtnav.envs.scenes.scene import FURNITURE, Room, rasterize_boxes


@dataclass(frozen=True)
class Piece:
    """One box of a group in the group's frame: centre, half-extents, yaw (m, rad), height."""

    name: str
    x: float
    y: float
    hx: float
    hy: float
    yaw: float
    height: float
    kind: int = FURNITURE


@dataclass(frozen=True)
class Group:
    """Pieces that move together; footprint half-extents (hx, hy) centred on the origin.

    The group's front is local +y: against a wall its back (-y) faces the wall.
    """

    pieces: tuple[Piece, ...]
    hx: float
    hy: float
    # Seats all round (tables with chairs): pushed against a wall they would wall in a
    # pocket between chairs, so such groups keep the gap from every wall.
    free_standing: bool = False


def make_group(pieces: list[Piece], free_standing: bool = False) -> Group:
    """Group whose footprint is the bounding rectangle of its pieces, recentred on it."""
    pts = np.concatenate([corners((p.x, p.y, p.hx, p.hy, p.yaw)) for p in pieces])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mid = (lo + hi) / 2
    moved = tuple(
        Piece(p.name, p.x - mid[0], p.y - mid[1], p.hx, p.hy, p.yaw, p.height, p.kind)
        for p in pieces
    )
    half = (hi - lo) / 2
    return Group(moved, float(half[0]), float(half[1]), free_standing)


# Yaw that turns a group's front (+y) to face into the room from each wall side.
SIDE_YAW = {"S": 0.0, "N": math.pi, "W": -math.pi / 2, "E": math.pi / 2}


class Furnisher:
    """Places groups inside one room of a plan.

    room: its rect is the free interior (wall faces), metres. cap: most boxes this room may add.
    gap: clearance between groups and from walls, metres (default cfg.furniture_gap).
    """

    def __init__(
        self,
        plan: PlanBuilder,
        room: Room,
        rng: np.random.Generator,
        cap: int,
        gap: float | None = None,
    ):
        self.plan = plan
        self.room = room
        self.rect = room.rect
        self.rng = rng
        self.cap = cap
        self.gap = plan.cfg.furniture_gap if gap is None else gap
        self.attach = plan.cfg.attach_dist
        self.placed: list[tuple[Obb, tuple[bool, bool, bool, bool]]] = []
        self.keepouts = [rect_obb(k) for k in plan.keepouts]
        self._patch_init()

    def _patch_init(self) -> None:
        """The room's patch of the final grid (same cell lattice), walls and furniture so far."""
        res, cfg = self.plan.cfg.quantum, self.plan.cfg
        ox, oy = self.plan.bounds[0] - cfg.grid_margin, self.plan.bounds[1] - cfg.grid_margin
        pad = cfg.robot_radius + 3 * res
        rx0, ry0, rx1, ry1 = self.rect
        j0, j1 = math.floor((rx0 - pad - ox) / res), math.ceil((rx1 + pad - ox) / res)
        i0, i1 = math.floor((ry0 - pad - oy) / res), math.ceil((ry1 + pad - oy) / res)
        self._window = (ox + j0 * res, oy + i0 * res, ox + j1 * res, oy + i1 * res)
        boxes = np.array([b.box for b in self.plan.boxes], dtype=np.float32).reshape(-1, 6)
        self._occ = self._raster(boxes)
        h, w = self._occ.shape
        xs = self._window[0] + (np.arange(w) + 0.5) * res
        ys = self._window[1] + (np.arange(h) + 0.5) * res
        self._inside = ((ys >= ry0) & (ys <= ry1))[:, None] & ((xs >= rx0) & (xs <= rx1))[None, :]

    def _raster(self, boxes: np.ndarray) -> np.ndarray:
        grid, _ = rasterize_boxes(boxes, np.asarray(self._window), self.plan.cfg.quantum, 0.0)
        return grid

    def _stays_connected(self, boxes: np.ndarray) -> np.ndarray | None:
        """Patch occupancy with boxes added, or None when the room's free space would split."""
        occ = self._occ | self._raster(boxes)
        cfg = self.plan.cfg
        free = inflated_free(occ, cfg.robot_radius, cfg.quantum) & self._inside
        _, n = ndimage.label(free)
        return occ if n == 1 else None

    @property
    def width(self) -> float:
        return self.rect[2] - self.rect[0]

    @property
    def depth(self) -> float:
        return self.rect[3] - self.rect[1]

    def _flush(self, obb: Obb, free_standing: bool = False) -> tuple[bool, ...] | None:
        """Which walls (W, E, S, N) obb is attached to; None when it breaks a wall rule."""
        x0, y0, x1, y1 = aabb(obb)
        rx0, ry0, rx1, ry1 = self.rect
        dists = (x0 - rx0, rx1 - x1, y0 - ry0, ry1 - y1)
        if min(dists) < -1e-6:
            return None
        attach = 0.0 if free_standing else self.attach
        flush = tuple(d < attach for d in dists)
        if any(not f and d < self.gap for f, d in zip(flush, dists, strict=True)):
            return None
        if (flush[0] and flush[1]) or (flush[2] and flush[3]):
            return None
        return flush

    def fits(self, obb: Obb, free_standing: bool = False) -> bool:
        flush = self._flush(obb, free_standing)
        if flush is None:
            return False
        if any(obb_overlap(k, obb) for k in self.keepouts):
            return False
        for other, oflush in self.placed:
            if not obb_overlap(other, obb, self.gap):
                continue
            common = any(a and b for a, b in zip(flush, oflush, strict=True))
            if not common or obb_overlap(other, obb) or not obb_overlap(other, obb, self.attach):
                return False
        return True

    def at(self, group: Group, x: float, y: float, yaw: float) -> bool:
        """Place group with its centre at (x, y) metres turned by yaw; False if it breaks a rule."""
        n = len(group.pieces)
        if n > self.cap or n > self.plan.remaining():
            return False
        obb = (x, y, group.hx, group.hy, yaw)
        if not self.fits(obb, group.free_standing):
            return False
        c, s = math.cos(yaw), math.sin(yaw)
        world = [
            (x + c * p.x - s * p.y, y + s * p.x + c * p.y, p.hx, p.hy, yaw + p.yaw, p.height)
            for p in group.pieces
        ]
        occ = self._stays_connected(np.array(world, dtype=np.float32))
        if occ is None:
            return False
        self._occ = occ
        for p, (wx, wy, hx, hy, a, h) in zip(group.pieces, world, strict=True):
            self.plan.add_box(wx, wy, hx, hy, a, h, p.kind, p.name, self.room.name)
        self.cap -= n
        self.placed.append((obb, self._flush(obb, group.free_standing)))
        return True

    def against_wall(
        self, group: Group, sides: str = "SNWE", tries: int = 16, corner: bool = False
    ) -> bool:
        """Back of group flush against one of sides, at a random place along it (or a corner)."""
        rx0, ry0, rx1, ry1 = self.rect
        e = 0.02  # leave a hair between furniture and wall faces
        options = [s for s in sides if s in SIDE_YAW]
        if not options:
            return False
        for _ in range(tries):
            side = options[int(self.rng.integers(len(options)))]
            lo, hi = (rx0, rx1) if side in "SN" else (ry0, ry1)
            span = hi - lo - 2 * group.hx - 2 * e
            if span < 0:
                continue
            if corner:
                t = lo + e + group.hx + (span if self.rng.random() < 0.5 else 0.0)
            else:
                t = lo + e + group.hx + float(self.rng.uniform(0, span))
            if side == "S":
                x, y = t, ry0 + e + group.hy
            elif side == "N":
                x, y = t, ry1 - e - group.hy
            elif side == "W":
                x, y = rx0 + e + group.hy, t
            else:
                x, y = rx1 - e - group.hy, t
            if self.at(group, x, y, SIDE_YAW[side]):
                return True
        return False

    def free(self, group: Group, yaw: float | None = None, tries: int = 24) -> bool:
        """At a random place in the room: free-standing, or pushed up to a wall or corner."""
        rx0, ry0, rx1, ry1 = self.rect
        e = 0.02
        for _ in range(tries):
            a = float(self.rng.uniform(-math.pi, math.pi)) if yaw is None else yaw
            x0, y0, x1, y1 = aabb((0.0, 0.0, group.hx, group.hy, a))
            lo_x, hi_x = rx0 + e - x0, rx1 - e - x1
            lo_y, hi_y = ry0 + e - y0, ry1 - e - y1
            if lo_x > hi_x or lo_y > hi_y:
                continue
            x = float(self.rng.uniform(lo_x, hi_x))
            y = float(self.rng.uniform(lo_y, hi_y))
            if self.at(group, x, y, a):
                return True
        return False

    def centre(self, group: Group, yaw: float = 0.0, jitter: float = 0.3) -> bool:
        """Near the middle of the room, falling back to anywhere it fits."""
        rx0, ry0, rx1, ry1 = self.rect
        for _ in range(8):
            x = (rx0 + rx1) / 2 + float(self.rng.uniform(-jitter, jitter))
            y = (ry0 + ry1) / 2 + float(self.rng.uniform(-jitter, jitter))
            if self.at(group, x, y, yaw):
                return True
        return self.free(group, yaw=yaw)

    def lattice(
        self,
        make,
        pitch: tuple[float, float],
        size: tuple[float, float],
        yaw_of,
        jitter: float = 0.15,
        inset: float | None = None,
    ) -> int:
        """Try one group per node of a lattice centred in the room; returns how many landed.

        make: () -> Group; yaw_of: () -> float radians. pitch: node spacing (x, y) and size:
        the groups' extent along x and y, metres; as many nodes as fit inside the room less
        inset (default: the furniture gap) on every side.
        """
        rx0, ry0, rx1, ry1 = self.rect
        inset = self.gap if inset is None else inset
        nx = max(1, int((rx1 - rx0 - 2 * inset - size[0]) // pitch[0]) + 1)
        ny = max(1, int((ry1 - ry0 - 2 * inset - size[1]) // pitch[1]) + 1)
        x_start = (rx0 + rx1) / 2 - (nx - 1) * pitch[0] / 2
        y_start = (ry0 + ry1) / 2 - (ny - 1) * pitch[1] / 2
        count = 0
        for i in range(ny):
            for j in range(nx):
                x = x_start + j * pitch[0] + float(self.rng.uniform(-jitter, jitter))
                y = y_start + i * pitch[1] + float(self.rng.uniform(-jitter, jitter))
                count += self.at(make(), x, y, yaw_of())
        return count
