"""The route estimate the Return interfaces consume, and its geometry from a pose.

Body frame: x forward, y left; bearings in radians, + = left (CCW). The target anchor is the
one the row heads for (current - 1 in recording index; anchor 0, the start s0, last).

Consumers: route_hint.hint_fields(anchor_index, distance, bearing, remaining, dx, dy, ...,
guard_ok=guard.hint); action_arbiter.arbitrate(..., bearing, distance, ...,
guard_ok=guard.override); terminal_verifier.verify(..., confidence, home_distance,
home_bearing, anchor_distance=distance, anchor_from_start, guard_ok=guard.force_stop);
route_follower.follow(..., pose); stuck_recovery.recover(..., home_distance,
next_bearing=bearing).

The oracle's estimate from simulator pose is rtnav.tracking.oracle; `true_geometry` here gives the
simulator truth of any target (labels, post-hoc checks).
"""

from __future__ import annotations

from enum import IntEnum

import jax
import jax.numpy as jnp
from flax import struct

from rtnav.kernels import pose2d
from rtnav.memory import route_memory
from rtnav.memory.route_memory import RouteMemory
from rtnav.reliability import guard as reliability
from rtnav.tracking.belief_config import BELIEF_COLUMNS


class TrackOutcome(IntEnum):
    """What a decision did to the route state. Proposed for rtnav.reason_codes (6xx)."""

    INACTIVE = 600  # row not tracked (no memory, not in Return)
    LOCALISED = 601  # consistent registration: belief corrected, route state kept
    PROMOTED = 602  # next anchor promoted to current
    PROMOTION_GUARD_BLOCKED = 603  # promotion votes passed, reliability guard refused
    JUMPED = 604  # confirmed relocalisation to another anchor of the recovery window
    JUMP_GUARD_BLOCKED = 605  # confirmed relocalisation, reliability guard refused
    PENDING = 606  # localisation disagrees with the belief: kept, awaiting confirmation
    CLOSURE_FAILED = 607  # current and next disagree and neither dominates
    REJECTED = 608  # no candidate passed the rejection rules: odometry only
    ORACLE = 609  # oracle estimate from simulator pose
    BELIEF_UPDATED = 610  # belief tracker: registration evidence updated the route belief
    BELIEF_PREDICTED = 611  # belief tracker: no candidate accepted, motion model only
    BELIEF_RECOVERY = 612  # belief tracker: the window was registered with every yaw seed


@struct.dataclass
class RouteEstimate:
    """One decision's route estimate per row; all fields [B] unless noted."""

    anchor_index: jax.Array  # int32 target anchor
    current: jax.Array  # int32 anchor reached
    bearing: jax.Array  # rad, body frame, + left: target anchor
    distance: jax.Array  # m to the target anchor
    dx: jax.Array  # m, target anchor in the body frame (forward)
    dy: jax.Array  # m (left)
    remaining: jax.Array  # m: distance + the target's cumulative distance from the start
    home_distance: jax.Array  # m, straight-line distance to anchor 0 (s0)
    home_bearing: jax.Array  # rad, body frame
    anchor_from_start: jax.Array  # m: the target anchor's own distance from anchor 0
    pose: jax.Array  # [B, 3] believed robot pose in the memory's odometry frame
    confidence: jax.Array  # relocalisation confidence in [0, 1]
    relocalised: jax.Array  # bool: this decision's registration localised the row
    multimodal: jax.Array  # bool: a registered candidate was high-confidence multimodal
    ambiguous: jax.Array  # bool: the registration used was multimodal
    recovering: jax.Array  # bool: the row is in recovery (after a failure streak)
    promoted: jax.Array  # bool: the route state advanced this decision
    outcome: jax.Array  # int32 TrackOutcome
    registrations: jax.Array  # int32 candidate x seed registrations run for the row
    reliability: jax.Array  # [B, 3] (r_pose, r_bearing, r_distance)
    guard: reliability.GuardDecision
    features: jax.Array  # [B, F]
    belief: jax.Array  # [B, len(BELIEF_COLUMNS)] the route belief's summary; NaN: no belief
    feature_names: tuple[str, ...] = struct.field(pytree_node=False, default=())


def no_belief(batch: int) -> jax.Array:
    """The `RouteEstimate.belief` of rows without a route belief: [batch, columns] NaN."""
    return jnp.full((batch, len(BELIEF_COLUMNS)), jnp.nan, jnp.float32)


def geometry(memory: RouteMemory, robot: jax.Array, target: jax.Array) -> dict[str, jax.Array]:
    """Estimated quantities for a robot pose [B, 3] in the memory frame and target [B]."""
    t_pose = route_memory.take(memory.pose, target)
    rel = pose2d.compose(pose2d.invert(robot), t_pose)
    home = pose2d.compose(pose2d.invert(robot), memory.pose[:, 0])
    start_xy = memory.pose[:, 0, :2]
    return _quantities(
        memory, rel, home, jnp.linalg.norm(t_pose[:, :2] - start_xy, axis=-1), target
    )


def _quantities(memory, rel, home, from_start, target) -> dict[str, jax.Array]:
    dist = jnp.hypot(rel[:, 0], rel[:, 1])
    return dict(
        anchor_index=target.astype(jnp.int32),
        bearing=jnp.arctan2(rel[:, 1], rel[:, 0]),
        distance=dist,
        dx=rel[:, 0],
        dy=rel[:, 1],
        remaining=dist + route_memory.take(memory.cumdist, target),
        home_distance=jnp.hypot(home[:, 0], home[:, 1]),
        home_bearing=jnp.arctan2(home[:, 1], home[:, 0]),
        anchor_from_start=from_start,
    )


def true_geometry(memory: RouteMemory, true_pose: jax.Array, target: jax.Array) -> dict:
    """Simulator truth for any target [B] (labels and post-hoc checks): the `geometry` fields."""
    t_true = route_memory.take(memory.true_pose, target)
    s0 = memory.true_pose[:, 0]
    rel = pose2d.compose(pose2d.invert(true_pose), t_true)
    home = pose2d.compose(pose2d.invert(true_pose), s0)
    return _quantities(
        memory, rel, home, jnp.linalg.norm(t_true[:, :2] - s0[:, :2], axis=-1), target
    )
