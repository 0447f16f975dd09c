"""Fixed-capacity voxel-grid downsampling of masked 2-D points.

Each occupied voxel (cells of `voxel` metres, keyed by (floor(y / voxel), floor(x / voxel)))
is represented by the centroid of its valid points. Output voxels are ordered by key (row ky,
then column kx), valid ones first. The centroid sums run over the voxel's points in a
canonical (x, y) order, so the output does not depend on input order or on masked points.

If more than `capacity` voxels are occupied, the kept subset is evenly strided through the
key order (voxel ranks floor(i * n / capacity), i = 0 .. capacity - 1), so coverage stays
spread over the whole scan rather than cut at one edge.

Coordinates must satisfy |x|, |y| < 2^31 * voxel (the keys are int32).
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp


@dataclass(frozen=True)
class VoxelConfig:
    """Paper defaults of the anchor and scan point sets (docs/method.md, "Route memory")."""

    voxel: float = 0.10
    """Voxel edge in metres."""
    capacity: int = 512
    """Maximum number of points kept (P)."""


DEFAULT_VOXEL = VoxelConfig()


def _segment_sum(start, values):
    """Inclusive segmented prefix sums of values [N, k]; a segment begins where start [N]."""

    def op(a, b):
        fa, va = a
        fb, vb = b
        return fa | fb, jnp.where(fb[..., None], vb, va + vb)

    return jax.lax.associative_scan(op, (start, values), axis=0)[1]


def _downsample_row(points, mask, voxel: float, capacity: int):
    n = mask.shape[0]
    x = jnp.where(mask, points[:, 0], 0.0)
    y = jnp.where(mask, points[:, 1], 0.0)
    kx = jnp.floor(x / voxel).astype(jnp.int32)
    ky = jnp.floor(y / voxel).astype(jnp.int32)
    inv = (~mask).astype(jnp.int32)
    inv, ky, kx, x, y = jax.lax.sort((inv, ky, kx, x, y), num_keys=5)
    same = (inv[1:] == inv[:-1]) & (ky[1:] == ky[:-1]) & (kx[1:] == kx[:-1])
    start = jnp.concatenate([jnp.ones(1, bool), ~same])
    end = jnp.concatenate([~same, jnp.ones(1, bool)]) & (inv == 0)
    vals = jnp.stack([x, y, jnp.ones_like(x)], axis=-1)
    sums = _segment_sum(start, vals)
    centroid = sums[:, :2] / sums[:, 2:3]
    n_vox = jnp.sum(end).astype(jnp.int32)
    where_end = jnp.nonzero(end, size=n, fill_value=n - 1)[0]
    i = jnp.arange(capacity, dtype=jnp.int32)
    rank = jnp.where(n_vox > capacity, (i * n_vox) // capacity, i)
    keep = rank < n_vox
    out = centroid[where_end[jnp.minimum(rank, n - 1)]]
    return jnp.where(keep[:, None], out, 0.0), keep


def voxel_downsample(
    points: jnp.ndarray,
    mask: jnp.ndarray,
    voxel: float = DEFAULT_VOXEL.voxel,
    capacity: int = DEFAULT_VOXEL.capacity,
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Voxel centroids of the valid points.

    points: [..., N, 2] metres; mask: [..., N] bool.
    Returns (points [..., capacity, 2] metres, 0 where invalid; mask [..., capacity] bool).
    """
    if points.ndim < 2 or points.shape[-1] != 2:
        raise ValueError(f"points must be [..., N, 2], got shape {points.shape}")
    if mask.shape != points.shape[:-1]:
        raise ValueError(f"mask must be {points.shape[:-1]}, got {mask.shape}")
    if not voxel > 0:
        raise ValueError(f"voxel must be > 0, got {voxel}")
    if capacity < 1:
        raise ValueError(f"capacity must be >= 1, got {capacity}")
    lead = points.shape[:-2]
    n = points.shape[-2]
    flat_p = points.reshape((-1, n, 2)).astype(jnp.float32)
    flat_m = mask.reshape((-1, n)).astype(bool)
    out, keep = jax.vmap(lambda p, m: _downsample_row(p, m, voxel, capacity))(flat_p, flat_m)
    return out.reshape(lead + (capacity, 2)), keep.reshape(lead + (capacity,))
