"""Temporal route belief: a discrete Bayes filter over the anchors of the reversed route.

Hypothesis k of a row means "the robot is in anchor k's cell of the route" (the tracker's
`current`; the target is k - 1). Anchor k's cell runs from `cell_lead` before k to
`cell_lead` before k - 1, so the target changes where the oracle's does (0.35 m before it is
reached). Per hypothesis the belief keeps a continuous part:
- `progress` [B, K]: metres of route travelled past anchor k towards anchor k - 1 (negative:
  not yet there), the coordinate the motion model moves along;
- `offset` [B, K, 3]: the robot pose in anchor k's frame (SE(2)), the geometry the estimate
  reads (bearing and distance to the target).

Motion (`predict`): hypothesis i's pose is composed with the odometry increment and its
progress advances by the increment's projection on the Return direction at anchor i (before a
corner anchor, on the edge arriving at it: rtnav.tracking.progress), a (signed)
a_i; its position is then Gaussian in route distance, N(progress_i + a_i, sigma^2) with
sigma^2 = progress_std_min^2 + motion_noise^2 * path (path: metres travelled), and its mass goes
to each anchor j in proportion to the Gaussian's integral over j's cell (from the recorded
cumulative distances). A stationary robot keeps its mass; one that crossed a cell boundary
hands it on; one that walked away from home hands it back. The pieces' means (truncated-normal
moments) and offsets (re-expressed through the recorded anchor poses) are mixed per destination
by mass. Along-route uncertainty lives in the spread of mass over anchors, not in a variance per
hypothesis: the per-step kernel does not accumulate dead-reckoning drift (measurements do the
correcting; `correct_offsets` resets the continuous part from a registration, `rebin` then
moves mass whose registered position lies in a neighbouring cell).

Measurement (`update`): per-candidate log-likelihoods [B, W] of a window of anchors (relative
to an uninformative 0: anchors outside the window are unchanged), tempered per row by a
temperature (from reliability: `temperature_from_reliability`), added in log space and
renormalised. `measurement_log_likelihood` gives the documented formula from registration
statistics. Nothing collapses multimodality: two aliased anchors with equal likelihoods keep
equal mass. A floor (`floor` of the mass spread uniformly over recorded anchors, mixed in after
every step) keeps every hypothesis alive so the filter can recover.

Unrecorded slots (k >= count) have log-probability -inf and never receive mass; padding K
changes nothing. A row with no anchors has no mass (its summary reports mode 0, mass 0).
The belief's own reliability and the route estimate read off it: rtnav.tracking.belief_readout.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct
from jax.scipy.special import logsumexp, ndtr

from rtnav.kernels import pose2d
from rtnav.memory.route_memory import RouteMemory
from rtnav.tracking import progress as route_progress
from rtnav.tracking.belief_config import DEFAULT_BELIEF, BeliefConfig

_TINY = 1e-30  # cell masses below this count as 0 for the mass, not for the mixing weights


@struct.dataclass
class BeliefState:
    """Belief of every row over its K anchor slots.

    log_prob: [B, K] log-probabilities (-inf on unrecorded slots; logsumexp 0 where count > 0).
    progress: [B, K] m of route past anchor k towards k - 1, per hypothesis.
    offset: [B, K, 3] robot pose (x m, y m, yaw rad) in anchor k's frame, per hypothesis.
    valid: [B, K] bool, recorded anchors (memory.valid at `init_belief`).
    """

    log_prob: jax.Array
    progress: jax.Array
    offset: jax.Array
    valid: jax.Array

    @property
    def prob(self) -> jax.Array:
        """[B, K] probabilities (0 on unrecorded slots)."""
        return jnp.exp(self.log_prob)


def _normalise(logp: jax.Array, valid: jax.Array) -> jax.Array:
    """logp [B, K] renormalised over valid [B, K]; rows without valid slots: all -inf."""
    logp = jnp.where(valid, logp, -jnp.inf)
    any_valid = jnp.any(valid, axis=-1, keepdims=True)
    lse = logsumexp(jnp.where(any_valid, logp, 0.0), axis=-1, keepdims=True)
    return jnp.where(valid & any_valid, logp - lse, -jnp.inf)


def _with_floor(logp: jax.Array, valid: jax.Array, floor: float) -> jax.Array:
    """(1 - floor) p + floor / n_valid on valid slots, in log space (logp normalised)."""
    if floor == 0:
        return logp
    n = jnp.maximum(jnp.sum(valid, axis=-1, keepdims=True), 1).astype(logp.dtype)
    mixed = jnp.logaddexp(logp + jnp.log1p(-floor), jnp.log(floor) - jnp.log(n))
    return jnp.where(valid, mixed, -jnp.inf)


def init_belief(memory: RouteMemory, odom_pose: jax.Array | None = None) -> BeliefState:
    """The belief at the Return start: all mass on the last recorded anchor (count - 1, the
    final anchor recorded at the Return start). Offsets: odom_pose [B, 3] (the robot in the
    memory's odometry frame) seen from every anchor, inv(pose_k) o odom_pose, so every
    hypothesis starts from the same dead-reckoned pose; None: zero (robot at each anchor)."""
    valid = memory.valid
    b, k = valid.shape
    last = jnp.maximum(memory.count - 1, 0)
    at_last = (jnp.arange(k)[None, :] == last[:, None]) & valid
    if odom_pose is None:
        offset = jnp.zeros((b, k, 3), jnp.float32)
    else:
        odom_pose = jnp.asarray(odom_pose, jnp.float32)
        if odom_pose.shape != (b, 3):
            raise ValueError(f"odom_pose must be [B={b}, 3], got shape {odom_pose.shape}")
        offset = pose2d.compose(pose2d.invert(memory.pose), odom_pose[:, None])
    return BeliefState(
        log_prob=jnp.where(at_last, 0.0, -jnp.inf).astype(jnp.float32),
        progress=jnp.zeros((b, k), jnp.float32),
        offset=jnp.where(valid[..., None], offset, 0.0).astype(jnp.float32),
        valid=valid,
    )


def check_state(state: BeliefState, memory: RouteMemory) -> None:
    """Raises ValueError unless the belief's [B, K] matches the memory's anchor slots."""
    b, k = state.log_prob.shape
    if memory.pose.shape[:2] != (b, k):
        raise ValueError(
            f"belief is [B={b}, K={k}] but memory anchors are {tuple(memory.pose.shape[:2])}"
        )


def _cells(cumdist: jax.Array, valid: jax.Array, lead: float) -> tuple[jax.Array, jax.Array]:
    """Extent of each anchor's route cell [B, K] in its own progress coordinate: (behind,
    towards k + 1; ahead, towards k - 1), +inf past the route's ends. Every boundary lies
    `lead` before its anchor, so anchor k's cell is [-lead, gap_k - lead] of progress past k
    (width gap_k = c_k - c_(k-1) >= 0; an anchor recorded where the previous one lies, e.g. the
    final anchor, has an empty cell: the robot there has already reached the next one)."""
    inf = jnp.full_like(cumdist[:, :1], jnp.inf)
    gap = cumdist[:, 1:] - cumdist[:, :-1]  # gap[:, k - 1] = c_k - c_(k-1)
    nxt_valid = jnp.concatenate([valid[:, 1:], jnp.zeros_like(valid[:, :1])], axis=1)
    behind = jnp.where(nxt_valid, lead, jnp.inf) * jnp.ones_like(cumdist)
    ahead = jnp.concatenate([inf, gap - lead], axis=1)
    return behind, ahead


def _cell_moments(x, sigma, lo, hi):
    """Mass and mean of N(x, sigma^2) [.., K, 1] over cells [lo, hi] [.., K, K]."""
    a = (lo - x) / sigma
    c = (hi - x) / sigma
    # Upper tail cells lose precision as 1 - 1: integrate the mirrored tail there.
    upper = a > 0
    z = jnp.where(upper, ndtr(-a) - ndtr(-c), ndtr(c) - ndtr(a))
    z = jnp.maximum(z, 0.0)
    pdf_a = jnp.where(jnp.isfinite(a), jax.scipy.stats.norm.pdf(a), 0.0)
    pdf_c = jnp.where(jnp.isfinite(c), jax.scipy.stats.norm.pdf(c), 0.0)
    safe = z > _TINY
    mean = x + sigma * (pdf_a - pdf_c) / jnp.where(safe, z, 1.0)
    mean = jnp.where(safe, jnp.clip(mean, lo, hi), jnp.clip(x, lo, hi))
    return z, mean


def _redistribute(
    state: BeliefState,
    memory: RouteMemory,
    position: jax.Array,
    path: jax.Array,
    config: BeliefConfig,
    floor: bool,
) -> BeliefState:
    """Hands each hypothesis' mass to the cells its position distribution covers.

    position: [B, K] progress of each source hypothesis (m past its anchor, towards k - 1)
    after the motion; path: [B] m travelled (sets the spread); state.offset: the sources'
    robot poses after the motion. Destinations mix their sources' progress (truncated-normal
    means) and poses (re-expressed in the destination anchor's frame) by contributed mass.
    """
    valid = state.valid
    c = memory.cumdist
    behind, ahead = _cells(c, valid, config.cell_lead)
    u = c[:, :, None] - c[:, None, :]  # [B, i, j]: anchor j in source i's progress coordinate
    lo = u - behind[:, None, :]
    hi = u + ahead[:, None, :]
    sigma2 = config.progress_std_min**2 + config.motion_noise**2 * path
    sigma = jnp.sqrt(sigma2)[:, None, None]
    z, mean = _cell_moments(position[:, :, None], sigma, lo, hi)
    z = jnp.where(valid[:, None, :], z, 0.0)
    log_z = jnp.log(jnp.where(z > _TINY, z, 1.0)) + jnp.where(z > _TINY, 0.0, -jnp.inf)
    src = state.log_prob[:, :, None]  # [B, i, 1]
    log_mass = logsumexp(src + log_z, axis=1)  # [B, j]
    # Mixing weights of the sources of each destination; a destination no source reaches
    # (mass 0 before the floor) takes the sources' own masses (where the belief puts the robot).
    log_w = src + jnp.log(jnp.maximum(z, _TINY))
    w = jax.nn.softmax(jnp.where(jnp.isfinite(src), log_w, -jnp.inf), axis=1)
    w = jnp.where(jnp.any(jnp.isfinite(src), axis=1, keepdims=True), w, 0.0)
    progress = jnp.sum(w * (mean - u), axis=1)
    rel = pose2d.compose(pose2d.invert(memory.pose)[:, :, None], memory.pose[:, None])
    # rel[b, j, i] = inv(pose_j) o pose_i: re-expresses hypothesis i's robot in anchor j.
    seen = pose2d.compose(rel, state.offset[:, None])  # [B, j, i, 3]
    wt = jnp.swapaxes(w, 1, 2)  # [B, j, i]
    xy = jnp.sum(wt[..., None] * seen[..., :2], axis=2)
    yaw = jnp.arctan2(
        jnp.sum(wt * jnp.sin(seen[..., 2]), axis=2), jnp.sum(wt * jnp.cos(seen[..., 2]), axis=2)
    )
    offset = jnp.concatenate([xy, yaw[..., None]], axis=-1)
    has = jnp.any(valid, axis=-1)[:, None]
    logp = _normalise(log_mass, valid)
    if floor:
        logp = _with_floor(logp, valid, config.floor)
    return state.replace(
        log_prob=logp,
        progress=jnp.where(has & valid, progress, state.progress),
        offset=jnp.where((has & valid)[..., None], offset, state.offset),
    )


def predict(
    state: BeliefState,
    memory: RouteMemory,
    odom_delta: jax.Array,
    config: BeliefConfig = DEFAULT_BELIEF,
    distance: jax.Array | None = None,
) -> BeliefState:
    """Motion along the reversed route (see the module docstring).

    odom_delta: [B, 3] the robot's motion since the last step, in its previous body frame
    (inv(previous odometry pose) o new pose; commanded or measured odometry). Each hypothesis
    advances by the motion's projection on the Return direction at its anchor (signed: a robot
    walking away from home moves its belief back along the route; turning in place moves
    nothing). distance: [B] m of path travelled (e.g. the odometry distance increase), which
    sets the spread; None: the chord hypot(dx, dy) of odom_delta.
    """
    check_state(state, memory)
    b = state.log_prob.shape[0]
    odom_delta = jnp.asarray(odom_delta, jnp.float32)
    if odom_delta.shape != (b, 3):
        raise ValueError(f"odom_delta must be [B={b}, 3], got shape {odom_delta.shape}")
    if distance is None:
        path = jnp.hypot(odom_delta[:, 0], odom_delta[:, 1])
    else:
        path = jnp.asarray(distance, jnp.float32)
        if path.shape != (b,):
            raise ValueError(f"distance must be [B={b}], got shape {path.shape}")
        path = jnp.maximum(path, 0.0)
    moved = pose2d.compose(state.offset, odom_delta[:, None])  # [B, K, 3]
    step = moved[..., :2] - state.offset[..., :2]
    along = route_progress.progress_direction(memory, state.progress, config)
    advance = jnp.sum(step * along, axis=-1)
    return _redistribute(
        state.replace(offset=moved), memory, state.progress + advance, path, config, floor=True
    )


def rebin(state: BeliefState, memory: RouteMemory, config: BeliefConfig = DEFAULT_BELIEF):
    """Moves each hypothesis' mass to the cell its progress lies in, without motion or floor
    (after `correct_offsets`: a registration that places the robot past its anchor's cell
    hands that anchor's mass to the next one)."""
    check_state(state, memory)
    zero = jnp.zeros(state.log_prob.shape[:1], jnp.float32)
    return _redistribute(state, memory, state.progress, zero, config, floor=False)


def check_window(state: BeliefState, window, valid, name: str, values, last: int | None = None):
    """Checked (window [B, W] int32, valid [B, W] bool, values [B, W] or [B, W, last] f32);
    `name` names `values` in the error."""
    b = state.log_prob.shape[0]
    window = jnp.asarray(window)
    if window.ndim != 2 or window.shape[0] != b:
        raise ValueError(f"window must be [B={b}, W], got shape {window.shape}")
    valid = jnp.asarray(valid, bool)
    if valid.shape != window.shape:
        raise ValueError(f"valid must be {window.shape}, got {valid.shape}")
    values = jnp.asarray(values, jnp.float32)
    want = window.shape + (() if last is None else (last,))
    if values.shape != want:
        raise ValueError(f"{name} must be {want}, got {values.shape}")
    return window.astype(jnp.int32), valid, values


def _scatter_mask(state: BeliefState, window: jax.Array, valid: jax.Array) -> jax.Array:
    """[B, W, K] one-hot of window entries that are recorded anchors, first occurrence only."""
    k = state.log_prob.shape[1]
    hit = (window[..., None] == jnp.arange(k)) & valid[..., None]
    hit = hit & jnp.take_along_axis(state.valid, jnp.clip(window, 0, k - 1), axis=1)[..., None]
    earlier = jnp.cumsum(hit, axis=1) - hit  # duplicates of an earlier entry are ignored
    return hit & (earlier == 0)


def update(
    state: BeliefState,
    log_likelihood: jax.Array,
    window: jax.Array,
    valid: jax.Array,
    config: BeliefConfig = DEFAULT_BELIEF,
    temperature: jax.Array | None = None,
) -> BeliefState:
    """Bayes update with window [B, W] int anchors' log_likelihood [B, W] (valid [B, W] bool).

    log p'(k) = log p(k) + ll(k) / T - log Z, ll = 0 for anchors not (validly) in the window;
    then the floor. temperature: [B] per row (`temperature_from_reliability`); None: config's.
    Duplicate window entries count once (the first).
    """
    window, valid, ll = check_window(state, window, valid, "log_likelihood", log_likelihood)
    b = ll.shape[0]
    if temperature is None:
        t = jnp.full((b,), config.temperature, jnp.float32)
    else:
        t = jnp.asarray(temperature, jnp.float32)
        if t.shape != (b,):
            raise ValueError(f"temperature must be [B={b}], got shape {t.shape}")
    onehot = _scatter_mask(state, window, valid)
    ll = jnp.where(valid, ll, 0.0)
    per_anchor = jnp.sum(jnp.where(onehot, ll[..., None], 0.0), axis=1) / t[:, None]
    logp = _normalise(state.log_prob + per_anchor, state.valid)
    return state.replace(log_prob=_with_floor(logp, state.valid, config.floor))


def temperature_from_reliability(
    reliability: jax.Array, config: BeliefConfig = DEFAULT_BELIEF
) -> jax.Array:
    """[B] likelihood temperature from a calibrated reliability [B] in [0, 1]:
    T = temperature / clip(r, min_reliability, 1), so an unreliable registration moves the
    belief less."""
    r = jnp.clip(jnp.asarray(reliability, jnp.float32), config.min_reliability, 1.0)
    return config.temperature / r


def measurement_log_likelihood(
    confidence: jax.Array,
    inliers: jax.Array,
    accepted: jax.Array,
    config: BeliefConfig = DEFAULT_BELIEF,
) -> jax.Array:
    """[B, W] log-likelihood ratio of each candidate anchor from its registration.

    score = confidence x min(1, inliers / inlier_scale) for accepted candidates, else 0
    (confidence: tracker_candidates' overlap x residual term, in [0, 1]);
    ll = log(score + score_epsilon) - log(null_score + score_epsilon): 0 at the score of an
    anchor the robot is not at, log(eps / (null + eps)) for a rejected candidate.
    """
    confidence = jnp.asarray(confidence, jnp.float32)
    inliers = jnp.asarray(inliers, jnp.float32)
    accepted = jnp.asarray(accepted, bool)
    if inliers.shape != confidence.shape or accepted.shape != confidence.shape:
        raise ValueError(
            f"confidence, inliers, accepted must share a shape, got {confidence.shape}, "
            f"{inliers.shape}, {accepted.shape}"
        )
    score = jnp.where(
        accepted,
        jnp.clip(confidence, 0.0, 1.0) * jnp.minimum(1.0, inliers / config.inlier_scale),
        0,
    )
    eps = config.score_epsilon
    return jnp.log(score + eps) - jnp.log(config.null_score + eps)


def candidate_log_likelihood(candidates, config: BeliefConfig = DEFAULT_BELIEF) -> jax.Array:
    """`measurement_log_likelihood` of tracker_candidates.Candidates [B, C] (rejected and
    empty slots score 0)."""
    return measurement_log_likelihood(
        candidates.confidence, candidates.inliers, candidates.accepted & candidates.valid, config
    )


def correct_offsets(
    state: BeliefState,
    memory: RouteMemory,
    window: jax.Array,
    anchor_in_scan: jax.Array,
    accepted: jax.Array,
    config: BeliefConfig = DEFAULT_BELIEF,
) -> BeliefState:
    """Resets the continuous part of registered hypotheses: window [B, W] anchors whose
    registration (anchor_in_scan [B, W, 3], the anchor frame in the scan frame, as
    tracker_candidates.Candidates.pose) was accepted [B, W] bool get offset = inv(pose) and
    progress = its projection on the Return direction at the anchor (with
    config.progress_on_arrival_edge, on the edge arriving at the anchor while the robot is
    before it: `route_progress.progress_of`). Masses are unchanged."""
    check_state(state, memory)
    window, accepted, pose = check_window(
        state, window, accepted, "anchor_in_scan", anchor_in_scan, last=3
    )
    onehot = _scatter_mask(state, window, accepted)  # [B, W, K]
    robot = pose2d.invert(pose)  # robot in the anchor frame
    got = jnp.any(onehot, axis=1)
    off = jnp.sum(jnp.where(onehot[..., None], robot[:, :, None], 0.0), axis=1)
    prog = route_progress.progress_of(memory, off[..., :2], config)
    return state.replace(
        offset=jnp.where(got[..., None], off, state.offset),
        progress=jnp.where(got, prog, state.progress),
    )


def window_around_mode(
    state: BeliefState, window: int | None = None, ahead: int | None = None
) -> tuple[jax.Array, jax.Array]:
    """Candidate anchors around the mode, in reverse-route order (descending index).

    window: W (default config's 5); ahead: of these, anchors ahead of the mode (default
    min(3, W - 1)). Near the route's ends the window shifts to stay on recorded anchors.
    Returns (index [B, W] int32, valid [B, W] bool: a recorded anchor).
    """
    w = DEFAULT_BELIEF.window if window is None else int(window)
    if w < 1:
        raise ValueError(f"window must be >= 1, got {w}")
    a = min(DEFAULT_BELIEF.window_ahead, w - 1) if ahead is None else int(ahead)
    if not 0 <= a < w:
        raise ValueError(f"ahead must be in [0, {w}), got {a}")
    count = jnp.sum(state.valid, axis=-1)
    mode = jnp.argmax(state.log_prob, axis=-1)
    low = jnp.clip(mode - a, 0, jnp.maximum(count - w, 0))  # lowest index of the window
    idx = (low[:, None] + (w - 1) - jnp.arange(w)[None, :]).astype(jnp.int32)
    return idx, idx < count[:, None]


def window_top_mass(
    state: BeliefState, window: int | None = None, locality: float | None = None
) -> tuple[jax.Array, jax.Array]:
    """The W most probable recorded anchors of each row (covers every mode of a multimodal
    belief, which `window_around_mode` does not).

    Anchors are ranked by log-mass - locality x (|k - mode| + 0.5 [k behind the mode]) (default
    locality: BeliefConfig.window_locality): among anchors of equal mass (the floor) the ones
    nearest the mode, ahead first, win. Returns (index [B, W] int32, valid [B, W]).
    """
    w = DEFAULT_BELIEF.window if window is None else int(window)
    lam = DEFAULT_BELIEF.window_locality if locality is None else float(locality)
    k = state.log_prob.shape[1]
    if not 1 <= w <= k:
        raise ValueError(f"window must be in [1, K={k}], got {w}")
    if lam < 0:
        raise ValueError(f"locality must be >= 0, got {lam}")
    mode = jnp.argmax(state.log_prob, axis=-1)[:, None]
    ks = jnp.arange(k)[None, :]
    away = jnp.abs(ks - mode) + 0.5 * (ks > mode)
    score, idx = jax.lax.top_k(state.log_prob - lam * away, w)
    return idx.astype(jnp.int32), jnp.isfinite(score)


def window_with(
    index: jax.Array, valid: jax.Array, anchor: jax.Array, anchor_valid: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """The window index [B, W] (+ valid [B, W]) with anchor [B] in it: where a valid
    (anchor_valid [B]) anchor is missing, it replaces the last entry (the lowest-ranked of
    `window_top_mass`); rows that hold it already, or whose anchor is not valid, are unchanged."""
    index = jnp.asarray(index, jnp.int32)
    anchor = jnp.asarray(anchor, jnp.int32)
    if index.ndim != 2 or anchor.shape != index.shape[:1] or valid.shape != index.shape:
        raise ValueError(
            f"window_with needs index and valid [B, W] and anchor [B], got {index.shape}, "
            f"{valid.shape}, {anchor.shape}"
        )
    present = jnp.any(valid & (index == anchor[:, None]), axis=1)
    put = (jnp.asarray(anchor_valid, bool) & ~present)[:, None] & (
        jnp.arange(index.shape[1]) == index.shape[1] - 1
    )[None, :]
    return jnp.where(put, anchor[:, None], index), valid | put
