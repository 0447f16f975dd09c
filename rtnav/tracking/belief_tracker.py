"""Route tracking by temporal route belief (ours; the paper's tracker is
rtnav.tracking.paper_tracker).

Per Return decision and row (TrackerState.belief holds the belief, rtnav.tracking.belief):
1. Motion: predict with the increment since the row's last decision: the scan registered onto
   the previous decision's scan (3 seeds) where that fits well, else the odometry's.
2. Candidates: the W anchors of most mass (`window_top_mass`: every mode of an aliased belief,
   then the floor anchors nearest the mode), each seeded from its own hypothesis: the anchor
   seen from the robot pose that hypothesis predicts, with a few yaw offsets
   (BeliefConfig.yaw_offsets_deg): W x S_t registrations in one batched multi-seed ICP call.
3. Recovery, only when some row has gone `recovery_after` decisions without a good
   registration near its mode: the same window with every yaw seed plus the prior, for every
   such row, in fixed-shape calls of ceil(B x recovery_fraction) rows (as many as needed,
   none when no row needs it: rtnav.tracking.row_rounds).
4. Reliability: the paper schema's decision features of the predicted mode pair
   (rtnav.tracking.belief_features) scored by the calibrated model; r_pose sets the likelihood
   temperature, so weak evidence moves the belief less.
5. Measurement: tempered log-likelihoods of the window candidates, then the accepted
   registrations reset their hypotheses' offsets and `rebin` hands mass to the cell each
   registration places the robot in. An accepted registration outside the consistency bounds
   of its hypothesis' prediction (outside recovery) counts as no measurement: a confident
   wrong fit (a mirrored corridor, a kidnapped odometry) cannot drag the belief, and a streak
   of them starts recovery.
6. Estimate: current, target, bearing, distance and remaining from the mode hypothesis. The
   belief's own reliability (one mode, agreement, entropy, a recent registration near the
   mode) is the guard of the hint, the override and the verifier (reliability.belief_guard;
   the override also needs the decision's pose reliability over its threshold); the
   estimate's confidence is the agreement mass (the authorisation gate reads it).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from rtnav.kernels import icp, pose2d
from rtnav.memory import route_memory
from rtnav.memory.odometry import Odometry
from rtnav.memory.route_memory import RouteMemory
from rtnav.reliability import guard as reliability
from rtnav.reliability.guard import (
    DEFAULT_GUARD,
    POSE,
    GuardConfig,
    HeuristicReliability,
    ReliabilityModel,
)
from rtnav.tracking import belief as route_belief
from rtnav.tracking import (
    belief_features,
    belief_readout,
    edge_refinement,
    feature_windows,
    row_rounds,
)
from rtnav.tracking import candidates as cand
from rtnav.tracking.estimate import RouteEstimate, TrackOutcome, geometry
from rtnav.tracking.tracker import check_scan
from rtnav.tracking.tracker_config import DEFAULT_TRACKER, TrackerConfig
from rtnav.tracking.tracker_features import decision_names, describe_scan
from rtnav.tracking.tracker_state import TrackerState, merge

DEFAULT_MODEL = HeuristicReliability()


def _merge_belief(rows, new: route_belief.BeliefState, old: route_belief.BeliefState):
    return jax.tree.map(
        lambda a, b: jnp.where(rows.reshape((-1,) + (1,) * (a.ndim - 1)), a, b), new, old
    )


def recovery_rows(batch: int, fraction: float) -> int:
    """Rows registered with every yaw seed per decision for a batch of `batch` rows."""
    return min(batch, max(1, math.ceil(batch * fraction)))


def _register_recovery(state, memory, index, prior, scan, scan_mask, described, recovering,
                       config: TrackerConfig):  # fmt: skip
    """Window index [B, W] with every yaw seed + prior [B, W, 3] for every recovering row, R
    rows per call (row_rounds). Returns (Candidates [B, W], empty on rows not registered;
    in_call [B] bool)."""
    b, w = index.shape
    r = recovery_rows(b, config.belief.recovery_fraction)

    def call(rows, sel):
        sub = jax.tree.map(lambda a: a[rows], memory)
        got = cand.register(
            scan[rows], scan_mask[rows], jax.tree.map(lambda a: a[rows], described), sub,
            index[rows], jnp.zeros((r, 3)), cand.recovery_seeds(prior[rows], config),
            config.min_confidence_recovery, config, prior=prior[rows],
        )  # fmt: skip
        return cand.scatter_rows(got, rows, sel, b)

    priority = jnp.where(recovering, state.recovery_age + 1, 0)
    return row_rounds.serve_rows(recovering, priority, r, call, cand.empty(b, w))


def scan_odometry(
    last_scan: jax.Array,
    last_mask: jax.Array,
    scan: jax.Array,
    scan_mask: jax.Array,
    delta: jax.Array,
    config: TrackerConfig,
) -> tuple[jax.Array, jax.Array]:
    """The motion since the last decision from the scans: last_scan [B, P, 2] (+ mask) of the
    previous decision registered onto scan [B, P, 2] (+ mask), seeded at the odometry
    increment delta [B, 3] (previous body frame -> current), at no motion and at the
    increment's rotation alone; the best basin (the one nearest the odometry when near-tied).
    Returns (delta [B, 3]: the measured increment where the fit is good, else the odometry's;
    measured [B] bool)."""
    seeds = jnp.stack(
        [
            pose2d.invert(delta),
            jnp.zeros_like(delta),
            pose2d.invert(delta.at[:, :2].set(0.0)),
        ],
        axis=1,
    )[:, None]  # [B, 1, 3, 3]: the previous body frame in the current one
    reg = icp.register(scan, scan_mask, last_scan[:, None], last_mask[:, None], seeds, config.icp)
    fit = jax.tree.map(
        lambda x: x[:, 0], cand.basin_fit(reg, pose2d.invert(delta)[:, None], config)
    )
    ok = (
        jnp.any(last_mask, axis=1)
        & fit.has_basin
        & (fit.inliers >= config.min_inliers)
        & (fit.confidence >= config.belief.odometry_min_confidence)
    )
    return jnp.where(ok[:, None], pose2d.invert(fit.pose), delta), ok


def refine_anchors(
    state: TrackerState, memory: RouteMemory, config: TrackerConfig
) -> tuple[TrackerState, jax.Array]:
    """Rows at their first decision get the memory's edges measured from its scans
    (rtnav.tracking.edge_refinement) and their belief restarted on that view, as `init_belief` would
    have placed it with the measured anchors; skipped (lax.cond) when no row is at its first
    decision (rows the paper's tracker decides for count decisions too, so they take part in
    one call at most). Returns (state, the rows refined [B] bool)."""
    need = state.active & (state.decisions == 0) & ~state.anchors_refined

    def run(s):
        got = edge_refinement.refine(memory, config, need)
        pose = jnp.where(need[:, None, None], got.pose, s.anchor_pose)
        cumdist = jnp.where(need[:, None], got.cumdist, s.anchor_cumdist)
        fresh = route_belief.init_belief(edge_refinement.view(memory, pose, cumdist), s.last_odom)
        return s.replace(
            anchor_pose=pose,
            anchor_cumdist=cumdist,
            anchors_refined=s.anchors_refined | need,
            belief=_merge_belief(need, fresh, s.belief),
        )

    return jax.lax.cond(jnp.any(need), run, lambda s: s, state), need


def track(
    state: TrackerState,
    memory: RouteMemory,
    odom: Odometry,
    scan_pts: jax.Array,
    scan_mask: jax.Array,
    config: TrackerConfig = DEFAULT_TRACKER,
    model: ReliabilityModel = DEFAULT_MODEL,
    guard: GuardConfig = DEFAULT_GUARD,
) -> tuple[TrackerState, RouteEstimate]:
    """One Return decision for every row (jittable with config static); see tracker.Tracker.

    scan_pts: [B, P, 2] metres, body frame (voxelised like the anchors); scan_mask: [B, P].
    odom: the rows' odometry (same frame as the memory). model scores the decision features
    into the reliabilities that temper the evidence; guard: per-row mode (GATE_NONE rows are
    authorised throughout) and thresholds (logged as `trusted` only).
    """
    bc = config.belief
    scan_pts, scan_mask = check_scan(memory, scan_pts, scan_mask)
    b = scan_pts.shape[0]
    if bc.window > memory.capacity:
        raise ValueError(f"belief window {bc.window} exceeds the memory capacity {memory.capacity}")
    active = state.active
    refined = jnp.zeros((b,), bool)
    if bc.refine_edges:
        state, refined = refine_anchors(state, memory, config)
        memory = edge_refinement.view(memory, state.anchor_pose, state.anchor_cumdist)

    # 1. Motion.
    delta = pose2d.compose(pose2d.invert(state.last_odom), odom.pose)
    path = odom.distance - state.last_distance
    if bc.scan_odometry:
        delta, measured = scan_odometry(
            state.last_scan, state.last_scan_mask, scan_pts, scan_mask, delta, config
        )
        path = jnp.where(measured, jnp.hypot(delta[:, 0], delta[:, 1]), path)
    pred = route_belief.predict(state.belief, memory, delta, bc, distance=path)
    pred = _merge_belief(active, pred, state.belief)
    s_pred = belief_readout.summary(pred, bc)
    mode = s_pred.mode
    mode_offset = jnp.take_along_axis(pred.offset, mode[:, None, None], axis=1)[:, 0]
    mode_robot = pose2d.compose(route_memory.take(memory.pose, mode), mode_offset)
    geo_pred = geometry(memory, mode_robot, jnp.maximum(mode - 1, 0))

    # 2-3. Registrations of the window, each candidate seeded from its own hypothesis.
    index, in_window = route_belief.window_top_mass(pred, bc.window, bc.window_locality)
    if bc.window_includes_target and bc.window > 1:
        target = mode - 1
        index, in_window = route_belief.window_with(index, in_window, target, target >= 0)
    index = jnp.where(in_window, index, -1)
    offsets = jnp.take_along_axis(pred.offset, jnp.maximum(index, 0)[..., None], axis=1)
    prior = pose2d.invert(offsets)
    described = describe_scan(scan_pts, scan_mask)
    seeds = icp.tracking_seeds(prior, bc.yaw_offsets_deg)
    trk = cand.register(
        scan_pts, scan_mask, described, memory, index, mode_robot, seeds, config.min_confidence,
        config, prior=prior,
    )  # fmt: skip
    recovering = active & (state.fail_streak >= bc.recovery_after)
    rec, in_rec = _register_recovery(
        state, memory, index, prior, scan_pts, scan_mask, described, recovering, config
    )
    c = cand.pick(in_rec, rec, trk)
    # A registration far from its hypothesis' prediction is a wrong fit or a wrong prediction:
    # neither evidence for nor against the anchor, and no correction, until recovery (whose
    # seeds do not trust the prediction) registers the window again.
    surprise = pose2d.compose(prior, pose2d.invert(c.pose))  # registered robot in predicted
    consistent = in_rec[:, None] | (
        (jnp.hypot(surprise[..., 0], surprise[..., 1]) <= bc.consistency_translation)
        & (jnp.abs(surprise[..., 2]) <= jnp.deg2rad(bc.consistency_rotation_deg))
    )
    usable = c.valid & c.accepted & consistent

    # 4. Reliability of this decision's evidence (the predicted mode pair).
    ev = belief_features.pair_evidence(c, memory, mode, mode_robot, geo_pred, config)
    windows = feature_windows.push(state.windows, ev.window_values, active)
    features = belief_features.decision_features(
        ev, geo_pred, mode, recovering, in_rec, state.fail_streak, windows, config
    )
    names = decision_names(config)
    rel = jnp.clip(model.score(features, names), 0.0, 1.0)
    temperature = route_belief.temperature_from_reliability(rel[:, POSE], bc)

    # 5. Measurement.
    ll = route_belief.candidate_log_likelihood(c, bc)
    measured = c.valid & (consistent | ~c.accepted)
    post = route_belief.update(pred, ll, c.index, measured, bc, temperature=temperature)
    post = route_belief.correct_offsets(post, memory, c.index, c.pose, usable, bc)
    post = route_belief.rebin(post, memory, bc)
    post = _merge_belief(active, post, state.belief)

    # 6. Estimate and the belief's own gate.
    s = belief_readout.summary(post, bc)
    good = usable & (c.confidence >= bc.good_confidence)
    fix = jnp.any(good & (jnp.abs(c.index - s.mode[:, None]) <= bc.agreement_radius), axis=1)
    since_fix = jnp.where(fix, 0, state.since_fix + 1).astype(jnp.int32)
    gate_ok = belief_readout.gate(s, bc) & (since_fix <= bc.gate_stale) & active
    g = reliability.belief_guard(gate_ok, rel, guard, bc.override_needs_pose)
    own = None
    if bc.target_from_own_registration:
        readable = usable
        if bc.target_skips_consistency:
            confident = c.accepted & ~c.multimodal & (c.confidence >= bc.good_confidence)
            readable = usable | (c.valid & confident)
        own = (c.index, c.pose, readable)
    fields = belief_readout.to_estimate_fields(post, memory, own, bc, reached=state.current)
    current = fields.pop("current")
    pose = fields.pop("pose")
    new = state.replace(
        current=current,
        confidence=s.agreement,
        fail_streak=jnp.where(fix, 0, state.fail_streak + 1).astype(jnp.int32),
        recovery_age=jnp.where(in_rec, 0, state.recovery_age + 1).astype(jnp.int32),
        decisions=state.decisions + 1,
        windows=windows,
        belief=post,
        last_odom=odom.pose,
        last_distance=odom.distance,
        since_fix=since_fix,
        last_scan=scan_pts,
        last_scan_mask=scan_mask,
    )
    new = merge(active, new, state)

    R = TrackOutcome
    outcome = jnp.select(
        [~active, in_rec, jnp.any(usable, axis=1)],
        [R.INACTIVE, R.BELIEF_RECOVERY, R.BELIEF_UPDATED],
        R.BELIEF_PREDICTED,
    ).astype(jnp.int32)
    s_t = len(bc.yaw_offsets_deg)
    s_r = config.recovery_yaw_seeds + 1
    s_o = 3 if bc.scan_odometry else 0
    i32 = jnp.int32
    cost = (
        (bc.window * s_t + s_o) * active.astype(i32)
        + bc.window * s_r * in_rec.astype(i32)
        + edge_refinement.registrations(memory.count, config) * refined.astype(i32)
    )
    f32 = jnp.float32
    summary_cols = jnp.stack(
        [
            s.mode_mass, s.entropy, s.modes.astype(f32), s.agreement, gate_ok.astype(f32),
            since_fix.astype(f32),
        ],
        axis=-1,
    )  # fmt: skip
    multimodal = (s.modes > 1) & active
    est = RouteEstimate(
        current=new.current,
        pose=pose,
        confidence=jnp.where(active, s.agreement, 0.0),
        relocalised=fix & active,
        multimodal=multimodal,
        ambiguous=multimodal,
        recovering=recovering,
        promoted=(new.current != state.current) & active,
        outcome=outcome,
        registrations=cost.astype(jnp.int32),
        reliability=rel,
        guard=g,
        features=features,
        belief=jnp.where(active[:, None], summary_cols, jnp.nan),
        feature_names=names,
        **fields,
    )
    return new, est
