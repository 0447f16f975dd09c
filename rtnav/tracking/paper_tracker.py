"""Online route-state tracking over the reversed anchor sequence (one call per Return decision).

Per decision and row:
1. Tracking registration: candidates current and next (C = 2), seeds = the paper's grid of
   `tracking_yaw_seeds` yaws around each prior (24), or on rows with the `near_seeds` rule
   (ours) a few yaw offsets near it (5): 2 x S_t registrations per row. Each seed set is one
   fixed-shape call, skipped (lax.cond) when no row uses it.
2. Recovery registration, only when some row has failed `recovery_after` decisions in a row:
   the window current + 1 .. current - 2 (C = 4) with all 24 yaw seeds plus the prior, for at
   most ceil(B x recovery_fraction) such rows (oldest attempt first), in a second fixed-shape
   call that is skipped entirely when no row needs it. Its best accepted candidate h and h - 1
   form the pair.
3. Closure check, multi-frame consistency and ambiguity (tracker_rules), features and
   reliability, the guard, promotion votes, and the estimate (route_estimate).
`RouteEstimate.registrations` reports the candidate x seed registrations each row cost.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from rtnav.kernels import pose2d
from rtnav.memory import route_memory
from rtnav.memory.odometry import Odometry
from rtnav.memory.route_memory import RouteMemory
from rtnav.reliability import guard as reliability
from rtnav.reliability.guard import (
    DEFAULT_GUARD,
    GuardConfig,
    HeuristicReliability,
    ReliabilityModel,
)
from rtnav.tracking import candidates as cand
from rtnav.tracking import feature_windows
from rtnav.tracking import rules as tracker_rules
from rtnav.tracking.estimate import RouteEstimate, TrackOutcome, geometry, no_belief
from rtnav.tracking.tracker import check_scan
from rtnav.tracking.tracker_config import DEFAULT_TRACKER, TrackerConfig, TrackerRules
from rtnav.tracking.tracker_features import decision_names, decision_vector, describe_scan
from rtnav.tracking.tracker_state import TrackerState, fresh_state, merge

DEFAULT_MODEL = HeuristicReliability()
"""The model of a direct call: the heuristic stand-in (the runner passes its engine's model)."""


def init_tracker(
    memory: RouteMemory, odom: Odometry, rows: jax.Array, config: TrackerConfig = DEFAULT_TRACKER
) -> TrackerState:
    """Tracker state at the Return start (current = the last anchor, no yaw snap)."""
    return fresh_state(memory, odom.pose, rows, config, odom.distance)


def track(
    state: TrackerState,
    memory: RouteMemory,
    odom: Odometry,
    scan_pts: jax.Array,
    scan_mask: jax.Array,
    config: TrackerConfig = DEFAULT_TRACKER,
    model: ReliabilityModel = DEFAULT_MODEL,
    guard: GuardConfig = DEFAULT_GUARD,
    rules: TrackerRules | None = None,
    seed_sets: tuple[bool, bool] = (True, True),
) -> tuple[TrackerState, RouteEstimate]:
    """One Return decision for every row (jittable with config and seed_sets static).

    scan_pts: [B, P, 2] metres, body frame (voxelised like the anchors); scan_mask: [B, P].
    odom: the rows' dead reckoning (same odometry frame as the memory). model scores the
    features into reliabilities; guard (thresholds and mode per row) authorises promotion;
    rules: the rows' rule switches (None: the paper's rules on every row). seed_sets:
    whether the (24-seed grid, near-seed) tracking registrations are compiled at all; pass
    False only for a set no row uses (rules.near_seeds), whose call would be skipped anyway.
    """
    scan_pts, scan_mask = check_scan(memory, scan_pts, scan_mask)
    b = scan_pts.shape[0]
    rules = TrackerRules.uniform(b) if rules is None else rules
    active = state.active
    odom_pose = odom.pose
    robot = pose2d.compose(state.correction, odom_pose)
    recovering = active & (state.fail_streak >= config.recovery_after)

    # 1-2. Registrations.
    t_idx = cand.tracking_index(state.current)
    t_prior = cand.priors(memory, t_idx, robot)
    described = describe_scan(scan_pts, scan_mask)
    near = jnp.asarray(rules.near_seeds, bool)

    def tracking(offsets):
        def run(_):
            return cand.register(
                scan_pts, scan_mask, described, memory, t_idx, robot,
                cand.tracking_seeds(t_prior, offsets), config.min_confidence, config,
            )  # fmt: skip

        return run

    def skip(_):
        return cand.empty(b, 2)

    # The two seed sets are separate calls so a run whose rows all use one set pays for it
    # alone; rows of a mixed run are registered by both and keep their own.
    use_grid, use_near = seed_sets
    trk_grid = (
        jax.lax.cond(jnp.any(active & ~near), tracking(config.grid_offsets_deg), skip, None)
        if use_grid
        else skip(None)
    )
    trk_near = (
        jax.lax.cond(jnp.any(active & near), tracking(config.tracking_yaw_offsets_deg), skip, None)
        if use_near
        else skip(None)
    )
    trk = cand.pick(near, trk_near, trk_grid)
    rec, in_rec = cand.register_recovery(
        state, memory, robot, scan_pts, scan_mask, described, recovering, config
    )
    # The current anchor keeps the pair unless another is clearly better (jump_ratio).
    favour = jnp.where(rec.index == state.current[:, None], config.jump_ratio, 1.0)
    best = jnp.argmax(jnp.where(rec.accepted, rec.quality * favour, -1.0), axis=1)
    use_rec = in_rec & jnp.any(rec.accepted, axis=1)
    nxt = cand.select(rec, best + 1)
    # The next anchor toward home is the next slot of the same window (recovery_place puts
    # a second window after the first).
    nxt = nxt.replace(valid=nxt.valid & ((best + 1) % config.recovery_window != 0))
    h = cand.pick(use_rec, cand.select(rec, best), cand.select(trk, jnp.zeros((b,), jnp.int32)))
    n = cand.pick(use_rec, nxt, cand.select(trk, jnp.ones((b,), jnp.int32)))
    h_index = jnp.where(use_rec, h.index, state.current)

    # 3. Closure and the localisation it gives.
    h_pose = route_memory.take(memory.pose, h_index)
    n_pose = route_memory.take(memory.pose, jnp.maximum(n.index, 0))
    clo = tracker_rules.closure(
        h, n, pose2d.compose(pose2d.invert(h_pose), n_pose), config, rules.closure_far_bearing
    )
    use_n = clo.use_n
    measured = jnp.where(use_n[:, None], clo.pose_n, clo.pose_h)
    src_pose = jnp.where(use_n[:, None], n_pose, h_pose)
    used = cand.pick(use_n, n, h)
    ambiguous = used.multimodal & clo.ok

    prop = tracker_rules.localise(
        state,
        odom_pose,
        src_pose,
        measured,
        h_index,
        clo.ok & active,
        ~recovering | in_rec,
        config,
    )
    amb = jnp.where(ambiguous, config.ambiguous_factor, 1.0)
    decay = state.confidence * config.confidence_decay
    conf_p = jnp.where(prop.accepted, used.confidence * amb, decay)
    belief_p = pose2d.compose(prop.correction, odom_pose)
    geo_p = geometry(memory, belief_p, jnp.maximum(prop.current - 1, 0))

    # Votes (with the proposal; a jump frame resets them instead).
    changed_p = prop.current != state.current
    has_next = prop.current > 0
    approach = tracker_rules.push_front(state.approach, geo_p["distance"])
    approach_count = jnp.where(has_next, state.approach_count + 1, 0)
    trend = tracker_rules.approaching(approach, approach_count, config, rules.trend_cap)
    after = route_memory.take(memory.pose, jnp.maximum(prop.current - 2, 0))
    target_pose = route_memory.take(memory.pose, jnp.maximum(prop.current - 1, 0))
    beyond = tracker_rules.passed(belief_p, target_pose, after, prop.current > 1)
    passed = tracker_rules.vote(
        h, n, clo, prop.accepted, ambiguous, geo_p["distance"], trend, beyond, config,
        rules.passed_votes, rules.strict_votes,
    )  # fmt: skip
    votes = tracker_rules.push_front(state.votes, passed)
    vote_count = jnp.minimum(state.vote_count + 1, votes.shape[1])
    similar_all = cand.mark_similar(cand.mark_similar(state.self_similar, trk), rec)
    similar = route_memory.take(similar_all, h_index) | route_memory.take(
        similar_all, jnp.maximum(h_index - 1, 0)
    )
    request = (
        active & has_next & prop.accepted & ~ambiguous & ~changed_p
        & tracker_rules.promotion_due(votes, vote_count, similar, config)
    )  # fmt: skip

    # Features, reliability, guard.
    windows = feature_windows.push(
        state.windows,
        jnp.stack(
            [
                jnp.where(clo.ok, used.confidence, 0.0), used.overlap, used.median, used.ratio,
                geo_p["distance"], jnp.hypot(prop.innovation[:, 0], prop.innovation[:, 1]),
            ],
            axis=-1,
        ),
        active,
    )  # fmt: skip
    tracker_cols = {
        "reloc_confidence": conf_p, "used_confidence": used.confidence,
        "used_overlap": used.overlap, "used_multimodal": used.multimodal,
        "used_ratio": used.ratio, "used_is_next": use_n,
        "target_distance": geo_p["distance"], "target_abs_bearing": jnp.abs(geo_p["bearing"]),
        "home_distance": geo_p["home_distance"], "closure_dt": clo.dt,
        "closure_dbearing": clo.dbearing, "closure_failed": clo.failed,
        "rebuilt_cur": clo.rebuilt_h, "rebuilt_next": clo.rebuilt_n,
        "innovation_t": jnp.hypot(prop.innovation[:, 0], prop.innovation[:, 1]),
        "innovation_r": jnp.abs(prop.innovation[:, 2]), "consistent": prop.consistent,
        "pending": prop.pending_count, "localised": prop.accepted, "recovering": recovering,
        "recovery_call": in_rec, "fail_streak": state.fail_streak,
        "votes_recent": jnp.sum(votes[:, : config.votes_window], axis=1), "votes_long":
        jnp.sum(votes, axis=1), "self_similar": similar, "has_next": has_next,
        "anchors_left": prop.current,
    }  # fmt: skip
    features = decision_vector(h, n, tracker_cols, windows, config)
    names = decision_names(config)
    rel = jnp.clip(model.score(features, names), 0.0, 1.0)
    g = reliability.decide(rel, state.guard, guard)

    # Final update with the guard's authorisation of route-state changes.
    loc = tracker_rules.authorise(prop, state, h_index, g.promotion)
    promote = request & g.promotion
    current = jnp.where(promote, loc.current - 1, loc.current).astype(jnp.int32)
    changed = current != state.current
    conf = jnp.where(loc.accepted, used.confidence * amb, decay)
    # Paper: a decision fails when it did not localise; ours (confidence_floor): also when it
    # localised below good_confidence.
    good = loc.accepted & (~rules.confidence_floor | (used.confidence >= config.good_confidence))
    new = state.replace(
        current=current,
        correction=loc.correction,
        fail_streak=jnp.where(good, 0, state.fail_streak + 1).astype(jnp.int32),
        votes=jnp.where(changed[:, None] | ~has_next[:, None], False, votes),
        vote_count=jnp.where(changed | ~has_next, 0, vote_count).astype(jnp.int32),
        approach=approach,
        approach_count=jnp.where(changed, 0, approach_count).astype(jnp.int32),
        pending_anchor=loc.pending_anchor,
        pending_correction=loc.pending_correction,
        pending_count=loc.pending_count,
        self_similar=similar_all,
        recovery_age=jnp.where(in_rec, 0, state.recovery_age + 1).astype(jnp.int32),
        confidence=conf,
        decisions=state.decisions + 1,
        windows=windows,
        guard=reliability.record_promotion(
            state.guard, request | (prop.jump_wanted & rules.failopen_jumps), g.promotion, guard
        ),
    )
    new = merge(active, new, state)

    R = TrackOutcome
    outcome = jnp.select(
        [
            ~active, loc.jumped, prop.jump_wanted & ~g.promotion, promote,
            request & ~g.promotion, loc.accepted, clo.failed, clo.ok,
        ],
        [
            R.INACTIVE, R.JUMPED, R.JUMP_GUARD_BLOCKED, R.PROMOTED, R.PROMOTION_GUARD_BLOCKED,
            R.LOCALISED, R.CLOSURE_FAILED, R.PENDING,
        ],
        R.REJECTED,
    ).astype(jnp.int32)  # fmt: skip
    s_t = jnp.where(near, len(config.tracking_yaw_offsets_deg), config.tracking_yaw_seeds)
    s_r = config.recovery_yaw_seeds + 1
    cost = 2 * s_t * active.astype(jnp.int32) + config.recovery_candidates * s_r * in_rec.astype(
        jnp.int32
    )
    belief = pose2d.compose(new.correction, odom_pose)
    est = RouteEstimate(
        current=new.current,
        pose=belief,
        confidence=jnp.where(active, new.confidence, 0.0),
        relocalised=loc.accepted & active,
        multimodal=(jnp.any(trk.multimodal, axis=1) | jnp.any(rec.multimodal, axis=1)) & active,
        ambiguous=ambiguous & active,
        recovering=recovering,
        promoted=changed & active,
        outcome=outcome,
        registrations=cost.astype(jnp.int32),
        reliability=rel,
        guard=g,
        features=features,
        belief=no_belief(b),
        feature_names=names,
        **geometry(memory, belief, jnp.maximum(new.current - 1, 0)),
    )
    return new, est
