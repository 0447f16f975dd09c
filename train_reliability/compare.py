"""Is one model's ranking better than another's on the same rows? A paired bootstrap over
episodes of the AUROC difference.

Rows of one episode are correlated (consecutive decisions of one walk), so the resampling unit
is the episode: each replicate draws episodes with replacement, keeps every row of each drawn
episode, and scores both models on exactly those rows. The interval is the percentile interval
of the replicates' differences; replicates holding only one class are skipped.
"""

from __future__ import annotations

import numpy as np

from rtnav.train_reliability.probability_metrics import auroc


def paired_auroc_bootstrap(
    p_a: np.ndarray,
    p_b: np.ndarray,
    y: np.ndarray,
    episode: np.ndarray,
    n_boot: int = 1000,
    seed: int = 0,
    level: float = 0.95,
) -> dict:
    """AUROC(p_a) - AUROC(p_b) on rows [N] (scores ranking the positive class y high) and its
    paired episode-bootstrap interval: {"diff", "lo", "hi", "episodes", "replicates"}."""
    p_a, p_b = np.asarray(p_a, np.float64), np.asarray(p_b, np.float64)
    y, episode = np.asarray(y, bool), np.asarray(episode)
    if not (p_a.shape == p_b.shape == y.shape == episode.shape) or p_a.ndim != 1:
        raise ValueError(
            f"scores, labels and episodes must be the same [N], got {p_a.shape}, {p_b.shape}, "
            f"{y.shape}, {episode.shape}"
        )
    if n_boot < 1 or not 0 < level < 1:
        raise ValueError(f"need n_boot >= 1 and level in (0, 1), got {n_boot}, {level}")
    diff = auroc(p_a, y) - auroc(p_b, y)
    groups, inverse = np.unique(episode, return_inverse=True)
    order = np.argsort(inverse, kind="stable")
    bounds = np.searchsorted(inverse[order], np.arange(len(groups) + 1))
    members = [order[bounds[g] : bounds[g + 1]] for g in range(len(groups))]
    rng = np.random.default_rng(seed)
    reps = []
    for _ in range(n_boot):
        idx = np.concatenate([members[g] for g in rng.integers(0, len(groups), len(groups))])
        yy = y[idx]
        if yy.all() or not yy.any():
            continue
        reps.append(auroc(p_a[idx], yy) - auroc(p_b[idx], yy))
    tail = 100 * (1 - level) / 2
    lo, hi = np.percentile(reps, [tail, 100 - tail]) if reps else (np.nan, np.nan)
    return {
        "diff": float(diff), "lo": float(lo), "hi": float(hi),
        "episodes": int(len(groups)), "replicates": len(reps),
    }  # fmt: skip


__all__ = ["paired_auroc_bootstrap"]
