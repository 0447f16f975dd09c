"""One fixed, named feature vector per (row, candidate) of a relocalisation attempt.

`registration_features` flattens an ICP `Registration`, the localizability of the anchor and
of the current scan, and the Scan Context match into values [B, C, F] float32 with names
`FEATURE_NAMES` (F = len(FEATURE_NAMES)). Temporal windows are added later from ring buffers;
this vector is a pure function of one attempt. "Best" = the best-scoring seed; basin k = the
k-th basin by leader score (k = 0..3); basin deltas are basin k's leader pose minus basin 0's.
Missing basins give zeros (residual: the correspondence radius). The pair partner of
candidate 0 is candidate 1 and of every other candidate is candidate 0 (current vs next);
with one candidate the pair differences are 0.

| name | meaning | units |
|---|---|---|
| confidence | min(1, overlap * max(0, 1 - median/0.45) * 1.5) at the best seed | 1 |
| score | best seed score, overlap * max(0, 1 - median/0.45) * sqrt(inliers) | sqrt(points) |
| overlap | best inliers / min(anchor points, scan points) | 1 |
| fitness | best inliers / anchor points | 1 |
| inliers | best seed correspondences within 0.45 m | points |
| sqrt_inliers | sqrt(inliers) | sqrt(points) |
| rmse | best seed inlier RMS distance | m |
| mean_residual | best seed mean inlier distance | m |
| median_residual | best seed median inlier distance | m |
| iterations | pose updates of the best seed | count |
| converged | best seed converged (1) or not (0) | 1 |
| pose_x, pose_y | anchor origin in the scan (body) frame, best seed | m |
| pose_yaw | anchor yaw in the scan frame, best seed | rad |
| distance | hypot(pose_x, pose_y): estimated distance to the anchor | m |
| bearing | atan2(pose_y, pose_x): bearing of the anchor from the robot | rad |
| n_source, n_target | valid anchor / scan points | points |
| point_ratio | n_source / max(n_target, 1) | 1 |
| seed_converged_frac | fraction of seeds that converged | 1 |
| seed_mean_iterations | mean pose updates over seeds | count |
| seed_score_mean, seed_score_std | mean / std of the seed scores | sqrt(points) |
| basin_count | basins of seeds (<= 0.35 m and <= 20 deg of a leader) | count |
| near_ties | basins scoring >= 0.85 x the best basin | count |
| basin_ratio | second / best basin score | 1 |
| basin_margin | best - second basin score | sqrt(points) |
| multimodal | high-confidence multimodal flag (docs/method.md) | 1 |
| second_dt | translation between the best two basins (0 if one) | m |
| second_dyaw | abs yaw between the best two basins (0 if one) | rad |
| basin{k}_valid | basin k exists | 1 |
| basin{k}_score | basin k leader score | sqrt(points) |
| basin{k}_seeds | seeds in basin k | count |
| basin{k}_overlap | basin k leader overlap | 1 |
| basin{k}_residual | basin k leader median residual | m |
| basin{k}_inliers | basin k leader inliers | points |
| basin{k}_dx, basin{k}_dy | basin k leader translation minus basin 0's | m |
| basin{k}_dyaw | basin k leader yaw minus basin 0's, wrapped | rad |
| basin_spread_xy | RMS distance of the valid top-4 leaders from basin 0 | m |
| basin_spread_yaw | RMS wrapped yaw of the valid top-4 leaders from basin 0 | rad |
| yaw_entropy | entropy of the seed scores / log(seeds) | 1 |
| yaw_peak_width | fraction of seeds scoring >= half the best | 1 |
| {a,s}_eig0..2 | normalised eigenvalues of H (a = anchor, s = scan), ascending | per point |
| {a,s}_log10_condition | log10 of lambda_max / lambda_min of H | 1 |
| {a,s}_yaw_information | yaw Schur complement of H per point | m^2 |
| {a,s}_degeneracy | lambda_min / lambda_max of sum n n^T | 1 |
| {a,s}_weak | weak localizability flag | 1 |
| {a,s}_normal_frac | points with a normal / valid points | 1 |
| sc_similarity | Scan Context similarity at the best shift | 1 |
| sc_yaw | Scan Context yaw estimate | rad |
| sc_icp_yaw_diff | abs wrapped difference of pose_yaw and sc_yaw | rad |
| sc_agreeing | largest agreeing sector run / sectors | 1 |
| sc_ring_key_distance | mean abs ring key difference | 1 |
| pair_d_confidence | confidence minus the partner's | 1 |
| pair_d_score | score minus the partner's | sqrt(points) |
| pair_d_inliers | inliers minus the partner's | points |
| pair_d_overlap | overlap minus the partner's | 1 |
| pair_d_median_residual | median_residual minus the partner's | m |
| pair_d_distance | distance minus the partner's | m |
| pair_d_bearing | bearing minus the partner's, wrapped | rad |
"""

