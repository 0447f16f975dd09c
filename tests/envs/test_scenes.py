"""Procedural scenes: determinism, box budgets, the occupancy grid, free space for the robot.

References are computed here independently of the generator: point-in-rotated-box by
half-planes through the corners, inflation by dilation with a disc, geodesic distance by
breadth-first search on a sparse graph.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from rtnav.envs.scenes import COLUMN, FAMILIES, FURNITURE, WALL, Scene, make_scene, max_boxes

SEEDS = (0, 1, 2)
RADIUS = 0.30  # robot radius, metres


@pytest.fixture(scope="module")
def scenes() -> dict[tuple[str, int], Scene]:
    return {(f, s): make_scene(f, s) for f in FAMILIES for s in SEEDS}


EVERY_SCENE = pytest.mark.parametrize("key", [(f, s) for f in FAMILIES for s in SEEDS], ids=str)


def _inside_boxes(boxes: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Point in any rotated box, by the four edge half-planes of its corners.

    Returns (inside [P] bool, ambiguous [P] bool: within 1e-5 m of some box edge).
    """
    inside = np.zeros(len(pts), dtype=bool)
    ambiguous = np.zeros(len(pts), dtype=bool)
    for cx, cy, hx, hy, yaw, _ in boxes.astype(np.float64):
        ex = np.array([math.cos(yaw), math.sin(yaw)])
        ey = np.array([-math.sin(yaw), math.cos(yaw)])
        c = np.array([cx, cy])
        corners = [c - hx * ex - hy * ey, c + hx * ex - hy * ey, c + hx * ex + hy * ey]
        corners.append(c - hx * ex + hy * ey)
        signed = []
        for a, b in zip(corners, corners[1:] + corners[:1], strict=True):
            edge = (b - a) / np.linalg.norm(b - a)
            rel = pts - a
            signed.append(edge[0] * rel[:, 1] - edge[1] * rel[:, 0])  # left of edge > 0
        signed = np.stack(signed)
        inside |= (signed >= 0).all(axis=0)
        ambiguous |= ((np.abs(signed) < 1e-5) & (signed > -1e-5).all(axis=0)).any(axis=0)
    return inside, ambiguous


def _main_free(scene: Scene) -> tuple[np.ndarray, int]:
    """Free cells at RADIUS inflation (disc dilation), 4-connected, inside the outer walls.

    Returns (mask of the largest inner piece, number of inner pieces).
    """
    r = int(round(RADIUS / scene.grid_resolution))
    disc = np.hypot(*np.mgrid[-r : r + 1, -r : r + 1]) <= r + 1e-9
    free = ~ndimage.binary_dilation(scene.grid, structure=disc)
    labels, n = ndimage.label(free)
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    sizes[0] = 0
    sizes[border] = 0
    inner = int((sizes > 0).sum())
    return labels == int(np.argmax(sizes)), inner


def _cells_in(scene: Scene, rect) -> tuple[slice, slice]:
    """Row and column slices of the cells whose centres lie inside rect."""
    res, (ox, oy) = scene.grid_resolution, scene.grid_origin.astype(np.float64)
    j0 = math.ceil((rect[0] - ox) / res - 0.5)
    j1 = math.floor((rect[2] - ox) / res - 0.5)
    i0 = math.ceil((rect[1] - oy) / res - 0.5)
    i1 = math.floor((rect[3] - oy) / res - 0.5)
    return slice(i0, i1 + 1), slice(j0, j1 + 1)


def _longest_geodesic(mask: np.ndarray, res: float) -> float:
    """Double-sweep BFS over 8-connected cells: hops x res, a lower bound on path length."""
    idx = -np.ones(mask.shape, dtype=np.int64)
    idx[mask] = np.arange(int(mask.sum()))
    h, w = mask.shape
    rows, cols = [], []
    for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = idx[0 : h - di, max(0, -dj) : w - max(0, dj)]
        b = idx[di:h, max(0, dj) : w + min(0, dj)]
        keep = (a >= 0) & (b >= 0)
        rows.append(a[keep])
        cols.append(b[keep])
    r, c = np.concatenate(rows), np.concatenate(cols)
    n = int(mask.sum())
    graph = coo_matrix((np.ones(r.size), (r, c)), shape=(n, n)).tocsr()
    d = dijkstra(graph, directed=False, unweighted=True, indices=0)
    d = dijkstra(graph, directed=False, unweighted=True, indices=int(np.argmax(d)))
    return float(d[np.isfinite(d)].max()) * res


