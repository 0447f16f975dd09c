"""LearnedReliability at inference: name-based column selection, NaN handling shared with
training, jit, Platt; checkpoints: save -> load identical, schema and damage errors."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rtnav.reliability.checkpoint import CheckpointError, load_default_reliability, load_reliability
from rtnav.reliability.guard import DEFAULT_GUARD, ReliabilityModel, decide, init_guard
from rtnav.reliability.learned import (
    FeatureSchema,
    LearnedReliability,
    SchemaMismatch,
    normalise,
)
from rtnav.train_reliability.mlp_fit import fit_normaliser
from rtnav.train_reliability.platt import apply_platt
from rtnav.train_reliability.predict import predict_logits
from rtnav.train_reliability.write_checkpoint import save_checkpoint


@pytest.fixture(scope="module")
def model(trained) -> LearnedReliability:
    return trained.model


@pytest.fixture(scope="module")
def saved(model, tmp_path_factory):
    return save_checkpoint(tmp_path_factory.mktemp("ckpt") / "model", model, extra={"k": 1})


def test_protocol_and_range(model, small_rows):
    proto: ReliabilityModel = model  # the protocol's members: name and score
    assert proto.name == "learned_mlp" and callable(proto.score)
    r = np.asarray(model.score(small_rows.features[:64], small_rows.schema.names))
    assert r.shape == (64, 3) and np.isfinite(r).all() and ((r >= 0) & (r <= 1)).all()


def test_score_is_one_minus_platt_of_logits(model, small_rows):
    x = small_rows.features[:200]
    z = predict_logits(model, x)
    expect = 1.0 - apply_platt(z, np.asarray(model.platt_slope), np.asarray(model.platt_intercept))
    np.testing.assert_allclose(model.score(x, small_rows.schema.names), expect, atol=1e-5)


def test_columns_selected_by_name(model, small_rows):
    names = small_rows.schema.names
    x = small_rows.features[:50]
    base = np.asarray(model.score(x, names))
    perm = np.random.default_rng(0).permutation(len(names))
    extra = np.random.default_rng(1).normal(size=(50, 2)).astype(np.float32)
    shuffled = np.concatenate([x[:, perm], extra], axis=1)
    shuffled_names = tuple(names[i] for i in perm) + ("unused_a", "unused_b")
    np.testing.assert_allclose(model.score(shuffled, shuffled_names), base, atol=1e-6)
    with pytest.raises(ValueError, match="feat_002"):
        model.score(np.delete(x, 2, axis=1), names[:2] + names[3:])


def test_jittable_and_guard_compatible(model, small_rows):
    names = small_rows.schema.names
    x = jnp.asarray(small_rows.features[:16])
    fn = jax.jit(lambda m, f: m.score(f, names))
    r = fn(model, x)
    np.testing.assert_allclose(r, model.score(x, names), atol=1e-6)
    assert decide(r, init_guard(16), DEFAULT_GUARD).trusted.shape == (16, 3)


def test_nan_handling_matches_training_normaliser():
    rng = np.random.default_rng(0)
    x = rng.normal(3.0, 2.0, (500, 4)).astype(np.float32)
    x[rng.random(x.shape) < 0.2] = np.nan
    x[:, 3] = 7.0  # constant column
    x[0, 1] = np.inf  # heavy tail: clipped
    norm = fit_normaliser(x, clip=5.0)
    assert np.asarray(norm.missing).tolist() == [0, 1, 2]
    z = np.asarray(normalise(norm, x))
    assert z.shape == (500, 7) and np.isfinite(z).all()
    finite = np.isfinite(x[:, 0])
    ref = (x[finite, 0] - x[finite, 0].mean()) / x[finite, 0].std()
    np.testing.assert_allclose(z[finite, 0], np.clip(ref, -5, 5), atol=1e-4)
    np.testing.assert_array_equal(z[:, 4:], np.isnan(x[:, :3]))
    assert (z[np.isnan(x[:, 0]), 0] == 0).all() and (z[:, 3] == 0).all() and z[0, 1] == 5.0


def test_save_load_identical_scores(model, saved, small_rows):
    loaded = load_reliability(saved, small_rows.schema)
    names = small_rows.schema.names
    x = small_rows.features
    np.testing.assert_array_equal(
        np.asarray(loaded.score(x, names)), np.asarray(model.score(x, names))
    )
    assert loaded.schema == model.schema and loaded.hidden == model.hidden


def test_schema_mismatch_is_a_clear_error(saved, small_rows):
    names = small_rows.schema.names
    with pytest.raises(SchemaMismatch, match="version 'synthetic-1'.*'tracker-9'"):
        load_reliability(saved, FeatureSchema(names, "tracker-9"))
    with pytest.raises(SchemaMismatch, match="feat_000"):
        load_reliability(saved, FeatureSchema(names[1:], "synthetic-1"))
    # A superset of the names in another order is fine.
    load_reliability(saved, FeatureSchema(("other",) + names[::-1], "synthetic-1"))


def _copy(saved, tmp_path):
    import shutil

    dst = tmp_path / "copy"
    shutil.copytree(saved, dst)
    return dst


def test_damaged_checkpoints_error(saved, tmp_path):
    # Array bytes changed: caught by orbax or by the digest.
    dst = _copy(saved, tmp_path)
    blobs = sorted((p for p in (dst / "state").rglob("*") if p.is_file() and "/d/" in str(p)),
                   key=lambda p: p.stat().st_size)  # fmt: skip
    data = bytearray(blobs[-1].read_bytes())
    data[len(data) // 2] ^= 0xFF
    blobs[-1].write_bytes(bytes(data))
    with pytest.raises(CheckpointError):
        load_reliability(dst)


def test_tampered_record_and_missing_parts_error(saved, tmp_path):
    dst = _copy(saved, tmp_path)
    meta = dst / "meta" / "metadata"
    record = json.loads(meta.read_text())
    record["platt_tampered"] = True
    record["array_digest"] = "0" * 64
    meta.write_text(json.dumps(record))
    with pytest.raises(CheckpointError, match="digest"):
        load_reliability(dst)
    record["format"] = "something-else"
    meta.write_text(json.dumps(record))
    with pytest.raises(CheckpointError, match="not a reliability checkpoint"):
        load_reliability(dst)
    meta.write_text("{not json")
    with pytest.raises(CheckpointError, match="cannot be read"):
        load_reliability(dst)
    with pytest.raises(CheckpointError, match="does not exist"):
        load_reliability(tmp_path / "nowhere")
    import shutil

    dst2 = _copy(saved, tmp_path / "two")
    shutil.rmtree(dst2 / "state")
    with pytest.raises(CheckpointError, match="cannot be read"):
        load_reliability(dst2)


def test_overwrite_protection(model, saved):
    with pytest.raises(ValueError, match="already exists"):
        save_checkpoint(saved, model)


def test_default_checkpoint_and_online_model(monkeypatch, tmp_path, saved, small_rows):
    import shutil

    import rtnav.reliability.checkpoint as lr
    from rtnav.tracking.tracker_features import decision_schema

    monkeypatch.setattr(lr, "DEFAULT_CHECKPOINT", tmp_path / "absent")
    with pytest.raises(CheckpointError, match="no trained reliability model is bundled"):
        load_default_reliability()
    # No silent stand-in: the online model without a bundled one is an error naming the choices.
    with pytest.raises(CheckpointError, match="--reliability heuristic"):
        lr.online_model(decision_schema())
    shutil.copytree(saved, tmp_path / "bundled")
    monkeypatch.setattr(lr, "DEFAULT_CHECKPOINT", tmp_path / "bundled")
    assert lr.online_model(small_rows.schema).name == "learned_mlp"
    # A bundled model of other features is refused, never silently replaced.
    with pytest.raises(SchemaMismatch, match="tracker-decision-1"):
        lr.online_model(decision_schema())


def test_log_checkpoint(monkeypatch, tmp_path, saved, small_rows):
    import shutil

    import rtnav.reliability.checkpoint as lr

    monkeypatch.setattr(lr, "LOG_CHECKPOINT", tmp_path / "absent")
    with pytest.raises(CheckpointError, match="collect-logs"):
        lr.load_log_reliability()
    shutil.copytree(saved, tmp_path / "bundled")
    monkeypatch.setattr(lr, "LOG_CHECKPOINT", tmp_path / "bundled")
    assert lr.load_log_reliability(small_rows.schema).name == "learned_mlp"


def test_bundled_log_model_reads_the_replay_features():
    """The committed simulated-log model scores the replay's decision columns."""
    import rtnav.reliability.checkpoint as lr
    from rtnav.logs.replay import feature_names

    model = lr.load_log_reliability()
    names = feature_names()
    x = np.full((3, len(names)), np.nan, np.float32)
    p = np.asarray(model.score(x, names))
    assert p.shape == (3, 3) and np.isfinite(p).all() and ((p >= 0) & (p <= 1)).all()


