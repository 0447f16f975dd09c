"""Batched multi-seed SE(2) point-to-point ICP: every anchor (source) onto the current scan.

Shapes: B rows, C candidate anchors per row, S initial poses (seeds) per candidate, P points.
A pose (x, y, yaw) is the anchor frame expressed in the scan frame: anchor points p map to
R(yaw) p + (x, y) in the scan (body) frame, so (x, y) is the anchor origin seen from the robot.

Per seed, iteration i (at most `max_iterations`): exact nearest neighbour in the scan of every
transformed anchor point within `max_correspondence` (see `nearest.py`), closed-form 2-D
least-squares pose from the inlier pairs (solved for the absolute pose from anchor-frame
points), stop when the update is below tolerance (converged) or fewer than
`min_correspondences` inliers remain. Statistics are then evaluated at the final pose.
Residual statistics of a seed without inliers are reported as `max_correspondence`.

Seeds matter: on walls sampled every ~0.1 m, point-to-point ICP started more than ~1 deg from
the truth can stop in a lock-in minimum ~1 deg / a few cm off (far points matched to the
neighbouring sample). The 15 deg global seeds find the right basin; a fine re-seed around the
best pose (`tracking_seeds`, offsets 2 deg apart) then reaches the few-millimetre answer.

Points are put in a canonical order (valid first, then by x, then y) before matching, so
results do not depend on the order of the input points, and masked points never count: both
hold bit for bit (sums over points use a fixed pairwise tree). Registering a row inside a
batch of another size may differ in the last float32 bits (XLA's code differs per shape).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

from rtnav.kernels import basins, nearest_pallas, pose2d
from rtnav.kernels.icp_config import ICPConfig, resolve_nn_method
from rtnav.kernels.nearest import nearest, nearest_stream_prefix

DEFAULT_ICP = ICPConfig()
"""The paper defaults."""


@struct.dataclass
class Registration:
    """Result of `register`. Per seed fields are [B, C, S]; per candidate fields [B, C]."""

    pose: jnp.ndarray  # [B, C, S, 3] final pose (m, m, rad), anchor frame in scan frame
    inliers: jnp.ndarray  # [B, C, S] int32 correspondences within the radius at the final pose
    fitness: jnp.ndarray  # [B, C, S] inliers / valid anchor points
    overlap: jnp.ndarray  # [B, C, S] inliers / min(valid anchor points, valid scan points)
    rmse: jnp.ndarray  # [B, C, S] m, root mean squared inlier distance
    mean_residual: jnp.ndarray  # [B, C, S] m, mean inlier distance
    median_residual: jnp.ndarray  # [B, C, S] m, median inlier distance
    iterations: jnp.ndarray  # [B, C, S] int32 pose updates applied
    converged: jnp.ndarray  # [B, C, S] bool, last update below tolerance
    score: jnp.ndarray  # [B, C, S] overlap * max(0, 1 - median/radius) * sqrt(inliers)
    basin: jnp.ndarray  # [B, C, S] int32 basin index of each seed, -1 if none
    best_seed: jnp.ndarray  # [B, C] int32 seed with the highest score
    best_pose: jnp.ndarray  # [B, C, 3] pose of the best seed
    confidence: jnp.ndarray  # [B, C] min(1, overlap * max(0, 1 - median/radius) * 1.5), best seed
    basin_count: jnp.ndarray  # [B, C] int32 number of basins
    basin_valid: jnp.ndarray  # [B, C, K] bool, top-K basins (K = cfg.top_basins)
    basin_score: jnp.ndarray  # [B, C, K] leader score, 0 where invalid
    basin_seeds: jnp.ndarray  # [B, C, K] int32 seeds in the basin
    basin_overlap: jnp.ndarray  # [B, C, K] leader overlap
    basin_median_residual: jnp.ndarray  # [B, C, K] m, leader median residual
    basin_inliers: jnp.ndarray  # [B, C, K] int32 leader inliers
    basin_pose: jnp.ndarray  # [B, C, K, 3] leader pose
    ratio: jnp.ndarray  # [B, C] second / best basin score, 0 with fewer than two basins
    margin: jnp.ndarray  # [B, C] best - second basin score
    multimodal: jnp.ndarray  # [B, C] bool, high-confidence multimodal (docs/method.md)
    yaw_entropy: jnp.ndarray  # [B, C] normalised entropy of the score over seeds, [0, 1]
    yaw_peak_width: jnp.ndarray  # [B, C] fraction of seeds scoring >= half the best score
    n_source: jnp.ndarray  # [B, C] int32 valid anchor points
    n_target: jnp.ndarray  # [B] int32 valid scan points


def yaw_seeds(num: int = 24) -> jnp.ndarray:
    """Evenly spaced yaw seeds from -180 deg (num=24: -180..165 every 15 deg), zero translation.

    Returns [num, 3] (0, 0, yaw radians).
    """
    if num < 1:
        raise ValueError(f"num must be >= 1, got {num}")
    yaw = -math.pi + 2.0 * math.pi * jnp.arange(num, dtype=jnp.float32) / num
    return jnp.stack([jnp.zeros_like(yaw), jnp.zeros_like(yaw), yaw], axis=-1)


def broadcast_seeds(seeds: jnp.ndarray, batch: int, candidates: int) -> jnp.ndarray:
    """The same seeds [S, 3] for every row and candidate: [batch, candidates, S, 3]."""
    if seeds.ndim != 2 or seeds.shape[-1] != 3:
        raise ValueError(f"seeds must be [S, 3], got shape {seeds.shape}")
    return jnp.broadcast_to(seeds, (batch, candidates) + seeds.shape).astype(jnp.float32)


def tracking_seeds(
    prior: jnp.ndarray, yaw_offsets_deg: tuple[float, ...] = (-4.0, -2.0, 0.0, 2.0, 4.0)
) -> jnp.ndarray:
    """Seeds around a prior pose for tracking: prior [B, C, 3] -> [B, C, len(offsets), 3].

    Each seed keeps the prior translation and adds one yaw offset (degrees) to its yaw.
    """
    if prior.shape[-1] != 3:
        raise ValueError(f"prior must end in 3 (x, y, yaw), got shape {prior.shape}")
    if len(yaw_offsets_deg) < 1:
        raise ValueError("yaw_offsets_deg must hold at least one offset")
    off = jnp.deg2rad(jnp.asarray(yaw_offsets_deg, jnp.float32))
    seeds = jnp.broadcast_to(prior[..., None, :], prior.shape[:-1] + (off.shape[0], 3))
    return seeds.at[..., 2].set(pose2d.wrap_angle(seeds[..., 2] + off))


def _psum(x: jnp.ndarray) -> jnp.ndarray:
    """Sum over the last (point) axis as a fixed adjacent-pairs tree of explicit adds.

    Valid points come first and masked ones add exact zeros at the right of the tree, so the
    rounding of the sum does not depend on the padded capacity: padding never changes a
    result, not even in the last bit (XLA's own reductions regroup with the array length).
    """
    n = x.shape[-1]
    width = 1 << max(0, (n - 1).bit_length())
    x = jnp.pad(x, [(0, 0)] * (x.ndim - 1) + [(0, width - n)])
    while x.shape[-1] > 1:
        x = x[..., 0::2] + x[..., 1::2]
    return x[..., 0]


def _canonical(points: jnp.ndarray, mask: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Sorts points [..., N, 2] valid first, then by x, then y; masked points become 0."""
    x = jnp.where(mask, points[..., 0], 0.0)
    y = jnp.where(mask, points[..., 1], 0.0)
    inv, x, y = jax.lax.sort((~mask, x, y), dimension=-1, num_keys=3)
    return jnp.stack([x, y], axis=-1), ~inv


def _correspond(pose, src, n_src, tgt, tmask, cfg: ICPConfig):
    """Nearest scan point of every transformed anchor point. Returns (d2, matched [.., 2], ok).

    n_src: [B, C] valid anchor points; anchor points are canonical (valid first), so the
    "stream" and "pallas" searches skip every index past them.
    """
    b, c, s = pose.shape[:3]
    p = src.shape[-2]
    q = pose2d.apply(pose, src[:, :, None])  # [B, C, S, P, 2]
    shape = (b, c, s, p)
    method = resolve_nn_method(cfg.nn_method)
    if method == "stream":
        grouped = jnp.moveaxis(q, 3, 1).reshape(b, p, c * s, 2)
        d2, idx = nearest_stream_prefix(
            grouped, jnp.max(n_src), tgt, tmask, cfg.max_correspondence, cfg.nn_block,
            cfg.nn_chunk,
        )  # fmt: skip
        d2 = jnp.moveaxis(d2.reshape(b, p, c, s), 1, 3)
        idx = jnp.moveaxis(idx.reshape(b, p, c, s), 1, 3)
    elif method == "pallas":
        counts = jnp.broadcast_to(n_src[:, :, None], (b, c, s)).reshape(b, c * s)
        d2, idx = nearest_pallas.nearest_grouped(
            q.reshape(b, c * s, p, 2), counts, tgt, tmask, cfg.max_correspondence,
            cfg.nn_query_block, cfg.nn_target_tile, cfg.nn_warps, jax.default_backend() != "gpu",
        )  # fmt: skip
        d2, idx = d2.reshape(shape), idx.reshape(shape)
    else:
        d2, idx = nearest(q.reshape(b, c * s * p, 2), tgt, tmask, cfg.max_correspondence, "dense")
        d2, idx = d2.reshape(shape), idx.reshape(shape)
    safe = jnp.maximum(idx, 0).reshape(b, -1)
    mx = jnp.take_along_axis(tgt[..., 0], safe, axis=1).reshape(shape)
    my = jnp.take_along_axis(tgt[..., 1], safe, axis=1).reshape(shape)
    return d2, jnp.stack([mx, my], axis=-1), idx >= 0


def _solve(src, matched, w):
    """Closed-form least-squares pose [B, C, S, 3] mapping src [B, C, 1, P, 2] onto matched.

    w: [B, C, S, P] float weights (1 for inlier pairs). Returns (pose, n = sum of weights).
    """
    n = _psum(w)
    inv = 1.0 / jnp.maximum(n, 1.0)
    px, py = src[..., 0], src[..., 1]
    qx, qy = matched[..., 0], matched[..., 1]
    mpx = _psum(w * px) * inv
    mpy = _psum(w * py) * inv
    mqx = _psum(w * qx) * inv
    mqy = _psum(w * qy) * inv
    ax, ay = px - mpx[..., None], py - mpy[..., None]
    bx, by = qx - mqx[..., None], qy - mqy[..., None]
    dot = _psum(w * (ax * bx + ay * by))
    cross = _psum(w * (ax * by - ay * bx))
    yaw = jnp.arctan2(cross, dot)
    cs, sn = jnp.cos(yaw), jnp.sin(yaw)
    tx = mqx - (cs * mpx - sn * mpy)
    ty = mqy - (sn * mpx + cs * mpy)
    return jnp.stack([tx, ty, yaw], axis=-1), n


def _iterate(src, smask, tgt, tmask, init, cfg: ICPConfig):
    """Runs the ICP loop; returns (pose, iterations, converged, d2, ok) at the final pose."""
    sm = smask[:, :, None, :]
    src_b = src[:, :, None]
    n_src = jnp.sum(smask, axis=-1)

    def cond(carry):
        it, _, done, _, _ = carry
        return (it < cfg.max_iterations) & jnp.any(~done)

    def body(carry):
        it, pose, done, conv, iters = carry
        _, matched, ok = _correspond(pose, src, n_src, tgt, tmask, cfg)
        new, n = _solve(src_b, matched, (ok & sm).astype(jnp.float32))
        step = ~done & (n >= cfg.min_correspondences)
        new = jnp.where(step[..., None], new, pose)
        moved_t = jnp.hypot(new[..., 0] - pose[..., 0], new[..., 1] - pose[..., 1])
        moved_r = jnp.abs(pose2d.wrap_angle(new[..., 2] - pose[..., 2]))
        now = step & (moved_t <= cfg.tol_translation) & (moved_r <= cfg.tol_rotation)
        done = done | now | ~step
        return it + 1, new, done, conv | now, iters + step.astype(jnp.int32)

    shape = init.shape[:3]
    carry = (
        jnp.int32(0),
        init.astype(jnp.float32),
        jnp.zeros(shape, bool),
        jnp.zeros(shape, bool),
        jnp.zeros(shape, jnp.int32),
    )
    _, pose, _, conv, iters = jax.lax.while_loop(cond, body, carry)
    d2, _, ok = _correspond(pose, src, n_src, tgt, tmask, cfg)
    return pose, iters, conv, d2, ok & sm


def _seed_stats(d2, inl, n_src, n_tgt, cfg: ICPConfig):
    """Per-seed statistics from final squared distances d2 [B, C, S, P] and inlier mask."""
    r = jnp.float32(cfg.max_correspondence)
    n = jnp.sum(inl, axis=-1, dtype=jnp.int32)
    nf = n.astype(jnp.float32)
    has = n > 0
    d2 = jnp.where(inl, d2, 0.0)
    dist = jnp.sqrt(d2)
    rmse = jnp.where(has, jnp.sqrt(_psum(d2) / jnp.maximum(nf, 1.0)), r)
    mean = jnp.where(has, _psum(dist) / jnp.maximum(nf, 1.0), r)
    srt = jnp.sort(jnp.where(inl, dist, jnp.inf), axis=-1)
    lo = jnp.take_along_axis(srt, jnp.maximum((n - 1) // 2, 0)[..., None], -1)[..., 0]
    hi = jnp.take_along_axis(srt, (n // 2)[..., None], -1)[..., 0]
    median = jnp.where(has, 0.5 * (lo + jnp.where(has, hi, 0.0)), r)
    nsrc = n_src[:, :, None].astype(jnp.float32)
    small = jnp.minimum(nsrc, n_tgt[:, None, None].astype(jnp.float32))
    fitness = nf / jnp.maximum(nsrc, 1.0)
    overlap = nf / jnp.maximum(small, 1.0)
    quality = overlap * jnp.maximum(0.0, 1.0 - median / r)
    score = quality * jnp.sqrt(nf)
    return n, fitness, overlap, rmse, mean, median, quality, score


def _register_rows(scan, scan_mask, anchors, anchor_mask, init, cfg: ICPConfig) -> dict:
    tgt, tmask = _canonical(scan, scan_mask)
    src, smask = _canonical(anchors, anchor_mask)
    pose, iters, conv, d2, inl = _iterate(src, smask, tgt, tmask, init, cfg)
    n_src = jnp.sum(smask, -1).astype(jnp.int32)
    n_tgt = jnp.sum(tmask, -1).astype(jnp.int32)
    n, fit, ovl, rmse, mean, med, quality, score = _seed_stats(d2, inl, n_src, n_tgt, cfg)
    return dict(
        pose=pose, inliers=n, fitness=fit, overlap=ovl, rmse=rmse, mean_residual=mean,
        median_residual=med, iterations=iters, converged=conv, score=score,
        quality=quality, n_source=n_src, n_target=n_tgt,
    )  # fmt: skip


def _chunked(fn, args, rows_per_chunk: int):
    """Applies fn to row chunks of args (leading axis B) with lax.map; pads the last chunk."""
    b = args[0].shape[0]
    if rows_per_chunk >= b:
        return fn(*args)
    nchunk = -(-b // rows_per_chunk)
    pad = nchunk * rows_per_chunk - b

    def split(a):
        a = jnp.pad(a, [(0, pad)] + [(0, 0)] * (a.ndim - 1))
        return a.reshape((nchunk, rows_per_chunk) + a.shape[1:])

    out = jax.lax.map(lambda xs: fn(*xs), tuple(split(a) for a in args))
    return jax.tree.map(lambda a: a.reshape((nchunk * rows_per_chunk,) + a.shape[2:])[:b], out)


def _check(scan, scan_mask, anchors, anchor_mask, init) -> None:
    if scan.ndim != 3 or scan.shape[-1] != 2:
        raise ValueError(f"scan must be [B, P, 2], got shape {scan.shape}")
    b = scan.shape[0]
    if scan_mask.shape != scan.shape[:2]:
        raise ValueError(f"scan_mask must be {scan.shape[:2]}, got {scan_mask.shape}")
    if anchors.ndim != 4 or anchors.shape[0] != b or anchors.shape[-1] != 2:
        raise ValueError(f"anchors must be [B={b}, C, P, 2], got shape {anchors.shape}")
    if anchor_mask.shape != anchors.shape[:3]:
        raise ValueError(f"anchor_mask must be {anchors.shape[:3]}, got {anchor_mask.shape}")
    c = anchors.shape[1]
    if init.ndim != 4 or init.shape[:2] != (b, c) or init.shape[-1] != 3:
        raise ValueError(f"init must be [B={b}, C={c}, S, 3], got shape {init.shape}")


def register(
    scan: jnp.ndarray,
    scan_mask: jnp.ndarray,
    anchors: jnp.ndarray,
    anchor_mask: jnp.ndarray,
    init: jnp.ndarray,
    cfg: ICPConfig = DEFAULT_ICP,
) -> Registration:
    """Registers every candidate anchor of every row onto that row's current scan.

    scan: [B, P, 2] metres, body frame (target); scan_mask: [B, P] bool.
    anchors: [B, C, P', 2] metres, anchor frames (sources); anchor_mask: [B, C, P'] bool.
    init: [B, C, S, 3] initial poses (x m, y m, yaw rad), e.g. `broadcast_seeds(yaw_seeds())`.
    """
    _check(scan, scan_mask, anchors, anchor_mask, init)
    b, c, p = anchors.shape[:3]
    s = init.shape[2]
    rows = max(1, cfg.max_queries_per_chunk // max(1, c * s * p))
    args = (
        scan.astype(jnp.float32), scan_mask.astype(bool), anchors.astype(jnp.float32),
        anchor_mask.astype(bool), init.astype(jnp.float32),
    )  # fmt: skip
    seed = _chunked(lambda *a: _register_rows(*a, cfg), args, rows)
    return _summarise(seed, cfg)


def _summarise(seed: dict, cfg: ICPConfig) -> Registration:
    """Adds basins and the per-candidate statistics to the per-seed results."""
    pose, score = seed["pose"], seed["score"]
    label, leader = basins.cluster(pose, score, cfg)
    k = cfg.top_basins
    s = score.shape[-1]
    if k > s:  # fewer seeds than reported basins: pad the leader table
        leader = jnp.pad(leader, [(0, 0), (0, 0), (0, k - s)], constant_values=-1)
    lead = leader[..., :k]
    valid = lead >= 0
    safe = jnp.maximum(lead, 0)

    def at(x):
        return jnp.take_along_axis(x, safe, axis=-1)

    b_score = jnp.where(valid, at(score), 0.0)
    b_seeds = jnp.sum(label[..., None, :] == jnp.arange(k)[:, None], axis=-1).astype(jnp.int32)
    b_pose = jnp.take_along_axis(pose, safe[..., None], axis=-2)
    best = jnp.argmax(score, axis=-1).astype(jnp.int32)
    best_pose = jnp.take_along_axis(pose, best[..., None, None], axis=-2)[..., 0, :]
    best_quality = jnp.take_along_axis(seed["quality"], best[..., None], -1)[..., 0]
    two = valid[..., 1]
    ratio = jnp.where(
        two & (b_score[..., 0] > 0), b_score[..., 1] / jnp.maximum(b_score[..., 0], 1e-12), 0.0
    )
    d_t = jnp.hypot(b_pose[..., 1, 0] - b_pose[..., 0, 0], b_pose[..., 1, 1] - b_pose[..., 0, 1])
    d_r = jnp.abs(pose2d.wrap_angle(b_pose[..., 1, 2] - b_pose[..., 0, 2]))
    apart = (d_t >= cfg.multimodal_translation) | (d_r >= jnp.deg2rad(cfg.multimodal_rotation_deg))
    entropy, width = basins.yaw_curve(score)
    return Registration(
        pose=pose, inliers=seed["inliers"], fitness=seed["fitness"], overlap=seed["overlap"],
        rmse=seed["rmse"], mean_residual=seed["mean_residual"],
        median_residual=seed["median_residual"], iterations=seed["iterations"],
        converged=seed["converged"], score=score, basin=label, best_seed=best,
        best_pose=best_pose,
        confidence=jnp.minimum(1.0, best_quality * cfg.confidence_gain),
        basin_count=jnp.sum(leader >= 0, axis=-1).astype(jnp.int32),
        basin_valid=valid, basin_score=b_score, basin_seeds=b_seeds,
        basin_overlap=jnp.where(valid, at(seed["overlap"]), 0.0),
        basin_median_residual=jnp.where(valid, at(seed["median_residual"]), cfg.max_correspondence),
        basin_inliers=jnp.where(valid, at(seed["inliers"]), 0),
        basin_pose=jnp.where(valid[..., None], b_pose, 0.0),
        ratio=ratio, margin=b_score[..., 0] - b_score[..., 1],
        multimodal=two & (ratio >= cfg.multimodal_ratio) & apart,
        yaw_entropy=entropy, yaw_peak_width=width,
        n_source=seed["n_source"], n_target=seed["n_target"],
    )  # fmt: skip
