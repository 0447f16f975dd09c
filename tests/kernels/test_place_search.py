"""The batched place search against a NumPy reference on small random descriptors: the
shifted Scan Context similarity (column cosines over the columns non-empty in both, at every
shift), the ring-key pre-filter and the top anchors."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from rtnav.kernels import place_search, scan_context


def _random_desc(rng, n, rings=5, sectors=12, empty=0.3):
    """Height-like descriptors (continuous values, so no ties), some columns all empty."""
    d = rng.random((n, rings, sectors)) * (rng.random((n, rings, sectors)) < 0.5)
    d *= rng.random((n, 1, sectors)) >= empty
    return d.astype(np.float32)


def _ref_similarity(q, a):
    """[S] similarity of every shift k: query column j against anchor column j - k."""
    s = q.shape[-1]
    out = np.zeros(s)
    for k in range(s):
        cos = []
        for j in range(s):
            u, v = q[:, j], a[:, (j - k) % s]
            nu, nv = np.linalg.norm(u), np.linalg.norm(v)
            if nu > 0 and nv > 0:
                cos.append(u @ v / (nu * nv))
        out[k] = np.mean(cos) if cos else 0.0
    return out


def _ref_search(q, a, eligible, prefilter, top):
    rk_q, rk_a = q.mean(-1), a.mean(-1)
    out = []
    for i in range(q.shape[0]):
        rk = np.abs(rk_q[i][None] - rk_a).mean(-1)
        ok = np.nonzero(eligible[i])[0]
        pre = ok[np.argsort(rk[ok], kind="stable")[:prefilter]]
        sims = [(-_ref_similarity(q[i], a[j]).max(), j) for j in pre]
        best = [j for _, j in sorted(sims)[:top]]
        out.append(best + [-1] * (top - len(best)))
    return np.asarray(out)


def test_shifted_similarity_is_the_reference_and_scan_contexts():
    rng = np.random.default_rng(0)
    q, a = _random_desc(rng, 3), _random_desc(rng, 12).reshape(3, 4, 5, 12)
    sim, shift, yaw = (np.asarray(x) for x in place_search.shifted_similarity(q, a))
    for b in range(3):
        for c in range(4):
            ref = _ref_similarity(q[b], a[b, c])
            assert sim[b, c] == pytest.approx(ref.max(), abs=1e-5)
            assert ref[shift[b, c]] == pytest.approx(ref.max(), abs=1e-5)
            want = (shift[b, c] * 2 * np.pi / 12 + np.pi) % (2 * np.pi) - np.pi
            assert yaw[b, c] == pytest.approx(want, abs=1e-5)
    m = scan_context.match(jnp.asarray(q), jnp.asarray(a), scan_context.ScanContextConfig(5, 12))
    np.testing.assert_allclose(sim, np.asarray(m.similarity), atol=1e-5)
    np.testing.assert_array_equal(shift, np.asarray(m.shift))


def test_a_rotated_copy_is_found_with_its_yaw():
    rng = np.random.default_rng(1)
    anchors = _random_desc(rng, 30, rings=6, sectors=24, empty=0.0)
    k = 7
    query = np.roll(anchors[[4, 11, 25]], k, axis=-1)  # anchor column j - k at query column j
    idx, sim, yaw = place_search.search(
        jnp.asarray(query), jnp.asarray(anchors), jnp.ones((3, 30), bool), 30, 3
    )
    np.testing.assert_array_equal(np.asarray(idx)[:, 0], [4, 11, 25])
    np.testing.assert_allclose(np.asarray(sim)[:, 0], 1.0, atol=1e-5)
    np.testing.assert_allclose(np.asarray(yaw)[:, 0], k * 2 * np.pi / 24, atol=1e-5)


@pytest.mark.parametrize("prefilter, top", [(40, 5), (6, 4), (3, 5)])
def test_search_is_the_numpy_reference(prefilter, top):
    rng = np.random.default_rng(prefilter)
    q, a = _random_desc(rng, 6), _random_desc(rng, 40)
    eligible = rng.random((6, 40)) < 0.6
    eligible[0] = False  # a query with no eligible anchor
    eligible[1, :] = False
    eligible[1, [3, 9]] = True  # fewer eligible than top
    idx, sim, _ = place_search.search(
        jnp.asarray(q), jnp.asarray(a), jnp.asarray(eligible), prefilter, top
    )
    idx = np.asarray(idx)
    want = _ref_search(q, a, eligible, prefilter, top)
    assert idx.shape == (6, top)
    np.testing.assert_array_equal(idx, want)
    assert (idx[0] == -1).all() and set(idx[1][idx[1] >= 0]) <= {3, 9}
    for i in range(6):
        for j, s in zip(idx[i], np.asarray(sim)[i], strict=True):
            if j >= 0:
                assert s == pytest.approx(_ref_similarity(q[i], a[j]).max(), abs=1e-5)


def test_config_rejects_bad_sizes():
    with pytest.raises(ValueError, match="prefilter"):
        place_search.PlaceSearchConfig(top=0)
    with pytest.raises(ValueError, match="sectors"):
        place_search.PlaceSearchConfig(sectors=1)
