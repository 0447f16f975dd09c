"""Episodes: sampling, collision-free reference paths, instructions and reverse episodes."""

from __future__ import annotations

import math
import re
from dataclasses import replace

import numpy as np
import pytest

from rtnav.envs import episodes as E
from rtnav.envs.instructions import route_instruction
from rtnav.envs.scenes.scene import FURNITURE, WALL, Landmark, Room, Scene, rasterize_boxes

ROBOT_RADIUS = 0.30


def wall(x0: float, y0: float, x1: float, y1: float, t: float = 0.2) -> list[float]:
    """An axis-aligned wall box between two points on its centreline."""
    return [
        (x0 + x1) / 2,
        (y0 + y1) / 2,
        abs(x1 - x0) / 2 + t / 2,
        abs(y1 - y0) / 2 + t / 2,
        0.0,
        2.5,
    ]


def office(width: float = 24.0, depth: float = 14.0, rooms_per_side: int = 4) -> Scene:
    """A corridor along x with rooms on both sides, 1.0 m doorways, one rotated piece each."""
    boxes, kinds, rooms, marks = [], [], [], []
    for b in (
        wall(0, 0, width, 0),
        wall(0, depth, width, depth),
        wall(0, 0, 0, depth),
        wall(width, 0, width, depth),
    ):
        boxes.append(b)
        kinds.append(WALL)
    c0, c1 = depth / 2 - 1.0, depth / 2 + 1.0
    rooms.append(Room("corridor", "corridor", (0.0, c0, width, c1)))
    names = iter(["kitchen", "office", "lounge", "lab", "library", "studio", "archive", "gym"])
    pieces = iter(["sofa", "table", "desk", "shelf", "cabinet", "bed", "counter", "plant"])
    for y0, y1, yw in ((0.0, c0, c0), (c1, depth, c1)):
        for r in range(rooms_per_side):
            x0, x1 = width * r / rooms_per_side, width * (r + 1) / rooms_per_side
            if r:
                boxes.append(wall(x0, y0, x0, y1))
                kinds.append(WALL)
            dx = (x0 + x1) / 2
            boxes += [wall(x0, yw, dx - 0.5, yw), wall(dx + 0.5, yw, x1, yw)]
            kinds += [WALL, WALL]
            name, piece = next(names), next(pieces)
            rooms.append(Room(name, "room", (x0, y0, x1, y1)))
            marks.append(Landmark("doorway", dx, yw, "", ("corridor", name)))
            fx, fy = x0 + 1.4, (y0 + y1) / 2
            boxes.append([fx, fy, 0.5, 0.35, 0.4 * r, 0.8])
            kinds.append(FURNITURE)
            marks.append(Landmark(piece, fx, fy, name))
    boxes = np.array(boxes, dtype=np.float32)
    bounds = np.array([-0.1, -0.1, width + 0.1, depth + 0.1], dtype=np.float32)
    grid, origin = rasterize_boxes(boxes, bounds)
    return Scene(
        "office",
        7,
        boxes,
        np.array(kinds, np.int8),
        bounds,
        grid,
        origin,
        tuple(rooms),
        tuple(marks),
    )


