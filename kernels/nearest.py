"""Exact nearest neighbours within a radius, for many query points against one small target set.

Semantics (both methods, bit-identical): for every query q the target t with the smallest
float32 squared distance (qx - tx)^2 + (qy - ty)^2 among valid targets with that distance
<= radius^2; ties go to the lowest target index; no such target gives index -1.

Two formulations of the same brute force:

- ``"stream"`` (default) walks the valid targets in blocks of ``block`` with a running
  (min, argmin) per query, so each step is an elementwise pass over the queries that XLA
  vectorises, memory stays O(queries), and the trip count is the batch's largest valid target
  count rather than the padded capacity. Measured ~6 G pairs/s on 2 CPU cores.
- ``"dense"`` materialises [Q, P] distance tiles and reduces them (variadic min/argmin);
  ~0.8 G pairs/s on the same cores; kept as the reference formulation and for accelerators.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

# Coordinate given to invalid targets: far enough that its squared distance (~1e30) never
# passes a radius test, small enough to stay finite in float32.
_FAR = 1.0e15


def _threshold(radius: float) -> jnp.ndarray:
    """Smallest float32 strictly above radius^2, so `d2 < thr` means `d2 <= radius^2`."""
    r2 = jnp.float32(radius) * jnp.float32(radius)
    return jnp.nextafter(r2, jnp.float32(jnp.inf))


def nearest_stream(
    queries: jnp.ndarray,
    targets: jnp.ndarray,
    target_mask: jnp.ndarray,
    radius: float,
    block: int = 32,
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Exact radius-limited nearest neighbour by streaming over targets.

    queries: [B, Q, 2] metres; targets: [B, P, 2] metres; target_mask: [B, P] bool.
    Returns (d2 [B, Q] squared metres, +inf where unmatched; index [B, Q] int32, -1 unmatched).
    """
    b, p = target_mask.shape
    nblk = -(-p // block)
    pad = nblk * block - p
    tx = jnp.where(target_mask, targets[..., 0], _FAR)
    ty = jnp.where(target_mask, targets[..., 1], _FAR)
    if pad:
        tx = jnp.pad(tx, ((0, 0), (0, pad)), constant_values=_FAR)
        ty = jnp.pad(ty, ((0, 0), (0, pad)), constant_values=_FAR)
    # Valid targets first (stable, so index order is kept): the loop then stops after the
    # batch's largest valid count instead of the capacity.
    order = jnp.argsort(~jnp.pad(target_mask, ((0, 0), (0, pad))), axis=-1, stable=True)
    tx = jnp.take_along_axis(tx, order, axis=-1).reshape(b, nblk, block)
    ty = jnp.take_along_axis(ty, order, axis=-1).reshape(b, nblk, block)
    n_blocks = -(-jnp.max(jnp.sum(target_mask, axis=-1)) // block)
    qx = queries[..., 0]
    qy = queries[..., 1]
    thr = _threshold(radius)

    def body(k, carry):
        best, arg = carry
        bx = tx[:, k]
        by = ty[:, k]
        for u in range(block):  # unrolled: one fused elementwise pass per target
            d2 = (qx - bx[:, u : u + 1]) ** 2 + (qy - by[:, u : u + 1]) ** 2
            better = d2 < best
            best = jnp.where(better, d2, best)
            arg = jnp.where(better, k * block + u, arg)
        return best, arg

    init = (jnp.full(qx.shape, thr, jnp.float32), jnp.full(qx.shape, -1, jnp.int32))
    best, arg = jax.lax.fori_loop(0, n_blocks, body, init)
    matched = arg >= 0
    # Back to the caller's target indices; ties were already resolved in index order.
    index = jnp.where(matched, jnp.take_along_axis(order, jnp.maximum(arg, 0), axis=-1), -1)
    return jnp.where(matched, best, jnp.inf), index.astype(jnp.int32)


def _min_arg(a, b):
    better = (b[0] < a[0]) | ((b[0] == a[0]) & (b[1] < a[1]))
    return jnp.where(better, b[0], a[0]), jnp.where(better, b[1], a[1])


def nearest_dense(
    queries: jnp.ndarray,
    targets: jnp.ndarray,
    target_mask: jnp.ndarray,
    radius: float,
    tile: int = 512,
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Same contract as `nearest_stream`, computed on [B, tile, P] distance tiles."""
    b, q = queries.shape[:2]
    p = targets.shape[1]
    ntile = -(-q // tile)
    qpad = jnp.pad(queries, ((0, 0), (0, ntile * tile - q), (0, 0)))
    qpad = jnp.moveaxis(qpad.reshape(b, ntile, tile, 2), 1, 0)
    idx = jnp.broadcast_to(jnp.arange(p, dtype=jnp.int32), (b, tile, p))
    thr = _threshold(radius)

    def one(qt):
        d2 = (qt[..., 0, None] - targets[:, None, :, 0]) ** 2 + (
            qt[..., 1, None] - targets[:, None, :, 1]
        ) ** 2
        d2 = jnp.where(target_mask[:, None, :] & (d2 < thr), d2, jnp.inf)
        best, arg = jax.lax.reduce((d2, idx), (jnp.float32(jnp.inf), jnp.int32(p)), _min_arg, (2,))
        return best, jnp.where(jnp.isfinite(best), arg, -1)

    best, arg = jax.lax.map(one, qpad)
    best = jnp.moveaxis(best, 0, 1).reshape(b, ntile * tile)[:, :q]
    arg = jnp.moveaxis(arg, 0, 1).reshape(b, ntile * tile)[:, :q]
    return best, arg.astype(jnp.int32)


def nearest(
    queries: jnp.ndarray,
    targets: jnp.ndarray,
    target_mask: jnp.ndarray,
    radius: float,
    method: str = "stream",
    block: int = 32,
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Dispatches to one exact formulation; see the module docstring for the contract.

    block: targets per unrolled step of "stream" (a speed knob only; results are identical).
    """
    if method == "stream":
        return nearest_stream(queries, targets, target_mask, radius, block)
    if method == "dense":
        return nearest_dense(queries, targets, target_mask, radius)
    raise ValueError(f"unknown nearest-neighbour method {method!r}; use 'stream' or 'dense'")
