"""The paper's threshold rule: per head, the largest coverage whose bootstrap upper bound of
the trusted bad rate stays below a limit.

Per head k, a row is trusted at threshold t when its reliability r_k >= t. On a grid of t:
coverage(t) = fraction trusted; bad rate(t) = fraction of trusted rows that are bad; its upper
bound = the `upper_quantile` quantile over bootstrap resamples. The chosen threshold is the
grid value of largest coverage (ties: the highest such t, the more conservative) with upper
bound < limit; None when no threshold qualifies (the head is never trusted). Limits follow
docs/method.md: bearing 0.10, distance 0.05, pose 0.05 (the paper's P(bad) thresholds 0.32 / 0.26 /
0.30 are reliability 0.68 / 0.74 / 0.70).

The bootstrap resamples clusters (episodes by default: rows of one episode are correlated,
so resampling rows would understate the uncertainty; `cluster="row"` resamples rows). It is
one vectorised pass: rows are binned on the grid, per-cluster trusted / trusted-bad counts
are cumulated from the top bin down ([E, T]), and every resample is a matrix product of its
cluster multiplicities [B, E] with those counts.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from rtnav.reliability.guard import PAPER_THRESHOLDS
from rtnav.train_reliability.labels import HEADS

PAPER_MAX_BAD_RATE = (0.05, 0.10, 0.05)
"""(pose, bearing, distance) bounds on the trusted bad rate (docs/method.md)."""


@dataclass(frozen=True)
class RuleConfig:
    max_bad_rate: tuple[float, float, float] = PAPER_MAX_BAD_RATE
    grid_step: float = 0.01  # thresholds 0, 0.01, ..., 1 on reliability
    n_bootstrap: int = 1000
    upper_quantile: float = 0.95  # one-sided 95% upper bound
    cluster: str = "episode"  # "episode" or "row"
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "max_bad_rate", tuple(float(v) for v in self.max_bad_rate))
        if len(self.max_bad_rate) != 3:
            raise ValueError("max_bad_rate needs 3 values (pose, bearing, distance)")
        if self.cluster not in ("episode", "row"):
            raise ValueError(f"cluster must be 'episode' or 'row', got {self.cluster!r}")
        if not 0 < self.grid_step <= 1 or self.n_bootstrap < 1:
            raise ValueError("grid_step must be in (0, 1] and n_bootstrap >= 1")
        if not 0 < self.upper_quantile < 1:
            raise ValueError("upper_quantile must be in (0, 1)")

    def grid(self) -> np.ndarray:
        return np.round(np.arange(0.0, 1.0 + self.grid_step / 2, self.grid_step), 10)

    def to_dict(self) -> dict:
        return asdict(self)


def multiplicity_chunks(n_clusters: int, n_bootstrap: int, seed: int):
    """Yields [b, E] float32: how often each cluster is drawn in each bootstrap resample (E
    draws with replacement per resample), in chunks that keep b x E near 8 M entries."""
    rng = np.random.default_rng(seed)
    chunk = max(1, min(256, (1 << 23) // max(n_clusters, 1)))
    for start in range(0, n_bootstrap, chunk):
        b = min(chunk, n_bootstrap - start)
        draws = rng.integers(0, n_clusters, size=(b, n_clusters))
        flat = (draws + (np.arange(b) * n_clusters)[:, None]).ravel()
        counts = np.bincount(flat, minlength=b * n_clusters).reshape(b, n_clusters)
        yield counts.astype(np.float32)


def trusted_counts(
    r: np.ndarray, bad: np.ndarray, cluster: np.ndarray, grid: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per cluster and grid threshold: rows trusted (r >= t) and trusted bad rows, [E, T] each.
    grid: [T] increasing. cluster: [N] integer ids 0..E-1."""
    t = len(grid)
    level = np.searchsorted(grid, r, side="right") - 1  # highest grid index with grid <= r
    n_clusters = int(cluster.max()) + 1
    flat = cluster * (t + 1) + (level + 1)  # level -1 (below every threshold) -> column 0
    size = n_clusters * (t + 1)
    n = np.bincount(flat, minlength=size).reshape(n_clusters, t + 1)[:, 1:]
    nb = np.bincount(flat, weights=bad.astype(np.float64), minlength=size)
    nb = nb.reshape(n_clusters, t + 1)[:, 1:]
    # trusted at grid index j <=> level >= j: cumulate from the top.
    return (np.cumsum(n[:, ::-1], axis=1)[:, ::-1], np.cumsum(nb[:, ::-1], axis=1)[:, ::-1])