def test_bundled_default_is_trees_on_the_tracker_features():
    """The committed default loads against the tracker's schema and scores NaN-laced rows."""
    import rtnav.reliability.checkpoint as lr
    from rtnav.tracking.tracker_features import decision_schema

    schema = decision_schema()
    model = lr.load_default_reliability(schema)
    assert model.kind == "trees" and model.trees.trees >= 1
    x = np.full((4, len(schema.names)), np.nan, np.float32)
    x[1] = 0.0
    r = np.asarray(model.score(x, schema.names))
    p = np.asarray(model.p_bad(x, schema.names))
    assert r.shape == (4, 3) and ((r >= 0) & (r <= 1)).all()
    np.testing.assert_allclose(r, 1.0 - p, atol=1e-6)


def test_decision_schema_is_the_trackers():
    from rtnav.tracking.tracker_config import DEFAULT_TRACKER
    from rtnav.tracking.tracker_features import decision_names, decision_schema

    schema = decision_schema()
    assert schema.names == decision_names(DEFAULT_TRACKER) and schema.version


def test_nan_free_model_round_trip(tmp_path):
    """A model whose training rows had no NaN (no missing-indicator inputs) saves and loads."""
    from rtnav.reliability.learned import Normaliser, ReliabilityMLP

    schema = FeatureSchema(("a", "b", "c"), "v1")
    params = ReliabilityMLP((4,)).init(jax.random.key(0), jnp.zeros((1, 3)))["params"]
    params = jax.tree.map(lambda a: a[None], params)  # one member
    norm = Normaliser(
        mean=jnp.array([0.0, 1.0, 2.0]),
        scale=jnp.array([1.0, 2.0, 0.5]),
        missing=jnp.zeros((0,), jnp.int32),
    )
    model = LearnedReliability(
        params=params, normaliser=norm, platt_slope=jnp.array([1.0, 0.5, 2.0]),
        platt_intercept=jnp.array([0.0, -1.0, 0.3]), schema=schema, hidden=(4,),
    )  # fmt: skip
    loaded = load_reliability(save_checkpoint(tmp_path / "m", model), schema)
    x = np.random.default_rng(0).normal(size=(10, 3)).astype(np.float32)
    x[0, 1] = np.nan
    np.testing.assert_array_equal(
        np.asarray(loaded.score(x, schema.names)), np.asarray(model.score(x, schema.names))
    )
    assert loaded.normaliser.missing.shape == (0,)


