"""Path planning on a Scene's occupancy grid: inflation, geodesic fields, A*, path simplification.

Cells are (row i, col j) as in `Scene.world_to_cell`; positions are world (x, y) metres. The
robot is a disc of radius `robot_radius`; a cell is free for it when its centre is at least
`robot_radius + clearance_margin` from every occupied cell centre. The margin absorbs the
grid's quantisation (a box edge lies up to one cell beyond the occupied cell centres, and a point
up to half a cell diagonal from its own cell centre), so a path certified on the inflated grid
keeps `robot_radius` from the true boxes, not just from the cells.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from rtnav.envs.scenes.scene import Scene

SQRT2 = math.sqrt(2.0)
# 8-connected moves (di, dj) and their length in cells.
_MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1))
_MOVE_COST = (1.0, 1.0, 1.0, 1.0, SQRT2, SQRT2, SQRT2, SQRT2)


@dataclass(frozen=True)
class PlanningConfig:
    """Paper and engine defaults for reference-path planning."""

    robot_radius: float = 0.30  # metres, collision disc of the robot
    clearance_margin: float = 0.10  # metres added to the radius for grid quantisation (2 cells)
    waypoint_spacing: float = 1.0  # metres, largest gap between consecutive waypoints
    segment_step: float = 0.0125  # metres between samples when checking a segment (res / 4)


@dataclass(frozen=True)
class NavGrid:
    """A scene's free space for a disc robot, ready for planning.

    free: [H, W] bool, True where the robot centre may stand.
    clearance: [H, W] float32 metres from each cell centre to the nearest occupied cell centre.
    origin: [2] world (x, y) of cell (0, 0)'s lower-left corner; resolution: metres per cell.
    """

    free: np.ndarray
    clearance: np.ndarray
    origin: np.ndarray
    resolution: float

    @property
    def shape(self) -> tuple[int, int]:
        return self.free.shape  # type: ignore[return-value]

    def to_cell(self, xy: np.ndarray) -> np.ndarray:
        """xy: [..., 2] metres -> [..., 2] int64 (row, col); may fall outside the grid."""
        xy = np.asarray(xy, dtype=np.float64)
        return np.floor((xy[..., ::-1] - self.origin[::-1]) / self.resolution).astype(np.int64)

    def to_world(self, ij: np.ndarray) -> np.ndarray:
        """ij: [..., 2] (row, col) -> [..., 2] float64 metres at the cell centre."""
        ij = np.asarray(ij, dtype=np.float64)
        return (ij[..., ::-1] + 0.5) * self.resolution + self.origin

    def is_free(self, xy: np.ndarray) -> np.ndarray:
        """xy: [..., 2] metres -> [...] bool; points off the grid are not free."""
        ij = self.to_cell(xy)
        h, w = self.shape
        inside = (ij[..., 0] >= 0) & (ij[..., 0] < h) & (ij[..., 1] >= 0) & (ij[..., 1] < w)
        ij = np.where(inside[..., None], ij, 0)
        return inside & self.free[ij[..., 0], ij[..., 1]]


def clearance_map(grid: np.ndarray, resolution: float) -> np.ndarray:
    """grid: [H, W] bool occupancy -> [H, W] float32 metres to the nearest occupied cell centre.

    Cells beyond the grid's border count as occupied, so the border itself has clearance one
    cell and nothing plans off the map.
    """
    padded = np.pad(~np.asarray(grid, dtype=bool), 1, constant_values=False)
    dist = ndimage.distance_transform_edt(padded)[1:-1, 1:-1]
    return (dist * resolution).astype(np.float32)


def nav_grid(scene: Scene, config: PlanningConfig = PlanningConfig()) -> NavGrid:
    """The scene's occupancy grid inflated by the robot radius plus the quantisation margin."""
    clearance = clearance_map(scene.grid, scene.grid_resolution)
    free = clearance >= config.robot_radius + config.clearance_margin
    return NavGrid(
        free=free,
        clearance=clearance,
        origin=np.asarray(scene.grid_origin, dtype=np.float64),
        resolution=float(scene.grid_resolution),
    )


