"""Oracle expert and route polyline geometry: NumPy references for arc length, interpolation
and windowed projection; the expert's action table; monotone progress on a route that folds
back on itself; masked reset; closed loop on procedural office scenes (>= 95% of legs)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rtnav.envs.bodies.kinematic import KinematicBody
from rtnav.envs.episodes import scene_episodes
from rtnav.envs.scenes import make_scene
from rtnav.envs.world import build_world
from rtnav.policies import path_geometry as pg
from rtnav.policies.actions import FORWARD, LEFT, RIGHT, STOP
from rtnav.policies.leg_rollout import RolloutConfig, make_leg_rollout, pad_paths
from rtnav.policies.oracle_expert import ExpertConfig, OracleExpert
from rtnav.policies.policy import OUTBOUND, Observation


def obs_for(path, mask, pose, goal=None) -> Observation:
    path = jnp.asarray(path, jnp.float32)
    mask = jnp.asarray(mask, bool)
    pose = jnp.asarray(pose, jnp.float32)
    b = pose.shape[0]
    if goal is None:
        goal = pg.point_at(pg.polyline(path, mask), pg.polyline(path, mask).total)
    z = jnp.zeros((b,), jnp.float32)
    zi = jnp.zeros((b,), jnp.int32)
    return Observation(
        phase=jnp.full((b,), OUTBOUND, jnp.int32),
        leg_step=zi,
        instruction_id=zi,
        path=path,
        path_mask=mask,
        goal=jnp.asarray(goal, jnp.float32),
        pose=pose,
        hint_shown=jnp.zeros((b,), bool),
        hint_direction=zi,
        hint_bearing=z,
        hint_distance=z,
        hint_remaining=z,
    )


# ----------------------------------------------------------------------------- geometry


def dense_reference(path: np.ndarray, step: float = 1e-3):
    """Route sampled every `step` m with its arc length (NumPy)."""
    pts, s = [path[0]], [0.0]
    for a, b in zip(path[:-1], path[1:], strict=True):
        n = max(int(np.ceil(np.linalg.norm(b - a) / step)), 1)
        for k in range(1, n + 1):
            pts.append(a + (b - a) * k / n)
            s.append(s[-1] + np.linalg.norm(b - a) / n)
    return np.asarray(pts), np.asarray(s)


def test_polyline_lengths_points_and_windowed_projection_match_numpy():
    rng = np.random.default_rng(0)
    path = np.cumsum(rng.uniform(-1.5, 1.5, size=(7, 2)), axis=0).astype(np.float32)
    # Padding with garbage behind a False mask, and a masked hole in the middle.
    padded = np.concatenate([path[:3], [[99.0, 99.0]], path[3:], [[-50.0, 7.0]] * 2])
    mask = np.array([1, 1, 1, 0, 1, 1, 1, 1, 0, 0], bool)
    line = pg.polyline(jnp.asarray(padded), jnp.asarray(mask))
    dense, s_ref = dense_reference(path.astype(np.float64))
    np.testing.assert_allclose(float(line.total), s_ref[-1], rtol=1e-5)

    s_query = np.array([-1.0, 0.0, 0.7, 2.5, s_ref[-1] * 0.6, s_ref[-1] + 3.0], np.float32)
    got = np.asarray(jax.vmap(lambda s: pg.point_at(line, s))(jnp.asarray(s_query)))
    for q, g in zip(s_query, got, strict=True):
        i = np.argmin(np.abs(s_ref - np.clip(q, 0, s_ref[-1])))
        np.testing.assert_allclose(g, dense[i], atol=2e-3)

    points = rng.uniform(path.min(0) - 1, path.max(0) + 1, size=(20, 2)).astype(np.float32)
    windows = np.sort(rng.uniform(0, s_ref[-1], size=(20, 2)), axis=1).astype(np.float32)
    s_all, d_all = jax.jit(jax.vmap(pg.project, in_axes=(None, 0, 0, 0)))(
        line, jnp.asarray(points), jnp.asarray(windows[:, 0]), jnp.asarray(windows[:, 1])
    )
    for p, (lo, hi), s, d in zip(points, windows, s_all, d_all, strict=True):
        inside = (s_ref >= lo) & (s_ref <= hi)
        gaps = np.linalg.norm(dense[inside] - p, axis=1)
        assert float(d) == pytest.approx(gaps.min(), abs=2e-3)
        assert lo - 1e-4 <= float(s) <= hi + 1e-4


def test_end_direction_and_bearing():
    path = jnp.asarray([[0.0, 0.0], [2.0, 0.0], [2.0, 3.0], [2.0, 3.0]])
    mask = jnp.asarray([True, True, True, False])
    np.testing.assert_allclose(pg.end_direction(pg.polyline(path, mask)), [0.0, 1.0], atol=1e-6)
    bearing, dist = pg.body_bearing(jnp.asarray([1.0, 1.0, math.pi / 2]), jnp.asarray([0.0, 1.0]))
    assert float(bearing) == pytest.approx(math.pi / 2, abs=1e-6) and float(dist) == 1.0


def test_polyline_rejects_bad_shapes():
    with pytest.raises(ValueError, match="path must be"):
        pg.polyline(jnp.zeros((4, 3)), jnp.ones((4,), bool))
    with pytest.raises(ValueError, match="path_mask shape"):
        pg.polyline(jnp.zeros((4, 2)), jnp.ones((3,), bool))


# ----------------------------------------------------------------------------- decisions

STRAIGHT = np.array([[0.0, 0.0], [5.0, 0.0], [10.0, 0.0]], np.float32)


@pytest.fixture(scope="module")
def oracle_act():
    policy = OracleExpert()
    return policy, jax.jit(policy.act)


@pytest.mark.parametrize(
    ("yaw_deg", "x", "kind", "chunks"),
    [
        (0.0, 0.0, FORWARD, 3),  # aligned, far from the goal: 75 cm
        (10.0, 0.0, FORWARD, 3),  # inside the 15 degree forward class
        (-20.0, 0.0, LEFT, 1),  # target 20 degree to the left: 15 degree turn
        (35.0, 0.0, RIGHT, 2),  # 35 degree to the right: 30 degree turn
        (120.0, 0.0, RIGHT, 3),  # far off: the largest turn, 45 degree
        (0.0, 8.8, FORWARD, 1),  # 1.2 m from the goal: 25 cm, not past the stop radius
        (0.0, 8.6, FORWARD, 2),  # 1.4 m: 50 cm
        (90.0, 9.2, STOP, 0),  # within 1.0 m of the goal: STOP whatever the heading
    ],
)
def test_oracle_action_table(oracle_act, yaw_deg, x, kind, chunks):
    policy, act = oracle_act
    pose = np.array([[x, 0.0, math.radians(yaw_deg)]], np.float32)
    state = policy.init(1, jax.random.PRNGKey(0))
    state = state.replace(progress=jnp.asarray([x], jnp.float32))
    _, a = act(state, obs_for(STRAIGHT[None], np.ones((1, 3), bool), pose), jax.random.PRNGKey(0))
    assert (int(a.kind[0]), int(a.chunks[0])) == (kind, chunks)


def test_progress_is_monotone_on_a_route_that_folds_back(oracle_act):
    """Out 6 m along y = 0, back along y = 0.6: on the way back the robot passes close to the
    outbound branch; progress must not jump back there and the expert keeps heading home-wards."""
    policy, act = oracle_act
    path = np.array([[0, 0], [6, 0], [6, 0.6], [0, 0.6]], np.float32)[None]
    mask = np.ones((1, 4), bool)
    state = policy.init(1, jax.random.PRNGKey(0))
    progress = []
    # Walk the route truthfully, then sit on the return branch just 0.3 m from the outbound one.
    walk = [(x, 0.0, 0.0) for x in np.arange(0.0, 6.01, 0.5)]
    walk += [(6.0, 0.3, math.pi / 2), (6.0, 0.6, math.pi)]
    walk += [(x, 0.6, math.pi) for x in np.arange(5.5, 2.9, -0.5)]
    walk += [(3.0, 0.3, math.pi)]  # drifted towards the outbound branch
    for pose in walk:
        state, a = act(state, obs_for(path, mask, np.array([pose], np.float32)), None)
        progress.append(float(state.progress[0]))
    assert np.all(np.diff(progress) >= -1e-6)
    assert progress[-1] > 6.6 + 2.5  # still on the return branch (> 6 m out, 0.6 across)
    # The lookahead is 0.8 m further along the return branch, at (2.2, 0.6): 20.6 degree to
    # the right of a west-facing robot at (3.0, 0.3), so a 15 degree right turn (the outbound
    # branch's lookahead would be behind it: a 45 degree turn).
    expected = math.degrees(math.atan2(0.3, -0.8)) - 180.0
    assert expected == pytest.approx(-20.6, abs=0.1)
    assert (int(a.kind[0]), int(a.chunks[0])) == (RIGHT, 1)


def test_reset_touches_only_masked_rows(oracle_act):
    policy, _ = oracle_act
    state = policy.init(4, jax.random.PRNGKey(0)).replace(
        progress=jnp.asarray([1.0, 2.0, 3.0, 4.0], jnp.float32)
    )
    out = policy.reset(state, jnp.asarray([True, False, True, False]), jax.random.PRNGKey(1))
    np.testing.assert_array_equal(out.progress, [0.0, 2.0, 0.0, 4.0])


def test_bad_config_rejected():
    with pytest.raises(ValueError, match="lookahead"):
        ExpertConfig(lookahead=0.0)
    with pytest.raises(ValueError, match="turn_deg"):
        ExpertConfig(turn_deg=200.0)


# ----------------------------------------------------------------------------- closed loop

B = 8
ROUNDS = 3
# 60 s: the 50 s Outbound budget plus a margin. A 20 m route with its turns takes the expert
# close to 50 s (measured up to 98 chunks); the test checks following, not the budget.
CHUNKS = 120


def test_oracle_completes_office_legs_closed_loop():
    body = KinematicBody()
    scenes = [make_scene("office", s) for s in range(B)]
    world, _ = build_world(scenes, body)
    policy = OracleExpert()
    rollout = make_leg_rollout(policy, body, RolloutConfig(chunks=CHUNKS))
    ok, total, lengths = 0, 0, []
    for r in range(ROUNDS):
        episodes = [scene_episodes(s, 1, seed=100 + r)[0] for s in scenes]
        # Alternate directions: odd rounds walk the reverse routes.
        if r % 2:
            episodes = [e.reverse() for e in episodes]
        path, mask = pad_paths([e.path for e in episodes], 48)
        starts = jnp.asarray(np.stack([e.start for e in episodes]))
        key = jax.random.PRNGKey(r)
        res = rollout(
            world,
            policy.init(B, key),
            starts,
            path,
            mask,
            jnp.full((B,), OUTBOUND, jnp.int32),
            jnp.zeros((B,), bool),
            key,
        )
        goal = np.stack([e.goal for e in episodes])
        dist = np.linalg.norm(np.asarray(res.final_pose)[:, :2] - goal, axis=1)
        ok += int(np.sum(np.asarray(res.stopped) & (dist <= 3.0)))
        total += B
        lengths += [e.geodesic_distance for e in episodes]
        # It stops where it means to: within its 1.0 m stop radius plus one chunk's lag.
        assert np.all(dist[np.asarray(res.stopped)] <= 1.3)
    assert ok >= math.ceil(0.95 * total), (ok, total)
    assert max(lengths) > 12.0  # the cohort includes long routes
