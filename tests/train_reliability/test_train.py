"""Training: learns the synthetic process, is calibrated out of fold, deterministic, writes
its resolved config beside the checkpoint; settings load from TOML with clear errors."""

from __future__ import annotations

import json

import jax
import numpy as np
import pytest

from rtnav.train_reliability.fit_model import (
    CHECKPOINT_DIR,
    CONFIG_FILE,
    REPORT_FILE,
    TrainConfig,
    load_config,
    train,
    train_from_file,
)
from rtnav.train_reliability.probability_metrics import auroc


def test_learns_held_out_scenes_and_families(trained, small_rows):
    te = small_rows.take(trained.test)
    r = np.asarray(trained.model.score(te.features, te.schema.names))
    for k in range(3):
        # The generating process gives ~0.9 AUROC to its Bayes classifier; chance is 0.5.
        assert auroc(1 - r[:, k], te.bad[:, k]) > 0.8
    oof = trained.report["out_of_fold"]
    assert all(oof[h]["ece"] < 0.06 for h in oof)
    assert trained.report["rows"]["train"] + trained.report["rows"]["test"] == len(small_rows)
    assert set(np.unique(te.family)) >= {"aliased"}


def test_deterministic_given_seed(trained, small_rows, small_config):
    again = train(small_rows, small_config)
    same = jax.tree.map(np.array_equal, trained.model.params, again.model.params)
    assert all(jax.tree.leaves(same))
    np.testing.assert_array_equal(trained.oof_logits, again.oof_logits)


def test_train_from_file_writes_config_and_checkpoint(tmp_path, small_rows, small_config):
    from dataclasses import replace

    from rtnav.reliability.checkpoint import load_reliability
    from rtnav.train_reliability.mlp_fit import MLPConfig
    from rtnav.train_reliability.rows import write_rows

    path = write_rows(tmp_path / "rows.parquet", small_rows.take(np.arange(1500)))
    cfg = replace(
        small_config, mlp=MLPConfig(hidden=(8,), batch_size=512, max_epochs=3), test_families=()
    )
    train_from_file(path, tmp_path / "run", cfg)
    resolved = json.loads((tmp_path / "run" / CONFIG_FILE).read_text())
    assert TrainConfig.from_dict(resolved["train"]) == cfg
    assert resolved["schema"]["version"] == "synthetic-1"
    report = json.loads((tmp_path / "run" / REPORT_FILE).read_text())
    assert max(report["final_fit"]["epochs_run"]) <= 3
    load_reliability(tmp_path / "run" / CHECKPOINT_DIR, small_rows.schema)
    with pytest.raises(ValueError, match="already exists"):
        train_from_file(path, tmp_path / "run", cfg)


def test_config_from_toml_and_overrides(tmp_path):
    toml = tmp_path / "t.toml"
    toml.write_text(
        "seed = 4\ntest_families = ['home']\n[mlp]\nhidden = [16, 8]\n[rule]\nn_bootstrap = 50\n"
    )
    cfg = load_config(toml, {"mlp.max_epochs": 7, "calibration_folds": None})
    assert cfg.seed == 4 and cfg.test_families == ("home",) and cfg.mlp.hidden == (16, 8)
    assert cfg.mlp.max_epochs == 7 and cfg.rule.n_bootstrap == 50 and cfg.calibration_folds == 3
    toml.write_text("[mlp]\nhiden = [3]\n")
    with pytest.raises(ValueError, match="unknown \\[mlp\\] setting"):
        load_config(toml)
    with pytest.raises(ValueError, match="unknown training setting"):
        load_config(None, {"sed": 1})
    with pytest.raises(ValueError, match="calibration_folds"):
        load_config(None, {"calibration_folds": 1})


def test_excluded_columns_are_left_out_of_the_model(small_rows, small_config):
    """A model trained without some columns has a schema without them and scores that do not
    depend on them (any values, NaN included); an unknown column is refused."""
    from dataclasses import replace

    drop = small_rows.schema.names[-3:]
    result = train(small_rows, replace(small_config, exclude_columns=drop))
    names = result.model.schema.names
    assert set(drop).isdisjoint(names) and len(names) == len(small_rows.schema.names) - 3
    te = small_rows.take(result.test)
    r = np.asarray(result.model.score(te.features, te.schema.names))
    scrambled = te.features.copy()
    scrambled[:, -3:] = np.random.default_rng(0).normal(50.0, 30.0, size=(len(te), 3))
    scrambled[::2, -1] = np.nan
    np.testing.assert_array_equal(r, np.asarray(result.model.score(scrambled, te.schema.names)))
    assert auroc(1 - r[:, 0], te.bad[:, 0]) > 0.6  # still learns from the rest (chance: 0.5)
    with pytest.raises(ValueError, match="not in the rows' schema"):
        train(small_rows, replace(small_config, exclude_columns=("no_such_column",)))
