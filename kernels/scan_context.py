"""2-D Scan Context: polar occupancy (or height) descriptor, ring key, yaw by column shift.

Descriptor bins: `rings` equal rings out to `max_radius` metres by `sectors` equal sectors;
sector j covers bearings [-pi + j d, -pi + (j + 1) d), d = 2 pi / sectors. A bin holds 1 if a
valid point falls in it (occupancy) or the largest height of its points (when heights are
given); empty bins hold 0; points at or beyond `max_radius` are ignored.

Matching a scan with an anchor tries every column shift k: scan column j against anchor
column j - k. The similarity of a shift is the mean cosine over columns non-empty in both
(0 if none). A pose yaw psi (anchor frame in the scan frame) moves anchor bearing phi to scan
bearing phi + psi, so the best shift estimates psi = k d (wrapped to [-pi, pi)).
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
from flax import struct

from rtnav.kernels.pose2d import wrap_angle


@dataclass(frozen=True)
class ScanContextConfig:
    """Descriptor layout (docs/method.md, "Reliability model") and the agreement threshold
    (ours)."""

    rings: int = 20
    """Radial bins."""
    sectors: int = 60
    """Angular bins (6 deg each by default)."""
    max_radius: float = 6.0
    """Descriptor radius in metres."""
    agree_cosine: float = 0.5
    """A sector pair agrees at the best shift when its column cosine is at least this."""

    def __post_init__(self) -> None:
        if self.rings < 1 or self.sectors < 2:
            raise ValueError(f"need rings >= 1 and sectors >= 2, got {self.rings}, {self.sectors}")
        if not self.max_radius > 0:
            raise ValueError(f"max_radius must be > 0, got {self.max_radius}")


DEFAULT_SC = ScanContextConfig()


@struct.dataclass
class ScanContextMatch:
    """Scan-vs-anchor Scan Context comparison, every field [B, C]."""

    similarity: jnp.ndarray  # mean column cosine at the best shift, [0, 1]
    yaw: jnp.ndarray  # rad, yaw estimate of the anchor frame in the scan frame
    shift: jnp.ndarray  # int32 best column shift k
    agreeing: jnp.ndarray  # largest circular run of agreeing sectors / sectors, [0, 1]
    ring_key_distance: jnp.ndarray  # mean |ring key difference|, [0, 1] for occupancy


def descriptor(
    points: jnp.ndarray,
    mask: jnp.ndarray,
    heights: jnp.ndarray | None = None,
    cfg: ScanContextConfig = DEFAULT_SC,
) -> jnp.ndarray:
    """Scan Context of points [..., N, 2] metres (mask [..., N]) -> [..., rings, sectors].

    heights: optional [..., N] metres; bins then hold their largest height (>= 0 assumed).
    """
    if points.shape[-1] != 2 or mask.shape != points.shape[:-1]:
        raise ValueError(
            f"points [..., N, 2] and mask [..., N] expected, got {points.shape}, {mask.shape}"
        )
    r = jnp.hypot(points[..., 0], points[..., 1])
    bearing = jnp.arctan2(points[..., 1], points[..., 0])
    ring = jnp.floor(r / cfg.max_radius * cfg.rings).astype(jnp.int32)
    sector = jnp.floor((bearing + jnp.pi) / (2 * jnp.pi) * cfg.sectors).astype(jnp.int32)
    sector = jnp.clip(sector, 0, cfg.sectors - 1)  # bearing == pi after rounding
    ok = mask & (ring < cfg.rings)
    nbin = cfg.rings * cfg.sectors
    flat = jnp.where(ok, ring * cfg.sectors + sector, nbin)  # nbin = dropped
    value = jnp.ones(r.shape, jnp.float32) if heights is None else heights.astype(jnp.float32)
    lead = r.shape[:-1]
    flat2 = flat.reshape((-1, r.shape[-1]))
    val2 = jnp.where(ok, value, 0.0).reshape(flat2.shape)

    def one(f, v):
        return jnp.zeros(nbin, jnp.float32).at[f].max(v, mode="drop")

    out = jax.vmap(one)(flat2, val2)
    return out.reshape(lead + (cfg.rings, cfg.sectors))


def ring_key(desc: jnp.ndarray) -> jnp.ndarray:
    """Rotation-invariant ring key: mean of each ring over sectors, [..., rings]."""
    return jnp.mean(desc, axis=-1)


def _longest_run(a: jnp.ndarray) -> jnp.ndarray:
    """Longest circular run of True along the last axis (length n), in [0, n]."""
    n = a.shape[-1]
    b = jnp.concatenate([a, a], axis=-1)
    idx = jnp.arange(2 * n)
    last_false = jax.lax.cummax(jnp.where(b, -1, idx), axis=b.ndim - 1)
    return jnp.minimum(jnp.max(idx - last_false, axis=-1), n)


def match(
    scan_desc: jnp.ndarray, anchor_desc: jnp.ndarray, cfg: ScanContextConfig = DEFAULT_SC
) -> ScanContextMatch:
    """Compares scan descriptors [B, R, S] with candidate anchor descriptors [B, C, R, S]."""
    s = cfg.sectors
    norm_s = jnp.linalg.norm(scan_desc, axis=-2)  # [B, S]
    norm_a = jnp.linalg.norm(anchor_desc, axis=-2)  # [B, C, S]
    unit_s = scan_desc / jnp.where(norm_s > 0, norm_s, 1.0)[..., None, :]
    unit_a = anchor_desc / jnp.where(norm_a > 0, norm_a, 1.0)[..., None, :]
    k = jnp.arange(s)
    src_col = (jnp.arange(s)[None, :] - k[:, None]) % s  # [K, S]: anchor column for scan col j
    rolled = unit_a[..., src_col]  # [B, C, R, K, S]
    cos = jnp.einsum("brj,bcrkj->bckj", unit_s, rolled)  # [B, C, K, S]
    both = (norm_s[:, None, None, :] > 0) & (norm_a[..., src_col] > 0)  # [B, C, K, S]
    count = jnp.sum(both, axis=-1)
    sim = jnp.where(count > 0, jnp.sum(jnp.where(both, cos, 0.0), -1) / jnp.maximum(count, 1), 0.0)
    best = jnp.argmax(sim, axis=-1).astype(jnp.int32)  # ties to the smallest shift
    take = best[..., None, None]
    cos_b = jnp.take_along_axis(cos, take, axis=-2)[..., 0, :]
    both_b = jnp.take_along_axis(both, take, axis=-2)[..., 0, :]
    run = _longest_run(both_b & (cos_b >= cfg.agree_cosine))
    rk = jnp.mean(jnp.abs(ring_key(scan_desc)[:, None] - ring_key(anchor_desc)), axis=-1)
    return ScanContextMatch(
        similarity=jnp.take_along_axis(sim, best[..., None], -1)[..., 0],
        yaw=wrap_angle(best.astype(jnp.float32) * (2 * jnp.pi / s)),
        shift=best,
        agreeing=run.astype(jnp.float32) / s,
        ring_key_distance=rk,
    )
