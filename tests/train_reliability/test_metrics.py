"""AUROC, AP, Brier and ECE against scikit-learn on random data (with tied scores)."""

from __future__ import annotations

import numpy as np
import pytest

from rtnav.train_reliability import probability_metrics

sk = pytest.importorskip("sklearn.metrics")
calibration = pytest.importorskip("sklearn.calibration")


def _data(n: int, seed: int, ties: bool):
    rng = np.random.default_rng(seed)
    y = rng.random(n) < 0.3
    p = np.clip(0.3 + 0.25 * (y - 0.3) + rng.normal(0, 0.2, n), 0, 1)
    return (np.round(p, 1) if ties else p), y


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("ties", [False, True])
def test_ranking_metrics_match_sklearn(seed, ties):
    p, y = _data(1500, seed, ties)
    assert probability_metrics.auroc(p, y) == pytest.approx(sk.roc_auc_score(y, p), abs=1e-12)
    assert probability_metrics.average_precision(p, y) == pytest.approx(
        sk.average_precision_score(y, p), abs=1e-12
    )
    assert probability_metrics.brier(p, y) == pytest.approx(sk.brier_score_loss(y, p), abs=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ece_matches_sklearn_quantile_bins(seed):
    p, y = _data(2000, seed, ties=False)
    prob_true, prob_pred = calibration.calibration_curve(y, p, n_bins=10, strategy="quantile")
    edges = np.percentile(p, np.linspace(0, 100, 11))
    counts = np.bincount(np.searchsorted(edges[1:-1], p), minlength=10)
    counts = counts[counts > 0]
    ref = float(np.sum(counts * np.abs(prob_true - prob_pred)) / len(p))
    assert probability_metrics.ece(p, y) == pytest.approx(ref, abs=1e-12)
    assert counts.tolist() == [200] * 10  # equal mass


def test_perfectly_calibrated_and_degenerate_cases():
    rng = np.random.default_rng(4)
    p = rng.random(200000)
    y = rng.random(200000) < p
    assert probability_metrics.ece(p, y) < 0.01
    assert np.isnan(probability_metrics.auroc(p, np.zeros_like(y)))
    assert probability_metrics.auroc(np.array([0.1, 0.9]), np.array([False, True])) == 1.0
    with pytest.raises(ValueError, match="finite"):
        probability_metrics.brier(np.array([np.nan]), np.array([True]))
