"""Grouped splits never put one scene on both sides; episode weights balance episodes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rtnav.train_reliability.fit_model import held_out_mask
from rtnav.train_reliability.split import (
    episode_weights,
    family_holdout,
    group_folds,
    group_holdout,
)


def _groups(sizes: list[int], seed: int) -> np.ndarray:
    g = np.repeat(np.arange(len(sizes)), sizes)
    return np.random.default_rng(seed).permutation(g).astype(str)


@settings(max_examples=40, deadline=None)
@given(
    sizes=st.lists(st.integers(1, 60), min_size=3, max_size=25),
    k=st.integers(2, 3),
    seed=st.integers(0, 1000),
)
def test_folds_never_split_a_group(sizes, k, seed):
    groups = _groups(sizes, seed)
    folds = group_folds(groups, k, seed)
    assert set(np.unique(folds)) <= set(range(k))
    for g in np.unique(groups):
        assert len(np.unique(folds[groups == g])) == 1
    # Every fold holds at least one group.
    assert len(np.unique(folds)) == k


@settings(max_examples=40, deadline=None)
@given(
    sizes=st.lists(st.integers(1, 60), min_size=2, max_size=25),
    fraction=st.floats(0.05, 0.6),
    seed=st.integers(0, 1000),
)
def test_holdout_never_splits_a_group(sizes, fraction, seed):
    groups = _groups(sizes, seed)
    held = group_holdout(groups, fraction, seed)
    assert held.any() and not held.all()
    assert not set(groups[held]) & set(groups[~held])


def test_folds_are_balanced_and_seeded():
    groups = _groups([50] * 30, 0)
    folds = group_folds(groups, 3, seed=1)
    np.testing.assert_array_equal(np.bincount(folds), [500, 500, 500])
    np.testing.assert_array_equal(folds, group_folds(groups, 3, seed=1))
    assert not np.array_equal(folds, group_folds(groups, 3, seed=2))


def test_too_few_groups_is_an_error():
    with pytest.raises(ValueError, match="cannot fill 3"):
        group_folds(np.array(["a", "b", "a"]), 3, 0)


def test_family_holdout_and_unknown_family():
    fam = np.array(["office", "home", "office", "aliased"])
    np.testing.assert_array_equal(family_holdout(fam, ("office",)), [True, False, True, False])
    with pytest.raises(ValueError, match="garden"):
        family_holdout(fam, ("garden",))


def test_rows_test_split_disjoint_by_scene(small_rows, small_config):
    test = held_out_mask(small_rows, small_config)
    keys = small_rows.scene_keys()
    assert not set(keys[test]) & set(keys[~test])
    assert (small_rows.family[test] == "aliased").any()
    assert not (small_rows.family[~test] == "aliased").any()
    # Same scene seed in two families is two scenes.
    assert len(np.unique(keys)) > len(np.unique(small_rows.scene_seed))


def test_episode_weights_balance_episodes():
    ep = np.array([7, 7, 7, 7, 2, 9, 9])
    w = episode_weights(ep)
    totals = {e: w[ep == e].sum() for e in np.unique(ep)}
    assert np.allclose(list(totals.values()), totals[7])
    assert np.isclose(w.mean(), 1.0)
