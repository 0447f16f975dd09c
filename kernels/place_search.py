"""Batched place recognition over Scan Context descriptors (`scan_context.descriptor`).

For R query descriptors and K anchor descriptors ([.., rings, sectors]), with a mask [R, K] of
the anchors each query may use:

1. Ring-key pre-filter: the mean |ring key difference| (`scan_context.ring_key`, rotation
   invariant) of every (query, anchor) pair; the `prefilter` closest eligible anchors of each
   query go on.
2. Full Scan Context similarity with the yaw shift (`shifted_similarity`): for every column
   shift k, the mean over columns non-empty in both of the cosine of query column j with
   anchor column j - k, the best shift's similarity and yaw, exactly as
   `scan_context.match` defines them (ties to the smallest shift), computed as one
   contraction per shift over the unit columns (an empty column's unit vector is zero, so
   the sum of cosines over all columns is the sum over the columns non-empty in both).
3. The `top` eligible anchors of highest similarity, best first (index -1: fewer eligible).

Yaw: the anchor frame in the query frame, k * 2 pi / sectors wrapped to [-pi, pi).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp

from rtnav.kernels.pose2d import wrap_angle
from rtnav.kernels.scan_context import ring_key


@dataclass(frozen=True)
class PlaceSearchConfig:
    """Descriptor layout and search sizes of the real-log replay's place recognition."""

    rings: int = 20
    """Radial bins of the descriptor."""
    sectors: int = 60
    """Angular bins (6 deg each)."""
    max_radius: float = 16.0
    """m, the descriptor's radius (the replay's scans reach 20 m)."""
    prefilter: int = 128
    """Anchors per query kept by the ring-key pre-filter (>= the anchors: exhaustive)."""
    top: int = 12
    """Anchors per query returned by the full Scan Context search."""
    chunk: int = 32
    """Queries per compiled search call."""

    def __post_init__(self) -> None:
        if self.rings < 1 or self.sectors < 2 or not self.max_radius > 0:
            raise ValueError("PlaceSearchConfig needs rings >= 1, sectors >= 2, max_radius > 0")
        if self.prefilter < 1 or self.top < 1 or self.chunk < 1:
            raise ValueError("PlaceSearchConfig needs prefilter, top and chunk >= 1")


DEFAULT_PLACE = PlaceSearchConfig()


def _unit_columns(desc: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """(columns scaled to unit norm [.., R, S] (zero where empty), non-empty [.., S])."""
    norm = jnp.linalg.norm(desc, axis=-2)
    return desc / jnp.where(norm > 0, norm, 1.0)[..., None, :], norm > 0


def shifted_similarity(query: jnp.ndarray, anchors: jnp.ndarray) -> tuple[jnp.ndarray, ...]:
    """Scan Context similarity at the best column shift of query [B, R, S] against anchors
    [B, C, R, S]: (similarity [B, C], shift [B, C] int32, yaw [B, C] rad)."""
    s = query.shape[-1]
    uq, oq = _unit_columns(query)
    ua, oa = _unit_columns(anchors)
    k = jnp.arange(s)
    # Query column (m + k) % S meets anchor column m at shift k.
    cols = (jnp.arange(s)[None, :] + k[:, None]) % s  # [K, S]
    rolled = uq[..., cols]  # [B, R, K, S]
    num = jnp.einsum("brkm,bcrm->bck", rolled, ua)
    count = jnp.einsum("bkm,bcm->bck", oq[..., cols].astype(jnp.float32), oa.astype(jnp.float32))
    sim = jnp.where(count > 0, num / jnp.maximum(count, 1.0), 0.0)
    best = jnp.argmax(sim, axis=-1).astype(jnp.int32)
    value = jnp.take_along_axis(sim, best[..., None], -1)[..., 0]
    return value, best, wrap_angle(best.astype(jnp.float32) * (2 * jnp.pi / s))


def ring_key_distance(query: jnp.ndarray, anchors: jnp.ndarray) -> jnp.ndarray:
    """Mean |ring key difference| of queries [Q, R, S] and anchors [K, R, S]: [Q, K]."""
    return jnp.mean(jnp.abs(ring_key(query)[:, None] - ring_key(anchors)[None]), axis=-1)


@partial(jax.jit, static_argnames=("prefilter", "top"))
def search(
    query: jnp.ndarray, anchors: jnp.ndarray, eligible: jnp.ndarray, prefilter: int, top: int
) -> tuple[jnp.ndarray, jnp.ndarray, jnp.ndarray]:
    """Queries [Q, R, S] against anchors [K, R, S] (eligible [Q, K] bool): (index [Q, top]
    int32 best first, -1 where fewer anchors are eligible; similarity [Q, top]; yaw [Q, top]
    rad). See the module docstring."""
    q, k = eligible.shape
    p = min(prefilter, k)
    t = min(top, p)
    rk = jnp.where(eligible, ring_key_distance(query, anchors), jnp.inf)
    neg, pre = jax.lax.top_k(-rk, p)  # [Q, P], closest ring keys first
    ok = jnp.isfinite(neg)
    sim, _, yaw = shifted_similarity(query, anchors[pre])
    score = jnp.where(ok, sim, -jnp.inf)
    val, pos = jax.lax.top_k(score, t)
    idx = jnp.take_along_axis(pre, pos, axis=1)
    good = jnp.isfinite(val)
    index = jnp.where(good, idx, -1).astype(jnp.int32)
    sim_t = jnp.where(good, val, 0.0)
    yaw_t = jnp.where(good, jnp.take_along_axis(yaw, pos, axis=1), 0.0)
    pad = top - t
    if pad:
        index = jnp.pad(index, ((0, 0), (0, pad)), constant_values=-1)
        sim_t = jnp.pad(sim_t, ((0, 0), (0, pad)))
        yaw_t = jnp.pad(yaw_t, ((0, 0), (0, pad)))
    return index, sim_t, yaw_t
