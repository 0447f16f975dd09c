"""Progress along the reversed route (rtnav.tracking.belief's continuous coordinate): the
Return direction at each anchor and, before a corner anchor, the edge arriving at it. All
directions are unit vectors in the anchor's own frame; memory: rtnav.memory.route_memory.RouteMemory
with poses [B, K, 3]."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from rtnav.kernels import pose2d
from rtnav.memory.route_memory import RouteMemory
from rtnav.tracking.belief_config import BeliefConfig


def return_direction(memory: RouteMemory) -> jax.Array:
    """[B, K, 2] unit Return direction at each anchor in its own frame: towards k - 1, or for
    anchor 0 away from anchor 1; (1, 0) where degenerate."""
    inv = pose2d.invert(memory.pose)
    prev = jnp.concatenate([memory.pose[:, :1], memory.pose[:, :-1]], axis=1)
    to_prev = pose2d.compose(inv, prev)[..., :2]
    from_next = -pose2d.compose(inv[:, :1], memory.pose[:, 1:2])[..., :2]  # anchor 0
    v = jnp.concatenate([from_next, to_prev[:, 1:]], axis=1)
    n = jnp.linalg.norm(v, axis=-1, keepdims=True)
    return jnp.where(n > 1e-6, v / jnp.where(n > 1e-6, n, 1.0), jnp.asarray([1.0, 0.0]))


def arrival_direction(memory: RouteMemory, min_edge: float) -> tuple[jax.Array, jax.Array]:
    """[B, K, 2] unit direction of the Return edge arriving at each anchor (from k + 1 to k)
    in the anchor's own frame, and [B, K] bool where it exists (k + 1 recorded, the edge at
    least min_edge m long)."""
    inv = pose2d.invert(memory.pose)
    nxt = jnp.concatenate([memory.pose[:, 1:], memory.pose[:, -1:]], axis=1)
    v = -pose2d.compose(inv, nxt)[..., :2]
    n = jnp.linalg.norm(v, axis=-1)
    k = memory.pose.shape[1]
    ok = (jnp.arange(k)[None, :] + 1 < memory.count[:, None]) & (n >= min_edge)
    return v / jnp.where(ok, n, 1.0)[..., None], ok


def progress_of(memory: RouteMemory, xy: jax.Array, config: BeliefConfig) -> jax.Array:
    """[B, K] progress of robots at xy [B, K, 2] (each in its anchor's frame): the projection
    on the Return direction at the anchor, or with config.progress_on_arrival_edge, for a
    robot before the anchor, on the edge arriving at it (see `progress_direction`)."""
    out = return_direction(memory)
    if not config.progress_on_arrival_edge:
        return jnp.sum(xy * out, axis=-1)
    arrive, ok = arrival_direction(memory, config.arrival_min_edge)
    # Past the anchor where the robot lies on the leaving side of the corner's bisector.
    past = ~ok | (jnp.sum(xy * (arrive + out), axis=-1) >= 0.0)
    return jnp.where(past, jnp.sum(xy * out, axis=-1), jnp.sum(xy * arrive, axis=-1))


def progress_direction(memory: RouteMemory, progress: jax.Array, config: BeliefConfig):
    """[B, K, 2] direction along which each hypothesis' motion advances its progress: the
    Return direction at the anchor, or with config.progress_on_arrival_edge the edge arriving
    at it while the hypothesis is before the anchor (progress < 0). At a corner the Return
    direction is the leaving edge's, on which a robot still arriving projects short of its
    true distance to the anchor (at 90 degrees, onto zero): it enters the anchor's cell,
    whose target is the anchor after, while still on its way to the corner."""
    out = return_direction(memory)
    if not config.progress_on_arrival_edge:
        return out
    arrive, ok = arrival_direction(memory, config.arrival_min_edge)
    return jnp.where((ok & (progress < 0.0))[..., None], arrive, out)
