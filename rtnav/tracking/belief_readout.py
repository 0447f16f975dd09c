"""Read-outs of the route belief (rtnav.tracking.belief): its own reliability (mode, mass,
entropy, modes, agreement; the gate of the belief tracker's interfaces) and the route
estimate's fields from the mode hypothesis."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from rtnav.kernels import pose2d
from rtnav.memory import route_memory
from rtnav.memory.route_memory import RouteMemory
from rtnav.tracking import belief as route_belief
from rtnav.tracking import estimate as route_estimate
from rtnav.tracking import oracle as route_oracle
from rtnav.tracking.belief import BeliefState
from rtnav.tracking.belief_config import DEFAULT_BELIEF, BeliefConfig


@struct.dataclass
class BeliefSummary:
    """Reliability of the belief itself, all [B]."""

    mode: jax.Array  # int32 anchor of highest mass
    mode_mass: jax.Array  # its probability
    entropy: jax.Array  # normalised by log(recorded anchors), in [0, 1]; 0 with one anchor
    modes: jax.Array  # int32 local maxima holding >= mode_threshold
    agreement: jax.Array  # mass within agreement_radius anchors of the mode


def summary(state: BeliefState, config: BeliefConfig = DEFAULT_BELIEF) -> BeliefSummary:
    """Mode, its mass, normalised entropy, number of modes and agreement of every row."""
    p = state.prob
    k = p.shape[1]
    mode = jnp.argmax(state.log_prob, axis=-1).astype(jnp.int32)
    mode_mass = jnp.take_along_axis(p, mode[:, None], axis=1)[:, 0]
    plogp = jnp.where(p > 0, p * state.log_prob, 0.0)
    n = jnp.sum(state.valid, axis=-1)
    entropy = jnp.where(
        n > 1, -jnp.sum(plogp, axis=-1) / jnp.log(jnp.maximum(n, 2).astype(p.dtype)), 0.0
    )
    pad = jnp.zeros_like(p[:, :1])
    left = jnp.concatenate([pad, p[:, :-1]], axis=1)
    right = jnp.concatenate([p[:, 1:], pad], axis=1)
    # Strict on one side so a plateau of two equal neighbours is one mode.
    peak = (p > left) & (p >= right) & (p >= config.mode_threshold) & state.valid
    near = jnp.abs(jnp.arange(k)[None, :] - mode[:, None]) <= config.agreement_radius
    return BeliefSummary(
        mode=mode,
        mode_mass=mode_mass,
        entropy=jnp.clip(entropy, 0.0, 1.0),
        modes=jnp.sum(peak, axis=-1).astype(jnp.int32),
        agreement=jnp.sum(jnp.where(near, p, 0.0), axis=-1),
    )


def gate(s: BeliefSummary, config: BeliefConfig = DEFAULT_BELIEF) -> jax.Array:
    """[B] bool: the belief is trustworthy (one mode, agreement >= gate_agreement, normalised
    entropy <= gate_entropy)."""
    return (
        (s.modes == 1) & (s.agreement >= config.gate_agreement) & (s.entropy <= config.gate_entropy)
    )


def to_estimate_fields(
    state: BeliefState,
    memory: RouteMemory,
    registration: tuple[jax.Array, jax.Array, jax.Array] | None = None,
    config: BeliefConfig = DEFAULT_BELIEF,
    reached: jax.Array | None = None,
) -> dict[str, jax.Array]:
    """route_estimate fields from the mode hypothesis: `pose` (robot in the odometry frame),
    route_estimate.geometry's fields towards the target anchor (bearing, distance, dx, dy,
    remaining, home...) and `current`, the anchor reached (target + 1, at most the start).
    The search starts at the mode (or at `reached`, below); the target is max(start - 1, 0),
    or with config.target_by_projection the oracle's progress rule
    (route_oracle.progress_target) applied to the mode's robot from the start on: a robot
    that cut a corner or left the route sideways heads for the end of the nearest segment
    ahead, as the Oracle rows' target does, not back to the anchor of its cell.

    registration: optional (window [B, W] anchors, anchor_in_scan [B, W, 3], accepted [B, W])
    of this decision, as `correct_offsets` takes them. Where the target is among the accepted
    and places the robot within the consistency bounds (config.consistency_translation,
    consistency_rotation_deg) of where the mode does, `pose` is the target's anchor pose o that
    registration's robot (the robot placed against the target's own scan); elsewhere the
    mode's anchor pose o the mode's offset. The bounds keep a target hypothesis that has slid
    along a corridor (its own fits consistent with its own wrong offset) from taking over the
    read-out of a mode that is right.

    reached: optional [B] int32, the anchor the previous decision reached; with
    config.target_regress_after > 0 the target's search starts there instead of at the mode
    unless the mode is ahead of it or that many anchors behind (BeliefConfig)."""
    route_belief.check_state(state, memory)
    mode = jnp.argmax(state.log_prob, axis=-1).astype(jnp.int32)
    robot = pose2d.compose(
        route_memory.take(memory.pose, mode), route_memory.take(state.offset, mode)
    )
    start = mode
    if reached is not None and config.target_regress_after > 0:
        reached = jnp.asarray(reached, jnp.int32)
        behind = (mode > reached) & (mode < reached + config.target_regress_after)
        start = jnp.where(behind, reached, mode)
    if config.target_by_projection:
        target = route_oracle.progress_target(
            memory.pose[..., :2],
            robot[:, :2],
            start,
            route_oracle.OracleTargetConfig(reach=config.target_reach),
        )
        target = jnp.where(memory.count > 1, jnp.minimum(target, jnp.maximum(start - 1, 0)), 0)
    else:
        target = jnp.maximum(start - 1, 0)
    current = jnp.minimum(start, target + 1)
    if registration is not None:
        window, accepted, pose = route_belief.check_window(
            state, registration[0], registration[2], "anchor_in_scan", registration[1], last=3
        )
        hit = accepted & (window == target[:, None])
        first = jnp.argmax(hit, axis=1)
        own = pose2d.invert(jnp.take_along_axis(pose, first[:, None, None], axis=1)[:, 0])
        own_robot = pose2d.compose(route_memory.take(memory.pose, target), own)
        d = pose2d.compose(pose2d.invert(robot), own_robot)
        agree = (jnp.hypot(d[:, 0], d[:, 1]) <= config.consistency_translation) & (
            jnp.abs(pose2d.wrap_angle(d[:, 2])) <= jnp.deg2rad(config.consistency_rotation_deg)
        )
        robot = jnp.where((jnp.any(hit, axis=1) & agree)[:, None], own_robot, robot)
    return dict(current=current, pose=robot, **route_estimate.geometry(memory, robot, target))
