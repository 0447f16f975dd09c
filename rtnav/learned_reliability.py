"""The trained reliability model at inference: feature schema, normalisation, MLP, Platt.

`LearnedReliability` implements `rtnav.reliability.ReliabilityModel`: features [B, F] named by
`names` -> reliabilities [B, 3] = (r_pose, r_bearing, r_distance), each P(component within
tolerance). Per decision:
  1. select the checkpoint's feature columns by name (any order or superset of columns is
     accepted; a missing name is a ValueError naming it);
  2. normalise: (x - mean) / scale clipped to +-clip, NaN -> 0, plus one 0/1 missing indicator
     per column that had NaN in the training rows (`normalise`, shared with training);
  3. a logit of P(bad) per head (pose, bearing, distance) from one of two model kinds:
     "trees", gradient-boosted trees (`rtnav.boosted_trees`, the paper's model type, fitted in
     JAX), which read the raw columns (NaN routed by each split); or "mlp", an ensemble of MLPs
     (`ReliabilityMLP`, flax) on the normalised inputs, the members' mean;
  4. per-head Platt scaling: P(bad) = sigmoid(a z + b), reliability = 1 - P(bad).

Checkpoints are orbax directories (`load_reliability`; the writer is
rtnav.train_reliability.checkpoint): an array tree (trees, or MLP parameters and normaliser;
Platt) and a JSON record of the format, the feature schema (names + version string), the
model kind and shape and a
SHA-256 digest of the arrays, so a checkpoint of another schema or a damaged one fails with
`SchemaMismatch` / `CheckpointError` instead of scoring garbage. This module must not import
rtnav.train_reliability (dependencies point one way): training imports the MLP and the
normalisation from here.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from rtnav.boosted_trees import TreeEnsemble, raw_scores
from rtnav.tracker_features import FEATURE_SCHEMA_VERSION

TRACKER_FEATURES_VERSION = FEATURE_SCHEMA_VERSION
"""Version string of the tracker's decision features (`decision_schema`), owned by
rtnav.tracker_features: old checkpoints are refused once it changes."""
CHECKPOINT_FORMAT = "rtnav-reliability-mlp"
CHECKPOINT_FORMAT_VERSION = 1
DEFAULT_CHECKPOINT = Path(__file__).with_name("reliability_model")
"""Where the committed trained default lives (absent until one is trained from collected data)."""
LOG_CHECKPOINT = Path(__file__).with_name("log_reliability_model")
"""The committed model for real logs' one-shot relocalisations: trained on simulated logs
(`rtnav reliability collect-logs`, the log's 180-beam sensor and the replay's decisions), never
on real rows; `rtnav logs replay` and the real-log benchmark score it on the logs."""


class SchemaMismatch(ValueError):
    """The checkpoint was trained on other features than the ones offered."""


class CheckpointError(ValueError):
    """A checkpoint is missing, unreadable, of another format, or its arrays are damaged."""


@dataclass(frozen=True)
class FeatureSchema:
    """Ordered feature names and the version string of the code that computes them."""

    names: tuple[str, ...]
    version: str

    def __post_init__(self) -> None:
        object.__setattr__(self, "names", tuple(str(n) for n in self.names))
        if not self.names:
            raise ValueError("a feature schema needs at least one feature name")
        if len(set(self.names)) != len(self.names):
            dup = sorted({n for n in self.names if self.names.count(n) > 1})
            raise ValueError(f"duplicate feature names in the schema: {dup[:5]}")
        if not isinstance(self.version, str) or not self.version:
            raise ValueError("a feature schema needs a non-empty version string")

    def fingerprint(self) -> str:
        """16 hex digits of SHA-256 over the version and the ordered names."""
        blob = json.dumps([self.version, list(self.names)]).encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    def to_dict(self) -> dict:
        names = list(self.names)
        return {"version": self.version, "names": names, "fingerprint": self.fingerprint()}

    @classmethod
    def from_dict(cls, d: dict) -> FeatureSchema:
        return cls(names=tuple(d["names"]), version=str(d["version"]))


def check_schema(trained: FeatureSchema, offered: FeatureSchema) -> None:
    """SchemaMismatch unless the versions agree and every trained name is offered."""
    if trained.version != offered.version:
        raise SchemaMismatch(
            f"reliability checkpoint was trained on feature schema version {trained.version!r}, "
            f"but the features offered are version {offered.version!r}; retrain the model"
        )
    missing = [n for n in trained.names if n not in set(offered.names)]
    if missing:
        raise SchemaMismatch(
            f"reliability checkpoint needs {len(missing)} feature(s) the schema lacks, "
            f"e.g. {missing[:5]}; retrain the model"
        )


def select_columns(features: jax.Array, names: tuple[str, ...], wanted: tuple[str, ...]):
    """Columns `wanted` of features [B, F] (named by names): [B, len(wanted)]."""
    names = tuple(names)
    if features.shape[-1] != len(names):
        raise ValueError(f"features have {features.shape[-1]} columns but {len(names)} names")
    if names == wanted:
        return features
    where = {n: i for i, n in enumerate(names)}
    missing = [n for n in wanted if n not in where]
    if missing:
        raise ValueError(
            f"the reliability model needs {len(missing)} feature(s) that are not among the "
            f"{len(names)} names given, e.g. {missing[:5]}"
        )
    return features[:, np.asarray([where[n] for n in wanted], np.int32)]


@struct.dataclass
class Normaliser:
    """Per-feature standardisation. mean, scale: [F]; missing: [M] int32 column indices that
    get a NaN indicator input; clip: bound on the standardised value (heavy tails, +-inf)."""

    mean: jax.Array
    scale: jax.Array
    missing: jax.Array
    clip: float = struct.field(pytree_node=False, default=8.0)

    @property
    def width(self) -> int:
        """Inputs of the MLP: F + M."""
        return int(self.mean.shape[0]) + int(self.missing.shape[0])


def normalise(norm: Normaliser, x: jax.Array) -> jax.Array:
    """features [B, F] float (NaN = missing) -> MLP inputs [B, F + M] float32."""
    x = jnp.asarray(x, jnp.float32)
    nan = jnp.isnan(x)
    z = jnp.clip((x - norm.mean) / norm.scale, -norm.clip, norm.clip)
    z = jnp.where(nan, 0.0, z)  # missing -> the training mean; the indicator says it was missing
    return jnp.concatenate([z, nan[:, norm.missing].astype(jnp.float32)], axis=-1)


class ReliabilityMLP(nn.Module):
    """Shared trunk, `outputs` logits: [B, D] -> [B, outputs]. The first three are P(bad) of
    the heads (pose, bearing, distance); any others are the auxiliary targets training used
    (error beyond other tolerances), unused at inference."""

    hidden: tuple[int, ...] = (64, 32)
    outputs: int = 3

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for width in self.hidden:
            x = nn.gelu(nn.Dense(width)(x))
        return nn.Dense(self.outputs)(x)


@struct.dataclass
class LearnedReliability:
    """Trained trees or MLP ensemble + per-head Platt scaling (pytree; schema and shapes are
    static).

    trees: a TreeEnsemble of the three heads (kind "trees"; params and normaliser None), or
    None and params: the flax parameter tree of `members` MLPs stacked on a leading axis
    [K, ...] (kind "mlp"; the ensemble's logit z of a head is the members' mean);
    platt_slope, platt_intercept: [3] (pose, bearing, distance) map z to
    P(bad) = sigmoid(a z + b).
    """

    params: dict | None
    normaliser: Normaliser | None
    platt_slope: jax.Array
    platt_intercept: jax.Array
    schema: FeatureSchema = struct.field(pytree_node=False)
    hidden: tuple[int, ...] = struct.field(pytree_node=False, default=(64, 32))
    outputs: int = struct.field(pytree_node=False, default=3)
    trees: TreeEnsemble | None = None

    @property
    def kind(self) -> str:
        return "mlp" if self.trees is None else "trees"

    @property
    def name(self) -> str:
        return f"learned_{self.kind}"

    @property
    def members(self) -> int:
        """MLPs in the ensemble (0 for trees)."""
        if self.params is None:
            return 0
        return int(jax.tree.leaves(self.params)[0].shape[0])

    def logits(self, features: jax.Array, names: tuple[str, ...]) -> jax.Array:
        """Uncalibrated logits of P(bad) [B, 3] (before Platt)."""
        x = select_columns(jnp.asarray(features), tuple(names), self.schema.names)
        if self.trees is not None:
            return raw_scores(self.trees, x)
        z = normalise(self.normaliser, x)
        net = ReliabilityMLP(self.hidden, self.outputs)
        per_member = jax.vmap(lambda p: net.apply({"params": p}, z)[:, :3])(self.params)
        return per_member.mean(axis=0)

    def score(self, features: jax.Array, names: tuple[str, ...]) -> jax.Array:
        """features [B, F] named by names -> reliabilities [B, 3] (pose, bearing, distance)."""
        z = self.logits(features, names)
        return jax.nn.sigmoid(-(self.platt_slope * z + self.platt_intercept))

    def p_bad(self, features: jax.Array, names: tuple[str, ...]) -> jax.Array:
        """Calibrated P(bad) [B, 3] = 1 - score, computed directly: in float32, 1 - score
        rounds every P(bad) below ~6e-8 to 0, and those ties would blur rankings."""
        z = self.logits(features, names)
        return jax.nn.sigmoid(self.platt_slope * z + self.platt_intercept)


# ----------------------------------------------------------------------------- checkpoints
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


def decision_schema(config=None) -> FeatureSchema:
    """The schema of the tracker's `RouteEstimate.features` for a TrackerConfig (default:
    rtnav.tracker_config.DEFAULT_TRACKER): what the collector writes and the tracker offers."""
    from rtnav.tracker_config import DEFAULT_TRACKER
    from rtnav.tracker_features import decision_names

    return FeatureSchema(decision_names(config or DEFAULT_TRACKER), TRACKER_FEATURES_VERSION)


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


def online_model(schema: FeatureSchema):
    """The reliability model of the online configuration: the committed trained default
    (checked against schema: a mismatch raises SchemaMismatch), or, while none is committed,
    `rtnav.reliability.HeuristicReliability` (its `name` says it is the stand-in)."""
    from rtnav.reliability import HeuristicReliability

    if not DEFAULT_CHECKPOINT.is_dir():
        return HeuristicReliability()
    return load_reliability(DEFAULT_CHECKPOINT, schema)


__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_FORMAT_VERSION",
    "DEFAULT_CHECKPOINT",
    "LOG_CHECKPOINT",
    "CheckpointError",
    "FeatureSchema",
    "LearnedReliability",
    "Normaliser",
    "ReliabilityMLP",
    "SchemaMismatch",
    "TRACKER_FEATURES_VERSION",
    "array_digest",
    "check_schema",
    "checkpoint_meta",
    "checkpoint_tree",
    "decision_schema",
    "load_default_reliability",
    "load_log_reliability",
    "load_reliability",
    "model_from_checkpoint",
    "normalise",
    "online_model",
    "select_columns",
]
