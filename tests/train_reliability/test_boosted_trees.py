"""Boosted trees: scoring against a NumPy traversal, binning, the fitted split against an
exhaustive NumPy search, Newton leaves, training/inference agreement, checkpoints."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from rtnav.reliability.boosted_trees import TreeEnsemble, raw_scores
from rtnav.reliability.checkpoint import CheckpointError, load_reliability
from rtnav.train_reliability.gbdt_fit import (
    TreesConfig,
    bin_codes,
    bin_edges,
    fit_trees,
)
from rtnav.train_reliability.write_checkpoint import save_checkpoint


def _numpy_tree(x, feature, threshold, nan_right, leaf):
    """Row-by-row heap traversal (the reference)."""
    out = np.zeros(len(x))
    depth = int(np.log2(len(leaf)))
    for n, row in enumerate(x):
        i = 0
        for _ in range(depth):
            v = row[feature[i]]
            right = nan_right[i] if np.isnan(v) else v > threshold[i]
            i = 2 * i + 1 + int(right)
        out[n] = leaf[i - (len(leaf) - 1)]
    return out


def _random_ensemble(rng, heads=3, trees=4, depth=3, features=5):
    internal = (1 << depth) - 1
    thr = rng.normal(size=(heads, trees, internal)).astype(np.float32)
    thr[rng.random(thr.shape) < 0.2] = np.inf  # some nodes did not split
    return TreeEnsemble(
        feature=jnp.asarray(rng.integers(0, features, (heads, trees, internal)), jnp.int32),
        threshold=jnp.asarray(thr),
        nan_right=jnp.asarray(rng.random((heads, trees, internal)) < 0.5),
        leaf=jnp.asarray(rng.normal(size=(heads, trees, 1 << depth)), jnp.float32),
        base=jnp.asarray(rng.normal(size=heads), jnp.float32),
    )


def test_raw_scores_match_a_numpy_traversal():
    rng = np.random.default_rng(0)
    ens = _random_ensemble(rng)
    x = rng.normal(size=(64, 5)).astype(np.float32)
    x[rng.random(x.shape) < 0.15] = np.nan
    x[0, :] = np.inf
    got = np.asarray(raw_scores(ens, x))
    e = {k: np.asarray(getattr(ens, k)) for k in ("feature", "threshold", "nan_right", "leaf")}
    want = np.stack(
        [
            e_base + sum(
                _numpy_tree(x, e["feature"][h, t], e["threshold"][h, t], e["nan_right"][h, t],
                            e["leaf"][h, t])
                for t in range(ens.trees)
            )
            for h, e_base in enumerate(np.asarray(ens.base))
        ],
        axis=-1,
    )  # fmt: skip
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)


def test_bin_codes_agree_with_edges():
    rng = np.random.default_rng(1)
    x = np.stack([rng.normal(size=500), rng.integers(0, 3, 500).astype(float)], axis=1)
    x = x.astype(np.float32)  # the models compare in float32
    x[rng.random(x.shape) < 0.1] = np.nan
    edges = bin_edges(x, 16)
    assert len(edges[0]) <= 15 and np.all(np.diff(edges[0]) > 0)
    np.testing.assert_allclose(edges[1], [0.5, 1.5])  # few distinct values: midpoints
    codes = bin_codes(x, edges, 16)
    for f, e in enumerate(edges):
        finite = ~np.isnan(x[:, f])
        assert np.all(codes[~finite, f] == 16)
        for j in range(len(e)):  # code <= j exactly when x <= edge j
            np.testing.assert_array_equal(codes[finite, f] <= j, x[finite, f] <= e[j])


def _exhaustive_stump(x, g, h, l2, min_leaf):
    """Best (gain, feature, threshold, nan_right) over every distinct-value cut of every
    feature and both sides for missing values."""
    best = (0.0, None, None, None)
    score = lambda gs, hs: gs**2 / (hs + l2)  # noqa: E731
    gt, ht = g.sum(), h.sum()
    for f in range(x.shape[1]):
        nan = np.isnan(x[:, f])
        for t in np.unique(x[~nan, f]):
            for nan_right in (False, True):
                left = (~nan & (x[:, f] <= t)) | (nan & (not nan_right))
                n_l, n_r = left.sum(), (~left).sum()
                if n_l < min_leaf or n_r < min_leaf:
                    continue
                gain = score(g[left].sum(), h[left].sum()) + score(
                    g[~left].sum(), h[~left].sum()
                ) - score(gt, ht)  # fmt: skip
                if gain > best[0] + 1e-9:
                    best = (gain, f, t, nan_right)
    return best


def test_stump_is_the_exhaustive_best_split_with_newton_leaves():
    """One depth-1 tree, bins covering every distinct value: the split is the exhaustive
    search's and the leaves are -lr G / (H + l2) of the first Newton step."""
    rng = np.random.default_rng(2)
    n = 300
    x = np.round(rng.normal(size=(n, 3)), 1).astype(np.float32)  # few distinct values
    x[rng.random(x.shape) < 0.1] = np.nan
    y = ((np.nan_to_num(x[:, 1], nan=2.0) > 0.3) ^ (rng.random(n) < 0.1)).astype(np.float32)
    w = rng.uniform(0.5, 1.5, n).astype(np.float32)
    cfg = TreesConfig(
        max_trees=1, depth=1, learning_rate=0.5, l2=1.0, min_samples_leaf=10, bins=128,
        subsample=1.0, colsample=1.0, val_fraction=0.0,
    )  # fmt: skip
    fit = fit_trees(x, y[:, None], w, np.zeros(n), cfg, seed=0)
    ens = fit.ensemble
    p0 = np.sum(w * y) / np.sum(w)
    g, h = w * (p0 - y), w * p0 * (1 - p0)
    gain, f, t, nan_right = _exhaustive_stump(x.astype(np.float64), g, h, 1.0, 10)
    assert int(ens.feature[0, 0, 0]) == f == 1
    assert bool(ens.nan_right[0, 0, 0]) == nan_right
    # the fitted threshold is a midpoint between t and the next distinct value
    above = np.unique(x[~np.isnan(x[:, f]), f])
    nxt = above[above > t].min()
    assert t < float(ens.threshold[0, 0, 0]) < nxt
    left = np.where(np.isnan(x[:, f]), not nan_right, x[:, f] <= t)
    want = [-0.5 * g[m].sum() / (h[m].sum() + 1.0) for m in (left, ~left)]
    np.testing.assert_allclose(np.asarray(ens.leaf[0, 0]), want, rtol=1e-4)
    assert float(ens.base[0]) == pytest.approx(np.log(p0 / (1 - p0)), rel=1e-5)