def test_families_and_bad_input():
    assert set(FAMILIES) == {"office", "aliased", "degenerate", "cluttered"}
    msg = "unknown scene family 'x'; choose from office, aliased, degenerate, cluttered"
    with pytest.raises(ValueError, match=msg):
        make_scene("x", 0)
    with pytest.raises(ValueError, match=msg):
        max_boxes("x")
    for bad in (-1, 1.5, True, "3"):
        with pytest.raises(ValueError, match="seed"):
            make_scene("office", bad)


@pytest.mark.parametrize("family", FAMILIES)
def test_same_seed_same_bytes_other_seed_differs(family, scenes):
    a, b = scenes[(family, 1)], make_scene(family, 1)
    for name in ("boxes", "box_kind", "bounds", "grid", "grid_origin"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), name
    assert a.rooms == b.rooms and a.landmarks == b.landmarks
    c = scenes[(family, 2)]
    assert a.boxes.shape != c.boxes.shape or a.boxes.tobytes() != c.boxes.tobytes()
    # Families drawn from the same seed are different plans.
    others = [scenes[(f, 1)] for f in FAMILIES if f != family]
    assert all(
        o.boxes.shape != a.boxes.shape or not np.array_equal(o.boxes, a.boxes) for o in others
    )


@pytest.mark.parametrize("family", FAMILIES)
def test_box_budget_and_dtypes(family, scenes):
    g = max_boxes(family)
    assert 60 <= g <= 128
    for s in SEEDS:
        sc = scenes[(family, s)]
        assert sc.boxes.dtype == np.float32 and sc.boxes.ndim == 2 and sc.boxes.shape[1] == 6
        assert sc.box_kind.dtype == np.int8 and sc.box_kind.shape == (sc.num_boxes,)
        assert 0 < sc.num_boxes <= g
        assert sc.grid.dtype == bool and sc.grid_resolution == pytest.approx(0.05)


@EVERY_SCENE
def test_grid_agrees_with_point_in_box(key, scenes):
    sc = scenes[key]
    rng = np.random.default_rng(7)
    h, w = sc.grid.shape
    # Uniform cells plus cells near every box, where edges are.
    ij = [np.stack([rng.integers(0, h, 3000), rng.integers(0, w, 3000)], axis=1)]
    for cx, cy, hx, hy, _, _ in sc.boxes:
        r = float(np.hypot(hx, hy)) + 0.1
        pts = np.array([cx, cy]) + rng.uniform(-r, r, size=(12, 2))
        ij.append(sc.world_to_cell(pts))
    ij = np.concatenate(ij)
    ij = ij[(ij[:, 0] >= 0) & (ij[:, 0] < h) & (ij[:, 1] >= 0) & (ij[:, 1] < w)]
    centres = sc.cell_to_world(ij)
    inside, ambiguous = _inside_boxes(sc.boxes, centres)
    got = sc.grid[ij[:, 0], ij[:, 1]]
    ok = ~ambiguous
    assert ok.mean() > 0.99
    np.testing.assert_array_equal(got[ok], inside[ok])


@EVERY_SCENE
def test_dimensions_and_enclosure(key, scenes):
    sc = scenes[key]
    kind, boxes = sc.box_kind, sc.boxes.astype(np.float64)
    walls, furn, cols = boxes[kind == WALL], boxes[kind == FURNITURE], boxes[kind == COLUMN]
    np.testing.assert_allclose(walls[:, 5], 2.5)
    thick = 2 * np.minimum(walls[:, 2], walls[:, 3])
    assert (thick >= 0.1 - 1e-5).all() and (thick <= 0.2 + 1e-5).all()
    assert ((furn[:, 5] >= 0.3 - 1e-6) & (furn[:, 5] <= 2.0 + 1e-6)).all()
    np.testing.assert_allclose(cols[:, 5], 2.5)
    x0, y0, x1, y1 = sc.bounds.astype(np.float64)
    assert 15.0 <= max(x1 - x0, y1 - y0) <= 35.5
    # Every box lies within the plan's bounds.
    c, s = np.abs(np.cos(boxes[:, 4])), np.abs(np.sin(boxes[:, 4]))
    ex, ey = c * boxes[:, 2] + s * boxes[:, 3], s * boxes[:, 2] + c * boxes[:, 3]
    assert (boxes[:, 0] - ex >= x0 - 1e-4).all() and (boxes[:, 0] + ex <= x1 + 1e-4).all()
    assert (boxes[:, 1] - ey >= y0 - 1e-4).all() and (boxes[:, 1] + ey <= y1 + 1e-4).all()
    # Enclosed: free space outside the outer walls never reaches a room.
    labels, _ = ndimage.label(~sc.grid)
    outside = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    outside = outside[outside > 0]
    for room in sc.rooms:
        rows, cols_ = _cells_in(sc, room.rect)
        assert not np.isin(labels[rows, cols_], outside).any(), room.name


