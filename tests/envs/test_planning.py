"""Planning on occupancy grids: A* and the geodesic field against SciPy's Dijkstra."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from rtnav.envs import planning as P


def random_grid(seed: int, h: int = 24, w: int = 31, p: float = 0.3) -> np.ndarray:
    """Random free mask [H, W] with blobs of obstacles."""
    rng = np.random.default_rng(seed)
    return rng.random((h, w)) > p


def reference_graph(free: np.ndarray) -> coo_matrix:
    """Independent 8-connected grid graph in cells (no corner cutting), built cell by cell."""
    h, w = free.shape
    rows, cols, wts = [], [], []
    for i in range(h):
        for j in range(w):
            if not free[i, j]:
                continue
            for di in (-1, 0, 1):
                for dj in (-1, 0, 1):
                    a, b = i + di, j + dj
                    if (di, dj) == (0, 0) or not (0 <= a < h and 0 <= b < w) or not free[a, b]:
                        continue
                    if di and dj and not (free[i, b] and free[a, j]):
                        continue
                    rows.append(i * w + j)
                    cols.append(a * w + b)
                    wts.append(math.sqrt(2.0) if di and dj else 1.0)
    return coo_matrix((wts, (rows, cols)), shape=(h * w, h * w)).tocsr()


def assert_valid_cell_path(free: np.ndarray, cells: np.ndarray) -> None:
    step = np.diff(cells, axis=0)
    assert np.all(np.abs(step).max(axis=1) == 1), "moves must be to 8-neighbours"
    assert free[cells[:, 0], cells[:, 1]].all(), "path enters an occupied cell"
    for (i, j), (di, dj) in zip(cells[:-1], step, strict=True):
        if di and dj:
            assert free[i + di, j] and free[i, j + dj], "diagonal move cuts a corner"


@pytest.mark.parametrize("seed", range(6))
def test_astar_is_optimal_against_scipy_dijkstra(seed):
    free = random_grid(seed)
    graph = reference_graph(free)
    rng = np.random.default_rng(100 + seed)
    cells = np.argwhere(free)
    h, w = free.shape
    checked = 0
    for _ in range(8):
        s, g = cells[rng.integers(len(cells), size=2)]
        ref = dijkstra(graph, indices=s[0] * w + s[1])[g[0] * w + g[1]]
        path = P.astar(free, tuple(s), tuple(g))
        if not np.isfinite(ref):
            assert path is None
            continue
        assert path is not None
        assert tuple(path[0]) == tuple(s) and tuple(path[-1]) == tuple(g)
        assert_valid_cell_path(free, path)
        assert P.path_cost(path) == pytest.approx(ref, abs=1e-9)
        checked += 1
    assert checked >= 3


def test_astar_unreachable_and_blocked_endpoints():
    free = np.ones((10, 10), dtype=bool)
    free[:, 5] = False  # a full wall splits the grid
    assert P.astar(free, (2, 2), (2, 8)) is None
    assert P.astar(free, (2, 5), (2, 2)) is None
    assert P.astar(free, (2, 2), (2, 2)).tolist() == [[2, 2]]


@pytest.mark.parametrize("seed", range(3))
def test_geodesic_field_and_tree_paths_match_reference(seed):
    free = random_grid(seed, 40, 35, 0.25)
    res = 0.05
    graph = P.grid_graph(free, res)
    ref_graph = reference_graph(free)
    cells = np.argwhere(free)
    s = tuple(cells[len(cells) // 2])
    dist, parent = P.geodesic_field(graph, free.shape, s)
    ref = dijkstra(ref_graph, indices=s[0] * free.shape[1] + s[1]).reshape(free.shape) * res
    np.testing.assert_allclose(dist, ref, atol=1e-9)
    reach = np.argwhere(np.isfinite(ref))
    for g in reach[:: max(1, len(reach) // 10)]:
        path = P.tree_path(parent, tuple(g))
        assert tuple(path[0]) == s and tuple(path[-1]) == tuple(g)
        assert_valid_cell_path(free, path)
        assert P.path_cost(path) * res == pytest.approx(ref[tuple(g)], abs=1e-9)
    limited, _ = P.geodesic_field(graph, free.shape, s, limit=0.5)
    assert np.all(limited[np.isfinite(limited)] <= 0.5 + 1e-12)
    assert np.isfinite(limited).sum() < np.isfinite(ref).sum()


def test_clearance_map_against_brute_force():
    rng = np.random.default_rng(3)
    grid = rng.random((15, 12)) > 0.9
    res = 0.05
    h, w = grid.shape
    # Occupied centres, including the ring of cells just beyond the border.
    occ = [
        (i, j)
        for i in range(-1, h + 1)
        for j in range(-1, w + 1)
        if not (0 <= i < h and 0 <= j < w) or grid[i, j]
    ]
    occ = np.array(occ, dtype=np.float64)
    ii, jj = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    d = np.sqrt((ii[..., None] - occ[:, 0]) ** 2 + (jj[..., None] - occ[:, 1]) ** 2).min(axis=2)
    ref = np.where(grid, 0.0, d) * res
    np.testing.assert_allclose(P.clearance_map(grid, res), ref, atol=1e-6)


def open_nav(h: int = 60, w: int = 80) -> P.NavGrid:
    """A 4 x 3 m room (res 0.05) with a wall from the left, free everywhere else."""
    free = np.ones((h, w), dtype=bool)
    free[28:32, :50] = False  # wall rows 28-31 (y 1.40-1.60 m), x 0-2.5 m
    return P.NavGrid(
        free=free, clearance=np.zeros(free.shape, np.float32), origin=np.zeros(2), resolution=0.05
    )


def test_segments_free_rejects_crossings():
    nav = open_nav()
    a = np.array([[1.0, 0.5], [1.0, 0.5], [3.0, 0.5]])
    b = np.array([[1.0, 2.5], [2.0, 0.5], [3.0, 2.5]])  # through the wall, along it, past its end
    assert P.segments_free(nav, a, b, 0.0125).tolist() == [False, True, True]


def test_simplify_keeps_free_corners_and_spacing():
    nav = open_nav()
    start, goal = nav.to_cell(np.array([0.5, 0.5])), nav.to_cell(np.array([0.5, 2.5]))
    plan = P.plan_path(nav, tuple(start), tuple(goal), P.PlanningConfig())
    assert plan is not None
    wp = plan.waypoints
    np.testing.assert_allclose(wp[0], nav.to_world(start))
    np.testing.assert_allclose(wp[-1], nav.to_world(goal))
    gaps = np.linalg.norm(np.diff(wp, axis=0), axis=1)
    assert gaps.max() <= 1.0 + 1e-9 and gaps.min() > 0
    assert P.segments_free(nav, wp[:-1], wp[1:], 0.005).all()
    # Every corner is a waypoint, and the shortcut is no longer than the cell path.
    for c in plan.corners:
        assert np.min(np.linalg.norm(wp - c, axis=1)) < 1e-9
    assert plan.length <= P.path_cost(plan.cells) * nav.resolution + 1e-9
    assert plan.length == pytest.approx(P.polyline_length(wp), abs=1e-9)
    # It must round the wall's end at x = 2.5 m: some waypoint lies beyond it.
    assert wp[:, 0].max() >= 2.5


def test_resample_splits_legs_evenly():
    corners = np.array([[0.0, 0.0], [2.5, 0.0], [2.5, 0.4]])
    wp = P.resample(corners, 1.0)
    np.testing.assert_allclose(
        wp, [[0, 0], [2.5 / 3, 0], [5 / 3, 0], [2.5, 0], [2.5, 0.4]], atol=1e-12
    )
