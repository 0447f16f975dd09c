"""The random streams of an evaluation's rows, derived from what each row is.

A row's key is a function of (run seed, episode id, configuration name, leg) only, and each
chunk's keys fold in the chunk index; nothing depends on the batch a row sits in, its position
there or the other rows. So batch size, device count, sharding, Ray sharding, resume and the
set of other configurations leave every row's draws unchanged.

    episode:  fold_in(PRNGKey(seed), episode_id)
    Outbound: fold_in(episode, OUTBOUND_STREAM)                (shared by every configuration)
    Return:   fold_in(fold_in(episode, name_id(configuration)), RETURN_STREAM)
    pilot j:  fold_in(episode, PILOT_STREAM + j)               (cohort selection only)
    chunk t:  split(fold_in(leg key, t), 3) -> (policy, body, LiDAR)

The leg key itself also draws the leg's start (the Outbound's first body state, scan and
policy state; the Return's policy reset), split apart from the chunk keys.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from rtnav.envs import row_keys

OUTBOUND_STREAM = 0
RETURN_STREAM = 1
PILOT_STREAM = 2
"""Cohort pilots (rtnav.evaluation.cohort.pilot_select): pilot j's Outbound runs on stream
PILOT_STREAM + j, independent of the evaluation's own Outbound."""


def name_id(name: str) -> int:
    """A configuration's stream id: CRC-32 of its name (uint32), stable across runs."""
    return zlib.crc32(name.encode("utf-8")) & 0xFFFFFFFF


def episode_keys(seed: int, episode_ids: Sequence[int]) -> jax.Array:
    """[n, 2] uint32 keys of episodes by id."""
    ids = np.asarray(episode_ids, np.int64)
    if ids.size and (ids.min() < 0 or ids.max() > 0xFFFFFFFF):
        raise ValueError("episode ids must be in [0, 2**32) to key their random streams")
    base = jnp.broadcast_to(jax.random.PRNGKey(seed), (ids.size, 2))
    return row_keys.fold_rows(base, jnp.asarray(ids.astype(np.uint32)))


def outbound_keys(episodes: jax.Array) -> jax.Array:
    """[n, 2] Outbound leg keys of episode keys [n, 2]."""
    return row_keys.fold_rows(episodes, OUTBOUND_STREAM)


def return_keys(episodes: jax.Array, names: Sequence[str]) -> jax.Array:
    """[n, 2] Return leg keys of rows with episode keys [n, 2] and configuration names [n]."""
    ids = jnp.asarray(np.array([name_id(n) for n in names], np.uint32))
    return row_keys.fold_rows(row_keys.fold_rows(episodes, ids), RETURN_STREAM)


def chunk_keys(keys: jax.Array, t) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(policy, body, LiDAR) keys [B, 2] of chunk t of legs keyed [B, 2]."""
    return row_keys.split_rows(row_keys.fold_rows(keys, t), 3)