@EVERY_SCENE
def test_free_space_connected_at_robot_radius(key, scenes):
    sc = scenes[key]
    main, pieces = _main_free(sc)
    assert pieces == 1
    # Every room and corridor is reachable.
    for room in sc.rooms:
        rows, cols = _cells_in(sc, room.rect)
        assert main[rows, cols].any(), room.name


@EVERY_SCENE
def test_doorways_passable_and_wide(key, scenes):
    sc = scenes[key]
    main, _ = _main_free(sc)
    names = {r.name for r in sc.rooms}
    doors = [lm for lm in sc.landmarks if lm.name == "doorway"]
    assert doors
    for d in doors:
        assert len(d.joins) == 2 and set(d.joins) <= names and d.joins[0] != d.joins[1]
        i, j = sc.world_to_cell(np.array([d.x, d.y]))
        assert main[i, j], (d, "doorway centre not reachable at the robot radius")
        # Free run through the centre along both axes: the shorter one is the door width.
        runs = []
        for line, at in ((sc.grid[i, :], j), (sc.grid[:, j], i)):
            occ = np.nonzero(line)[0]
            lo, hi = occ[occ < at], occ[occ > at]
            runs.append((hi.min() if hi.size else line.size) - (lo.max() if lo.size else -1) - 1)
        assert min(runs) * sc.grid_resolution >= 0.9 - 1e-6, d


@EVERY_SCENE
def test_corridors_wide_and_clear(key, scenes):
    sc = scenes[key]
    corridors = [r for r in sc.rooms if r.kind == "corridor"]
    assert corridors
    for c in corridors:
        x0, y0, x1, y1 = c.rect
        assert min(x1 - x0, y1 - y0) >= 1.4 - 1e-6, c.name
        rows, cols = _cells_in(sc, c.rect)
        patch = sc.grid[rows, cols]
        across = patch if (x1 - x0) >= (y1 - y0) else patch.T  # [across, along]
        for line in across.T:
            free = np.concatenate([[0], (~line).astype(int), [0]])
            edges = np.flatnonzero(np.diff(free))
            longest = (edges[1::2] - edges[::2]).max()
            assert longest * sc.grid_resolution >= 1.4 - 1e-6, c.name


@pytest.mark.parametrize("family", FAMILIES)
def test_room_for_long_routes(family, scenes):
    sc = scenes[(family, 0)]
    main, _ = _main_free(sc)
    assert _longest_geodesic(main, sc.grid_resolution) >= 12.0


@EVERY_SCENE
def test_rooms_and_landmarks(key, scenes):
    sc = scenes[key]
    names = [r.name for r in sc.rooms]
    assert len(names) == len(set(names))
    assert {r.kind for r in sc.rooms} <= {"room", "corridor"}
    x0, y0, x1, y1 = sc.bounds
    rect_of = {r.name: r.rect for r in sc.rooms}
    for r in sc.rooms:
        assert x0 <= r.rect[0] < r.rect[2] <= x1 and y0 <= r.rect[1] < r.rect[3] <= y1
    furniture = [lm for lm in sc.landmarks if lm.name != "doorway"]
    assert furniture
    for lm in furniture:
        rx0, ry0, rx1, ry1 = rect_of[lm.room]
        assert rx0 <= lm.x <= rx1 and ry0 <= lm.y <= ry1, lm
        assert lm.joins == ()
    # Landmarks name the furniture boxes that stand at their positions.
    centres = sc.boxes[sc.box_kind != WALL, :2]
    for lm in furniture:
        assert np.min(np.hypot(*(centres - [lm.x, lm.y]).T)) < 1e-4


