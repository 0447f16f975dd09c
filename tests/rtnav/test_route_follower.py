"""Geometry-only reverse-polyline follower: closed loop on kinematic paths, hysteresis table,
progress window, masks, jit and batching."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rtnav.interfaces.follower import (
    FollowerConfig,
    FollowerState,
    follow,
    init_state,
    reversed_polyline,
)
from rtnav.policies.actions import FORWARD, LEFT, RIGHT, STOP
from rtnav.reason_codes import Reason, codes_of

R = Reason


@pytest.fixture(scope="module")
def follow_jit():
    return jax.jit(follow)


def _polyline(corners, spacing=1.0):
    """Breadcrumbs every `spacing` m along straight segments between corners."""
    pts = [np.asarray(corners[0], float)]
    for a, b in zip(corners[:-1], corners[1:], strict=True):
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = max(1, int(round(np.linalg.norm(b - a) / spacing)))
        pts += [a + (b - a) * (i / n) for i in range(1, n + 1)]
    return np.array(pts)


def _distance_to_polyline(p, pts):
    a, b = pts[:-1], pts[1:]
    d = b - a
    t = np.clip(np.sum((p - a) * d, axis=1) / np.maximum(np.sum(d * d, axis=1), 1e-12), 0, 1)
    return float(np.min(np.linalg.norm(a + t[:, None] * d - p, axis=1)))


def _drive(follow_jit, crumbs, pose, queries=200, k_pad=None):
    """Closed loop with a kinematic body executing the follower's actions exactly."""
    k_pad = k_pad or len(crumbs)
    c = np.zeros((1, k_pad, 2), np.float32)
    c[0, : len(crumbs)] = crumbs
    m = np.zeros((1, k_pad), bool)
    m[0, : len(crumbs)] = True
    x, y, yaw = pose
    state = init_state(1)
    log = []
    for _ in range(queries):
        d, state = follow_jit(state, jnp.asarray(c), jnp.asarray(m), jnp.array([[x, y, yaw]]))
        kind, chunks = int(d.kind[0]), int(d.chunks[0])
        log.append((R(int(d.reason[0])), kind, (x, y, yaw), float(state.progress[0])))
        if kind == STOP:
            break
        if kind == FORWARD:
            x, y = x + 0.25 * chunks * math.cos(yaw), y + 0.25 * chunks * math.sin(yaw)
        else:
            yaw += math.radians(15 * chunks) * (1 if kind == LEFT else -1)
    return log


@pytest.mark.parametrize(
    "corners,yaw0",
    [
        ([(0, 0), (5, 0)], math.pi),  # straight, already facing home
        ([(0, 0), (5, 0)], 0.0),  # straight, facing away: must turn round
        ([(0, 0), (4, 0), (4, 4)], -math.pi / 2),  # L-shape
        ([(0, 0), (3, 0), (3, 3), (-1, 3), (-1, 1)], 0.3),  # spiral-ish, four corners
    ],
)
def test_closed_loop_returns_home_along_the_route(follow_jit, corners, yaw0):
    crumbs = _polyline(corners)
    end = crumbs[-1]
    log = _drive(follow_jit, crumbs, (end[0], end[1], yaw0), k_pad=len(crumbs) + 3)
    reason, kind, (x, y, _), _ = log[-1]
    assert reason == R.FOLLOW_ARRIVED and kind == STOP
    assert math.hypot(x - crumbs[0][0], y - crumbs[0][1]) <= FollowerConfig().stop_radius
    # Stays near the recorded route (lookahead 0.65 m cuts corners by less than that).
    worst = max(_distance_to_polyline(np.array(p[:2]), crumbs) for _, _, p, _ in log)
    assert worst < 0.6
    progress = [p for *_, p in log]
    assert all(b >= a for a, b in zip(progress[:-1], progress[1:], strict=True))
    # Forward steps of 50 cm: the number of queries stays near the route length.
    length = np.sum(np.linalg.norm(np.diff(crumbs, axis=0), axis=1))
    assert len(log) < 2 * length / 0.5 + 20


