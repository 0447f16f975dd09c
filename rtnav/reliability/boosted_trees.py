"""Gradient-boosted trees at inference: fixed-depth trees stored as arrays, scored in JAX.

Every tree is a complete binary tree of depth D in heap order (node i has children 2i+1 and
2i+2; the 2^D leaves follow the 2^D - 1 internal nodes). An internal node sends a row right
when its feature is > the node's threshold, or, for a missing (NaN) value, when the node's
`nan_right` flag says so; a node that did not split has threshold +inf and sends everything
left. One ensemble per head (pose, bearing, distance); the raw score of a head is its base
score plus the sum of its trees' leaf values (a logit of P(bad)).

The fitting lives in rtnav.train_reliability.gbdt_fit; this module only stores and scores.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class TreeEnsemble:
    """Boosted trees of H heads, T trees each, depth D (pytree of arrays).

    feature: [H, T, 2^D - 1] int32 column of each internal node (in the model's columns);
    threshold: [H, T, 2^D - 1] float32 (x <= threshold goes left; +inf: no split);
    nan_right: [H, T, 2^D - 1] bool, where a missing value goes;
    leaf: [H, T, 2^D] float32 values added to the raw score; base: [H] float32 initial score.
    """

    feature: jax.Array
    threshold: jax.Array
    nan_right: jax.Array
    leaf: jax.Array
    base: jax.Array

    @property
    def depth(self) -> int:
        return int(self.leaf.shape[-1]).bit_length() - 1

    @property
    def trees(self) -> int:
        return int(self.leaf.shape[1])


def tree_values(x: jax.Array, feature, threshold, nan_right, leaf) -> jax.Array:
    """One tree's leaf values [B] for rows x [B, F] float32: feature, threshold, nan_right
    [2^D - 1] and leaf [2^D] in heap order."""
    internal = feature.shape[-1]
    node = jnp.zeros(x.shape[0], jnp.int32)
    for _ in range(int(leaf.shape[-1]).bit_length() - 1):
        v = jnp.take_along_axis(x, feature[node][:, None], axis=1)[:, 0]
        right = jnp.where(jnp.isnan(v), nan_right[node], v > threshold[node])
        node = 2 * node + 1 + right.astype(jnp.int32)
    return leaf[node - internal]


def raw_scores(ens: TreeEnsemble, x: jax.Array) -> jax.Array:
    """x [B, F] float (NaN = missing, columns in the ensemble's order) -> raw scores [B, H]."""
    x = jnp.asarray(x, jnp.float32)
    per_tree = jax.vmap(jax.vmap(lambda *t: tree_values(x, *t)))(
        ens.feature, ens.threshold, ens.nan_right, ens.leaf
    )  # [H, T, B]
    return (per_tree.sum(axis=1) + ens.base[:, None]).T


__all__ = ["TreeEnsemble", "raw_scores", "tree_values"]
