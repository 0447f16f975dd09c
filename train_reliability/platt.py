"""Platt scaling per head: P(bad) = sigmoid(a z + b) fitted to held-out logits z.

Maximum likelihood by Newton's method on the two parameters of each head (vmapped over
heads, a fixed number of steps), with a tiny ridge so separable data stays finite. Each step
takes the best of a fixed ladder of step lengths along the Newton direction (0 included), so
the loss never rises: plain Newton from (1, 0) can overshoot and settle far from the optimum
when most logits sit deep in one tail (boosted trees put ~70% of the distance head's rows
near -10), which once left a head at slope 3.9 where the optimum is 0.56.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

RIDGE = 1e-6  # per-row scale of the L2 penalty on (a, b): negligible unless separable
STEPS = 60
STEP_LENGTHS = (1.0, 0.5, 0.25, 0.125, 0.0625, 0.03125, 0.0)


def _fit_one(z: jax.Array, y: jax.Array, w: jax.Array) -> jax.Array:
    """z, y, w: [N] -> (a, b)."""
    x = jnp.stack([z, jnp.ones_like(z)], axis=-1)  # [N, 2]
    total = jnp.sum(w)
    lengths = jnp.asarray(STEP_LENGTHS, z.dtype)

    def loss(theta):  # [..., 2] -> [...]
        t = theta @ x.T
        nll = jnp.sum(w * (jnp.logaddexp(0.0, t) - y * t), axis=-1) / total
        return nll + 0.5 * RIDGE * jnp.sum(theta * theta, axis=-1)

    def step(theta, _):
        p = jax.nn.sigmoid(x @ theta)
        grad = x.T @ (w * (p - y)) / total + RIDGE * theta
        hess = (x.T * (w * p * (1 - p))) @ x / total + RIDGE * jnp.eye(2)
        delta = jnp.linalg.solve(hess, grad)
        delta = jnp.where(jnp.isfinite(delta), delta, grad)  # singular: gradient direction
        trial = theta[None] - lengths[:, None] * delta[None]  # [L, 2]
        return trial[jnp.argmin(loss(trial))], None

    theta, _ = jax.lax.scan(step, jnp.array([1.0, 0.0], z.dtype), None, length=STEPS)
    return theta


@jax.jit
def _fit(z: jax.Array, y: jax.Array, w: jax.Array) -> jax.Array:
    return jax.vmap(_fit_one, in_axes=(1, 1, None))(z, y, w)


def fit_platt(
    logits: np.ndarray, bad: np.ndarray, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """logits [N, H] (held-out model logits of P(bad)), bad [N, H] bool, weights [N] or None
    -> (slope [H], intercept [H]) float32."""
    z = np.asarray(logits, np.float32)
    y = np.asarray(bad, np.float32)
    if z.ndim != 2 or z.shape != y.shape:
        raise ValueError(f"logits and labels must be the same [N, H], got {z.shape}, {y.shape}")
    if not np.isfinite(z).all():
        raise ValueError("Platt scaling needs finite logits")
    w = np.ones(len(z), np.float32) if weights is None else np.asarray(weights, np.float32)
    theta = np.asarray(_fit(jnp.asarray(z), jnp.asarray(y), jnp.asarray(w)))
    return theta[:, 0].astype(np.float32), theta[:, 1].astype(np.float32)


def apply_platt(logits: np.ndarray, slope: np.ndarray, intercept: np.ndarray) -> np.ndarray:
    """Calibrated P(bad) [N, H] (NumPy, for offline evaluation)."""
    t = np.asarray(slope) * np.asarray(logits, np.float64) + np.asarray(intercept)
    return 1.0 / (1.0 + np.exp(-t))


__all__ = ["apply_platt", "fit_platt"]