def box_distance(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Exact distance from points [N, 2] to the nearest rotated box [G, 6]: [N] m (0 inside)."""
    d = points[:, None, :] - boxes[None, :, :2].astype(np.float64)
    c, s = np.cos(boxes[:, 4]), np.sin(boxes[:, 4])
    lx = c * d[..., 0] + s * d[..., 1]
    ly = -s * d[..., 0] + c * d[..., 1]
    ex = np.maximum(np.abs(lx) - boxes[:, 2], 0.0)
    ey = np.maximum(np.abs(ly) - boxes[:, 3], 0.0)
    return np.sqrt(ex**2 + ey**2).min(axis=1)


def dense(path: np.ndarray, step: float = 0.01) -> np.ndarray:
    """Points every `step` metres along every segment of path [W, 2]."""
    out = [path[:1].astype(np.float64)]
    for a, b in zip(path[:-1].astype(np.float64), path[1:].astype(np.float64), strict=True):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
        out.append(a + np.linspace(0, 1, n + 1)[1:, None] * (b - a))
    return np.concatenate(out)


@pytest.fixture(scope="module")
def scene() -> Scene:
    return office()


@pytest.fixture(scope="module")
def episodes(scene) -> list[E.Episode]:
    return E.scene_episodes(scene, 6, seed=11)


def test_episodes_are_deterministic_by_seed(scene, episodes):
    again = E.scene_episodes(scene, 6, seed=11)
    assert again == episodes
    other = E.scene_episodes(scene, 6, seed=12)
    assert other != episodes
    one = E.make_episode(scene, 5)
    assert E.make_episode(scene, 5) == one
    assert E.make_episode(scene, np.random.default_rng(5)) == one


def test_geodesic_distance_and_path_shape(scene, episodes):
    assert [e.episode_id for e in episodes] == [0, 2, 4, 6, 8, 10]
    for ep in episodes:
        assert 8.0 <= ep.geodesic_distance <= 20.0
        length = np.linalg.norm(np.diff(ep.path.astype(np.float64), axis=0), axis=1)
        assert length.sum() == pytest.approx(ep.geodesic_distance, abs=1e-4)
        assert length.max() <= 1.0 + 1e-5 and length.min() > 0.05
        assert np.array_equal(ep.path[0], ep.start[:2]) and np.array_equal(ep.path[-1], ep.goal)
        d = ep.path[1] - ep.path[0]
        assert ep.start[2] == pytest.approx(math.atan2(d[1], d[0]), abs=1e-6)
        assert np.linalg.norm(ep.goal - ep.start[:2]) <= ep.geodesic_distance
        assert ep.goal_radius == 3.0 and ep.scene_id == "rtnav/office/7"


def test_reference_paths_keep_robot_radius_from_boxes(scene, episodes):
    worst = min(box_distance(dense(ep.path), scene.boxes).min() for ep in episodes)
    assert worst >= ROBOT_RADIUS, f"a reference path comes {worst:.3f} m from a box"


def test_geodesic_is_near_the_true_shortest_path(scene, episodes):
    # The octile grid distance bounds the any-angle length from above and, divided by the
    # octile stretch, from below.
    from rtnav.envs import planning as P

    nav = P.nav_grid(scene)
    graph = P.grid_graph(nav.free, nav.resolution)
    for ep in episodes[:3]:
        s = tuple(nav.to_cell(ep.start[:2]))
        dist, _ = P.geodesic_field(graph, nav.shape, s)
        octile = dist[tuple(nav.to_cell(ep.goal))]
        assert octile / 1.0824 - 1e-6 <= ep.geodesic_distance <= octile + 1e-6


def test_reverse_episode(scene, episodes):
    ep = episodes[0]
    rev = ep.reverse()
    assert rev.episode_id == ep.episode_id + 1 and rev.trajectory_id == ep.trajectory_id + 1
    assert np.array_equal(rev.path, ep.path[::-1])
    assert np.array_equal(rev.start[:2], ep.goal) and np.array_equal(rev.goal, ep.start[:2])
    d = rev.path[1] - rev.path[0]
    assert rev.start[2] == pytest.approx(math.atan2(d[1], d[0]), abs=1e-6)
    assert rev.instruction == ep.reverse_instruction and rev.reverse_instruction == ep.instruction
    assert rev.instruction != ep.instruction
    assert rev.geodesic_distance == ep.geodesic_distance
    assert rev.reverse() == ep
    # Without a stored reverse instruction, one is generated from the scene.
    bare = E.Episode(**{**ep.__dict__, "reverse_instruction": ""})
    with pytest.raises(ValueError, match="no reverse instruction"):
        bare.reverse()
    assert bare.reverse(scene).instruction.startswith(tuple("ABCDEFGHIJKLMNOPQRSTUVWXYZ"))


def test_impossible_request_is_a_clear_error(scene):
    small = office(width=6.0, depth=5.0, rooms_per_side=1)
    with pytest.raises(ValueError, match=r"no start/goal pair 8-20 m apart .* office scene seed 7"):
        E.make_episode(small, 0)
    with pytest.raises(ValueError, match="min_dist"):
        E.make_episode(scene, 0, min_dist=10.0, max_dist=5.0)
    with pytest.raises(ValueError, match="first_id must be even"):
        E.scene_episodes(scene, 1, 0, first_id=3)


def test_distance_band_is_respected(scene):
    ep = E.make_episode(scene, 3, min_dist=4.0, max_dist=5.0)
    assert 4.0 <= ep.geodesic_distance <= 5.0


# --- instructions on hand-made paths in the same scene -------------------------------------


def words(text: str) -> str:
    return " ".join(re.findall(r"[a-z]+", text.lower()))


def test_instruction_turn_sides_and_rooms(scene):
    rng = np.random.default_rng(0)
    # In the corridor heading east, then north through the archive's doorway (x = 15 m).
    left = np.array([[10.0, 7.0], [12.0, 7.0], [15.0, 7.0], [15.0, 9.0], [15.0, 10.5]])
    text = words(route_instruction(scene, left, 0.0, rng))
    assert "left" in text and "right" not in text
    assert re.search(r"(doorway|door) into the archive", text)
    # Mirror image: heading east, then south into the office (doorway x = 9 m, y = 6 m).
    right = np.array([[4.0, 7.0], [9.0, 7.0], [9.0, 5.0], [9.0, 3.5]])
    text = words(route_instruction(scene, right, 0.0, rng))
    assert "right" in text and "left" not in text
    assert "into the office" in text
    # An initial heading opposite to the path starts with turning around.
    text = words(route_instruction(scene, left, math.pi, rng))
    assert text.startswith(("turn around", "make a u turn", "turn all the way around"))


def test_instruction_mentions_distance_landmarks_and_stop(scene):
    # Straight along the corridor: about 12 m, no turn; then a path past the kitchen's sofa.
    straight = np.array([[2.0, 7.0], [8.0, 7.0], [14.0, 7.0]])
    text = words(route_instruction(scene, straight, 0.0, np.random.default_rng(1)))
    assert "meters" in text and "left" not in text and "right" not in text
    assert "corridor" in text
    # The sofa stands at (1.4, 3.0) in the kitchen; walking north along x = 2.5 and out of the
    # kitchen's doorway (3, 6) leaves it on the left.
    past = np.array([[2.5, 0.8], [2.5, 3.0], [3.0, 5.5], [3.0, 7.2]])
    texts = {
        words(route_instruction(scene, past, math.pi / 2, np.random.default_rng(k)))
        for k in range(12)
    }
    assert all("sofa" in t for t in texts)
    assert any("on your left" in t for t in texts) and not any("on your right" in t for t in texts)
    assert all(re.search(r"\b(stop|wait)\b", t) for t in texts)
    assert all(re.search(r"(exit the kitchen|into the corridor)", t) for t in texts)
    assert len(texts) >= 3, "phrasing should vary with the seed"


def test_instruction_stops_at_goal_landmark(scene):
    # The archive (x 12-18, y 8-14) has its counter at (13.4, 11.0).
    path = np.array([[15.0, 7.0], [15.0, 9.5], [14.5, 10.5]])
    for k in range(5):
        text = words(route_instruction(scene, path, math.pi / 2, np.random.default_rng(k)))
        assert re.search(r"\b(stop|wait)\b[a-z ]*\bcounter$", text), text


def test_make_episodes_batches_scenes_independently(monkeypatch):
    import rtnav.envs.scenes as scenes

    built = {3: office(width=20.0), 4: office(width=22.0)}
    monkeypatch.setattr(
        scenes, "make_scene", lambda family, seed: replace(built[seed], seed=seed), raising=False
    )
    both = E.make_episodes("office", [3, 4], 2, seed=5)
    assert [e.episode_id for e in both] == [0, 2, 4, 6]
    assert [e.scene_seed for e in both] == [3, 3, 4, 4]
    assert {e.scene_id for e in both} == {"rtnav/office/3", "rtnav/office/4"}
    alone = E.make_episodes("office", [4], 2, seed=5)
    # Scene 4's routes do not depend on scene 3 being drawn first; only the ids shift.
    for a, b in zip(alone, both[2:], strict=True):
        assert np.array_equal(a.path, b.path) and a.instruction == b.instruction
        assert b.episode_id == a.episode_id + 4


def test_make_episodes_on_a_procedural_office():
    from rtnav.envs.scenes import make_scene

    eps = E.make_episodes("office", [0, 1], 2, seed=3)
    assert eps == E.make_episodes("office", [0, 1], 2, seed=3)
    for ep in eps:
        sc = make_scene("office", ep.scene_seed)
        assert 8.0 <= ep.geodesic_distance <= 20.0
        assert box_distance(dense(ep.path), sc.boxes).min() >= ROBOT_RADIUS
        assert ep.instruction and ep.reverse_instruction


@pytest.mark.slow
def test_make_episodes_on_procedural_scenes():
    scenes = pytest.importorskip("rtnav.envs.scenes")
    if not hasattr(scenes, "make_scene"):
        pytest.skip("procedural scene generator not available")
    from rtnav.envs.scenes import make_scene

    for family in scenes.FAMILIES:
        eps = E.make_episodes(family, [0, 1], 2, seed=3)
        assert eps == E.make_episodes(family, [0, 1], 2, seed=3)
        for ep in eps:
            sc = make_scene(family, ep.scene_seed)
            assert 8.0 <= ep.geodesic_distance <= 20.0
            assert box_distance(dense(ep.path), sc.boxes).min() >= ROBOT_RADIUS
