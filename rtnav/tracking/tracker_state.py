"""Per-row state of the route-state tracker (online and oracle modes share it).

Route state: `current` is the anchor the row has reached (recording index; the Return walks
from count - 1 down to 0); the target it heads for is current - 1 (anchor 0 once current is
0). Belief: the robot's pose in the memory's odometry frame is compose(correction, odometry
pose); registrations update `correction`, odometry moves the belief between decisions.

The belief tracker (rtnav.tracking.belief_tracker) keeps its route belief in `belief` and reads
`current` (its mode), `confidence`, `fail_streak`, `recovery_age`, `decisions`, `windows` and
`guard` like the paper's tracker; the paper's tracker never reads `belief`, `last_odom`,
`last_distance`, `since_fix`, `last_scan` or the `anchor_*` view of the memory. `true_current`
is a label for the logs (the oracle's progress state from simulator pose), never read by
either tracker.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from rtnav.memory.route_memory import RouteMemory
from rtnav.reliability.guard import GuardState, init_guard
from rtnav.tracking import feature_windows
from rtnav.tracking.belief import BeliefState, init_belief
from rtnav.tracking.feature_windows import FeatureWindows
from rtnav.tracking.tracker_config import DEFAULT_TRACKER, TrackerConfig
from rtnav.tracking.tracker_features import WINDOW_KEYS


@struct.dataclass
class TrackerState:
    """All fields have leading axis B."""

    active: jax.Array  # bool: the row is being tracked (Return with a memory)
    current: jax.Array  # int32 anchor reached
    correction: jax.Array  # [B, 3] pose of the odometry frame in the memory frame
    fail_streak: jax.Array  # int32 consecutive decisions without a localisation
    votes: jax.Array  # [B, V] bool promotion votes, most recent first
    vote_count: jax.Array  # int32 votes cast since the last change of current
    approach: jax.Array  # [B, T] m distances to next, most recent first
    approach_count: jax.Array  # int32
    pending_anchor: jax.Array  # int32 anchor of an unconfirmed localisation (-1: none)
    pending_correction: jax.Array  # [B, 3]
    pending_count: jax.Array  # int32 agreeing frames so far
    self_similar: jax.Array  # [B, K] bool anchors seen multimodal or weakly localizable
    recovery_age: jax.Array  # int32 decisions since the row's last recovery registration
    confidence: jax.Array  # relocalisation confidence of the last decision
    decisions: jax.Array  # int32 decisions tracked
    windows: FeatureWindows
    guard: GuardState
    belief: BeliefState  # route belief over the K anchors (belief tracker)
    last_odom: jax.Array  # [B, 3] odometry pose at the row's last tracked decision
    last_distance: jax.Array  # m, odometry distance then
    since_fix: jax.Array  # int32 decisions since the belief's mode was registered (belief)
    last_scan: jax.Array  # [B, P, 2] m, body frame: the scan of the row's last decision (belief)
    last_scan_mask: jax.Array  # [B, P] bool (all False before the first decision)
    anchor_pose: (
        jax.Array
    )  # [B, K, 3] anchor poses the belief reads (rtnav.tracking.edge_refinement)
    anchor_cumdist: jax.Array  # [B, K] m, their cumulative distances
    anchors_refined: jax.Array  # bool: anchor_pose/cumdist hold the measured edges (belief)
    true_current: jax.Array  # int32 label: the oracle's anchor reached, from simulator pose


def fresh_state(
    memory: RouteMemory,
    odom_pose: jax.Array,
    rows: jax.Array,
    config: TrackerConfig = DEFAULT_TRACKER,
    odom_distance: jax.Array | None = None,
) -> TrackerState:
    """Fresh state at the Return start: current = the last anchor, identity correction.

    odom_pose [B, 3], odom_distance [B] m (None: 0): the odometry at the Return start. The
    paper's tracker does not use them: its belief starts from odometry alone (no privileged
    yaw snap to the route); the route belief starts its hypotheses there and measures its
    motion from them. rows [B] bool: rows that start tracking (those without anchors never
    do).
    """
    b, k = memory.count.shape[0], memory.capacity
    odom_pose = jnp.broadcast_to(jnp.asarray(odom_pose, jnp.float32), (b, 3))
    dist = jnp.zeros((b,), jnp.float32) if odom_distance is None else odom_distance
    z = jnp.zeros((b,), jnp.int32)
    return TrackerState(
        active=jnp.asarray(rows, bool) & (memory.count > 0),
        current=jnp.maximum(memory.count - 1, 0).astype(jnp.int32),
        correction=jnp.zeros((b, 3), jnp.float32),
        fail_streak=z,
        votes=jnp.zeros((b, config.vote_memory), bool),
        vote_count=z,
        approach=jnp.zeros((b, config.trend_samples), jnp.float32),
        approach_count=z,
        pending_anchor=jnp.full((b,), -1, jnp.int32),
        pending_correction=jnp.zeros((b, 3), jnp.float32),
        pending_count=z,
        self_similar=jnp.zeros((b, k), bool),
        recovery_age=z,
        confidence=jnp.ones((b,), jnp.float32),
        decisions=z,
        windows=feature_windows.init_windows(b, len(WINDOW_KEYS), max(config.windows)),
        guard=init_guard(b),
        belief=init_belief(memory, odom_pose),
        last_odom=odom_pose,
        last_distance=jnp.asarray(dist, jnp.float32).reshape(b),
        since_fix=z,
        last_scan=jnp.zeros((b, memory.points.shape[2], 2), jnp.float32),
        last_scan_mask=jnp.zeros((b, memory.points.shape[2]), bool),
        anchor_pose=memory.pose,
        anchor_cumdist=memory.cumdist,
        anchors_refined=jnp.zeros((b,), bool),
        true_current=jnp.maximum(memory.count - 1, 0).astype(jnp.int32),
    )


def merge(rows: jax.Array, new: TrackerState, old: TrackerState) -> TrackerState:
    """new on rows [B] bool, old elsewhere."""
    rows = jnp.asarray(rows, bool)

    def pick(a, b):
        return jnp.where(rows.reshape((-1,) + (1,) * (a.ndim - 1)), a, b)

    return jax.tree.map(pick, new, old)
