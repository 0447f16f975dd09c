"""Candidate anchors of a decision: which ones, their seeds, registration and rejection.

A candidate is an anchor registered onto the current scan; its prior is the anchor's pose
seen from the believed robot pose (both in the odometry frame of the memory):
prior = inv(robot) o anchor_pose. Per candidate the tracker uses one basin: the best one, or,
when the registration is high-confidence multimodal, the near-tie basin (score >= the
multimodal ratio x best) closest to the prior, so a repeated structure cannot pull the state
to the strongest single-frame match.

Tracking registers current and next with `tracking_seeds` (the paper's 24-yaw grid around
the prior, or the near-prior offsets of the `near_seeds` rule); `register_recovery` registers the
recovery window of a bounded number of rows with `recovery_seeds`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from rtnav.kernels import icp, place_search, pose2d
from rtnav.memory import route_memory
from rtnav.memory.route_memory import RouteMemory
from rtnav.tracking import row_rounds
from rtnav.tracking.tracker_config import TrackerConfig
from rtnav.tracking.tracker_features import CANDIDATE_NAMES, ScanDescription, candidate_block


@struct.dataclass
class Candidates:
    """Registered candidates, all [B, C, ...]; index -1 marks an empty slot."""

    index: jax.Array  # int32 anchor index
    valid: jax.Array  # bool: a recorded anchor, not a duplicate, was registered
    pose: jax.Array  # [.., 3] chosen basin: anchor frame in the scan frame
    prior: jax.Array  # [.., 3]
    inliers: jax.Array  # int32, chosen basin
    overlap: jax.Array
    median: jax.Array  # m
    confidence: jax.Array  # min(1, overlap x max(0, 1 - median / radius) x gain)
    quality: jax.Array  # confidence x sqrt(inliers); 0 when not accepted
    accepted: jax.Array  # bool: passed the rejection rules
    multimodal: jax.Array  # bool
    weak: jax.Array  # bool: the anchor's geometry is weakly localizable
    ratio: jax.Array  # second / best basin score
    features: jax.Array  # [.., F_c]


def tracking_index(current: jax.Array) -> jax.Array:
    """[B, 2]: current and next (current - 1; -1 when current is anchor 0)."""
    return jnp.stack([current, jnp.where(current > 0, current - 1, -1)], axis=-1)


def recovery_index(current: jax.Array, config: TrackerConfig) -> jax.Array:
    """[B, C_r]: current + behind ... current - ahead, in reverse-route order."""
    offsets = jnp.arange(config.recovery_behind, -config.recovery_ahead - 1, -1)
    return current[:, None] + offsets[None, :]


def place_centre(context: jax.Array, memory: RouteMemory) -> jax.Array:
    """[B] the recorded anchor whose Scan Context best matches the scan's context [B, R, S]
    at its best yaw shift (rtnav.kernels.place_search.shifted_similarity); 0 when none is
    recorded."""
    sim, _, _ = place_search.shifted_similarity(context, memory.context)
    recorded = jnp.arange(sim.shape[1])[None, :] < memory.count[:, None]
    best = jnp.argmax(jnp.where(recorded, sim, -jnp.inf), axis=1)
    return jnp.where(memory.count > 0, best, 0).astype(jnp.int32)


def recovery_candidates(
    current: jax.Array, context: jax.Array, memory: RouteMemory, config: TrackerConfig
) -> jax.Array:
    """[B, config.recovery_candidates] anchors of a recovery registration: the window around
    current [B]; with `recovery_place` then the window around the place-recognised anchor
    (context [B, R, S]: the scan's), -1 where an anchor is already in the first window."""
    idx = recovery_index(current, config)
    if not config.recovery_place:
        return idx
    place = recovery_index(place_centre(context, memory), config)
    seen = jnp.any(place[..., None] == idx[:, None, :], axis=-1)
    return jnp.concatenate([idx, jnp.where(seen, -1, place)], axis=1)


def priors(memory: RouteMemory, index: jax.Array, robot: jax.Array) -> jax.Array:
    """[B, C, 3] anchor poses seen from robot [B, 3] (odometry frame)."""
    apose = jnp.take_along_axis(memory.pose, jnp.clip(index, 0, None)[..., None], axis=1)
    return pose2d.compose(pose2d.invert(robot)[:, None], apose)


def choose_basin(reg: icp.Registration, prior: jax.Array, config: TrackerConfig) -> jax.Array:
    """[B, C] index of the basin used (0 = best; the near-tie basin closest to prior [B, C, 3]
    when the registration is multimodal)."""
    tie = reg.basin_valid & (
        reg.basin_score >= config.icp.multimodal_ratio * reg.basin_score[..., :1]
    )
    d = reg.basin_pose - prior[..., None, :]
    cost = jnp.hypot(d[..., 0], d[..., 1]) / config.basin_scale_translation + jnp.abs(
        pose2d.wrap_angle(d[..., 2])
    ) / jnp.deg2rad(config.basin_scale_rotation_deg)
    near = jnp.argmin(jnp.where(tie, cost, jnp.inf), axis=-1)
    return jnp.where(reg.multimodal, near, 0).astype(jnp.int32)


@struct.dataclass
class BasinFit:
    """The basin used per candidate (`choose_basin`) and its statistics, all [B, C, ...]."""

    basin: jax.Array  # int32 basin index
    pose: jax.Array  # [.., 3] anchor (source) frame in the scan (target) frame
    inliers: jax.Array
    overlap: jax.Array
    median: jax.Array  # m, median residual
    confidence: jax.Array  # min(1, overlap x max(0, 1 - median / radius) x gain)
    has_basin: jax.Array  # bool


def basin_fit(reg: icp.Registration, prior: jax.Array, config: TrackerConfig) -> BasinFit:
    """The chosen basin of every candidate of reg (prior [B, C, 3] breaks near-ties)."""
    k = choose_basin(reg, prior, config)

    def basin(x):
        return jnp.take_along_axis(x, k[..., None], axis=-1)[..., 0]

    overlap = basin(reg.basin_overlap)
    median = basin(reg.basin_median_residual)
    confidence = jnp.minimum(
        1.0,
        overlap
        * jnp.maximum(0.0, 1.0 - median / config.icp.max_correspondence)
        * config.icp.confidence_gain,
    )
    return BasinFit(
        basin=k,
        pose=jnp.take_along_axis(reg.basin_pose, k[..., None, None], axis=-2)[..., 0, :],
        inliers=basin(reg.basin_inliers),
        overlap=overlap,
        median=median,
        confidence=confidence,
        has_basin=basin(reg.basin_valid),
    )


def register(
    scan: jax.Array,
    scan_mask: jax.Array,
    described: ScanDescription,
    memory: RouteMemory,
    index: jax.Array,
    robot: jax.Array,
    seeds: jax.Array,
    min_confidence: float,
    config: TrackerConfig,
    prior: jax.Array | None = None,
) -> Candidates:
    """Registers anchors index [B, C] onto scan [B, P, 2] (+ mask) from seeds [B, C, S, 3].

    described: the scan's `describe_scan` (for the features); robot: [B, 3] believed robot
    pose in the odometry frame (gives each candidate's prior). prior: [B, C, 3] per-candidate
    priors instead (anchor in the scan frame; a belief whose hypotheses place the robot
    differently per anchor); robot is then unused.
    """
    pts, msk, _ = route_memory.gather(memory, index)
    dup = jnp.concatenate(
        [jnp.zeros_like(index[:, :1], bool), index[:, 1:] == index[:, :-1]], axis=1
    )
    valid = (index >= 0) & (index < memory.count[:, None]) & ~dup
    msk = msk & valid[..., None]
    prior = priors(memory, index, robot) if prior is None else jnp.asarray(prior, jnp.float32)
    reg = icp.register(scan, scan_mask, pts, msk, seeds, config.icp)
    fit = basin_fit(reg, prior, config)
    k, pose, inliers, overlap = fit.basin, fit.pose, fit.inliers, fit.overlap
    median, confidence, has_basin = fit.median, fit.confidence, fit.has_basin
    accepted = (
        valid
        & has_basin
        & (inliers >= config.min_inliers)
        & (overlap >= config.min_overlap)
        & (confidence >= min_confidence)
    )
    quality = jnp.where(accepted, confidence * jnp.sqrt(inliers.astype(jnp.float32)), 0.0)
    a_loc, a_ctx = route_memory.gather_descriptions(memory, index)
    feats, weak = candidate_block(
        reg, described, a_loc, a_ctx, k, pose, prior, inliers, overlap, median, confidence, quality,
        accepted,
    )  # fmt: skip
    return Candidates(
        index=jnp.where(valid, index, -1).astype(jnp.int32),
        valid=valid,
        pose=jnp.where(has_basin[..., None], pose, prior),
        prior=prior,
        inliers=inliers.astype(jnp.int32),
        overlap=overlap,
        median=median,
        confidence=confidence,
        quality=quality,
        accepted=accepted,
        multimodal=reg.multimodal & valid,
        weak=weak & valid,
        ratio=reg.ratio,
        features=feats,
    )


def tracking_seeds(prior: jax.Array, offsets_deg: tuple[float, ...]) -> jax.Array:
    """[B, C, S_t, 3]: the prior with each yaw offset (degrees) added, translation kept: the
    paper's grid (TrackerConfig.grid_offsets_deg) or the near-prior set (ours)."""
    return icp.tracking_seeds(prior, offsets_deg)


def recovery_seeds(prior: jax.Array, config: TrackerConfig) -> jax.Array:
    """[B, C, S_r + 1, 3]: every evenly spaced yaw seed with the anchor at the robot (the
    position is not trusted in recovery; the window spans the anchors it may be near), plus
    the prior itself."""
    b, c = prior.shape[:2]
    grid = icp.broadcast_seeds(icp.yaw_seeds(config.recovery_yaw_seeds), b, c)
    return jnp.concatenate([grid, prior[:, :, None]], axis=2)


def select(c: Candidates, position: jax.Array) -> Candidates:
    """The candidate at position [B] (clipped) of every row: fields [B, ...]."""
    pos = jnp.clip(position, 0, c.index.shape[1] - 1)

    def at(x):
        idx = pos.reshape((-1, 1) + (1,) * (x.ndim - 2))
        return jnp.take_along_axis(x, idx, axis=1)[:, 0]

    return jax.tree.map(at, c)


def empty(b: int, c: int) -> Candidates:
    """[b, c] candidates with nothing registered."""
    z = jnp.zeros((b, c), jnp.float32)
    f = jnp.zeros((b, c), bool)
    return Candidates(
        index=jnp.full((b, c), -1, jnp.int32), valid=f, pose=jnp.zeros((b, c, 3)),
        prior=jnp.zeros((b, c, 3)), inliers=jnp.zeros((b, c), jnp.int32), overlap=z, median=z,
        confidence=z, quality=z, accepted=f, multimodal=f, weak=f, ratio=z,
        features=jnp.zeros((b, c, len(CANDIDATE_NAMES)), jnp.float32),
    )  # fmt: skip


def scatter_rows(got: Candidates, rows: jax.Array, sel: jax.Array, b: int):
    """Candidates [R, C] of the registered rows placed back into a batch of b rows: rows [R]
    their batch indices, sel [R] bool the ones that really asked (top_k also picks idle rows
    when fewer than R recover; theirs count as not registered). Returns (Candidates [b, C],
    empty elsewhere; in_call [b] bool)."""
    keep = sel[:, None]
    got = got.replace(
        valid=got.valid & keep, accepted=got.accepted & keep,
        multimodal=got.multimodal & keep, weak=got.weak & keep,
    )  # fmt: skip
    full = jax.tree.map(lambda e, g: e.at[rows].set(g), empty(b, got.valid.shape[1]), got)
    return full, jnp.zeros((b,), bool).at[rows].set(sel)


def register_recovery(state, memory, robot, scan, scan_mask, described, recovering, config):
    """Wide registration of every row of recovering [B] bool, in rounds of
    R = config.recovery_rows(B) rows (rtnav.tracking.row_rounds; longest since their last one
    first), so no row waits on the others: `recovery_candidates` with `recovery_seeds`.

    state: TrackerState; robot [B, 3] believed poses; scan, scan_mask, described: the rows'
    scan. Returns (Candidates [B, C_r], empty on rows not registered; in_call [B] bool).
    No round runs when no row recovers.
    """
    b = scan.shape[0]
    r, c = config.recovery_rows(b), config.recovery_candidates

    def call(rows, sel):
        sub = jax.tree.map(lambda a: a[rows], memory)
        idx = recovery_candidates(state.current[rows], described.context[rows], sub, config)
        prior = priors(sub, idx, robot[rows])
        got = register(
            scan[rows], scan_mask[rows], jax.tree.map(lambda a: a[rows], described), sub, idx,
            robot[rows],
            recovery_seeds(prior, config), config.min_confidence_recovery, config,
        )  # fmt: skip
        return scatter_rows(got, rows, sel, b)

    priority = jnp.where(recovering, state.recovery_age + 1, 0)
    return row_rounds.serve_rows(recovering, priority, r, call, empty(b, c))


def pick(use: jax.Array, a: Candidates, b: Candidates) -> Candidates:
    """a on rows use [B] bool, b elsewhere."""
    return jax.tree.map(
        lambda x, y: jnp.where(use.reshape((-1,) + (1,) * (x.ndim - 1)), x, y), a, b
    )


def mark_similar(similar: jax.Array, c: Candidates) -> jax.Array:
    """self_similar [B, K] with the anchors of multimodal or weakly localizable candidates set."""
    k = similar.shape[1]
    hit = (c.index[..., None] == jnp.arange(k)) & (c.multimodal | c.weak)[..., None]
    return similar | jnp.any(hit, axis=1)