def _one_query(follow_jit, heading_error_deg, turning):
    # Reversed route from (10, 0) towards (0, 0): the lookahead point lies along -x.
    crumbs = jnp.asarray(_polyline([(0, 0), (10, 0)]), jnp.float32)[None]
    yaw = math.pi - math.radians(heading_error_deg)
    state = FollowerState(progress=jnp.zeros(1), turning=jnp.array([turning], jnp.int32))
    d, s = follow_jit(
        state, crumbs, jnp.ones(crumbs.shape[:2], bool), jnp.array([[10.0, 0.0, yaw]])
    )
    return R(int(d.reason[0])), int(d.kind[0]), int(d.chunks[0]), int(s.turning[0])


@pytest.mark.parametrize(
    "error_deg,turning,reason,kind,chunks,new_turning",
    [
        (20.0, 0, R.FOLLOW_FORWARD, FORWARD, 2, 0),  # below the 28 degree entry
        (-27.0, 0, R.FOLLOW_FORWARD, FORWARD, 2, 0),
        (30.0, 0, R.FOLLOW_TURN_LEFT, LEFT, 1, 1),  # enters a turn
        (-30.0, 0, R.FOLLOW_TURN_RIGHT, RIGHT, 1, -1),
        (20.0, 1, R.FOLLOW_TURN_LEFT, LEFT, 1, 1),  # keeps turning above the 12 degree exit
        (13.0, 1, R.FOLLOW_TURN_LEFT, LEFT, 1, 1),
        (11.0, 1, R.FOLLOW_FORWARD, FORWARD, 2, 0),  # exits
        (-20.0, 1, R.FOLLOW_TURN_RIGHT, RIGHT, 1, -1),  # overshoot: turns back
    ],
)
def test_hysteresis(follow_jit, error_deg, turning, reason, kind, chunks, new_turning):
    assert _one_query(follow_jit, error_deg, turning) == (reason, kind, chunks, new_turning)


def test_progress_search_window_ignores_a_nearby_later_part(follow_jit):
    # U-turn: the reversed route starts at (0, 0.8) and ends at home (0, 0). The estimate sits
    # nearer the final segment than the first one; without the window it would jump to the
    # end and request STOP at once.
    crumbs = _polyline([(0, 0), (3, 0), (3, 0.8), (0, 0.8)])
    c = jnp.asarray(crumbs, jnp.float32)[None]
    d, s = follow_jit(init_state(1), c, jnp.ones(c.shape[:2], bool), jnp.array([[0.0, 0.35, 0.0]]))
    assert int(d.kind[0]) != STOP and float(s.progress[0]) < 0.5
    # It steers at the lookahead point of the first segment, (0.65, 0.8): 35 degree left.
    np.testing.assert_allclose(np.asarray(d.target[0]), [0.65, 0.8], atol=1e-5)
    assert R(int(d.reason[0])) == R.FOLLOW_TURN_LEFT
    # A teleport far along a straight route advances progress by at most the window + 1 segment.
    c = jnp.asarray(_polyline([(0, 0), (10, 0)]), jnp.float32)[None]
    _, s = follow_jit(init_state(1), c, jnp.ones(c.shape[:2], bool), jnp.array([[4.0, 0.0, 0.0]]))
    assert float(s.progress[0]) <= FollowerConfig().search_ahead + 1.0 + 1e-5


