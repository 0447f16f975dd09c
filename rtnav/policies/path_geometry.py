"""Arc-length geometry of masked route polylines, shared by the embedded policies.

A route is `path [..., W, 2]` metres with `mask [..., W]` bool (valid waypoints may be any
subset; a segment counts when both its ends are valid). Arc length runs along the valid
segments only. All functions broadcast over leading axes and are jittable.
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Polyline:
    """Segments of a masked route, each [..., W-1] (start/direction [..., W-1, 2]).

    start: segment start points, m; delta: segment vectors, m; length: m (0 when invalid);
    cum: [..., W] arc length at each segment start (cum[..., -1] = total); valid: bool.
    """

    start: jnp.ndarray
    delta: jnp.ndarray
    length: jnp.ndarray
    cum: jnp.ndarray
    valid: jnp.ndarray

    @property
    def total(self) -> jnp.ndarray:
        """[...] route length, m."""
        return self.cum[..., -1]


def polyline(path: jnp.ndarray, mask: jnp.ndarray) -> Polyline:
    """Segments of path [..., W, 2] m with mask [..., W] (W >= 2)."""
    path = jnp.asarray(path, jnp.float32)
    mask = jnp.asarray(mask, bool)
    if path.ndim < 2 or path.shape[-1] != 2 or path.shape[-2] < 2:
        raise ValueError(f"path must be [..., W >= 2, 2], got shape {path.shape}")
    if mask.shape != path.shape[:-1]:
        raise ValueError(f"path_mask shape {mask.shape} does not match path {path.shape}")
    # Compact valid waypoints to the front so gaps in the mask do not create long jumps.
    order = jnp.argsort(~mask, axis=-1, stable=True)
    pts = jnp.take_along_axis(path, order[..., None], axis=-2)
    ok = jnp.take_along_axis(mask, order, axis=-1)
    valid = ok[..., :-1] & ok[..., 1:]
    delta = jnp.where(valid[..., None], pts[..., 1:, :] - pts[..., :-1, :], 0.0)
    length = jnp.linalg.norm(delta, axis=-1)
    zero = jnp.zeros_like(length[..., :1])
    cum = jnp.concatenate([zero, jnp.cumsum(length, axis=-1)], axis=-1)
    return Polyline(start=pts[..., :-1, :], delta=delta, length=length, cum=cum, valid=valid)


def point_at(line: Polyline, s: jnp.ndarray) -> jnp.ndarray:
    """Point at arc length s [...] m (clipped to [0, total]) -> [..., 2] m."""
    s = jnp.clip(jnp.asarray(s, jnp.float32), 0.0, line.total)
    n = line.length.shape[-1]
    # Last valid segment starting at or before s; invalid (padded) segments have zero length.
    starts = jnp.where(line.valid, line.cum[..., :-1], jnp.inf)
    j = jnp.clip(jnp.sum(starts <= s[..., None], axis=-1) - 1, 0, n - 1)
    a = jnp.take_along_axis(line.start, j[..., None, None], axis=-2)[..., 0, :]
    d = jnp.take_along_axis(line.delta, j[..., None, None], axis=-2)[..., 0, :]
    ln = jnp.take_along_axis(line.length, j[..., None], axis=-1)[..., 0]
    c = jnp.take_along_axis(line.cum, j[..., None], axis=-1)[..., 0]
    frac = jnp.clip((s - c) / jnp.maximum(ln, 1e-9), 0.0, 1.0)
    return a + frac[..., None] * d


def project(
    line: Polyline, point: jnp.ndarray, s_min: jnp.ndarray, s_max: jnp.ndarray
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Closest route point to point [..., 2] among arc lengths in [s_min, s_max] [...].

    Returns (s [...] m, distance [...] m). A window containing no route returns s_min clipped
    to the route and its distance.
    """
    point = jnp.asarray(point, jnp.float32)
    s_min = jnp.asarray(s_min, jnp.float32)
    s_max = jnp.asarray(s_max, jnp.float32)
    rel = point[..., None, :] - line.start
    len2 = jnp.maximum(line.length**2, 1e-12)
    t = jnp.sum(rel * line.delta, axis=-1) / len2
    s_seg = line.cum[..., :-1] + jnp.clip(t, 0.0, 1.0) * line.length
    # Restrict each segment to the window; a segment outside it is skipped.
    lo = jnp.maximum(line.cum[..., :-1], s_min[..., None])
    hi = jnp.minimum(line.cum[..., 1:], s_max[..., None])
    inside = line.valid & (lo <= hi)
    s_seg = jnp.clip(s_seg, lo, hi)
    frac = (s_seg - line.cum[..., :-1]) / jnp.maximum(line.length, 1e-9)
    foot = line.start + frac[..., None] * line.delta
    gap = jnp.where(inside, jnp.linalg.norm(point[..., None, :] - foot, axis=-1), jnp.inf)
    best = jnp.argmin(gap, axis=-1)
    s = jnp.take_along_axis(s_seg, best[..., None], axis=-1)[..., 0]
    dist = jnp.take_along_axis(gap, best[..., None], axis=-1)[..., 0]
    none = ~jnp.any(inside, axis=-1)
    s_fallback = jnp.clip(s_min, 0.0, line.total)
    s = jnp.where(none, s_fallback, s)
    dist = jnp.where(none, jnp.linalg.norm(point - point_at(line, s_fallback), axis=-1), dist)
    return s, dist


def end_direction(line: Polyline) -> jnp.ndarray:
    """Unit direction [..., 2] of the route's last non-empty segment (+x if none)."""
    n = line.length.shape[-1]
    idx = jnp.arange(n)
    last = jnp.max(jnp.where(line.length > 1e-6, idx, -1), axis=-1)
    d = jnp.take_along_axis(line.delta, jnp.clip(last, 0)[..., None, None], axis=-2)[..., 0, :]
    ln = jnp.linalg.norm(d, axis=-1, keepdims=True)
    unit = jnp.where(ln > 1e-6, d / jnp.maximum(ln, 1e-9), jnp.array([1.0, 0.0], jnp.float32))
    return jnp.where((last >= 0)[..., None], unit, jnp.array([1.0, 0.0], jnp.float32))


def body_bearing(pose: jnp.ndarray, target: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Bearing (rad, + left, in [-pi, pi)) and distance (m) of target [..., 2] seen from
    pose [..., 3] (x, y, yaw)."""
    d = target - pose[..., :2]
    bearing = jnp.arctan2(d[..., 1], d[..., 0]) - pose[..., 2]
    bearing = (bearing + jnp.pi) % (2.0 * jnp.pi) - jnp.pi
    return bearing, jnp.linalg.norm(d, axis=-1)
