"""Exact radius-limited nearest neighbours against a SciPy cKDTree reference."""

from __future__ import annotations

import jax
import numpy as np
import pytest
from scipy.spatial import cKDTree

from rtnav.kernels import nearest

RADIUS = 0.45


def _reference(q, t, m):
    """Index of the nearest valid target within RADIUS, -1 if none (float64 cKDTree)."""
    valid = np.flatnonzero(m)
    d, i = cKDTree(t[valid].astype(float)).query(q.astype(float), k=1)
    return np.where(d <= RADIUS, valid[np.minimum(i, len(valid) - 1)], -1), d


@pytest.mark.parametrize("method", ["stream", "dense"])
def test_matches_kdtree(method):
    rng = np.random.default_rng(0)
    q = rng.uniform(-4, 4, (2, 700, 2)).astype(np.float32)
    t = rng.uniform(-4, 4, (2, 300, 2)).astype(np.float32)
    m = rng.uniform(size=(2, 300)) < 0.6
    t[~m] = 0.0  # masked targets sit right among the queries: they must be ignored
    d2, idx = jax.jit(lambda *a: nearest.nearest(*a, RADIUS, method))(q, t, m)
    for b in range(2):
        ref, dist = _reference(q[b], t[b], m[b])
        # float32 vs float64 can only disagree on near-ties or at the radius itself
        clear = np.abs(dist - RADIUS) > 1e-5
        np.testing.assert_array_equal(np.asarray(idx[b])[clear], ref[clear])
        hit = np.asarray(idx[b]) >= 0
        np.testing.assert_allclose(np.sqrt(np.asarray(d2[b])[hit]), dist[hit], atol=1e-5)
        assert np.all(np.isinf(np.asarray(d2[b])[~hit]))


def test_methods_bit_identical_and_ties_to_lowest_index():
    rng = np.random.default_rng(1)
    t = rng.uniform(-2, 2, (1, 100, 2)).astype(np.float32)
    t[0, 70] = t[0, 20]  # exact duplicate: index 20 must win
    t[0, 90] = t[0, 10]
    m = np.ones((1, 100), bool)
    m[0, 10] = False  # ... but a masked original loses to its valid copy
    q = np.concatenate([t[:, [20, 10]], rng.uniform(-2, 2, (1, 500, 2)).astype(np.float32)], 1)
    ds, i_s = nearest.nearest(q, t, m, RADIUS, "stream", block=7)
    dd, i_d = nearest.nearest(q, t, m, RADIUS, "dense")
    np.testing.assert_array_equal(np.asarray(i_s), np.asarray(i_d))
    np.testing.assert_array_equal(np.asarray(ds), np.asarray(dd))
    assert int(i_s[0, 0]) == 20 and int(i_s[0, 1]) == 90


def test_unknown_method_raises():
    with pytest.raises(ValueError, match="method"):
        nearest.nearest(np.zeros((1, 1, 2)), np.zeros((1, 1, 2)), np.ones((1, 1), bool), 1.0, "kd")


def test_prefix_variant_matches_and_skips_tail_groups():
    rng = np.random.default_rng(2)
    q = rng.uniform(-3, 3, (2, 50, 6, 2)).astype(np.float32)  # [B, G, M, 2]
    t = rng.uniform(-3, 3, (2, 200, 2)).astype(np.float32)
    m = rng.uniform(size=(2, 200)) < 0.7
    d_ref, i_ref = nearest.nearest_stream(q.reshape(2, -1, 2), t, m, RADIUS)
    d_ref, i_ref = np.asarray(d_ref).reshape(2, 50, 6), np.asarray(i_ref).reshape(2, 50, 6)
    d, i = jax.jit(lambda *a: nearest.nearest_stream_prefix(*a, RADIUS, chunk=8))(q, 37, t, m)
    np.testing.assert_array_equal(np.asarray(i)[:, :37], i_ref[:, :37])
    np.testing.assert_array_equal(np.asarray(d)[:, :37], d_ref[:, :37])
    assert np.all(np.asarray(i)[:, 40:] == -1)  # whole chunks past the prefix are skipped
    assert np.any(i_ref[:, 40:] >= 0)  # ... though they do have neighbours
