"""Reliability checkpoints: the arrays and record of a `LearnedReliability`, and loading them.

A checkpoint is an orbax directory (the writer is rtnav.train_reliability.write_checkpoint): an
array tree (trees, or MLP parameters and normaliser; Platt) and a JSON record of the format, the
feature schema (names + version string), the model kind and shape and a SHA-256 digest of the
arrays, so a checkpoint of another schema or a damaged one fails with `SchemaMismatch` /
`CheckpointError` instead of scoring garbage. The committed models live beside this module.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from rtnav.reliability.boosted_trees import TreeEnsemble
from rtnav.reliability.learned import (
    FeatureSchema,
    LearnedReliability,
    Normaliser,
    SchemaMismatch,
    check_schema,
)

CHECKPOINT_FORMAT = "rtnav-reliability-mlp"
CHECKPOINT_FORMAT_VERSION = 1
DEFAULT_CHECKPOINT = Path(__file__).with_name("reliability_model")
"""Where the committed trained default lives (absent until one is trained from collected data)."""
LOG_CHECKPOINT = Path(__file__).with_name("log_reliability_model")
"""The committed model for real logs' one-shot relocalisations: trained on simulated logs
(`rtnav reliability collect-logs`, the log's 180-beam sensor and the replay's decisions), never
on real rows; `rtnav logs replay` and the real-log benchmark score it on the logs."""


class CheckpointError(ValueError):
    """A checkpoint is missing, unreadable, of another format, or its arrays are damaged."""


def checkpoint_tree(model: LearnedReliability) -> dict:
    """The arrays a checkpoint stores, as NumPy. For an MLP, the missing-indicator columns are
    stored as an int8 mask [F] (orbax cannot store the empty index array of a NaN-free
    training set); for trees, the TreeEnsemble's fields."""
    tree = {"platt": {"slope": model.platt_slope, "intercept": model.platt_intercept}}
    if model.trees is not None:
        t = model.trees
        tree["trees"] = {
            "feature": t.feature, "threshold": t.threshold,
            "nan_right": np.asarray(t.nan_right).astype(np.int8), "leaf": t.leaf, "base": t.base,
        }  # fmt: skip
    else:
        mask = np.zeros(model.normaliser.mean.shape[0], np.int8)
        mask[np.asarray(model.normaliser.missing)] = 1
        tree["params"] = model.params
        tree["normaliser"] = {
            "mean": model.normaliser.mean,
            "scale": model.normaliser.scale,
            "missing_mask": mask,
        }
    return jax.tree.map(np.asarray, tree)


def array_digest(tree: dict) -> str:
    """SHA-256 over every leaf's path, dtype, shape and bytes (detects damaged arrays)."""
    h = hashlib.sha256()
    for path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]:
        a = np.ascontiguousarray(np.asarray(leaf))
        h.update(f"{jax.tree_util.keystr(path)}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def checkpoint_meta(model: LearnedReliability, extra: dict | None = None) -> dict:
    """The JSON record stored beside the arrays."""
    if model.trees is not None:
        shape = {"kind": "trees", "trees": model.trees.trees, "depth": model.trees.depth}
    else:
        shape = {
            "kind": "mlp",
            "hidden": list(model.hidden),
            "clip": model.normaliser.clip,
            "members": model.members,
            "outputs": model.outputs,
        }
    return {
        "format": CHECKPOINT_FORMAT,
        "format_version": CHECKPOINT_FORMAT_VERSION,
        "schema": model.schema.to_dict(),
        "model": shape,
        "array_digest": array_digest(checkpoint_tree(model)),
        **({"extra": extra} if extra else {}),
    }


def _trees_from(tree: dict, meta: dict, n_features: int) -> TreeEnsemble:
    t = tree["trees"]
    ens = TreeEnsemble(
        feature=jnp.asarray(t["feature"], jnp.int32),
        threshold=jnp.asarray(t["threshold"], jnp.float32),
        nan_right=jnp.asarray(np.asarray(t["nan_right"]) != 0),
        leaf=jnp.asarray(t["leaf"], jnp.float32),
        base=jnp.asarray(t["base"], jnp.float32),
    )
    internal, leaves = ens.feature.shape[-1], ens.leaf.shape[-1]
    ok = (
        ens.feature.shape == ens.threshold.shape == ens.nan_right.shape
        and ens.feature.shape[:2] == ens.leaf.shape[:2] == (3, int(meta["trees"]))
        and leaves == 1 << int(meta["depth"]) and internal == leaves - 1
        and ens.base.shape == (3,)
        and 0 <= int(np.min(t["feature"])) and int(np.max(t["feature"])) < n_features
    )  # fmt: skip
    if not ok:
        raise CheckpointError("reliability checkpoint trees do not match their record")
    return ens


def _mlp_from(tree: dict, meta: dict) -> dict:
    hidden = tuple(int(h) for h in meta["hidden"])
    members = meta.get("members")  # absent: one unstacked MLP (older records)
    params = jax.tree.map(jnp.asarray, tree["params"])
    if members is None:
        params = jax.tree.map(lambda a: a[None], params)
    elif jax.tree.leaves(params)[0].shape[0] != int(members):
        raise CheckpointError("reliability checkpoint holds another number of members")
    norm = tree["normaliser"]
    normaliser = Normaliser(
        mean=jnp.asarray(norm["mean"]),
        scale=jnp.asarray(norm["scale"]),
        missing=jnp.asarray(np.flatnonzero(np.asarray(norm["missing_mask"])), jnp.int32),
        clip=float(meta["clip"]),
    )
    return {
        "params": params, "normaliser": normaliser, "hidden": hidden,
        "outputs": int(meta.get("outputs", 3)),
    }  # fmt: skip


def model_from_checkpoint(tree: dict, meta: dict) -> LearnedReliability:
    """Rebuild the model from restored arrays and record (digest and format checked)."""
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"not a reliability checkpoint (format {meta.get('format')!r})")
    if meta.get("format_version") != CHECKPOINT_FORMAT_VERSION:
        raise CheckpointError(
            f"reliability checkpoint format version {meta.get('format_version')!r} is not "
            f"the supported {CHECKPOINT_FORMAT_VERSION}"
        )
    try:
        schema = FeatureSchema.from_dict(meta["schema"])
        shape = meta["model"]
        kind = shape.get("kind", "mlp")  # records before trees existed are MLPs
        platt = tree["platt"]
    except (KeyError, TypeError, ValueError, AttributeError) as err:
        raise CheckpointError(f"reliability checkpoint record is incomplete: {err}") from None
    if kind not in ("mlp", "trees"):
        raise CheckpointError(f"reliability checkpoint holds an unknown model kind {kind!r}")
    if schema.fingerprint() != meta["schema"].get("fingerprint"):
        raise CheckpointError("reliability checkpoint schema record is inconsistent (fingerprint)")
    if array_digest(tree) != meta.get("array_digest"):
        raise CheckpointError("reliability checkpoint arrays do not match their digest (damaged)")
    try:
        if kind == "trees":
            parts = {
                "params": None,
                "normaliser": None,
                "trees": _trees_from(tree, shape, len(schema.names)),
            }
        else:
            parts = _mlp_from(tree, shape)
    except (KeyError, TypeError, ValueError) as err:
        raise CheckpointError(f"reliability checkpoint record is incomplete: {err}") from None
    model = LearnedReliability(
        platt_slope=jnp.asarray(platt["slope"]),
        platt_intercept=jnp.asarray(platt["intercept"]),
        schema=schema,
        **parts,
    )
    if model.normaliser is not None and model.normaliser.mean.shape != (len(schema.names),):
        raise CheckpointError("reliability checkpoint normaliser does not match its schema")
    return model


