"""The HistGradientBoosting + Platt anchor: learns, takes NaN and inf, calibrated output;
a clear message when scikit-learn is missing."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from rtnav.train_reliability.anchor import MissingDependency, anchor_p_bad, require_sklearn
from rtnav.train_reliability.probability_metrics import auroc
from rtnav.train_reliability.split import episode_weights, group_folds
from rtnav.train_reliability.synthetic import synthetic_rows


def test_anchor_learns_with_nan_and_inf():
    pytest.importorskip("sklearn")
    from rtnav.train_reliability.anchor import fit_anchor

    rows = synthetic_rows(1500, 8, seed=4)
    x = rows.features.copy()
    x[::50, 7] = np.inf  # the heavy-tailed column overflows
    x[1::50, 7] = -np.inf
    tr, te = np.arange(1500) < 1000, np.arange(1500) >= 1000
    folds = group_folds(rows.scene_keys()[tr], 2, 0)
    fitted = fit_anchor(
        x[tr], rows.bad[tr], episode_weights(rows.episode_id[tr]), folds, n_threads=1
    )
    p = anchor_p_bad(fitted, x[te], n_threads=1)
    assert p.shape == (500, 3) and ((p >= 0) & (p <= 1)).all()
    assert all(auroc(p[:, k], rows.bad[te, k]) > 0.75 for k in range(3))
    assert fitted.oof_scores.shape == (1000, 3) and (fitted.slope > 0).all()


def test_missing_sklearn_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "sklearn", None)
    with pytest.raises(MissingDependency, match="pip install 'rtnav\\[bench\\]'"):
        require_sklearn()
