"""Exact nearest neighbours within a radius, for many query points against one small target set.

Semantics (both methods, bit-identical): for every query q the target t with the smallest
float32 squared distance (qx - tx)^2 + (qy - ty)^2 among valid targets with that distance
<= radius^2; ties go to the lowest target index; no such target gives index -1.

Two formulations of the same brute force:

- ``"stream"`` (default) walks the valid targets in blocks of ``block`` with a running
  (min, argmin) per query, so each step is an elementwise pass over the queries that XLA
  vectorises, memory stays O(queries), and the trip count is the batch's largest valid target
  count rather than the padded capacity; an order of magnitude faster on CPU cores than the
  [Q, P] broadcast formulations (benchmarks/results/icp_cpu.json). `nearest_stream_prefix` also
  skips queries past a valid prefix (the masked anchor points of ICP).

Tried and dropped: sorting queries and targets by x so that each chunk of queries visits only
the target blocks it can reach (exact, and it visits few blocks on room scans) was slower on
CPU cores, because XLA's CPU sort of the queries alone costs more than a whole streaming pass.
- ``"dense"`` materialises [Q, P] distance tiles and reduces them (variadic min/argmin);
  kept as the reference formulation.

On a GPU both are bound by memory traffic and kernel launches; `nearest_pallas.py` holds the
GPU formulation (one kernel that keeps its queries in registers).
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


def _prepare_targets(targets, target_mask, block: int):
    """Valid targets first (stable, so index order is kept) in blocks of `block`.

    Returns (tx, ty [B, nblk, block], order [B, nblk * block], n_blocks): the loop then stops
    after the batch's largest valid count instead of the capacity.
    """
    b, p = target_mask.shape
    nblk = -(-p // block)
    pad = nblk * block - p
    tx = jnp.where(target_mask, targets[..., 0], _FAR)
    ty = jnp.where(target_mask, targets[..., 1], _FAR)
    if pad:
        tx = jnp.pad(tx, ((0, 0), (0, pad)), constant_values=_FAR)
        ty = jnp.pad(ty, ((0, 0), (0, pad)), constant_values=_FAR)
    order = jnp.argsort(~jnp.pad(target_mask, ((0, 0), (0, pad))), axis=-1, stable=True)
    tx = jnp.take_along_axis(tx, order, axis=-1).reshape(b, nblk, block)
    ty = jnp.take_along_axis(ty, order, axis=-1).reshape(b, nblk, block)
    n_blocks = -(-jnp.max(jnp.sum(target_mask, axis=-1)) // block)
    return tx, ty, order, n_blocks


def _stream(qx, qy, tx, ty, n_blocks, thr, block: int):
    """Running (min d2, argmin) of queries [B, Q] over the first n_blocks target blocks."""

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
    return jax.lax.fori_loop(0, n_blocks, body, init)


def _finish(best, arg, order):
    matched = arg >= 0
    # Back to the caller's target indices; ties were already resolved in index order.
    flat = arg.reshape(arg.shape[0], -1)
    index = jnp.take_along_axis(order, jnp.maximum(flat, 0), axis=-1).reshape(arg.shape)
    return jnp.where(matched, best, jnp.inf), jnp.where(matched, index, -1).astype(jnp.int32)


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
    tx, ty, order, n_blocks = _prepare_targets(targets, target_mask, block)
    thr = _threshold(radius)
    best, arg = _stream(queries[..., 0], queries[..., 1], tx, ty, n_blocks, thr, block)
    return _finish(best, arg, order)


def nearest_stream_prefix(
    queries: jnp.ndarray,
    n_groups: jnp.ndarray,
    targets: jnp.ndarray,
    target_mask: jnp.ndarray,
    radius: float,
    block: int = 32,
    chunk: int = 16,
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """`nearest_stream` for grouped queries [B, G, M, 2] of which only groups < n_groups matter.

    Groups are processed `chunk` at a time and the loop stops after n_groups (a traced
    scalar), so padding groups cost nothing; groups >= n_groups are returned unmatched, the
    others exactly as `nearest_stream` would. ICP puts anchor point indices on G (valid points
    first) and candidates x seeds on M. Returns (d2, index), both [B, G, M].
    """
    b, g, m, _ = queries.shape
    nch = -(-g // chunk)
    q = jnp.pad(queries, ((0, 0), (0, nch * chunk - g), (0, 0), (0, 0)))
    qx = q[..., 0].reshape(b, nch, chunk * m)
    qy = q[..., 1].reshape(b, nch, chunk * m)
    tx, ty, order, n_blocks = _prepare_targets(targets, target_mask, block)
    thr = _threshold(radius)

    def outer(ci, carry):
        best_all, arg_all = carry
        best, arg = _stream(qx[:, ci], qy[:, ci], tx, ty, n_blocks, thr, block)
        return best_all.at[:, ci].set(best), arg_all.at[:, ci].set(arg)

    init = (jnp.full(qx.shape, thr, jnp.float32), jnp.full(qx.shape, -1, jnp.int32))
    n_chunks = jnp.minimum(-(-n_groups // chunk), nch)
    best, arg = jax.lax.fori_loop(0, n_chunks, outer, init)
    best = best.reshape(b, nch * chunk, m)[:, :g]
    arg = arg.reshape(b, nch * chunk, m)[:, :g]
    return _finish(best, arg, order)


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
