"""The paper's model type as an anchor: scikit-learn HistGradientBoosting + Platt, per head.

Hyper-parameters from docs/method.md (150 trees, learning rate 0.07, 31 leaves, depth 6, min leaf
30, l2 1.0), episode-balancing sample weights, NaN handled natively by the trees. Platt
scaling is fitted on out-of-fold raw scores over the same grouped folds the model uses, and the
final trees are fitted on all training rows. scikit-learn is an optional dependency (extras
`bench` and `test`), imported only here, lazily.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from rtnav.train_reliability.labels import HEADS
from rtnav.train_reliability.platt import apply_platt, fit_platt


class MissingDependency(ImportError):
    """An optional package is not installed."""


def require_sklearn():
    """The sklearn.ensemble module, or MissingDependency saying how to install it."""
    try:
        from sklearn import ensemble
    except ImportError:
        raise MissingDependency(
            "scikit-learn is not installed; the HistGradientBoosting anchor needs it: "
            "pip install 'rtnav[bench]' (or skip the anchor with --no-anchor)"
        ) from None
    return ensemble


@dataclass(frozen=True)
class AnchorConfig:
    max_iter: int = 150
    learning_rate: float = 0.07
    max_leaf_nodes: int = 31
    max_depth: int = 6
    min_samples_leaf: int = 30
    l2_regularization: float = 1.0

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class Anchor:
    models: list  # one fitted HistGradientBoostingClassifier per head
    slope: np.ndarray  # [3] Platt on out-of-fold raw scores
    intercept: np.ndarray
    oof_scores: np.ndarray  # [N_train, 3]


def _threads(n_threads: int | None):
    """Limit OpenMP threads (scikit-learn's trees spin-wait badly on a busy host)."""
    if n_threads is None:
        return contextlib.nullcontext()
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=n_threads)


def _finite(x: np.ndarray) -> np.ndarray:
    """NaN kept (the trees route missing values), +-inf -> the largest finite float32 (the
    trees refuse infinities; as a bin edge the largest value is equivalent)."""
    x = np.asarray(x, np.float32)
    if np.isinf(x).any():
        big = np.finfo(np.float32).max
        x = np.where(np.isposinf(x), big, np.where(np.isneginf(x), -big, x))
    return x


def _make(config: AnchorConfig, seed: int):
    ensemble = require_sklearn()
    return ensemble.HistGradientBoostingClassifier(
        early_stopping=False, random_state=seed, **config.to_dict()
    )


def fit_anchor(
    x: np.ndarray,
    bad: np.ndarray,
    weights: np.ndarray,
    folds: np.ndarray,
    config: AnchorConfig | None = None,
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
    n_threads: int | None = None,
) -> Anchor:
    """x [N, F] (NaN = missing), bad [N, 3], weights [N], folds [N] grouped fold ids;
    n_threads: OpenMP threads of the trees (None: scikit-learn's default)."""
    config = config or AnchorConfig()
    require_sklearn()
    with _threads(n_threads):
        return _fit(_finite(x), bad, weights, folds, config, seed, progress)


def _fit(x, bad, weights, folds, config, seed, progress) -> Anchor:
    oof = np.zeros((len(x), 3), np.float64)
    models = []
    for k, head in enumerate(HEADS):
        y = bad[:, k].astype(int)
        for f in np.unique(folds):
            fit_on = folds != f
            if progress is not None:
                progress(f"anchor {head}: fold {int(f) + 1}")
            m = _make(config, seed).fit(x[fit_on], y[fit_on], sample_weight=weights[fit_on])
            oof[~fit_on, k] = m.decision_function(x[~fit_on])
        models.append(_make(config, seed).fit(x, y, sample_weight=weights))
    slope, intercept = fit_platt(oof, bad)
    return Anchor(models=models, slope=slope, intercept=intercept, oof_scores=oof)


def anchor_p_bad(anchor: Anchor, x: np.ndarray, n_threads: int | None = None) -> np.ndarray:
    """Calibrated P(bad) [N, 3]."""
    with _threads(n_threads):
        raw = np.stack([m.decision_function(_finite(x)) for m in anchor.models], axis=-1)
    return apply_platt(raw, anchor.slope, anchor.intercept)


__all__ = [
    "Anchor",
    "AnchorConfig",
    "MissingDependency",
    "anchor_p_bad",
    "fit_anchor",
    "require_sklearn",
]
