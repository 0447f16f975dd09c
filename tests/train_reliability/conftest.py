"""Shared synthetic rows and one small trained model for the reliability-training tests
(trained once per session: compiles are the expensive part on 2 CPU cores)."""

from __future__ import annotations

import pytest

from rtnav.train_reliability.fit_model import TrainConfig, train
from rtnav.train_reliability.gbdt_fit import TreesConfig
from rtnav.train_reliability.mlp_fit import MLPConfig
from rtnav.train_reliability.synthetic import synthetic_rows
from rtnav.train_reliability.thresholds import RuleConfig

FAMILIES = ("office", "home", "warehouse", "aliased")


@pytest.fixture(scope="session")
def small_config() -> TrainConfig:
    """The MLP kind (the tests of its ensemble, normaliser and checkpoints use it)."""
    return TrainConfig(
        model="mlp",
        mlp=MLPConfig(
            hidden=(32,),
            batch_size=512,
            learning_rate=1e-2,
            weight_decay=1e-3,
            max_epochs=30,
            patience=4,
        ),
        rule=RuleConfig(n_bootstrap=200),
        calibration_folds=2,
        test_families=("aliased",),
        test_scene_fraction=0.2,
        seed=3,
    )


@pytest.fixture(scope="session")
def small_rows():
    """4,000 decisions, 12 features (NaN-laced), 4 families x 6 scenes x 3 episodes."""
    return synthetic_rows(4000, 12, seed=5, families=FAMILIES, scenes_per_family=6)


@pytest.fixture(scope="session")
def trained(small_rows, small_config):
    return train(small_rows, small_config)


@pytest.fixture(scope="session")
def small_trees_config(small_config) -> TrainConfig:
    """small_config with the trees kind: 40 trees of depth 3."""
    from dataclasses import replace

    trees = TreesConfig(max_trees=40, depth=3, learning_rate=0.2, bins=32)
    return replace(small_config, model="trees", trees=trees)


@pytest.fixture(scope="session")
def trained_trees(small_rows, small_trees_config):
    return train(small_rows, small_trees_config)
