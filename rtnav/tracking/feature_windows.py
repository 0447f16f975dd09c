"""Causal temporal windows over a few per-attempt features, in fixed-size ring buffers.

Each row keeps its last L values of n key features, most recent first (index 0 = this
attempt). Over the last w attempts (w in the configured windows, fewer if fewer exist) the
statistics are: delta (newest - oldest in the window), mean, std (population) and the OLS
slope of value against attempt number (units per attempt). With fewer than two values in a
window, delta, std and slope are 0.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

STATS = ("delta", "mean", "std", "slope")


@struct.dataclass
class FeatureWindows:
    """values: [B, L, n] most recent first; count: [B] int32 values pushed (saturates at L)."""

    values: jax.Array
    count: jax.Array


def init_windows(batch: int, keys: int, length: int) -> FeatureWindows:
    """Empty rings of `length` attempts for `keys` features."""
    if length < 2 or keys < 1:
        raise ValueError(f"windows need length >= 2 and keys >= 1, got {length}, {keys}")
    return FeatureWindows(
        values=jnp.zeros((batch, length, keys), jnp.float32),
        count=jnp.zeros((batch,), jnp.int32),
    )


def push(w: FeatureWindows, x: jax.Array, rows: jax.Array | None = None) -> FeatureWindows:
    """Appends x [B, n] as the most recent attempt on rows [B] bool (None: all)."""
    x = jnp.asarray(x, jnp.float32)
    if x.shape != (w.values.shape[0], w.values.shape[2]):
        raise ValueError(f"x must be {(w.values.shape[0], w.values.shape[2])}, got {x.shape}")
    length = w.values.shape[1]
    values = jnp.concatenate([x[:, None], w.values[:, :-1]], axis=1)
    count = jnp.minimum(w.count + 1, length)
    if rows is not None:
        rows = jnp.asarray(rows, bool)
        values = jnp.where(rows[:, None, None], values, w.values)
        count = jnp.where(rows, count, w.count)
    return FeatureWindows(values=values, count=count)


def stats(w: FeatureWindows, windows: tuple[int, ...]) -> jax.Array:
    """[B, n * len(windows) * 4], ordered key-major, then window, then STATS."""
    length = w.values.shape[1]
    if max(windows) > length:
        raise ValueError(f"window {max(windows)} exceeds the ring length {length}")
    age = jnp.arange(length, dtype=jnp.float32)
    out = []
    for size in windows:
        m = jnp.minimum(w.count, size)  # [B] values in this window
        valid = (age[None, :] < m[:, None]).astype(jnp.float32)[..., None]  # [B, L, 1]
        nf = jnp.maximum(m.astype(jnp.float32), 1.0)[:, None]
        v = w.values
        mean = jnp.sum(v * valid, axis=1) / nf
        var = jnp.sum(((v - mean[:, None]) ** 2) * valid, axis=1) / nf
        oldest = jnp.take_along_axis(v, jnp.maximum(m - 1, 0)[:, None, None], axis=1)[:, 0]
        delta = v[:, 0] - oldest
        t = -age[None, :, None]  # attempt number relative to now
        tm = jnp.sum(t * valid, axis=1) / nf
        sxx = jnp.sum(((t - tm[:, None]) ** 2) * valid, axis=1)
        sxy = jnp.sum((t - tm[:, None]) * (v - mean[:, None]) * valid, axis=1)
        slope = jnp.where(sxx > 0, sxy / jnp.where(sxx > 0, sxx, 1.0), 0.0)
        two = (m >= 2)[:, None]
        out.append(
            jnp.stack(
                [jnp.where(two, delta, 0.0), mean, jnp.sqrt(var), jnp.where(two, slope, 0.0)],
                axis=-1,
            )
        )  # [B, n, 4]
    full = jnp.stack(out, axis=2)  # [B, n, W, 4]
    return full.reshape(full.shape[0], -1)


def names(keys: tuple[str, ...], windows: tuple[int, ...]) -> tuple[str, ...]:
    """Column names of `stats`, e.g. 'used_confidence_w8_slope'."""
    return tuple(f"{k}_w{s}_{st}" for k in keys for s in windows for st in STATS)