def bad_rate_curve(
    r: np.ndarray,
    bad: np.ndarray,
    cluster: np.ndarray,
    grid: np.ndarray,
    n_bootstrap: int,
    upper_quantile: float,
    seed: int,
) -> dict[str, np.ndarray]:
    """coverage, bad_rate and its bootstrap upper bound at each grid threshold: [T] each
    (bad rate NaN where nothing is trusted). cluster: [N] ids 0..E-1; resamples are
    `multiplicity_chunks(E, n_bootstrap, seed)`."""
    n_tr, n_bad = trusted_counts(r, bad, cluster, grid)
    tot, tot_bad = n_tr.sum(axis=0), n_bad.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(tot > 0, tot_bad / np.maximum(tot, 1), np.nan)
        boot = []
        for m in multiplicity_chunks(n_tr.shape[0], n_bootstrap, seed):
            bn, bb = m @ n_tr, m @ n_bad
            boot.append(np.where(bn > 0, bb / np.maximum(bn, 1), np.nan))
    boot = np.concatenate(boot)
    has = ~np.isnan(boot)
    # A resample trusting nothing has no bad rate; it is left out of the quantile.
    upper = np.full(len(grid), np.nan)
    ok = has.any(axis=0)
    if ok.any():
        upper[ok] = np.nanquantile(boot[:, ok], upper_quantile, axis=0)
    return {"threshold": grid, "coverage": tot / len(r), "bad_rate": rate, "upper": upper}


def choose(curve: dict[str, np.ndarray], max_bad_rate: float) -> float | None:
    """Threshold of largest coverage with upper < max_bad_rate (ties: the highest t)."""
    feasible = (curve["upper"] < max_bad_rate) & (curve["coverage"] > 0)
    if not feasible.any():
        return None
    cov = np.where(feasible, curve["coverage"], -1.0)
    best = np.flatnonzero(cov == cov.max())
    return float(curve["threshold"][best[-1]])


def _clusters(episode_id: np.ndarray, cfg: RuleConfig) -> np.ndarray:
    if cfg.cluster == "row":
        return np.arange(len(episode_id))
    return np.unique(np.asarray(episode_id), return_inverse=True)[1]


def paper_rule(
    reliability: np.ndarray, bad: np.ndarray, episode_id: np.ndarray, config: RuleConfig
) -> dict:
    """Per head: the rule's threshold and, beside it, the paper's fixed one, each with its
    coverage, trusted bad rate and upper bound. reliability [N, 3], bad [N, 3] bool."""
    r = np.asarray(reliability, np.float64)
    bad = np.asarray(bad, bool)
    if r.ndim != 2 or r.shape[1] != 3 or bad.shape != r.shape:
        raise ValueError(f"reliability and bad must be [N, 3], got {r.shape}, {bad.shape}")
    cluster = _clusters(episode_id, config)
    boot = (config.n_bootstrap, config.upper_quantile, config.seed)
    grid = config.grid()
    out = {"config": config.to_dict(), "heads": {}}
    for k, head in enumerate(HEADS):
        curve = bad_rate_curve(r[:, k], bad[:, k], cluster, grid, *boot)
        chosen = choose(curve, config.max_bad_rate[k])
        entry = {"max_bad_rate": config.max_bad_rate[k], "rule": _at(curve, chosen)}
        paper = bad_rate_curve(r[:, k], bad[:, k], cluster, np.array([PAPER_THRESHOLDS[k]]), *boot)
        entry["paper"] = _at(paper, PAPER_THRESHOLDS[k])
        entry["curve"] = {key: _floats(v) for key, v in curve.items()}
        out["heads"][head] = entry
    out["rule_thresholds"] = [out["heads"][h]["rule"]["threshold"] for h in HEADS]
    return out


def without_curves(rule: dict) -> dict:
    """paper_rule's result without the per-threshold curves (for compact reports)."""
    heads = {h: {k: v for k, v in e.items() if k != "curve"} for h, e in rule["heads"].items()}
    return {**rule, "heads": heads}


def _floats(v: np.ndarray) -> list:
    return [None if np.isnan(x) else float(x) for x in np.asarray(v, np.float64)]


def _at(curve: dict, threshold: float | None) -> dict:
    if threshold is None:
        return {"threshold": None, "coverage": 0.0, "bad_rate": None, "upper": None}
    j = int(np.argmin(np.abs(curve["threshold"] - threshold)))
    val = {k: curve[k][j] for k in ("coverage", "bad_rate", "upper")}
    return {"threshold": float(threshold)} | {
        k: (None if np.isnan(v) else float(v)) for k, v in val.items()
    }


__all__ = [
    "PAPER_MAX_BAD_RATE",
    "RuleConfig",
    "bad_rate_curve",
    "choose",
    "paper_rule",
    "multiplicity_chunks",
    "trusted_counts",
    "without_curves",
]