def grid_graph(free: np.ndarray, resolution: float) -> csr_matrix:
    """8-connected graph over all cells of free [H, W] (node i * W + j), edge weights in metres.

    Only free-to-free moves exist, and a diagonal move also needs both cells it squeezes
    between to be free (no corner cutting), the same rule `astar` uses.
    """
    h, w = free.shape
    pad = np.pad(np.asarray(free, dtype=bool), 1, constant_values=False)

    def shifted(di: int, dj: int) -> np.ndarray:
        return pad[1 + di : h + 1 + di, 1 + dj : w + 1 + dj]

    idx = np.arange(h * w).reshape(h, w)
    rows, cols, wts = [], [], []
    # Half of the moves; every undirected edge is mirrored below.
    for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
        ok = shifted(0, 0) & shifted(di, dj)
        if di and dj:
            ok &= shifted(di, 0) & shifted(0, dj)
        src = idx[ok]
        dst = src + di * w + dj
        cost = (SQRT2 if di and dj else 1.0) * resolution
        rows += [src, dst]
        cols += [dst, src]
        wts.append(np.full(2 * src.size, cost))
    return csr_matrix(
        (np.concatenate(wts), (np.concatenate(rows), np.concatenate(cols))), shape=(h * w, h * w)
    )


def geodesic_field(
    graph: csr_matrix, shape: tuple[int, int], start: tuple[int, int], limit: float = np.inf
) -> tuple[np.ndarray, np.ndarray]:
    """Shortest 8-connected path lengths from start to every cell, with the shortest-path tree.

    Returns (dist [H, W] float64 metres, inf where unreachable or beyond limit metres;
    parent [H, W] int64 flat index of each cell's predecessor, -1 at the start and where
    unreachable). Dijkstra stops at the limit.
    """
    h, w = shape
    # The graph holds both directions of every edge, so the directed search is the undirected
    # one without SciPy symmetrising the matrix on every call.
    dist, pred = dijkstra(
        graph,
        directed=True,
        indices=start[0] * w + start[1],
        limit=limit,
        return_predecessors=True,
    )
    pred = np.where(pred < 0, -1, pred).astype(np.int64)
    return dist.reshape(h, w), pred.reshape(h, w)


def tree_path(parent: np.ndarray, goal: tuple[int, int]) -> np.ndarray:
    """Cell path [N, 2] int64 from the tree's root to goal, following parent [H, W] back."""
    h, w = parent.shape
    flat = parent.ravel()
    out = [goal[0] * w + goal[1]]
    while flat[out[-1]] >= 0:
        out.append(int(flat[out[-1]]))
        if len(out) > h * w:
            raise ValueError("parent array has a cycle; not a shortest-path tree")
    out.reverse()
    return np.stack(np.divmod(np.array(out, dtype=np.int64), w), axis=1)


def astar(free: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> np.ndarray | None:
    """Shortest 8-connected cell path on free [H, W] (octile heuristic, no corner cutting).

    Returns [N, 2] int64 (row, col) from start to goal inclusive, or None when unreachable.
    Path cost in cells is `path_cost(path)`; multiply by the resolution for metres.
    """
    h, w = free.shape
    si, sj = start
    gi, gj = goal
    if not (free[si, sj] and free[gi, gj]):
        return None
    flat = free.ravel().tolist()
    n = h * w
    g = [math.inf] * n
    parent = [-1] * n
    closed = bytearray(n)
    s, t = si * w + sj, gi * w + gj
    g[s] = 0.0
    k = SQRT2 - 1.0

    def heur(i: int, j: int) -> float:
        di, dj = abs(i - gi), abs(j - gj)
        return max(di, dj) + k * min(di, dj)

    heap = [(heur(si, sj), 0, s)]
    tie = 0
    while heap:
        _, _, u = heapq.heappop(heap)
        if closed[u]:
            continue
        if u == t:
            break
        closed[u] = 1
        ui, uj = divmod(u, w)
        gu = g[u]
        for (di, dj), cost in zip(_MOVES, _MOVE_COST, strict=True):
            vi, vj = ui + di, uj + dj
            if vi < 0 or vi >= h or vj < 0 or vj >= w:
                continue
            v = vi * w + vj
            if not flat[v] or closed[v]:
                continue
            if di and dj and not (flat[ui * w + vj] and flat[vi * w + uj]):
                continue
            gv = gu + cost
            if gv < g[v]:
                g[v] = gv
                parent[v] = u
                tie += 1
                heapq.heappush(heap, (gv + heur(vi, vj), tie, v))
    if parent[t] < 0 and s != t:
        return None
    path = [t]
    while path[-1] != s:
        path.append(parent[path[-1]])
    path.reverse()
    return np.array([divmod(p, w) for p in path], dtype=np.int64)


def path_cost(cells: np.ndarray) -> float:
    """cells: [N, 2] 8-connected path -> length in cells (1 per straight, sqrt 2 per diagonal)."""
    steps = np.abs(np.diff(np.asarray(cells), axis=0)).sum(axis=1)
    return float(np.sum(np.where(steps == 2, SQRT2, 1.0)))


def segments_free(nav: NavGrid, a: np.ndarray, b: np.ndarray, step: float) -> np.ndarray:
    """Whether each segment a[k] -> b[k] lies in free space: a, b [K, 2] metres -> [K] bool.

    Samples every `step` metres (both ends included).
    """
    a = np.asarray(a, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 2)
    n = int(np.ceil(np.max(np.linalg.norm(b - a, axis=1), initial=0.0) / step)) + 1
    t = np.linspace(0.0, 1.0, max(n, 2))
    pts = a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]
    return nav.is_free(pts).all(axis=1)