from __future__ import annotations

import jax.numpy as jnp

from rtnav.kernels import scan_context
from rtnav.kernels.icp import DEFAULT_ICP, Registration, register
from rtnav.kernels.icp_config import ICPConfig
from rtnav.kernels.localizability import DEFAULT_LOC, Localizability, LocalizabilityConfig
from rtnav.kernels.localizability import localizability as _localizability
from rtnav.kernels.pose2d import wrap_angle
from rtnav.kernels.scan_context import DEFAULT_SC, ScanContextConfig, ScanContextMatch

TOP_BASINS = 4
_BASIN_FIELDS = ("valid", "score", "seeds", "overlap", "residual", "inliers", "dx", "dy", "dyaw")
_LOC_FIELDS = ("eig0", "eig1", "eig2", "log10_condition", "yaw_information", "degeneracy",
               "weak", "normal_frac")  # fmt: skip
_PAIR_FIELDS = ("confidence", "score", "inliers", "overlap", "median_residual", "distance",
                "bearing")  # fmt: skip

FEATURE_NAMES: tuple[str, ...] = (
    ("confidence", "score", "overlap", "fitness", "inliers", "sqrt_inliers", "rmse",
     "mean_residual", "median_residual", "iterations", "converged", "pose_x", "pose_y",
     "pose_yaw", "distance", "bearing", "n_source", "n_target", "point_ratio",
     "seed_converged_frac", "seed_mean_iterations", "seed_score_mean", "seed_score_std",
     "basin_count", "near_ties", "basin_ratio", "basin_margin", "multimodal", "second_dt",
     "second_dyaw")
    + tuple(f"basin{k}_{f}" for k in range(TOP_BASINS) for f in _BASIN_FIELDS)
    + ("basin_spread_xy", "basin_spread_yaw", "yaw_entropy", "yaw_peak_width")
    + tuple(f"a_{f}" for f in _LOC_FIELDS)
    + tuple(f"s_{f}" for f in _LOC_FIELDS)
    + ("sc_similarity", "sc_yaw", "sc_icp_yaw_diff", "sc_agreeing", "sc_ring_key_distance")
    + tuple(f"pair_d_{f}" for f in _PAIR_FIELDS)
)  # fmt: skip


def _best(x: jnp.ndarray, best: jnp.ndarray) -> jnp.ndarray:
    return jnp.take_along_axis(x, best[..., None], axis=-1)[..., 0]


def _loc_columns(loc: Localizability, n_valid: jnp.ndarray) -> list[jnp.ndarray]:
    f = jnp.float32
    return [
        loc.normalised[..., 0], loc.normalised[..., 1], loc.normalised[..., 2],
        jnp.log10(jnp.maximum(loc.condition, 1.0)), loc.yaw_information, loc.degeneracy,
        loc.weak.astype(f), loc.count.astype(f) / jnp.maximum(n_valid, 1).astype(f),
    ]  # fmt: skip


