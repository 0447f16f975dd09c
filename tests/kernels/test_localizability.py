"""Corridor vs corner localizability, and normals against a NumPy PCA reference."""

from __future__ import annotations

import numpy as np

from rtnav.kernels import localizability as lz
from tests.kernels import scenes


def _sets():
    rng = np.random.default_rng(0)
    cor = scenes.sample(scenes.corridor_segments(12.0, 2.0), 0.1, rng, 0.003)
    cnr = scenes.sample(scenes.corner_segments(4.0), 0.1, rng, 0.003) - 2.0
    (a, am), (b, bm) = scenes.pad(cor, 512), scenes.pad(cnr, 512)
    return np.stack([a, b]), np.stack([am, bm])


def test_corridor_is_degenerate_and_corner_is_not():
    pts, mask = _sets()
    out = lz.localizability(pts, mask)
    corridor, corner = 0, 1
    # along the corridor axis (x) nothing constrains the pose
    assert float(out.normalised[corridor, 0]) < 1e-3
    assert abs(float(out.weakest[corridor, 0])) > 0.99
    assert bool(out.weak[corridor]) and float(out.condition[corridor]) > 1e4
    assert float(out.degeneracy[corridor]) < 1e-3
    # in a corner every direction is observed
    assert float(out.normalised[corner].min()) > 0.1
    assert not bool(out.weak[corner]) and float(out.condition[corner]) < 50
    assert float(out.degeneracy[corner]) > 0.5
    assert float(out.yaw_information[corner]) > 0.1


def test_normals_match_numpy_pca_and_masks():
    rng = np.random.default_rng(1)
    pts = rng.uniform(-2, 2, (1, 120, 2)).astype(np.float32)
    mask = rng.uniform(size=(1, 120)) < 0.8
    pts[~mask] = 1e3  # far garbage: must never be a neighbour
    nrm, ok = lz.normals(np.where(mask[..., None], pts, 0.0), mask, 8)
    valid = np.flatnonzero(mask[0])
    for i in valid:
        d = np.linalg.norm(pts[0, valid] - pts[0, i], axis=1)
        nb = pts[0, valid[np.argsort(d)[:8]]].astype(float)
        w, v = np.linalg.eigh(np.cov(nb.T))
        assert abs(abs(float(np.dot(v[:, 0], np.asarray(nrm[0, i])))) - 1.0) < 1e-3
    np.testing.assert_array_equal(np.asarray(ok), mask)


def test_h_matches_direct_sum():
    pts, mask = _sets()
    out = lz.localizability(pts, mask)
    nrm, ok = lz.normals(np.where(mask[..., None], pts, 0.0), mask, 8)
    for b in range(2):
        p, n = pts[b][ok[b]].astype(float), np.asarray(nrm[b])[np.asarray(ok[b])].astype(float)
        j = np.stack([n[:, 0], n[:, 1], -n[:, 0] * p[:, 1] + n[:, 1] * p[:, 0]], 1)
        h = j.T @ j
        np.testing.assert_allclose(np.asarray(out.eigenvalues[b]), np.linalg.eigvalsh(h),
                                   rtol=1e-3, atol=1e-3)  # fmt: skip
        schur = h[2, 2] - h[2, :2] @ np.linalg.solve(h[:2, :2], h[:2, 2])
        np.testing.assert_allclose(float(out.yaw_information[b]), schur / len(p), rtol=1e-3,
                                   atol=1e-6)  # fmt: skip
