"""SE(2) poses as (x, y, yaw) arrays: apply, compose, invert, wrap.

A pose [..., 3] = (x metres, y metres, yaw radians) maps points p of its own frame to the
parent frame as R(yaw) p + (x, y).
"""

from __future__ import annotations

import jax.numpy as jnp


def wrap_angle(a: jnp.ndarray) -> jnp.ndarray:
    """Angles in radians wrapped to [-pi, pi)."""
    return (a + jnp.pi) % (2.0 * jnp.pi) - jnp.pi


def apply(pose: jnp.ndarray, points: jnp.ndarray) -> jnp.ndarray:
    """Transforms points [..., N, 2] by pose [..., 3]: R(yaw) p + t, same units."""
    c = jnp.cos(pose[..., 2])[..., None]
    s = jnp.sin(pose[..., 2])[..., None]
    x = points[..., 0]
    y = points[..., 1]
    return jnp.stack([c * x - s * y + pose[..., 0:1], s * x + c * y + pose[..., 1:2]], axis=-1)


def compose(a: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
    """a o b: the pose of frame b's child expressed in a's parent frame. Shapes [..., 3]."""
    c = jnp.cos(a[..., 2])
    s = jnp.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return jnp.stack([x, y, wrap_angle(a[..., 2] + b[..., 2])], axis=-1)


def invert(a: jnp.ndarray) -> jnp.ndarray:
    """Inverse pose [..., 3]: compose(a, invert(a)) is the identity."""
    c = jnp.cos(a[..., 2])
    s = jnp.sin(a[..., 2])
    x = -(c * a[..., 0] + s * a[..., 1])
    y = -(-s * a[..., 0] + c * a[..., 1])
    return jnp.stack([x, y, wrap_angle(-a[..., 2])], axis=-1)
