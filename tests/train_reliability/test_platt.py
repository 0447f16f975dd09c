"""Platt scaling recovers a known slope and intercept; agrees with scikit-learn's logistic
regression; stays finite on separable data."""

from __future__ import annotations

import numpy as np
import pytest

from rtnav.train_reliability.platt import apply_platt, fit_platt


def _synthetic(a: np.ndarray, b: np.ndarray, n: int, seed: int):
    rng = np.random.default_rng(seed)
    z = rng.normal(0.0, 2.0, (n, len(a)))
    y = rng.random((n, len(a))) < 1.0 / (1.0 + np.exp(-(a * z + b)))
    return z.astype(np.float32), y


def test_recovers_known_slope_and_intercept():
    a, b = np.array([1.7, 0.5, 3.0]), np.array([-0.4, 1.2, 0.0])
    z, y = _synthetic(a, b, 40000, 0)
    slope, intercept = fit_platt(z, y)
    # Standard errors at n = 40,000 are ~0.01-0.04; allow ~4 of them.
    np.testing.assert_allclose(slope, a, atol=0.12, rtol=0.03)
    np.testing.assert_allclose(intercept, b, atol=0.06)


def test_matches_unpenalised_logistic_regression():
    lm = pytest.importorskip("sklearn.linear_model")
    z, y = _synthetic(np.array([0.8, 2.0, 1.1]), np.array([0.3, -1.0, 0.0]), 3000, 1)
    slope, intercept = fit_platt(z, y)
    for k in range(3):
        ref = lm.LogisticRegression(C=np.inf, tol=1e-10, max_iter=1000).fit(
            z[:, k : k + 1], y[:, k]
        )
        np.testing.assert_allclose(slope[k], ref.coef_[0, 0], rtol=2e-3)
        np.testing.assert_allclose(intercept[k], ref.intercept_[0], atol=2e-3)


def test_converges_with_most_logits_deep_in_one_tail():
    """Boosted trees' logits: ~70% of rows near -10, the rest spread, a true slope of 0.5
    (where plain Newton from (1, 0) once stopped at a slope of ~4)."""
    lm = pytest.importorskip("sklearn.linear_model")
    rng = np.random.default_rng(4)
    n = 12000
    z = np.where(rng.random(n) < 0.7, rng.normal(-10.0, 0.7, n), rng.uniform(-8.0, 6.0, n))
    y = rng.random(n) < 1.0 / (1.0 + np.exp(-(0.5 * z + 0.3)))
    zz = np.stack([z, z, z], axis=1).astype(np.float32)
    slope, intercept = fit_platt(zz, np.stack([y, y, y], axis=1))
    ref = lm.LogisticRegression(C=np.inf, tol=1e-10, max_iter=1000).fit(zz[:, :1], y)
    np.testing.assert_allclose(slope, ref.coef_[0, 0], rtol=2e-3)
    np.testing.assert_allclose(intercept, ref.intercept_[0], atol=5e-3)
    assert abs(ref.coef_[0, 0] - 0.5) < 0.1


def test_weights_equal_repeated_rows():
    z, y = _synthetic(np.array([1.0, 1.0, 1.0]), np.array([0.0, 0.5, -0.5]), 400, 2)
    w = np.random.default_rng(3).integers(1, 4, len(z))
    a1, b1 = fit_platt(z, y, w.astype(np.float32))
    a2, b2 = fit_platt(np.repeat(z, w, axis=0), np.repeat(y, w, axis=0))
    np.testing.assert_allclose(a1, a2, rtol=1e-4)
    np.testing.assert_allclose(b1, b2, atol=1e-4)


def test_separable_data_stays_finite_and_ordered():
    z = np.linspace(-3, 3, 200, dtype=np.float32)[:, None].repeat(3, axis=1)
    y = z > 0
    slope, intercept = fit_platt(z, y)
    assert np.isfinite(slope).all() and np.isfinite(intercept).all() and (slope > 1).all()
    p = apply_platt(z, slope, intercept)
    assert (p[z > 0.1] > 0.9).all() and (p[z < -0.1] < 0.1).all()


def test_bad_input():
    with pytest.raises(ValueError, match="same"):
        fit_platt(np.zeros((5, 3)), np.zeros((5, 2), bool))
    with pytest.raises(ValueError, match="finite"):
        fit_platt(np.full((5, 3), np.nan), np.zeros((5, 3), bool))
