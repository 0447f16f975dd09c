"""Feature vectors of the tracker: per registered candidate, and per decision.

`candidate_block` turns one `Registration` into a per-candidate vector built from its fields
(overlap, residuals, inliers, basin table, yaw-curve shape, point counts, estimate geometry).
It is the single place to call `rtnav.kernels.features.registration_features` once that
kernel exists (normals, degeneracy, localizability, Scan Context need the point sets, which
is why the block receives them).

`decision_names` lists the columns of `RouteEstimate.features`: the current ("cur_") and next
("next_") candidates' blocks, pair differences, tracker state, and the temporal windows.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from rtnav import feature_windows
from rtnav.kernels import pose2d
from rtnav.kernels.icp import Registration
from rtnav.tracker_config import TrackerConfig

_TOP = 4  # basins described per candidate (the paper's top 4)

_BLOCK = (
    "confidence", "quality", "inliers", "overlap", "median_residual", "accepted", "multimodal",
    "ratio", "margin", "basin_count", "yaw_entropy", "yaw_peak_width", "n_source", "n_target",
    "fitness", "rmse", "mean_residual", "iterations", "converged", "distance", "abs_bearing",
    "prior_dt", "prior_dyaw", "basin_spread_t", "basin_spread_r",
) + tuple(
    f"basin{k}_{f}" for k in range(_TOP)
    for f in ("score", "seeds", "overlap", "residual", "inliers")
) + tuple(
    f"basin{k}_{f}" for k in range(1, _TOP) for f in ("dx", "dy", "dtheta")
)  # fmt: skip

CANDIDATE_NAMES: tuple[str, ...] = _BLOCK
"""Column names of `candidate_block`."""

PAIR_NAMES = ("pair_dconfidence", "pair_doverlap", "pair_dquality", "pair_dresidual")

TRACKER_NAMES = (
    "reloc_confidence", "used_confidence", "used_overlap", "used_multimodal", "used_ratio",
    "used_is_next", "target_distance", "target_abs_bearing", "home_distance",
    "closure_dt", "closure_dbearing", "closure_failed", "rebuilt_cur", "rebuilt_next",
    "innovation_t", "innovation_r", "consistent", "pending", "localised", "recovering",
    "recovery_call", "fail_streak", "votes_recent", "votes_long", "self_similar",
    "has_next", "anchors_left",
)  # fmt: skip

WINDOW_KEYS = (
    "used_confidence", "used_overlap", "used_residual", "used_ratio", "target_distance",
    "innovation_t",
)  # fmt: skip


def decision_names(config: TrackerConfig) -> tuple[str, ...]:
    """Column names of `RouteEstimate.features` for this configuration."""
    return (
        tuple(f"cur_{n}" for n in CANDIDATE_NAMES)
        + tuple(f"next_{n}" for n in CANDIDATE_NAMES)
        + PAIR_NAMES
        + TRACKER_NAMES
        + feature_windows.names(WINDOW_KEYS, config.windows)
    )


def _at(x: jax.Array, seed: jax.Array) -> jax.Array:
    return jnp.take_along_axis(x, seed[..., None], axis=-1)[..., 0]


def _pad_basins(reg: Registration) -> Registration:
    """Basin tables padded to _TOP entries (an ICPConfig may report fewer)."""
    k = reg.basin_score.shape[-1]
    if k >= _TOP:
        return reg

    def pad(x, value=0):
        width = [(0, 0)] * x.ndim
        width[2] = (0, _TOP - k)
        return jnp.pad(x, width, constant_values=value)

    return reg.replace(
        basin_valid=pad(reg.basin_valid, False), basin_score=pad(reg.basin_score),
        basin_seeds=pad(reg.basin_seeds), basin_overlap=pad(reg.basin_overlap),
        basin_median_residual=pad(reg.basin_median_residual),
        basin_inliers=pad(reg.basin_inliers), basin_pose=pad(reg.basin_pose),
    )  # fmt: skip


def candidate_block(
    reg: Registration,
    chosen_pose: jax.Array,
    prior: jax.Array,
    chosen_inliers: jax.Array,
    chosen_overlap: jax.Array,
    chosen_median: jax.Array,
    confidence: jax.Array,
    quality: jax.Array,
    accepted: jax.Array,
    scan_mask: jax.Array,
    anchor_mask: jax.Array,
) -> jax.Array:
    """[B, C, len(CANDIDATE_NAMES)] float32 features of every registered candidate.

    chosen_pose, prior: [B, C, 3] (anchor in the scan frame); chosen_inliers, chosen_overlap,
    chosen_median (m), confidence, quality, accepted: [B, C] of the basin the tracker uses;
    scan_mask [B, P], anchor_mask [B, C, P'] (for point-based kernels; the Registration
    already counts the points).
    """
    del scan_mask, anchor_mask  # used once point-based kernels are wired in
    reg = _pad_basins(reg)
    f = jnp.float32
    best = reg.best_seed
    b0 = reg.basin_pose[..., :1, :]
    rel = reg.basin_pose[..., 1:, :] - b0  # [B, C, K-1, 3]
    rel = rel.at[..., 2].set(pose2d.wrap_angle(rel[..., 2]))
    vk = reg.basin_valid[..., 1:]
    rel = jnp.where(vk[..., None], rel, 0.0)
    spread_t = jnp.max(jnp.where(vk, jnp.hypot(rel[..., 0], rel[..., 1]), 0.0), axis=-1)
    spread_r = jnp.max(jnp.where(vk, jnp.abs(rel[..., 2]), 0.0), axis=-1)
    d_prior = chosen_pose - prior
    cols = [
        confidence, quality, chosen_inliers.astype(f), chosen_overlap, chosen_median,
        accepted.astype(f), reg.multimodal.astype(f),
        reg.ratio, reg.margin, reg.basin_count.astype(f), reg.yaw_entropy, reg.yaw_peak_width,
        reg.n_source.astype(f), jnp.broadcast_to(reg.n_target[:, None], best.shape).astype(f),
        _at(reg.fitness, best), _at(reg.rmse, best), _at(reg.mean_residual, best),
        _at(reg.iterations, best).astype(f), _at(reg.converged, best).astype(f),
        jnp.hypot(chosen_pose[..., 0], chosen_pose[..., 1]),
        jnp.abs(jnp.arctan2(chosen_pose[..., 1], chosen_pose[..., 0])),
        jnp.hypot(d_prior[..., 0], d_prior[..., 1]), jnp.abs(pose2d.wrap_angle(d_prior[..., 2])),
        spread_t, spread_r,
    ]  # fmt: skip
    for k in range(_TOP):
        cols += [
            reg.basin_score[..., k], reg.basin_seeds[..., k].astype(f), reg.basin_overlap[..., k],
            reg.basin_median_residual[..., k], reg.basin_inliers[..., k].astype(f),
        ]  # fmt: skip
    for k in range(_TOP - 1):
        cols += [rel[..., k, 0], rel[..., k, 1], rel[..., k, 2]]
    out = jnp.stack([jnp.asarray(c, f) for c in cols], axis=-1)
    return jnp.where(jnp.isfinite(out), out, 0.0)
