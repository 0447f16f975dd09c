"""The Scene record: one procedural floor plan as boxes plus its occupancy grid.

Frame: world x east, y north, z up, metres; yaw counter-clockwise from +x, radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Box kinds (Scene.box_kind): walls bound rooms and corridors, furniture stands inside them.
WALL = 0
FURNITURE = 1
COLUMN = 2

GRID_RESOLUTION = 0.05  # metres per occupancy cell


@dataclass(frozen=True)
class Room:
    """A named region of the plan (room or corridor), axis-aligned rectangle in metres."""

    name: str  # e.g. "kitchen", "corridor", "office 3"
    kind: str  # "room" or "corridor"
    rect: tuple[float, float, float, float]  # (xmin, ymin, xmax, ymax)


@dataclass(frozen=True)
class Landmark:
    """A piece of furniture or a doorway an instruction may name."""

    name: str  # e.g. "sofa", "doorway", "table"
    x: float
    y: float
    room: str  # Room.name it belongs to ("" for doorways between rooms)
    joins: tuple[str, ...] = ()  # doorways: the two Room.names it connects; () for furniture


@dataclass(frozen=True)
class Scene:
    """One floor plan.

    boxes: [G, 6] float32 (cx, cy, hx, hy, yaw, height): centre and half-extents in metres,
        yaw in radians, height of the top face above the floor in metres (bottom at z = 0).
    box_kind: [G] int8, WALL / FURNITURE / COLUMN.
    bounds: [4] float32 (xmin, ymin, xmax, ymax) of the whole plan, walls included.
    grid: [H, W] bool occupancy at GRID_RESOLUTION; cell (i, j) covers
        x in [origin_x + j*res, origin_x + (j+1)*res), y in [origin_y + i*res, ...).
    grid_origin: [2] float32 world (x, y) of cell (0, 0)'s lower-left corner.
    """

    family: str
    seed: int
    boxes: np.ndarray
    box_kind: np.ndarray
    bounds: np.ndarray
    grid: np.ndarray
    grid_origin: np.ndarray
    rooms: tuple[Room, ...] = field(default_factory=tuple)
    landmarks: tuple[Landmark, ...] = field(default_factory=tuple)
    grid_resolution: float = GRID_RESOLUTION

    @property
    def num_boxes(self) -> int:
        return int(self.boxes.shape[0])

    def world_to_cell(self, xy: np.ndarray) -> np.ndarray:
        """xy: [..., 2] metres -> [..., 2] int (row i, col j); may fall outside the grid."""
        ij = np.floor((np.asarray(xy)[..., ::-1] - self.grid_origin[::-1]) / self.grid_resolution)
        return ij.astype(np.int64)

    def cell_to_world(self, ij: np.ndarray) -> np.ndarray:
        """ij: [..., 2] (row, col) -> [..., 2] metres at the cell centre."""
        ij = np.asarray(ij, dtype=np.float64)
        return (ij[..., ::-1] + 0.5) * self.grid_resolution + self.grid_origin


def rasterize_boxes(
    boxes: np.ndarray, bounds: np.ndarray, resolution: float = GRID_RESOLUTION, margin: float = 0.5
) -> tuple[np.ndarray, np.ndarray]:
    """Occupancy of rotated boxes on a grid covering bounds plus margin.

    boxes: [G, 6] (cx, cy, hx, hy, yaw, height); bounds: [4] (xmin, ymin, xmax, ymax), metres.
    A cell is occupied when its centre lies inside any box. Returns (grid [H, W] bool,
    origin [2] float32).
    """
    origin = np.asarray(bounds[:2], dtype=np.float64) - margin
    w = int(np.ceil((bounds[2] - bounds[0] + 2 * margin) / resolution))
    h = int(np.ceil((bounds[3] - bounds[1] + 2 * margin) / resolution))
    xs = origin[0] + (np.arange(w) + 0.5) * resolution
    ys = origin[1] + (np.arange(h) + 0.5) * resolution
    grid = np.zeros((h, w), dtype=bool)
    for cx, cy, hx, hy, yaw, _ in np.asarray(boxes, dtype=np.float64):
        r = float(np.hypot(hx, hy))
        j0, j1 = np.searchsorted(xs, [cx - r, cx + r])
        i0, i1 = np.searchsorted(ys, [cy - r, cy + r])
        if j0 >= j1 or i0 >= i1:
            continue
        dx = xs[None, j0:j1] - cx
        dy = ys[i0:i1, None] - cy
        c, s = np.cos(yaw), np.sin(yaw)
        lx = c * dx + s * dy
        ly = -s * dx + c * dy
        grid[i0:i1, j0:j1] |= (np.abs(lx) <= hx) & (np.abs(ly) <= hy)
    return grid, origin.astype(np.float32)