def _ensemble(members: int, outputs: int):
    from rtnav.reliability.learned import Normaliser, ReliabilityMLP

    schema = FeatureSchema(("a", "b"), "v1")
    net = ReliabilityMLP((5,), outputs)
    each = [net.init(jax.random.key(k), jnp.zeros((1, 2)))["params"] for k in range(members)]
    norm = Normaliser(mean=jnp.zeros(2), scale=jnp.ones(2), missing=jnp.zeros((0,), jnp.int32))
    model = LearnedReliability(
        params=jax.tree.map(lambda *a: jnp.stack(a), *each), normaliser=norm,
        platt_slope=jnp.ones(3), platt_intercept=jnp.zeros(3), schema=schema, hidden=(5,),
        outputs=outputs,
    )  # fmt: skip
    return model, net, each, schema


def test_ensemble_logits_are_the_members_mean_of_the_label_outputs(tmp_path):
    """Members' logits computed one by one (auxiliary outputs dropped), averaged."""
    model, net, each, schema = _ensemble(members=3, outputs=7)
    x = np.random.default_rng(1).normal(size=(6, 2)).astype(np.float32)
    one_by_one = [np.asarray(net.apply({"params": p}, x))[:, :3] for p in each]
    np.testing.assert_allclose(
        np.asarray(model.logits(x, schema.names)), np.mean(one_by_one, axis=0), rtol=1e-5, atol=1e-6
    )
    loaded = load_reliability(save_checkpoint(tmp_path / "m", model), schema)
    assert loaded.members == 3 and loaded.outputs == 7
    np.testing.assert_array_equal(
        np.asarray(loaded.score(x, schema.names)), np.asarray(model.score(x, schema.names))
    )


def test_single_mlp_record_without_members_loads_unstacked():
    """A record written before ensembles (no `members`, one unstacked MLP) still loads."""
    from rtnav.reliability.checkpoint import checkpoint_meta, checkpoint_tree, model_from_checkpoint

    model, net, each, schema = _ensemble(members=1, outputs=3)
    tree = checkpoint_tree(model)
    tree["params"] = jax.tree.map(lambda a: a[0], tree["params"])
    meta = checkpoint_meta(model)
    for key in ("members", "outputs"):
        del meta["model"][key]
    from rtnav.reliability.checkpoint import array_digest

    meta["array_digest"] = array_digest(tree)
    loaded = model_from_checkpoint(tree, meta)
    x = np.random.default_rng(2).normal(size=(4, 2)).astype(np.float32)
    np.testing.assert_allclose(
        np.asarray(loaded.logits(x, schema.names)), np.asarray(net.apply({"params": each[0]}, x))
    )
