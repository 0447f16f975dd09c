"""Paired episode bootstrap of an AUROC difference: the point estimate against scikit-learn's
AUROCs, intervals on cases whose answer is known, the episode as the resampling unit."""

import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from rtnav.train_reliability.compare import paired_auroc_bootstrap


def _rows(n_episodes=30, per=40, seed=0):
    rng = np.random.default_rng(seed)
    episode = np.repeat(np.arange(n_episodes), per)
    y = rng.random(len(episode)) < 0.3
    signal = y + rng.normal(0, 0.6, len(y))
    return y, episode, signal, rng


def test_difference_is_the_difference_of_aurocs():
    y, episode, signal, rng = _rows()
    weak = y + rng.normal(0, 1.5, len(y))
    c = paired_auroc_bootstrap(signal, weak, y, episode, n_boot=200)
    assert c["diff"] == pytest.approx(roc_auc_score(y, signal) - roc_auc_score(y, weak), abs=1e-12)
    assert c["lo"] <= c["diff"] <= c["hi"] and c["episodes"] == 30 and c["replicates"] == 200
    assert c["lo"] > 0  # a much better ranker stays better on every resample of 30 episodes


def test_identical_models_have_a_zero_interval_and_order_is_antisymmetric():
    y, episode, signal, rng = _rows(seed=1)
    same = paired_auroc_bootstrap(signal, signal, y, episode, n_boot=100)
    assert same["diff"] == same["lo"] == same["hi"] == 0.0
    other = signal + rng.normal(0, 0.3, len(y))
    ab = paired_auroc_bootstrap(signal, other, y, episode, n_boot=300, seed=5)
    ba = paired_auroc_bootstrap(other, signal, y, episode, n_boot=300, seed=5)
    assert ab["diff"] == pytest.approx(-ba["diff"])
    assert ab["lo"] == pytest.approx(-ba["hi"]) and ab["hi"] == pytest.approx(-ba["lo"])


def test_episodes_are_the_resampling_unit():
    """One episode: every replicate is the whole set, so the interval collapses onto the
    difference; spreading the same rows over many episodes gives a real interval."""
    y, _, signal, rng = _rows(seed=2)
    noisy = signal + rng.normal(0, 1.0, len(y))
    one = paired_auroc_bootstrap(signal, noisy, y, np.zeros(len(y), int), n_boot=50)
    assert one["lo"] == pytest.approx(one["diff"]) and one["hi"] == pytest.approx(one["diff"])
    many = paired_auroc_bootstrap(signal, noisy, y, np.arange(len(y)), n_boot=300)
    assert many["hi"] - many["lo"] > 0.005


def test_deterministic_and_checked():
    y, episode, signal, _ = _rows(seed=3)
    a = paired_auroc_bootstrap(signal, -signal, y, episode, n_boot=50, seed=9)
    assert a == paired_auroc_bootstrap(signal, -signal, y, episode, n_boot=50, seed=9)
    with pytest.raises(ValueError, match="same"):
        paired_auroc_bootstrap(signal[:-1], signal, y, episode)
    with pytest.raises(ValueError, match="n_boot"):
        paired_auroc_bootstrap(signal, signal, y, episode, n_boot=0)
