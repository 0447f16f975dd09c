"""Place recognition in the tracker's recovery (TrackerConfig.recovery_place): the second
window is centred on the anchor whose Scan Context matches the scan at any yaw, over the
recorded anchors only, and the paper's window is unchanged without it."""

from __future__ import annotations

from dataclasses import replace

import jax.numpy as jnp
import numpy as np
import pytest

from rtnav.kernels import scan_context as ksc
from rtnav.memory import route_memory as rm
from rtnav.tracking import candidates as cand
from rtnav.tracking.tracker_config import DEFAULT_TRACKER
from rtnav.tracking.tracker_features import describe_scan

K, P = 12, 400


def _room(rng) -> np.ndarray:
    """[P, 2] points of a distinct irregular room seen from inside, metres."""
    bearing = np.sort(rng.uniform(-np.pi, np.pi, P))
    bumps = rng.uniform(1.5, 9.0, 8)
    r = np.interp(bearing, np.linspace(-np.pi, np.pi, 8, endpoint=False), bumps, period=2 * np.pi)
    return np.stack([r * np.cos(bearing), r * np.sin(bearing)], -1).astype(np.float32)


def _rotate(pts: np.ndarray, yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return (pts @ np.array([[c, s], [-s, c]], np.float32)).astype(np.float32)


def _memory(rooms: np.ndarray, count: list[int]) -> rm.RouteMemory:
    b = rooms.shape[0]
    mem = rm.init_memory(b, replace(rm.DEFAULT_MEMORY, capacity=K, points=P))
    mask = jnp.ones((b, K, P), bool)
    return mem.replace(
        points=jnp.asarray(rooms), mask=mask, context=ksc.descriptor(jnp.asarray(rooms), mask),
        count=jnp.asarray(count, jnp.int32),
    )  # fmt: skip


def test_the_place_centre_is_the_matching_recorded_anchor_at_any_yaw():
    rng = np.random.default_rng(0)
    rooms = np.stack([np.stack([_room(rng) for _ in range(K)]) for _ in range(2)])
    # row 1 records 5 anchors; slot 9 (not recorded) holds its query's room exactly
    rooms[1, 9] = rooms[1, 2]
    mem = _memory(rooms, [10, 5])
    query = np.stack([_rotate(rooms[0, 7], np.pi / 2), _rotate(rooms[1, 2], -np.pi / 3)])
    described = describe_scan(jnp.asarray(query), jnp.ones((2, P), bool))
    assert cand.place_centre(described.context, mem).tolist() == [7, 2]
    empty = mem.replace(count=jnp.zeros(2, jnp.int32))
    assert cand.place_centre(described.context, empty).tolist() == [0, 0]


def test_the_second_window_leaves_out_the_anchors_of_the_first():
    rng = np.random.default_rng(1)
    rooms = np.stack([np.stack([_room(rng) for _ in range(K)]) for _ in range(2)])
    mem = _memory(rooms, [K, K])
    query = np.stack([rooms[0, 8], rooms[1, 3]])
    described = describe_scan(jnp.asarray(query), jnp.ones((2, P), bool))
    current = jnp.asarray([2, 4], jnp.int32)
    paper = cand.recovery_candidates(current, described.context, mem, DEFAULT_TRACKER)
    np.testing.assert_array_equal(paper, cand.recovery_index(current, DEFAULT_TRACKER))
    cfg = replace(DEFAULT_TRACKER, recovery_place=True)
    got = np.asarray(cand.recovery_candidates(current, described.context, mem, cfg))
    assert got.shape == (2, cfg.recovery_candidates) == (2, 2 * cfg.recovery_window)
    w = cfg.recovery_window
    offsets = np.arange(cfg.recovery_behind, -cfg.recovery_ahead - 1, -1)
    for row, (cur, centre) in enumerate([(2, 8), (4, 3)]):
        first = cur + offsets
        second = np.where(np.isin(centre + offsets, first), -1, centre + offsets)
        np.testing.assert_array_equal(got[row, :w], first)
        np.testing.assert_array_equal(got[row, w:], second)


@pytest.mark.slow  # two compiles of the tracker; the layout tests above run by default
def test_recovery_finds_a_distant_anchor_only_by_place_recognition():
    """The state sits at the last anchor, the scan is anchor 8's (row 0) and 3's (row 1): the
    window around the state never holds them; the place-recognised window does."""
    import jax

    from rtnav.memory import odometry as odo
    from rtnav.tracking import paper_tracker
    from rtnav.tracking.tracker_config import TrackerRules

    rng = np.random.default_rng(0)
    rooms = np.stack([np.stack([_room(rng) for _ in range(K)]) for _ in range(2)])
    mem = _memory(rooms, [K, K]).replace(frozen=jnp.ones(2, bool))
    odom = odo.init_odometry(2)
    scan, mask = jnp.asarray(np.stack([rooms[0, 8], rooms[1, 3]])), jnp.ones((2, P), bool)
    rules = TrackerRules.uniform(2, True)
    found = {}
    for place in (False, True):
        cfg = replace(DEFAULT_TRACKER, recovery_place=place)
        state = paper_tracker.init_tracker(mem, odom, jnp.ones(2, bool), cfg)
        step = jax.jit(lambda s, cfg=cfg: paper_tracker.track(s, mem, odom, scan, mask, cfg,
                                                              rules=rules))  # fmt: skip
        for _ in range(6):  # in recovery throughout; a recovered anchor is confirmed, then taken
            state, _ = step(state.replace(fail_streak=jnp.maximum(state.fail_streak, 3)))
        found[place] = np.asarray(state.current).tolist()
    assert found[True] == [8, 3]
    assert found[False] == [K - 1, K - 1]
