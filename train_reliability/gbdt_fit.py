"""Fit gradient-boosted trees (rtnav.reliability.boosted_trees.TreeEnsemble) in JAX: histogram
boosting.

Per head, logistic loss, Newton leaves (value = -lr G / (H + l2)), episode sample weights:
  1. bins: per feature up to `bins - 1` value bins from the training rows (midpoints between
     distinct values when there are few, else quantiles), one more bin for NaN;
  2. each tree grows level by level to a fixed depth: per level one histogram of (gradient,
     hessian, count) per node, feature and bin (a scatter-add per feature), then the best split
     per node over features, bin edges and the side missing values take; a split must leave
     `min_samples_leaf` rows and some hessian on each side and gain > 0, else the node passes
     everything left;
  3. stochastic boosting: each tree sees `subsample` of the rows (at most
     `max_rows_per_tree`: a contiguous window at a random offset of the rows shuffled once,
     which costs nothing per tree) and a random `colsample` of the features (fixed counts, so
     every tree has the same shapes; rows are padded with zero-weight rows to a multiple of
     1/8 of their power of two, so folds of similar size share one compiled function);
  4. early stopping on a validation split grouped by scene (the number of trees with the
     lowest weighted validation loss is kept; later trees are dropped).
All trees of a head are one `lax.scan`; the three heads reuse one compiled function.
Deterministic given the seed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from functools import lru_cache, partial

import jax
import jax.numpy as jnp
import numpy as np

from rtnav.reliability.boosted_trees import TreeEnsemble, tree_values
from rtnav.train_reliability.split import group_holdout

MIN_PAD = 2048


@dataclass(frozen=True)
class TreesConfig:
    """Boosting settings (per head). Near the paper's trees (150 x lr 0.07, 31 leaves, depth
    6, min leaf 30, l2 1). Held-out ranking was insensitive to depth, tree count, bins and
    subsampling near these values; early stopping on a scene split stopped early and ranked
    worse (the trees then see fewer rows), so it is off unless val_fraction > 0."""

    max_trees: int = 200
    learning_rate: float = 0.07
    depth: int = 6  # complete trees: 64 leaves at most (empty ones never reached)
    min_samples_leaf: int = 30
    l2: float = 1.0
    min_hessian: float = 1e-3
    bins: int = 64  # value bins per feature (one more holds NaN)
    subsample: float = 0.8  # rows per tree
    max_rows_per_tree: int = 12288  # bounds the cost per tree on large row sets
    colsample: float = 0.4  # features per tree
    val_fraction: float = 0.0  # rows (whole scenes) for early stopping (0: keep all trees)

    def __post_init__(self) -> None:
        if self.max_trees < 1 or not 1 <= self.depth <= 10 or self.max_rows_per_tree < 1:
            raise ValueError("max_trees and max_rows_per_tree must be >= 1, depth in 1..10")
        if not 2 <= self.bins <= 255:
            raise ValueError(f"bins must be in 2..255, got {self.bins}")
        if not (0 < self.subsample <= 1 and 0 < self.colsample <= 1):
            raise ValueError("subsample and colsample must be in (0, 1]")
        if self.learning_rate <= 0 or self.l2 < 0 or self.min_samples_leaf < 1:
            raise ValueError("learning_rate must be > 0, l2 >= 0, min_samples_leaf >= 1")
        if not 0 <= self.val_fraction < 1:
            raise ValueError(f"val_fraction must be in [0, 1), got {self.val_fraction}")

    def to_dict(self) -> dict:
        return asdict(self)


def bin_edges(x: np.ndarray, bins: int) -> list[np.ndarray]:
    """Per column, increasing float32 edges (at most bins - 1): value bin j holds
    edges[j-1] < x <= edges[j]. Midpoints between distinct values when a column has at most
    `bins` of them, else quantiles (one sort per column)."""
    out = []
    for col in np.asarray(x, np.float32).T:
        v = np.sort(col[np.isfinite(col)])
        distinct = v[np.r_[True, v[1:] != v[:-1]]] if len(v) else v
        if len(distinct) <= 1:
            out.append(np.zeros(0, np.float32))
            continue
        if len(distinct) <= bins:
            e = (distinct[:-1].astype(np.float64) + distinct[1:]) / 2
        else:
            at = np.arange(1, bins) * (len(v) - 1) / bins
            e = (v[np.floor(at).astype(int)].astype(np.float64) + v[np.ceil(at).astype(int)]) / 2
            e = e[e < distinct[-1]]  # a top edge at the maximum would leave an empty bin
        out.append(np.unique(e.astype(np.float32)))
    return out


def padded_size(n: int) -> int:
    """n rounded up to a multiple of 1/8 of its power of two (at least MIN_PAD): waste <=
    12.5%, and row counts within a few percent share a compiled fit."""
    q = max(MIN_PAD, 1 << max(0, n.bit_length() - 4))
    return -(-n // q) * q


def edge_table(edges: list[np.ndarray], bins: int) -> np.ndarray:
    """[F, bins] float32: edge j of each column, +inf past its last edge (split = no split)."""
    table = np.full((len(edges), bins), np.inf, np.float32)
    for f, e in enumerate(edges):
        table[f, : len(e)] = e
    return table


def bin_codes(x: np.ndarray, edges: list[np.ndarray], bins: int) -> np.ndarray:
    """x [N, F] -> uint8 codes [N, F]: value bins 0..bins-1 (number of edges below x), NaN
    -> bins."""
    x = np.asarray(x, np.float32)
    codes = np.empty(x.shape, np.uint8)
    for f, e in enumerate(edges):
        c = np.searchsorted(e, x[:, f], side="left")
        codes[:, f] = np.where(np.isnan(x[:, f]), bins, c)
    return codes


@dataclass
class FittedTrees:
    ensemble: TreeEnsemble
    history: dict


def _best_split(hist, cfg):
    """hist [K, nodes, bins + 1, 3] (g, h, count; last bin NaN) -> per node: gain, feature
    slot, bin, nan_right. Reductions over bins first, then features (no transposed copies
    of the [K, nodes, bins] candidates)."""
    g, h, c = (hist[..., i] for i in range(3))  # [K, nodes, bins + 1]
    cum = [jnp.cumsum(a[..., :-1], axis=-1) for a in (g, h, c)]  # value bins <= j
    nan = [a[..., -1:] for a in (g, h, c)]
    tot = [cu[..., -1:] + na for cu, na in zip(cum, nan, strict=True)]

    def side_gain(left):  # left: (g, h, count) of the left child, each [K, nodes, bins]
        right = [t - lf for t, lf in zip(tot, left, strict=True)]
        ok = (
            (left[2] >= cfg.min_samples_leaf)
            & (right[2] >= cfg.min_samples_leaf)
            & (left[1] >= cfg.min_hessian)
            & (right[1] >= cfg.min_hessian)
        )
        gain = left[0] ** 2 / (left[1] + cfg.l2) + right[0] ** 2 / (right[1] + cfg.l2)
        gain = jnp.where(ok, gain, -jnp.inf)
        return gain.max(axis=-1), gain.argmax(axis=-1)  # [K, nodes]

    gain_l, bin_l = side_gain([cu + na for cu, na in zip(cum, nan, strict=True)])  # NaN left
    gain_r, bin_r = side_gain(cum)  # NaN right
    nan_right = gain_r > gain_l
    gain = jnp.maximum(gain_l, gain_r)
    slot = jnp.argmax(gain, axis=0)  # [nodes]
    pick = lambda a: jnp.take_along_axis(a, slot[None], axis=0)[0]  # noqa: E731
    parent = tot[0][0, :, 0] ** 2 / (tot[1][0, :, 0] + cfg.l2)
    best = pick(gain) - parent
    return best, slot, jnp.where(pick(nan_right), pick(bin_r), pick(bin_l)), pick(nan_right)


def _grow(codes, g, h, live, cols, edges, cfg):
    """One tree on codes [M, K] (the sampled rows and columns), gradients g, h [M], live [M]
    (0 for padding rows): the tree arrays (feature indices in the full column set)."""
    m, bins = codes.shape[0], cfg.bins
    gh = jnp.stack([g, h, live], axis=-1)
    node = jnp.zeros(m, jnp.int32)
    feats, thrs, nan_rights = [], [], []
    for level in range(cfg.depth):
        n_nodes = 1 << level
        hist = jax.lax.map(
            lambda c, node=node, n_nodes=n_nodes: jax.ops.segment_sum(
                gh, node * (bins + 1) + c.astype(jnp.int32), num_segments=n_nodes * (bins + 1)
            ).reshape(n_nodes, bins + 1, 3),
            codes.T,
        )
        gain, slot, b, nan_right = _best_split(hist, cfg)
        split = gain > 0
        b = jnp.where(split, b, bins)  # bins: every value bin goes left
        nan_right = split & nan_right
        feature = cols[slot]
        feats.append(feature)
        thrs.append(jnp.where(split, edges[feature, jnp.minimum(b, bins - 1)], jnp.inf))
        nan_rights.append(nan_right)
        c = jnp.take_along_axis(codes, slot[node][:, None], axis=1)[:, 0].astype(jnp.int32)
        go = jnp.where(c == bins, nan_right[node], c > b[node])
        node = 2 * node + go.astype(jnp.int32)
    sums = jax.ops.segment_sum(gh[:, :2], node, num_segments=1 << cfg.depth)
    leaf = -cfg.learning_rate * sums[:, 0] / (sums[:, 1] + cfg.l2)
    return jnp.concatenate(feats), jnp.concatenate(thrs), jnp.concatenate(nan_rights), leaf


def _logloss(raw, y, w):
    return jnp.sum(w * (jnp.logaddexp(0.0, raw) - y * raw)) / jnp.maximum(jnp.sum(w), 1e-12)


@lru_cache(maxsize=8)
def _compiled(cfg: TreesConfig):
    @partial(jax.jit, static_argnames=("m", "k"))
    def boost(key, codes, x, y, w, xv, yv, wv, edges, base, m, k):
        n, f = codes.shape
        live = (w > 0).astype(jnp.float32)

        def step(carry, key):
            raw, raw_v = carry
            p = jax.nn.sigmoid(raw)
            g, h = w * (p - y), jnp.maximum(w * p * (1 - p), 1e-12) * live
            kr, kc = jax.random.split(key)
            start = jax.random.randint(kr, (), 0, n - m + 1)
            cols = jnp.sort(jax.random.permutation(kc, f)[:k])
            window = lambda a: jax.lax.dynamic_slice_in_dim(a, start, m)  # noqa: E731
            sub = window(codes)[:, cols]
            tree = _grow(sub, window(g), window(h), window(live), cols, edges, cfg)
            raw = raw + tree_values(x, *tree)
            raw_v = raw_v + tree_values(xv, *tree)
            return (raw, raw_v), (tree, _logloss(raw_v, yv, wv), _logloss(raw, y, w))

        init = (jnp.full(n, base), jnp.full(xv.shape[0], base))
        _, (trees, val, fit) = jax.lax.scan(step, init, jax.random.split(key, cfg.max_trees))
        return trees, val, fit

    return boost


def _base(y: np.ndarray, w: np.ndarray) -> float:
    p = float(np.clip(np.sum(w * y) / max(np.sum(w), 1e-12), 1e-6, 1 - 1e-6))
    return math.log(p / (1 - p))


def fit_trees(
    x: np.ndarray,
    bad: np.ndarray,
    weights: np.ndarray,
    groups: np.ndarray,
    config: TreesConfig | None = None,
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
    edges: list[np.ndarray] | None = None,
    pad_to: int = 0,
) -> FittedTrees:
    """x [N, F] float (NaN = missing), bad [N, H] 0/1, weights [N], groups [N] scene keys for
    the grouped early-stopping split; edges: `bin_edges` to use (default: of these rows; a
    caller fitting several folds of one row set can bin once, as the bins use no labels);
    pad_to: pad the rows to at least this count (folds padded alike share one compile)."""
    cfg = config or TreesConfig()
    x = np.asarray(x, np.float32)
    bad = np.asarray(bad, np.float32).reshape(len(x), -1)
    weights = np.asarray(weights, np.float32)
    val = np.zeros(len(x), bool)
    if cfg.val_fraction > 0 and len(np.unique(groups)) > 1:
        val = group_holdout(np.asarray(groups), cfg.val_fraction, seed + 7)
    has_val = bool(val.any())  # else one dead row stands in for the validation split
    fit = np.flatnonzero(~val)
    if edges is None:
        edges = bin_edges(x[fit], cfg.bins)
    elif len(edges) != x.shape[1]:
        raise ValueError(f"edges for {len(edges)} columns, but x has {x.shape[1]}")
    table = jnp.asarray(edge_table(edges, cfg.bins))
    # shuffled once (each tree's rows are a window of this order), padded with dead rows
    order = np.random.default_rng(seed).permutation(fit)
    pad = padded_size(max(len(order), pad_to)) - len(order)
    xf = np.concatenate([x[order], np.full((pad, x.shape[1]), np.nan, np.float32)])
    yf = np.concatenate([bad[order], np.zeros((pad, bad.shape[1]), np.float32)])
    wf = np.concatenate([weights[order], np.zeros(pad, np.float32)])
    codes = jnp.asarray(bin_codes(xf, edges, cfg.bins))
    m = max(1, min(round(cfg.subsample * len(xf)), cfg.max_rows_per_tree, len(xf)))
    k = max(1, round(cfg.colsample * x.shape[1]))
    boost = _compiled(cfg)
    xf, xv = jnp.asarray(xf), jnp.asarray(x[val] if has_val else x[:1])
    keys = jax.random.split(jax.random.PRNGKey(seed), bad.shape[1])
    heads, history = [], {"trees": [], "val_loss": [], "fit_loss": []}
    for j in range(bad.shape[1]):
        if progress is not None:
            progress(f"trees: head {j + 1}/{bad.shape[1]}")
        yv = bad[val, j] if has_val else bad[:1, j]
        wv = weights[val] if has_val else np.zeros(1, np.float32)
        base = _base(yf[:, j], wf)
        (feat, thr, nan_r, leaf), vloss, floss = boost(
            keys[j], codes, xf, jnp.asarray(yf[:, j]), jnp.asarray(wf), xv,
            jnp.asarray(yv), jnp.asarray(wv), table, base, m=m, k=k,
        )  # fmt: skip
        vloss, floss = np.asarray(vloss), np.asarray(floss)
        keep = int(np.argmin(vloss)) + 1 if has_val else cfg.max_trees
        leaf = leaf.at[keep:].set(0.0)  # fixed shape: dropped trees score nothing
        heads.append((feat, thr, nan_r, leaf, base))
        history["trees"].append(keep)
        history["val_loss"].append(float(vloss[keep - 1]) if has_val else None)
        history["fit_loss"].append(float(floss[keep - 1]))
    ens = TreeEnsemble(
        feature=jnp.stack([h[0] for h in heads]).astype(jnp.int32),
        threshold=jnp.stack([h[1] for h in heads]).astype(jnp.float32),
        nan_right=jnp.stack([h[2] for h in heads]),
        leaf=jnp.stack([h[3] for h in heads]).astype(jnp.float32),
        base=jnp.asarray([h[4] for h in heads], jnp.float32),
    )
    return FittedTrees(ensemble=ens, history=history)


__all__ = [
    "FittedTrees",
    "TreesConfig",
    "bin_codes",
    "bin_edges",
    "edge_table",
    "fit_trees",
    "padded_size",
]