def _learnable(n, seed):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 6)).astype(np.float32)
    x[rng.random(x.shape) < 0.05] = np.nan
    z = np.nan_to_num(x[:, 0]) * 2 - np.abs(np.nan_to_num(x[:, 1])) + 0.5 * rng.normal(size=n)
    bad = np.stack([z > 0, np.nan_to_num(x[:, 2]) > 0.5, z > 1], axis=1).astype(np.float32)
    return x, bad


@pytest.fixture(scope="module")
def fitted():
    x, bad = _learnable(3000, 3)
    groups = np.arange(3000) % 20
    cfg = TreesConfig(max_trees=30, depth=3, bins=32, learning_rate=0.2)
    return x, bad, fit_trees(x, bad, np.ones(3000, np.float32), groups, cfg, seed=1)


def test_training_loss_is_the_inference_paths_loss(fitted):
    """The loss training tracked on its binned rows equals the weighted log-loss of
    raw_scores on the float rows: both paths route every row the same way."""
    x, bad, fit = fitted
    raw = np.asarray(raw_scores(fit.ensemble, x), np.float64)
    loss = np.mean(np.logaddexp(0, raw) - bad * raw, axis=0)
    np.testing.assert_allclose(loss, fit.history["fit_loss"], rtol=1e-4)


def test_leaves_are_newton_steps_of_the_rows_the_float_path_routes_there():
    """Growth routes rows by bin codes, scoring by float thresholds: with one full-sample tree
    of depth 3, every leaf value is -lr G / (H + l2) over exactly the rows the float path sends
    to it (so the two routings agree row for row)."""
    x, bad = _learnable(1500, 6)
    w = np.random.default_rng(1).uniform(0.5, 2.0, 1500).astype(np.float32)
    cfg = TreesConfig(
        max_trees=1, depth=3, bins=32, learning_rate=0.3, subsample=1.0, colsample=1.0,
        min_samples_leaf=20,
    )  # fmt: skip
    ens = fit_trees(x, bad[:, :1], w, np.zeros(1500), cfg, seed=0).ensemble
    e = {k: np.asarray(getattr(ens, k))[0, 0] for k in ("feature", "threshold", "nan_right")}
    leaf = np.asarray(ens.leaf)[0, 0]
    y = bad[:, 0]
    p0 = np.sum(w * y) / np.sum(w)
    g, h = w * (p0 - y), w * p0 * (1 - p0)
    ids = _numpy_tree(x, e["feature"], e["threshold"], e["nan_right"], np.arange(8.0))
    assert len(np.unique(ids)) >= 4  # the tree did split
    for j in np.unique(ids).astype(int):
        m = ids == j
        assert m.sum() >= 20
        np.testing.assert_allclose(leaf[j], -0.3 * g[m].sum() / (h[m].sum() + 1.0), rtol=1e-4)


