"""The tracker's per-decision rules on a candidate pair (h = current, n = h - 1), per row.

closure:      n reprojected from h through the memory (T_hn = inv(pose_h) o pose_n) must agree
              within closure_translation and closure_bearing_deg (ours, `far_only`: the
              bearing only when next is at least closure_translation away); otherwise the
              weaker side is rebuilt from the other when the other's quality is
              rebuild_ratio x higher, else the closure fails. A side that was rejected is
              rebuilt from the accepted one.
localise:     the stronger direct registration gives a robot pose in the memory frame; it is
              consistent when the pair is the believed one and it lies within the consistency
              bounds of the belief. An inconsistent localisation is kept pending and accepted
              only when `consistency_frames` agreeing frames confirm it (a relocalisation jump
              to another anchor also needs the guard's route-state authorisation, `authorise`).
votes:        a vote passes when the closure did not fail, next quality >= vote_quality_ratio
              x current quality and next is within vote_near or approaching (trend; ours,
              `cap`: only within trend_max_distance); ours: also when next is already passed
              (`passed_votes`), and only on a localised, unambiguous frame whose next was
              measured, not rebuilt (`strict`); promote on votes_needed of the last
              votes_window (similar_votes_* for self-similar anchors).
Rule switches are [B] bools (rtnav.tracking.tracker_config.TrackerRules); False is the paper's.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from rtnav.kernels import pose2d
from rtnav.tracking.candidates import Candidates
from rtnav.tracking.tracker_config import TrackerConfig


@struct.dataclass
class Closure:
    """Closure outcome per row."""

    pose_h: jax.Array  # [B, 3] current anchor in the scan frame (measured or rebuilt)
    pose_n: jax.Array  # [B, 3] next anchor in the scan frame
    ok: jax.Array  # bool: some registration usable and the closure did not fail
    failed: jax.Array  # bool: both measured, disagreeing, neither dominant
    rebuilt_h: jax.Array  # bool
    rebuilt_n: jax.Array  # bool
    use_n: jax.Array  # bool: localise from next (else from current)
    dt: jax.Array  # m, |measured n - reprojected n| (0 unless both measured)
    dbearing: jax.Array  # rad, bearing disagreement (0 unless both measured)


def closure(
    h: Candidates,
    n: Candidates,
    t_hn: jax.Array,
    config: TrackerConfig,
    far_only: jax.Array | bool = True,
) -> Closure:
    """h, n: the pair's candidates ([B] fields); t_hn [B, 3]: n in h's frame (memory);
    far_only [B] or scalar bool: check the bearing only when the reprojected next is at least
    closure_translation away (ours; False: always, the paper's rule)."""
    has_n = n.valid
    n_ok = n.accepted & has_n
    both = h.accepted & n_ok
    pred_n = pose2d.compose(h.pose, t_hn)
    pred_h = pose2d.compose(n.pose, pose2d.invert(t_hn))
    dt = jnp.hypot(n.pose[:, 0] - pred_n[:, 0], n.pose[:, 1] - pred_n[:, 1])
    db = jnp.abs(
        pose2d.wrap_angle(
            jnp.arctan2(n.pose[:, 1], n.pose[:, 0]) - jnp.arctan2(pred_n[:, 1], pred_n[:, 0])
        )
    )
    far = (jnp.hypot(pred_n[:, 0], pred_n[:, 1]) >= config.closure_translation) | ~jnp.asarray(
        far_only, bool
    )
    agree = (dt <= config.closure_translation) & (
        ~far | (db <= jnp.deg2rad(config.closure_bearing_deg))
    )
    disagree = both & ~agree
    rebuild_n = disagree & (h.quality >= config.rebuild_ratio * n.quality)
    rebuild_h = disagree & ~rebuild_n & (n.quality >= config.rebuild_ratio * h.quality)
    failed = disagree & ~rebuild_n & ~rebuild_h
    only_h = h.accepted & ~n_ok
    only_n = n_ok & ~h.accepted
    rebuilt_h = rebuild_h | only_n
    rebuilt_n = (rebuild_n | only_h) & has_n
    use_n = n_ok & ~rebuild_n & (~h.accepted | rebuild_h | (n.quality > h.quality))
    return Closure(
        pose_h=jnp.where(rebuilt_h[:, None], pred_h, h.pose),
        pose_n=jnp.where(rebuilt_n[:, None], pred_n, n.pose),
        ok=(h.accepted | n_ok) & ~failed,
        failed=failed,
        rebuilt_h=rebuilt_h,
        rebuilt_n=rebuilt_n,
        use_n=use_n,
        dt=jnp.where(both, dt, 0.0),
        dbearing=jnp.where(both, db, 0.0),
    )


def within(delta: jax.Array, translation: float, rotation_deg: float) -> jax.Array:
    """[B] bool: pose difference delta [B, 3] inside both bounds."""
    return (jnp.hypot(delta[:, 0], delta[:, 1]) <= translation) & (
        jnp.abs(pose2d.wrap_angle(delta[:, 2])) <= jnp.deg2rad(rotation_deg)
    )


@struct.dataclass
class Localisation:
    """Belief update of one decision per row."""

    correction: jax.Array  # [B, 3] correction after this frame
    current: jax.Array  # int32 anchor reached after a (confirmed, authorised) jump
    accepted: jax.Array  # bool: belief corrected from this frame's registration
    consistent: jax.Array  # bool: agreed with the belief directly
    jump_wanted: jax.Array  # bool: confirmed localisation at another anchor
    jumped: jax.Array  # bool
    innovation: jax.Array  # [B, 3] measured robot pose in the believed robot frame
    pending_anchor: jax.Array
    pending_correction: jax.Array
    pending_count: jax.Array


def localise(
    state,
    odom_pose: jax.Array,
    anchor_pose: jax.Array,
    measured: jax.Array,
    h_index: jax.Array,
    usable: jax.Array,
    may_pend: jax.Array,
    config: TrackerConfig,
) -> Localisation:
    """Multi-frame consistency, assuming every relocalisation jump is authorised.

    state: TrackerState; odom_pose [B, 3]; anchor_pose [B, 3] memory pose of the anchor the
    localisation comes from; measured [B, 3] that anchor in the scan frame; h_index [B]: the
    pair's current anchor; usable [B]: the closure produced a localisation; may_pend [B]:
    this frame may start, confirm or clear a pending localisation (a recovering row's
    tracking-only frames may not, so they cannot displace its recovery hypothesis).
    `authorise` then withdraws the jumps the guard refuses.
    """
    robot = pose2d.compose(anchor_pose, pose2d.invert(measured))
    corr = pose2d.compose(robot, pose2d.invert(odom_pose))
    belief = pose2d.compose(state.correction, odom_pose)
    innovation = pose2d.compose(pose2d.invert(belief), robot)
    tr, rot = config.consistency_translation, config.consistency_rotation_deg
    same = h_index == state.current
    consistent = usable & same & within(innovation, tr, rot)
    off = usable & ~consistent & may_pend
    keep = ~may_pend
    # Agreement is on the correction (the odometry frame in the memory frame), which does not
    # change as the robot moves: frames at different anchors can confirm each other.
    agrees = (state.pending_anchor >= 0) & within(
        pose2d.compose(pose2d.invert(state.pending_correction), corr), tr, rot
    )
    count = jnp.where(off, jnp.where(agrees, state.pending_count + 1, 1), 0)
    confirmed = off & (count >= config.consistency_frames)
    jump = confirmed & ~same
    accepted = consistent | confirmed
    return Localisation(
        correction=jnp.where(accepted[:, None], corr, state.correction),
        current=jnp.where(jump, h_index, state.current).astype(jnp.int32),
        accepted=accepted,
        consistent=consistent,
        jump_wanted=jump,
        jumped=jump,
        innovation=jnp.where(usable[:, None], innovation, 0.0),
        pending_anchor=jnp.where(
            keep, state.pending_anchor, jnp.where(off & ~confirmed, h_index, -1)
        ).astype(jnp.int32),
        pending_correction=jnp.where(off[:, None], corr, state.pending_correction),
        pending_count=jnp.where(
            keep, state.pending_count, jnp.where(off & ~confirmed, count, 0)
        ).astype(jnp.int32),
    )


def authorise(loc: Localisation, state, h_index: jax.Array, allowed: jax.Array) -> Localisation:
    """Withdraws the jumps the guard refuses (allowed [B] bool): the belief and route state
    stay, and the confirmed localisation stays pending so a later frame may ask again."""
    blocked = loc.jump_wanted & ~allowed
    return loc.replace(
        correction=jnp.where(blocked[:, None], state.correction, loc.correction),
        current=jnp.where(blocked, state.current, loc.current),
        accepted=loc.accepted & ~blocked,
        jumped=loc.jumped & ~blocked,
        pending_anchor=jnp.where(blocked, h_index, loc.pending_anchor).astype(jnp.int32),
        pending_count=jnp.where(blocked, state.pending_count + 1, loc.pending_count).astype(
            jnp.int32
        ),
    )


def push_front(ring: jax.Array, value: jax.Array) -> jax.Array:
    """Ring [B, L] with value [B] as its most recent (first) entry."""
    return jnp.concatenate([value[:, None].astype(ring.dtype), ring[:, :-1]], axis=1)


def approaching(
    approach: jax.Array, count: jax.Array, config: TrackerConfig, cap: jax.Array | bool = True
) -> jax.Array:
    """[B] bool: the decreasing approach trend over the last `trend_samples` distances; cap
    [B] or scalar bool: only within trend_max_distance of next (ours; False: the paper's)."""
    full = count >= config.trend_samples
    steps = approach[:, :-1] < approach[:, 1:]  # newer below older
    drop = approach[:, -1] - approach[:, 0]
    return (
        full
        & (jnp.sum(steps, axis=1) >= config.trend_decreases)
        & (drop >= config.trend_min_drop)
        & (~jnp.asarray(cap, bool) | (approach[:, 0] <= config.trend_max_distance))
    )


def passed(robot: jax.Array, n_pose: jax.Array, after_pose: jax.Array, has_after) -> jax.Array:
    """[B] bool: the robot [B, 3] is beyond anchor n along the reversed route, i.e. on the
    side of the anchor after it (after_pose) of the line through n normal to the route."""
    d = after_pose[:, :2] - n_pose[:, :2]
    r = robot[:, :2] - n_pose[:, :2]
    return has_after & (jnp.sum(d * d, -1) > 0) & (jnp.sum(d * r, -1) > 0)


def vote(
    h: Candidates,
    n: Candidates,
    clo: Closure,
    accepted: jax.Array,
    ambiguous: jax.Array,
    distance_n: jax.Array,
    trend: jax.Array,
    beyond: jax.Array,
    config: TrackerConfig,
    passed_votes: jax.Array | bool = True,
    strict: jax.Array | bool = True,
) -> jax.Array:
    """[B] bool: this decision's promotion vote passes. beyond: `passed`; passed_votes and
    strict, [B] or scalar bool: the project's two extra clauses (module docstring; False:
    the paper's rule)."""
    measured_n = n.valid & n.accepted & ~clo.rebuilt_n
    strict = jnp.asarray(strict, bool)
    framed = jnp.where(strict, accepted & ~ambiguous & measured_n, clo.ok & n.valid)
    q_h = jnp.where(h.accepted, h.quality, 0.0)
    return (
        framed
        & (n.quality >= config.vote_quality_ratio * q_h)
        & ((distance_n <= config.vote_near) | trend | (beyond & jnp.asarray(passed_votes, bool)))
    )


def promotion_due(
    votes: jax.Array, vote_count: jax.Array, similar: jax.Array, config: TrackerConfig
) -> jax.Array:
    """[B] bool: enough passing votes among the recent ones (votes [B, V] most recent first)."""
    idx = jnp.arange(votes.shape[1])[None, :]
    cast = idx < vote_count[:, None]
    short = jnp.sum(votes & cast & (idx < config.votes_window), axis=1)
    long = jnp.sum(votes & cast & (idx < config.similar_votes_window), axis=1)
    return jnp.where(similar, long >= config.similar_votes_needed, short >= config.votes_needed)
