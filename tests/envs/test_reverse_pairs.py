"""Reverse-pair matching: planted reverse routes are found, near misses are rejected."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rtnav.envs.episodes import Episode
from rtnav.envs.reverse_pairs import (
    ReversePairConfig,
    find_reverse_pairs,
    greedy_match,
    match_scores,
)


def walk(rng: np.random.Generator, n: int, origin: np.ndarray, step: float = 1.0) -> np.ndarray:
    """A smooth random route of n waypoints `step` metres apart, starting at origin: [n, 2]."""
    heading = rng.uniform(-math.pi, math.pi)
    pts = [np.asarray(origin, dtype=np.float64)]
    for _ in range(n - 1):
        heading += rng.normal(0.0, math.radians(25))
        pts.append(pts[-1] + step * np.array([math.cos(heading), math.sin(heading)]))
    return np.array(pts)


def resample(path: np.ndarray, spacing: float) -> np.ndarray:
    """The same route at another waypoint spacing (both ends kept)."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    q = np.linspace(0.0, s[-1], max(2, int(round(s[-1] / spacing)) + 1))
    return np.stack([np.interp(q, s, path[:, 0]), np.interp(q, s, path[:, 1])], axis=1)


def episode(k: int, path: np.ndarray, scene_id: str = "rtnav/office/0") -> Episode:
    d = path[1] - path[0]
    return Episode(
        episode_id=2 * k,
        trajectory_id=2 * k,
        scene_id=scene_id,
        family="office",
        scene_seed=0,
        start=[path[0, 0], path[0, 1], math.atan2(d[1], d[0])],
        goal=path[-1],
        path=path,
        geodesic_distance=float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()),
        instruction=f"route {k}",
    )


def reference_match(cand: np.ndarray, target: np.ndarray, tol: float) -> int:
    """The paper's rule, one waypoint at a time."""
    cursor, matched = 0, 0
    for p in cand:
        if cursor >= len(target):
            break
        d = [np.linalg.norm(p - t) for t in target[cursor:]]
        j = int(np.argmin(d))
        if d[j] <= tol:
            matched += 1
            cursor += j + 1
    return matched


def test_greedy_match_equals_reference_loop():
    rng = np.random.default_rng(0)
    cands, targets = [], []
    for _ in range(40):
        a = walk(rng, int(rng.integers(3, 15)), rng.uniform(-3, 3, 2))
        b = a[::-1] + rng.normal(0, 0.8, a.shape) if rng.random() < 0.6 else walk(rng, 9, [0, 0])
        cands.append(a)
        targets.append(b[: int(rng.integers(2, len(b) + 1))])
    lc = np.array([len(c) for c in cands])
    lt = np.array([len(t) for t in targets])
    pc = np.full((40, lc.max(), 2), np.nan)
    pt = np.full((40, lt.max(), 2), np.nan)
    for k in range(40):
        pc[k, : lc[k]] = cands[k]
        pt[k, : lt[k]] = targets[k]
    got = greedy_match(pc, lc, pt, lt, 2.0)
    want = [reference_match(c, t, 2.0) for c, t in zip(cands, targets, strict=True)]
    assert got.tolist() == want
    assert 0 < sum(w > 0 for w in want) < 40  # the cases are mixed, not all trivial


@pytest.fixture(scope="module")
def routes() -> list[np.ndarray]:
    rng = np.random.default_rng(7)
    # Origins 100 m apart, so distinct routes never come within the tolerance.
    return [walk(rng, int(rng.integers(9, 20)), np.array([100.0 * k, 0.0])) for k in range(8)]


def test_planted_reverse_pairs_are_found(routes):
    rng = np.random.default_rng(8)
    noisy = [resample(r[::-1], rng.uniform(0.9, 1.1)) for r in routes]
    noisy = [p + rng.normal(0.0, 0.3, p.shape) for p in noisy]
    pool = [episode(k, r) for k, r in enumerate(routes)]
    pool += [episode(len(routes) + k, p) for k, p in enumerate(noisy)]
    pairs = find_reverse_pairs(pool)
    n = len(routes)
    partner = dict(zip(pairs.source.tolist(), pairs.partner.tolist(), strict=True))
    assert partner == {**{k: n + k for k in range(n)}, **{n + k: k for k in range(n)}}
    assert np.all(pairs.coverage >= 0.8)