def test_rotated_boxes_and_varied_heights(scenes):
    boxes = np.concatenate([sc.boxes[sc.box_kind == FURNITURE] for sc in scenes.values()])
    assert (np.abs(boxes[:, 4]) > 0.05).mean() > 0.05
    assert boxes[:, 5].min() < 0.6 and boxes[:, 5].max() > 1.8


def test_aliased_modules_repeat(scenes):
    for s in SEEDS:
        sc = scenes[("aliased", s)]
        rooms = [r for r in sc.rooms if r.kind == "room" and r.name != "stair hall"]
        sizes = {(round(r.rect[2] - r.rect[0], 3), round(r.rect[3] - r.rect[1], 3)) for r in rooms}
        assert len(rooms) >= 8 and len(sizes) == 1
        pad = (0.15, 0.15, -0.15, -0.15)  # a little of the walls, doorway gaps included
        crops = []
        for r in rooms:
            grown = tuple(v - p for v, p in zip(r.rect, pad, strict=True))
            rows, cols = _cells_in(sc, grown)
            crops.append(sc.grid[rows, cols])
        ref = crops[0]
        assert ref[1:-1, 1:-1].any()  # the module has furniture
        for c in crops:
            assert c.shape == ref.shape
            assert max((c == ref).mean(), (c == ref[::-1]).mean()) > 0.995


def test_degenerate_corridors_featureless(scenes):
    for s in SEEDS:
        sc = scenes[("degenerate", s)]
        best = 0.0
        for c in (r for r in sc.rooms if r.kind == "corridor"):
            x0, y0, x1, y1 = c.rect
            if max(x1 - x0, y1 - y0) < 20.0:
                continue
            rows, cols = _cells_in(sc, c.rect)
            patch = sc.grid[rows, cols]
            # Walls one cell beyond both long sides, occupied along the whole run.
            i0, i1 = rows.start - 1, rows.stop
            if (x1 - x0) < (y1 - y0):
                patch = patch.T
                side = np.stack([sc.grid[rows, cols.start - 1], sc.grid[rows, cols.stop]])
            else:
                side = np.stack([sc.grid[i0, cols], sc.grid[i1, cols]])
            solid = side.all(axis=0) & ~patch.any(axis=0)
            run = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], solid, [0]]))))[::2]
            best = max(best, run.max() * sc.grid_resolution if run.size else 0.0)
        assert best >= 20.0, s


def test_cluttered_denser_than_office(scenes):
    def density(sc):
        occ, area = 0, 0
        for r in sc.rooms:
            if r.kind == "room":
                rows, cols = _cells_in(sc, r.rect)
                occ += sc.grid[rows, cols].sum()
                area += sc.grid[rows, cols].size
        return occ / area

    office = np.mean([density(scenes[("office", s)]) for s in SEEDS])
    cluttered = np.mean([density(scenes[("cluttered", s)]) for s in SEEDS])
    assert cluttered > 1.3 * office


def _box_room(furniture_x: float | None, split_wall: bool):
    """A 6 x 4 m walled room, optionally with a shelf or a wall across it at x = 3 m."""
    from rtnav.envs.scenes.config import DEFAULT_CONFIG
    from rtnav.envs.scenes.floor_plan import PlanBuilder

    plan = PlanBuilder("office", 0, 16, DEFAULT_CONFIG)
    plan.bounds = (-0.1, -0.1, 6.1, 4.1)
    plan.wall(True, 0, -2, 122, 4)
    plan.wall(True, 80, -2, 122, 4)
    plan.wall(False, 0, 0, 80, 4)
    plan.wall(False, 120, 0, 80, 4)
    plan.add_box(1.4, 2.0, 0.3, 0.3, 0.4, 0.8, FURNITURE, "armchair", "room")
    if furniture_x is not None:  # wall to wall: cuts the room in two
        plan.add_box(furniture_x, 2.0, 0.2, 2.0, 0.0, 1.9, FURNITURE, "shelf", "room")
    if split_wall:
        plan.wall(False, 60, 0, 80, 2)
    return plan


def test_assemble_removes_cutting_furniture_and_rejects_cutting_walls():
    from rtnav.envs.scenes.assemble import assemble
    from rtnav.envs.scenes.floor_plan import LayoutError

    scene = assemble(_box_room(3.0, False))
    assert [lm.name for lm in scene.landmarks] == ["armchair"]  # the shelf went, not the chair
    assert _main_free(scene)[1] == 1
    with pytest.raises(LayoutError):
        assemble(_box_room(None, True))
