"""Scores of probabilities against binary outcomes (NumPy): AUROC, Brier, ECE, the
reliability diagram, and Platt re-calibration.

prob: [N] predicted probabilities of the positive outcome in [0, 1]; label: [N] bool.
- AUROC: the Mann-Whitney probability that a positive scores above a negative (ties count
  half); NaN with a single class.
- Brier: mean (prob - label)^2.
- ECE: sum over `bins` equal-width bins of |mean label - mean prob| x bin share
  (probability 1 falls in the last bin).
- Platt: sigmoid(a logit(p) + b) fitted by maximum likelihood with Platt's smoothed targets
  (positives (N+ + 1) / (N+ + 2), negatives 1 / (N- + 2)), so separable data gives a finite
  fit; p is clipped to [1e-6, 1 - 1e-6] before the logit.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize
from scipy.stats import rankdata

EPS = 1e-6


def _check(prob, label) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(prob, np.float64)
    y = np.asarray(label)
    if p.ndim != 1 or y.shape != p.shape:
        raise ValueError(f"prob and label must be [N] alike, got {p.shape}, {y.shape}")
    if y.dtype != bool and not np.isin(y, [0, 1]).all():
        raise ValueError("label must be boolean (0/1)")
    if p.size and (not np.all(np.isfinite(p)) or p.min() < 0 or p.max() > 1):
        raise ValueError("prob must be finite and in [0, 1]")
    return p, y.astype(bool)


def auroc(score, label) -> float:
    """Area under the ROC curve of score [N] (any real scale) for label [N]."""
    s = np.asarray(score, np.float64)
    y = np.asarray(label).astype(bool)
    if s.shape != y.shape or s.ndim != 1:
        raise ValueError(f"score and label must be [N] alike, got {s.shape}, {y.shape}")
    pos, neg = int(y.sum()), int((~y).sum())
    if pos == 0 or neg == 0:
        return float("nan")
    ranks = rankdata(s)
    return float((ranks[y].sum() - pos * (pos + 1) / 2) / (pos * neg))


def brier(prob, label) -> float:
    p, y = _check(prob, label)
    return float(np.mean((p - y) ** 2)) if p.size else float("nan")


def reliability_diagram(prob, label, bins: int = 10) -> list[dict]:
    """Per equal-width bin: lo, hi, count, mean_prob, frequency (fraction positive; None when
    the bin is empty)."""
    p, y = _check(prob, label)
    if bins < 1:
        raise ValueError(f"bins must be >= 1, got {bins}")
    which = np.minimum((p * bins).astype(np.int64), bins - 1)
    out = []
    for k in range(bins):
        m = which == k
        n = int(m.sum())
        out.append(
            dict(
                lo=k / bins,
                hi=(k + 1) / bins,
                count=n,
                mean_prob=float(p[m].mean()) if n else None,
                frequency=float(y[m].mean()) if n else None,
            )  # fmt: skip
        )
    return out


def ece(prob, label, bins: int = 10) -> float:
    p, _ = _check(prob, label)
    if not p.size:
        return float("nan")
    total = 0.0
    for b in reliability_diagram(prob, label, bins):
        if b["count"]:
            total += b["count"] / p.size * abs(b["frequency"] - b["mean_prob"])
    return float(total)


def _logit(p: np.ndarray) -> np.ndarray:
    p = np.clip(p, EPS, 1 - EPS)
    return np.log(p) - np.log1p(-p)


def platt_fit(prob, label) -> tuple[float, float]:
    """(a, b) of sigmoid(a logit(p) + b) (see the module docstring). Needs N >= 1."""
    p, y = _check(prob, label)
    if not p.size:
        raise ValueError("platt_fit needs at least one row")
    pos, neg = int(y.sum()), int((~y).sum())
    t = np.where(y, (pos + 1) / (pos + 2), 1 / (neg + 2))
    x = _logit(p)

    def nll(ab):
        z = ab[0] * x + ab[1]
        # log(1 + e^z) - t z, stably; gradient (sigmoid(z) - t) [x, 1]
        f = np.logaddexp(0.0, z) - t * z
        g = 1.0 / (1.0 + np.exp(-z)) - t
        return float(np.sum(f)), np.array([np.sum(g * x), np.sum(g)])

    res = minimize(nll, np.array([1.0, 0.0]), jac=True, method="L-BFGS-B")
    return float(res.x[0]), float(res.x[1])


def platt_apply(prob, a: float, b: float) -> np.ndarray:
    """sigmoid(a logit(p) + b) of prob [N]."""
    p = np.asarray(prob, np.float64)
    return 1.0 / (1.0 + np.exp(-(a * _logit(p) + b)))


def cross_fitted_platt(prob, label, fold) -> tuple[np.ndarray, list[tuple[float, float]]]:
    """Out-of-fold Platt: rows of fold [N] bool == f are mapped by the fit on the other fold.

    Returns (calibrated [N], [(a, b) fitted on fold False rows, (a, b) on fold True rows]); a
    fold without rows to fit leaves the other fold's probabilities unchanged ((1, 0)).
    """
    p, y = _check(prob, label)
    f = np.asarray(fold, bool)
    if f.shape != p.shape:
        raise ValueError(f"fold must be [N] like prob, got {f.shape}")
    out = p.copy()
    maps = []
    for src in (False, True):
        fit = f == src
        ab = platt_fit(p[fit], y[fit]) if fit.any() else (1.0, 0.0)
        maps.append(ab)
        out[~fit] = platt_apply(p[~fit], *ab)
    return out, maps


def scores(prob, label, bins: int = 10) -> dict:
    """n, positives, auroc, brier, ece and the reliability diagram of prob against label."""
    p, y = _check(prob, label)
    return dict(
        n=int(p.size), positives=int(y.sum()), auroc=auroc(p, y), brier=brier(p, y),
        ece=ece(p, y, bins), diagram=reliability_diagram(p, y, bins),
    )  # fmt: skip