def test_near_misses_are_rejected(routes):
    rng = np.random.default_rng(9)
    pool = [episode(k, r) for k, r in enumerate(routes)]
    for k, r in enumerate(routes):
        n = len(r)
        if k % 4 == 0:  # same direction, slightly noisy: the order is wrong
            miss = r + rng.normal(0.0, 0.2, r.shape)
        elif k % 4 == 1:  # reversed for the first half, then walks off on its own
            half, rest = r[::-1][: n // 2], r[::-1][n // 2 :]
            away = half[-1] - rest.mean(axis=0)
            away /= np.linalg.norm(away)
            tail = half[-1] + np.arange(1, len(rest) + 1)[:, None] * away
            miss = np.concatenate([half, tail])
        elif k % 4 == 2:  # reversed but only the first 60% of the route
            miss = r[::-1][: int(0.6 * n)]
        else:  # as many waypoints as the route, crowded onto its last third (reversed)
            miss = resample(r[::-1][: n // 3 + 1], 1.0 / 3.0)[:n]
        pool.append(episode(len(routes) + k, miss))
    pairs = find_reverse_pairs(pool)
    assert len(pairs) == 0, list(zip(pairs.source.tolist(), pairs.partner.tolist(), strict=True))


def test_endpoint_offsets_are_reported(routes):
    src = routes[0]
    rev = src[::-1].copy()
    rev[0] += [0.0, 1.5]  # starts 1.5 m from the source's goal
    rev[-1] += [1.0, 0.0]  # ends 1.0 m from the source's start
    other = routes[1][::-1].copy()
    other[0] += [0.5, 0.0]
    pool = [episode(0, src), episode(1, rev), episode(2, routes[1]), episode(3, other)]
    pairs = find_reverse_pairs(pool)
    row = {s: k for k, s in enumerate(pairs.source.tolist())}
    assert pairs.partner[row[0]] == 1 and pairs.partner[row[2]] == 3
    assert pairs.start_offset[row[0]] == pytest.approx(1.5)
    assert pairs.goal_offset[row[0]] == pytest.approx(1.0)
    # The reversal's own pair runs the other way: its start offset is the source's goal gap.
    assert pairs.start_offset[row[1]] == pytest.approx(1.0)
    summary = pairs.summary()
    assert summary["pairs"] == 4
    assert summary["start_offset_max"] == pytest.approx(1.5)
    assert summary["start_offset_mean"] == pytest.approx((1.5 + 1.0 + 0.5 + 0.0) / 4)


def test_target_without_last_point_rescues_short_routes():
    src = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    cand = src[::-1][:3] + [0.0, 0.3]  # walks back but stops one waypoint short of the start
    m, cov, ok = match_scores([cand], [src])
    assert ok[0, 0] and m[0, 0] == 3 and cov[0, 0] == 1.0
    # Against the full reversed source alone: 3 of 4, coverage 0.75 < 0.8.
    full = greedy_match(cand[None], np.array([3]), src[::-1][None], np.array([4]), 2.0)
    assert full[0] == 3 and 3 / 4 < ReversePairConfig().min_coverage


def test_pairs_stay_within_a_scene(routes):
    pool = [episode(0, routes[0], "rtnav/office/0"), episode(1, routes[0][::-1], "rtnav/office/1")]
    assert len(find_reverse_pairs(pool)) == 0
    assert np.isnan(find_reverse_pairs(pool).summary()["start_offset_mean"])


def test_chunking_does_not_change_results(routes):
    rng = np.random.default_rng(3)
    paths = routes + [r[::-1] + rng.normal(0, 0.3, r.shape) for r in routes]
    a = match_scores(paths, paths)
    b = match_scores(paths, paths, ReversePairConfig(chunk_pairs=7))
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