def test_masks_and_degenerate_routes(follow_jit):
    crumbs = _polyline([(0, 0), (4, 0)])
    # Invalid entries interleaved with garbage give the same answer as the compact route.
    noisy = np.full((1, 2 * len(crumbs), 2), 99.0, np.float32)
    noisy[0, ::2] = crumbs
    mask = np.zeros((1, 2 * len(crumbs)), bool)
    mask[0, ::2] = True
    pose = jnp.array([[3.5, 0.2, 2.5]])
    a, _ = follow_jit(init_state(1), jnp.asarray(noisy), jnp.asarray(mask), pose)
    b, _ = follow_jit(
        init_state(1), jnp.asarray(crumbs[None], jnp.float32), jnp.ones((1, 5), bool), pose
    )
    for name in ("kind", "chunks", "reason", "target", "remaining"):
        np.testing.assert_allclose(
            np.asarray(getattr(a, name)), np.asarray(getattr(b, name)), atol=1e-5
        )
    # No route at all: STOP requested with its own code.
    d, _ = follow_jit(init_state(1), jnp.asarray(noisy), jnp.zeros_like(jnp.asarray(mask)), pose)
    assert (R(int(d.reason[0])), int(d.kind[0])) == (R.FOLLOW_NO_ROUTE, STOP)
    # A single breadcrumb: head for it, stop next to it.
    one = jnp.array([[[1.0, 1.0]]])
    d, _ = jax.jit(follow)(
        init_state(1), one, jnp.ones((1, 1), bool), jnp.array([[3.0, 1.0, math.pi]])
    )
    assert R(int(d.reason[0])) == R.FOLLOW_FORWARD
    d, _ = jax.jit(follow)(init_state(1), one, jnp.ones((1, 1), bool), jnp.array([[1.2, 1.0, 0.0]]))
    assert R(int(d.reason[0])) == R.FOLLOW_ARRIVED


def test_reversed_polyline():
    crumbs = jnp.array([[[0, 0], [9, 9], [1, 0], [2, 0]]], jnp.float32)
    mask = jnp.array([[True, False, True, True]])
    pts, count = reversed_polyline(crumbs, mask)
    np.testing.assert_array_equal(pts[0], [[2, 0], [1, 0], [0, 0], [0, 0]])
    assert int(count[0]) == 3


def test_every_follower_code_is_reachable(follow_jit):
    seen = set()
    for corners, yaw in (([(0, 0), (5, 0)], 0.0), ([(0, 0), (5, 0)], math.pi - 0.6)):
        crumbs = _polyline(corners)
        seen |= {r for r, *_ in _drive(follow_jit, crumbs, (*crumbs[-1], yaw))}
    empty = jnp.zeros((1, 3, 2))
    d, _ = follow_jit(init_state(1), empty, jnp.zeros((1, 3), bool), jnp.zeros((1, 3)))
    seen.add(R(int(d.reason[0])))
    assert seen == set(codes_of("follower"))


def test_rows_independent_of_batch_composition(follow_jit):
    rng = np.random.default_rng(2)
    b, k = 8, 12
    crumbs = np.cumsum(rng.normal(0, 0.7, (b, k, 2)), axis=1).astype(np.float32)
    mask = rng.random((b, k)) < 0.8
    pose = np.concatenate(
        [crumbs[:, -1] + rng.normal(0, 0.3, (b, 2)), rng.uniform(-3, 3, (b, 1))], 1
    )
    state = FollowerState(
        progress=jnp.asarray(rng.uniform(0, 2, b), jnp.float32),
        turning=jnp.asarray(rng.integers(-1, 2, b), jnp.int32),
    )
    args = (jnp.asarray(crumbs), jnp.asarray(mask), jnp.asarray(pose, jnp.float32))
    d, s = follow_jit(state, *args)
    perm = rng.permutation(b)
    dp, _ = follow_jit(jax.tree.map(lambda x: x[perm], state), *(a[perm] for a in args))
    single = jax.jit(
        jax.vmap(
            lambda st, c, m, p: jax.tree.map(
                lambda x: x[0],
                follow(jax.tree.map(lambda x: x[None], st), c[None], m[None], p[None])[0],
            )
        )
    )(state, *args)
    for name in ("kind", "chunks", "reason", "heading_error", "target", "remaining"):
        a = np.asarray(getattr(d, name))
        np.testing.assert_allclose(np.asarray(getattr(dp, name)), a[perm], atol=1e-5)
        np.testing.assert_allclose(np.asarray(getattr(single, name)), a, atol=1e-5)


def test_bad_input():
    with pytest.raises(ValueError, match="exit_deg"):
        FollowerConfig(entry_deg=10.0, exit_deg=12.0)
    with pytest.raises(ValueError, match="crumbs must be"):
        follow(init_state(1), jnp.zeros((1, 3)), jnp.ones((1, 3), bool), jnp.zeros((1, 3)))
    with pytest.raises(ValueError, match="pose must be"):
        follow(init_state(1), jnp.zeros((1, 3, 2)), jnp.ones((1, 3), bool), jnp.zeros((2, 3)))
