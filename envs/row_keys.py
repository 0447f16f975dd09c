"""Per-row PRNG keys: every random draw of a batched row comes from that row's own key.

A batch's consumers (bodies, the LiDAR, policies, odometry) take `keys`, either one key per
row ([B, 2] uint32 raw keys, or [B] typed keys) or a single key, which `per_row` splits into
one per row. The evaluation runner always passes per-row keys derived from what a row is
(seed, episode, configuration, leg, chunk), so a row's draws do not depend on the batch it sits
in, its position there, or the other rows.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def _typed(key: jax.Array) -> bool:
    return jnp.issubdtype(key.dtype, jax.dtypes.prng_key)


def is_single(key: jax.Array) -> bool:
    """True for one key (raw uint32 [2] or a typed scalar key), False for a batch of keys."""
    key = jnp.asarray(key) if not _typed(key) else key
    return key.ndim == (0 if _typed(key) else 1)


def per_row(key: jax.Array, batch: int) -> jax.Array:
    """keys for `batch` rows: a batch of keys is checked and returned as it is; a single key is
    split into `batch` keys (row i gets split(key, batch)[i])."""
    if not _typed(key):
        key = jnp.asarray(key)
    if is_single(key):
        return jax.random.split(key, batch)
    if key.shape[0] != batch:
        raise ValueError(f"got keys for {key.shape[0]} rows, the batch has {batch}")
    return key


def fold_rows(keys: jax.Array, data) -> jax.Array:
    """keys [B, ...] with `data` folded in: a scalar (the same for every row) or [B] ints."""
    data = jnp.asarray(data, jnp.uint32)
    if data.ndim == 0:
        return jax.vmap(lambda k: jax.random.fold_in(k, data))(keys)
    return jax.vmap(jax.random.fold_in)(keys, data)


def split_rows(keys: jax.Array, n: int) -> tuple[jax.Array, ...]:
    """n independent key batches [B, ...] from keys [B, ...] (row i's from row i's key)."""
    parts = jax.vmap(lambda k: jax.random.split(k, n))(keys)  # [B, n, ...]
    return tuple(parts[:, i] for i in range(n))


def normal(keys: jax.Array, shape: tuple[int, ...] = ()) -> jax.Array:
    """[B, *shape] standard normal draws, row i's from keys[i]."""
    return jax.vmap(lambda k: jax.random.normal(k, shape))(keys)


def uniform(keys: jax.Array, shape: tuple[int, ...] = ()) -> jax.Array:
    """[B, *shape] uniform [0, 1) draws, row i's from keys[i]."""
    return jax.vmap(lambda k: jax.random.uniform(k, shape))(keys)
