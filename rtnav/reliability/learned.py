"""The trained reliability model at inference: feature schema, normalisation, MLP, Platt.

`LearnedReliability` implements `rtnav.reliability.guard.ReliabilityModel`: features [B, F] named by
`names` -> reliabilities [B, 3] = (r_pose, r_bearing, r_distance), each P(component within
tolerance). Per decision:
  1. select the checkpoint's feature columns by name (any order or superset of columns is
     accepted; a missing name is a ValueError naming it);
  2. normalise: (x - mean) / scale clipped to +-clip, NaN -> 0, plus one 0/1 missing indicator
     per column that had NaN in the training rows (`normalise`, shared with training);
  3. a logit of P(bad) per head (pose, bearing, distance) from one of two model kinds:
     "trees", gradient-boosted trees (`rtnav.reliability.boosted_trees`, the paper's model type,
     fitted in JAX), which read the raw columns (NaN routed by each split); or "mlp", an ensemble of
     MLPs (`ReliabilityMLP`, flax) on the normalised inputs, the members' mean;
  4. per-head Platt scaling: P(bad) = sigmoid(a z + b), reliability = 1 - P(bad).

Checkpoints (orbax directories: the arrays plus a JSON record of format, schema, model kind and
shape, and an array digest) are read by rtnav.reliability.checkpoint. This module must not
import rtnav.train_reliability (dependencies point one way): training imports the MLP and the
normalisation from here.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from rtnav.reliability.boosted_trees import TreeEnsemble, raw_scores


class SchemaMismatch(ValueError):
    """The checkpoint was trained on other features than the ones offered."""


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


__all__ = [
    "FeatureSchema",
    "LearnedReliability",
    "Normaliser",
    "ReliabilityMLP",
    "SchemaMismatch",
    "check_schema",
    "normalise",
    "select_columns",
]
