"""Seed clustering into pose basins and the per-candidate statistics derived from them.

Basins are built greedily: the highest-scoring unassigned seed (score > 0; ties to the lowest
seed index) leads a new basin, and every unassigned seed whose final pose lies within
`basin_translation` metres and `basin_rotation_deg` degrees of that leader joins it. Basins
are therefore numbered by decreasing leader score; seeds with score 0 join no basin.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from rtnav.kernels.icp_config import ICPConfig
from rtnav.kernels.pose2d import wrap_angle


def cluster(
    pose: jnp.ndarray, score: jnp.ndarray, cfg: ICPConfig
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Greedy leader clustering.

    pose: [..., S, 3] final seed poses; score: [..., S] seed scores.
    Returns (label [..., S] int32 basin index or -1, leader [..., S] int32 seed index of basin
    k's leader or -1 where basin k does not exist).
    """
    s = score.shape[-1]
    max_rot = jnp.deg2rad(jnp.float32(cfg.basin_rotation_deg))

    def body(k, carry):
        label, leader = carry
        eligible = (score > 0) & (label < 0)
        lead = jnp.argmax(jnp.where(eligible, score, -jnp.inf), axis=-1)
        has = jnp.any(eligible, axis=-1)
        lp = jnp.take_along_axis(pose, lead[..., None, None], axis=-2)  # [..., 1, 3]
        dt = jnp.hypot(pose[..., 0] - lp[..., 0], pose[..., 1] - lp[..., 1])
        dr = jnp.abs(wrap_angle(pose[..., 2] - lp[..., 2]))
        join = eligible & has[..., None] & (dt <= cfg.basin_translation) & (dr <= max_rot)
        label = jnp.where(join, k, label)
        leader = leader.at[..., k].set(jnp.where(has, lead, -1).astype(jnp.int32))
        return label, leader

    init = (jnp.full(score.shape, -1, jnp.int32), jnp.full(score.shape, -1, jnp.int32))
    return jax.lax.fori_loop(0, s, body, init)


def yaw_curve(score: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Shape of the score-over-seeds curve.

    score: [..., S]. Returns (entropy [...]: Shannon entropy of score / sum(score) divided by
    log S, in [0, 1], 1 when every score is 0; peak_width [...]: fraction of seeds scoring at
    least half the best score, 1 when every score is 0).
    """
    s = score.shape[-1]
    total = jnp.sum(score, axis=-1, keepdims=True)
    p = jnp.where(total > 0, score / jnp.where(total > 0, total, 1.0), 1.0 / s)
    plogp = jnp.where(p > 0, p * jnp.log(jnp.where(p > 0, p, 1.0)), 0.0)
    entropy = -jnp.sum(plogp, axis=-1) / jnp.log(jnp.float32(max(s, 2)))
    best = jnp.max(score, axis=-1, keepdims=True)
    width = jnp.mean((score >= 0.5 * best).astype(jnp.float32), axis=-1)
    return entropy, width