def test_ranks_held_out_rows_like_sklearn(fitted):
    from sklearn.ensemble import HistGradientBoostingClassifier

    _, _, fit = fitted
    xt, bt = _learnable(2000, 4)
    x, bad, _ = fitted
    ours = np.asarray(raw_scores(fit.ensemble, xt))
    for k in range(3):
        ref = HistGradientBoostingClassifier(max_iter=30, max_depth=3, learning_rate=0.2)
        ref.fit(x, bad[:, k])
        a_ref = roc_auc_score(bt[:, k], ref.decision_function(xt))
        a_ours = roc_auc_score(bt[:, k], ours[:, k])
        assert a_ours > 0.85 and a_ours > a_ref - 0.02


def test_deterministic_and_seeded(fitted):
    x, bad, fit = fitted
    groups = np.arange(3000) % 20
    cfg = TreesConfig(max_trees=30, depth=3, bins=32, learning_rate=0.2)
    again = fit_trees(x, bad, np.ones(3000, np.float32), groups, cfg, seed=1)
    other = fit_trees(x, bad, np.ones(3000, np.float32), groups, cfg, seed=2)
    np.testing.assert_array_equal(np.asarray(fit.ensemble.leaf), np.asarray(again.ensemble.leaf))
    assert not np.array_equal(np.asarray(fit.ensemble.leaf), np.asarray(other.ensemble.leaf))


def test_early_stopping_drops_the_later_trees():
    x, bad = _learnable(2000, 5)
    bad[:, 1] = np.random.default_rng(0).random(2000) < 0.3  # pure noise: stops early
    cfg = TreesConfig(max_trees=40, depth=4, bins=32, learning_rate=0.3, val_fraction=0.3)
    fit = fit_trees(x, bad, np.ones(2000, np.float32), np.arange(2000) % 25, cfg, seed=0)
    kept = fit.history["trees"]
    assert all(1 <= k <= 40 for k in kept) and kept[1] < 40
    leaf = np.asarray(fit.ensemble.leaf)
    assert np.all(leaf[1, kept[1] :] == 0)


def test_config_validation():
    with pytest.raises(ValueError, match="bins"):
        TreesConfig(bins=1)
    with pytest.raises(ValueError, match="subsample"):
        TreesConfig(subsample=0.0)


def test_trained_trees_model_round_trips(trained_trees, small_rows, tmp_path):
    model = trained_trees.model
    assert model.kind == "trees" and model.name == "learned_trees" and model.members == 0
    x = small_rows.features[:200]
    r = np.asarray(model.score(x, small_rows.schema.names))
    assert np.all((r >= 0) & (r <= 1))
    path = save_checkpoint(tmp_path / "ck", model)
    loaded = load_reliability(path, small_rows.schema)
    assert loaded.kind == "trees"
    np.testing.assert_array_equal(np.asarray(loaded.score(x, small_rows.schema.names)), r)


def test_trees_record_checked_on_load(trained_trees, tmp_path):
    from rtnav.reliability.checkpoint import checkpoint_meta, checkpoint_tree, model_from_checkpoint

    model = trained_trees.model
    tree, meta = checkpoint_tree(model), checkpoint_meta(model)
    bad_meta = {**meta, "model": {**meta["model"], "depth": meta["model"]["depth"] + 1}}
    with pytest.raises(CheckpointError, match="trees do not match"):
        model_from_checkpoint(tree, bad_meta)
    tree["trees"]["leaf"] = tree["trees"]["leaf"] + 1
    with pytest.raises(CheckpointError, match="digest"):
        model_from_checkpoint(tree, meta)


def test_trees_learn_held_out_families(trained_trees, small_rows):
    te = small_rows.take(trained_trees.test)
    r = np.asarray(trained_trees.model.score(te.features, te.schema.names))
    for k in range(3):
        assert roc_auc_score(te.bad[:, k], -r[:, k]) > 0.8
    assert trained_trees.report["model"] == "trees"