def registration_features(
    reg: Registration,
    anchor_loc: Localizability,
    scan_loc: Localizability,
    sc: ScanContextMatch,
) -> tuple[jnp.ndarray, tuple[str, ...]]:
    """Features of every (row, candidate).

    reg: `icp.register` result ([B, C] candidates); anchor_loc: localizability of the anchors,
    fields [B, C, ...]; scan_loc: of the current scan, [B, ...]; sc: `scan_context.match`
    result [B, C]. Returns (values [B, C, F] float32, FEATURE_NAMES).
    """
    if reg.basin_score.shape[-1] < TOP_BASINS:
        raise ValueError(f"need cfg.top_basins >= {TOP_BASINS}, got {reg.basin_score.shape[-1]}")
    f = jnp.float32
    b, c = reg.best_seed.shape
    best = reg.best_seed
    inl = _best(reg.inliers, best).astype(f)
    med = _best(reg.median_residual, best)
    px, py, pyaw = reg.best_pose[..., 0], reg.best_pose[..., 1], reg.best_pose[..., 2]
    dist = jnp.hypot(px, py)
    bearing = jnp.arctan2(py, px)
    score = _best(reg.score, best)
    overlap = _best(reg.overlap, best)
    bs = reg.basin_score
    valid = reg.basin_valid
    near = jnp.sum(valid & (bs >= 0.85 * bs[..., :1]), -1).astype(f)
    d = reg.basin_pose - reg.basin_pose[..., :1, :]
    dyaw = wrap_angle(d[..., 2]) * valid
    dx, dy = d[..., 0] * valid, d[..., 1] * valid
    nvalid = jnp.maximum(jnp.sum(valid[..., :TOP_BASINS], -1), 1).astype(f)
    top = slice(0, TOP_BASINS)
    spread_xy = jnp.sqrt(jnp.sum((dx**2 + dy**2)[..., top], -1) / nvalid)
    spread_yaw = jnp.sqrt(jnp.sum((dyaw**2)[..., top], -1) / nvalid)
    cols = [
        reg.confidence, score, overlap, _best(reg.fitness, best), inl, jnp.sqrt(inl),
        _best(reg.rmse, best), _best(reg.mean_residual, best), med,
        _best(reg.iterations, best).astype(f), _best(reg.converged, best).astype(f),
        px, py, pyaw, dist, bearing, reg.n_source.astype(f),
        jnp.broadcast_to(reg.n_target[:, None], (b, c)).astype(f),
        reg.n_source.astype(f) / jnp.maximum(reg.n_target, 1)[:, None].astype(f),
        jnp.mean(reg.converged.astype(f), -1), jnp.mean(reg.iterations.astype(f), -1),
        jnp.mean(reg.score, -1), jnp.std(reg.score, -1),
        reg.basin_count.astype(f), near, reg.ratio, reg.margin, reg.multimodal.astype(f),
        jnp.hypot(dx[..., 1], dy[..., 1]), jnp.abs(dyaw[..., 1]),
    ]  # fmt: skip
    for k in range(TOP_BASINS):
        cols += [
            valid[..., k].astype(f), bs[..., k], reg.basin_seeds[..., k].astype(f),
            reg.basin_overlap[..., k], reg.basin_median_residual[..., k],
            reg.basin_inliers[..., k].astype(f), dx[..., k], dy[..., k], dyaw[..., k],
        ]  # fmt: skip
    cols += [spread_xy, spread_yaw, reg.yaw_entropy, reg.yaw_peak_width]
    cols += _loc_columns(anchor_loc, reg.n_source)
    cols += [jnp.broadcast_to(x[:, None], (b, c)) for x in _loc_columns(scan_loc, reg.n_target)]
    cols += [
        sc.similarity, sc.yaw, jnp.abs(wrap_angle(pyaw - sc.yaw)), sc.agreeing,
        sc.ring_key_distance,
    ]  # fmt: skip
    pair = [reg.confidence, score, inl, overlap, med, dist, bearing]
    partner = jnp.where(jnp.arange(c) == 0, 1, 0) if c > 1 else jnp.arange(c)
    for i, x in enumerate(pair):
        diff = x - x[:, partner]
        cols.append(wrap_angle(diff) if i == len(pair) - 1 else diff)
    values = jnp.stack([jnp.asarray(x, f) for x in cols], axis=-1)
    return values, FEATURE_NAMES


def attempt_features(
    scan: jnp.ndarray,
    scan_mask: jnp.ndarray,
    anchors: jnp.ndarray,
    anchor_mask: jnp.ndarray,
    init: jnp.ndarray,
    icp_cfg: ICPConfig = DEFAULT_ICP,
    loc_cfg: LocalizabilityConfig = DEFAULT_LOC,
    sc_cfg: ScanContextConfig = DEFAULT_SC,
) -> tuple[Registration, jnp.ndarray]:
    """Registers, measures and flattens one attempt: shapes as in `icp.register`.

    Returns (registration, values [B, C, F]) with columns FEATURE_NAMES; jit-able as a whole.
    Anchor localizability depends on the anchor only: callers that keep it per anchor can call
    `registration_features` instead.
    """
    reg = register(scan, scan_mask, anchors, anchor_mask, init, icp_cfg)
    sc = scan_context.match(
        scan_context.descriptor(scan, scan_mask, cfg=sc_cfg),
        scan_context.descriptor(anchors, anchor_mask, cfg=sc_cfg),
        sc_cfg,
    )
    values, _ = registration_features(
        reg,
        _localizability(anchors, anchor_mask, loc_cfg),
        _localizability(scan, scan_mask, loc_cfg),
        sc,
    )
    return reg, values