def load_reliability(path: str | Path, schema: FeatureSchema | None = None) -> LearnedReliability:
    """The model saved at path (an orbax checkpoint directory).

    schema: the features the caller will offer; SchemaMismatch unless its version equals the
    checkpoint's and it contains every feature the checkpoint uses. CheckpointError for a
    missing, unreadable, foreign or damaged checkpoint."""
    import orbax.checkpoint as ocp

    path = Path(path).absolute()
    if not path.is_dir():
        raise CheckpointError(f"reliability checkpoint {str(path)!r} does not exist")
    try:
        with ocp.Checkpointer(ocp.CompositeCheckpointHandler()) as ckptr:
            meta = ckptr.restore(path, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]
            if not isinstance(meta, dict):
                raise CheckpointError("reliability checkpoint record is not a JSON object")
            if schema is not None and "schema" in meta:
                check_schema(FeatureSchema.from_dict(meta["schema"]), schema)
            tree = ckptr.restore(path, args=ocp.args.Composite(state=ocp.args.StandardRestore()))[
                "state"
            ]
    except (SchemaMismatch, CheckpointError):
        raise
    except Exception as err:  # orbax / tensorstore / JSON errors of a damaged directory
        first = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise CheckpointError(
            f"reliability checkpoint {str(path)!r} cannot be read: {first}"
        ) from err
    return model_from_checkpoint(tree, meta)


def load_default_reliability(schema: FeatureSchema | None = None) -> LearnedReliability:
    """The committed trained default (`DEFAULT_CHECKPOINT`); CheckpointError if none is there."""
    if not DEFAULT_CHECKPOINT.is_dir():
        raise CheckpointError(
            "no trained reliability model is bundled yet "
            f"({DEFAULT_CHECKPOINT} is absent); train one with `rtnav reliability train`"
        )
    return load_reliability(DEFAULT_CHECKPOINT, schema)


def load_log_reliability(schema: FeatureSchema | None = None) -> LearnedReliability:
    """The committed simulated-log model (`LOG_CHECKPOINT`); CheckpointError if none is there."""
    if not LOG_CHECKPOINT.is_dir():
        raise CheckpointError(
            f"no simulated-log reliability model is bundled ({LOG_CHECKPOINT} is absent); "
            "collect rows with `rtnav reliability collect-logs` and train one"
        )
    return load_reliability(LOG_CHECKPOINT, schema)


def online_model(schema: FeatureSchema) -> LearnedReliability:
    """The reliability model of the online configuration: the committed trained default,
    checked against schema (a mismatch raises SchemaMismatch). Never a silent stand-in: with
    no model bundled, or one that cannot be read, CheckpointError names the choices (the
    heuristic stand-in, `rtnav.reliability.guard.HeuristicReliability`, only when named)."""
    choices = (
        "name one: `--reliability PATH` (a checkpoint) or `--reliability heuristic` (the "
        "hand-written stand-in)"
    )
    if not DEFAULT_CHECKPOINT.is_dir():
        raise CheckpointError(
            f"no trained reliability model is bundled ({DEFAULT_CHECKPOINT} is absent): train "
            f"one with `rtnav reliability train`, or {choices}"
        )
    try:
        return load_reliability(DEFAULT_CHECKPOINT, schema)
    except CheckpointError as err:
        raise CheckpointError(f"the bundled reliability model: {err}; {choices}") from err


__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_FORMAT_VERSION",
    "DEFAULT_CHECKPOINT",
    "LOG_CHECKPOINT",
    "CheckpointError",
    "array_digest",
    "checkpoint_meta",
    "checkpoint_tree",
    "load_default_reliability",
    "load_log_reliability",
    "load_reliability",
    "model_from_checkpoint",
    "online_model",
]
