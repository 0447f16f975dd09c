"""Classification and calibration metrics of a probability of bad (NumPy, offline).

p: [N] predicted P(bad) in [0, 1]; y: [N] bool (bad). AUROC is the Mann-Whitney statistic with
tied scores counted half; AP is the step-wise area under precision-recall (as scikit-learn's
`average_precision_score`); Brier is the mean squared error of p; ECE uses 10 equal-mass bins
(rows sorted by p and cut into equal-count runs) and weighs each bin's |mean y - mean p| by
its share of the rows.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import rankdata


def _check(p: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(p, np.float64)
    y = np.asarray(y, bool)
    if p.ndim != 1 or p.shape != y.shape:
        raise ValueError(f"scores and labels must be the same [N], got {p.shape}, {y.shape}")
    if len(p) == 0 or not np.isfinite(p).all():
        raise ValueError("metrics need a non-empty array of finite scores")
    return p, y


def auroc(p: np.ndarray, y: np.ndarray) -> float:
    """Area under the ROC curve (NaN if only one class is present)."""
    p, y = _check(p, y)
    n_pos, n_neg = int(y.sum()), int((~y).sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    ranks = rankdata(p)  # average ranks for ties
    return float((ranks[y].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def average_precision(p: np.ndarray, y: np.ndarray) -> float:
    """sum over distinct thresholds of (recall step) x precision (NaN without positives)."""
    p, y = _check(p, y)
    n_pos = int(y.sum())
    if n_pos == 0:
        return float("nan")
    order = np.argsort(-p, kind="stable")
    ps, ys = p[order], y[order]
    last = np.r_[np.flatnonzero(np.diff(ps)), len(ps) - 1]  # end of each tied run
    tp = np.cumsum(ys)[last]
    precision = tp / (last + 1)
    recall_step = np.diff(np.r_[0, tp]) / n_pos
    return float(np.sum(recall_step * precision))


def brier(p: np.ndarray, y: np.ndarray) -> float:
    p, y = _check(p, y)
    return float(np.mean((p - y) ** 2))


def equal_mass_bins(p: np.ndarray, n_bins: int = 10) -> list[np.ndarray]:
    """Row indices of each of n_bins equal-count runs of rows sorted by p."""
    return np.array_split(np.argsort(np.asarray(p), kind="stable"), n_bins)


def ece(p: np.ndarray, y: np.ndarray, n_bins: int = 10) -> float:
    """Expected calibration error over n_bins equal-mass bins."""
    p, y = _check(p, y)
    total = 0.0
    for idx in equal_mass_bins(p, n_bins):
        if len(idx):
            total += len(idx) * abs(y[idx].mean() - p[idx].mean())
    return float(total / len(p))


def head_metrics(p: np.ndarray, y: np.ndarray, n_bins: int = 10) -> dict:
    """{auroc, ap, brier, ece, n, bad_rate} of one head."""
    p, y = _check(p, y)
    return {
        "auroc": auroc(p, y),
        "ap": average_precision(p, y),
        "brier": brier(p, y),
        "ece": ece(p, y, n_bins),
        "n": int(len(p)),
        "bad_rate": float(y.mean()),
    }


__all__ = ["auroc", "average_precision", "brier", "ece", "equal_mass_bins", "head_metrics"]
