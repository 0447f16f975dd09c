"""AUROC, Brier, ECE, reliability diagram and Platt re-calibration against scikit-learn and
analytic cases."""

from __future__ import annotations

import numpy as np
import pytest

from rtnav.reliability import calibration_metrics as cm

sklearn_metrics = pytest.importorskip("sklearn.metrics")


def test_auroc_and_brier_match_sklearn():
    rng = np.random.default_rng(0)
    y = rng.random(500) < 0.3
    p = np.clip(0.3 * y + rng.random(500) * 0.7, 0, 1)
    p[:50] = np.round(p[:50], 1)  # ties count half
    assert cm.auroc(p, y) == pytest.approx(sklearn_metrics.roc_auc_score(y, p), abs=1e-12)
    assert cm.brier(p, y) == pytest.approx(sklearn_metrics.brier_score_loss(y, p), abs=1e-12)
    assert np.isnan(cm.auroc(p, np.ones(500, bool)))


def test_ece_and_diagram_analytic():
    # Bin [0.2, 0.3): probs 0.25 x 4, one positive -> |0.25 - 0.25| = 0;
    # bin [0.9, 1.0]: probs 0.95, 1.0 (1.0 falls in the last bin), both negative -> 0.975.
    p = np.array([0.25, 0.25, 0.25, 0.25, 0.95, 1.0])
    y = np.array([1, 0, 0, 0, 0, 0], bool)
    assert cm.ece(p, y) == pytest.approx(2 / 6 * 0.975)
    d = cm.reliability_diagram(p, y)
    assert [b["count"] for b in d] == [0, 0, 4, 0, 0, 0, 0, 0, 0, 2]
    assert d[2]["frequency"] == 0.25 and d[9]["mean_prob"] == pytest.approx(0.975)
    assert d[0]["frequency"] is None


def test_platt_recovers_a_known_map():
    rng = np.random.default_rng(1)
    p = rng.uniform(0.02, 0.98, 20000)
    a, b = 0.6, -0.8
    y = rng.random(p.size) < cm.platt_apply(p, a, b)
    fa, fb = cm.platt_fit(p, y)
    assert fa == pytest.approx(a, abs=0.05) and fb == pytest.approx(b, abs=0.05)
    # Separable labels still give a finite, monotone map (smoothed targets).
    sa, sb = cm.platt_fit(np.array([0.1, 0.2, 0.8, 0.9]), np.array([0, 0, 1, 1], bool))
    assert np.isfinite(sa) and np.isfinite(sb) and sa > 0


def test_cross_fitting_scores_each_half_with_the_other_halfs_map():
    rng = np.random.default_rng(2)
    p = rng.random(400)
    y = rng.random(400) < p**2
    fold = np.arange(400) >= 200
    cal, maps = cm.cross_fitted_platt(p, y, fold)
    np.testing.assert_allclose(
        cal[fold], cm.platt_apply(p[fold], *cm.platt_fit(p[~fold], y[~fold]))
    )
    np.testing.assert_allclose(cal[~fold], cm.platt_apply(p[~fold], *maps[1]))
    # Relabelling the second half does not move its own calibrated values.
    y2 = y.copy()
    y2[fold] = ~y2[fold]
    np.testing.assert_array_equal(cm.cross_fitted_platt(p, y2, fold)[0][fold], cal[fold])


def test_bad_inputs():
    with pytest.raises(ValueError):
        cm.brier([0.5, 1.5], [0, 1])
    with pytest.raises(ValueError):
        cm.ece([0.5], [2])
    with pytest.raises(ValueError):
        cm.brier([0.5, 0.5], [1])