def string_pull(nav: NavGrid, points: np.ndarray, step: float, block: int = 32) -> np.ndarray:
    """Greedy line-of-sight shortcut of a free polyline: [N, 2] -> [C, 2] metres, C <= N.

    From each kept corner, jumps to the last point before the first later point that is not
    visible along a free segment (visibility is not monotone, so nothing past it is tried).
    Consecutive input points must already be joined by free segments. Later points are
    checked `block` at a time, so a jump costs about its own length, not the path's.
    """
    points = np.asarray(points, dtype=np.float64)
    keep = [0]
    i = 0
    n = len(points)
    while i < n - 1:
        j = n - 1  # unless a blocked point turns up
        for lo in range(i + 1, n, block):
            rest = points[lo : lo + block]
            ok = segments_free(nav, np.broadcast_to(points[i], rest.shape), rest, step)
            blocked = np.flatnonzero(~ok)
            if blocked.size:
                j = max(lo + int(blocked[0]) - 1, i + 1)
                break
        keep.append(j)
        i = j
    return points[keep]


def resample(corners: np.ndarray, spacing: float) -> np.ndarray:
    """Waypoints along a polyline at most `spacing` apart, every corner kept: [C, 2] -> [W, 2].

    Each corner-to-corner leg is cut into ceil(length / spacing) equal pieces, so every
    waypoint segment lies on one leg and inherits its clearance.
    """
    corners = np.asarray(corners, dtype=np.float64)
    out = [corners[:1]]
    for p, q in zip(corners[:-1], corners[1:], strict=True):
        n = max(1, int(np.ceil(np.linalg.norm(q - p) / spacing - 1e-9)))
        t = np.arange(1, n + 1)[:, None] / n
        out.append(p + t * (q - p))
    return np.concatenate(out, axis=0)


def polyline_length(points: np.ndarray) -> float:
    """points: [N, 2] metres -> total length in metres."""
    return float(np.linalg.norm(np.diff(np.asarray(points), axis=0), axis=1).sum())


@dataclass(frozen=True)
class Plan:
    """A planned reference path.

    cells: [N, 2] int64 optimal 8-connected cell path; corners: [C, 2] metres after
    line-of-sight shortcuts; waypoints: [W, 2] metres at most `waypoint_spacing` apart;
    length: metres along the corners (the geodesic distance we report).
    """

    cells: np.ndarray
    corners: np.ndarray
    waypoints: np.ndarray
    length: float


def simplify(nav: NavGrid, cells: np.ndarray, config: PlanningConfig = PlanningConfig()) -> Plan:
    """A free 8-connected cell path [N, 2] -> Plan (shortcut corners, ~1 m waypoints)."""
    corners = string_pull(nav, nav.to_world(cells), config.segment_step)
    return Plan(
        cells=np.asarray(cells, dtype=np.int64),
        corners=corners,
        waypoints=resample(corners, config.waypoint_spacing),
        length=polyline_length(corners),
    )


def plan_path(
    nav: NavGrid,
    start: tuple[int, int],
    goal: tuple[int, int],
    config: PlanningConfig = PlanningConfig(),
) -> Plan | None:
    """A* from start to goal cell, then `simplify`; None when the goal is unreachable."""
    cells = astar(nav.free, start, goal)
    return None if cells is None else simplify(nav, cells, config)
