"""The oracle route estimate: the Return interfaces' record from the simulator's pose.

The same `RouteEstimate` the trackers produce, from the simulator's pose and the anchors'
recorded true poses; confidence 1, relocalised, every guard operation authorised. Its target
advances by true progress: the robot is projected onto the reversed anchor polyline, searching
only `oracle_window` segments ahead of the current state (progress never goes back, and a
route passing near itself cannot skip ahead); the target is the end of the nearest segment,
and it moves on once the robot is within `reach` of it or has passed it.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp

from rtnav.kernels import pose2d
from rtnav.memory.route_memory import RouteMemory
from rtnav.reliability import guard as reliability
from rtnav.tracking.estimate import RouteEstimate, TrackOutcome, no_belief, true_geometry
from rtnav.tracking.tracker_config import DEFAULT_TRACKER, TrackerConfig
from rtnav.tracking.tracker_features import decision_names
from rtnav.tracking.tracker_state import TrackerState


@dataclass(frozen=True)
class OracleTargetConfig:
    """Target progress of the oracle estimate."""

    reach: float = 0.35
    """m: the target counts as reached this close (the arbiter stops arbitrating here too)."""
    oracle_window: int = 3
    """Segments ahead of the current state searched for the projection."""


DEFAULT_ORACLE_TARGET = OracleTargetConfig()


def _segment(p, a, b):
    """Projection of points p [B, 2] on segments a -> b [B, W, 2]: (distance, t in [0, 1])."""
    ab = b - a
    ap = p[:, None] - a
    den = jnp.sum(ab * ab, -1)
    t = jnp.clip(jnp.sum(ap * ab, -1) / jnp.where(den > 0, den, 1.0), 0.0, 1.0)
    t = jnp.where(den > 0, t, 1.0)
    closest = a + t[..., None] * ab
    return jnp.linalg.norm(p[:, None] - closest, axis=-1), t


def oracle_target(
    memory: RouteMemory, true_pose: jax.Array, current: jax.Array, config: OracleTargetConfig
) -> jax.Array:
    """[B] int32 target anchor by true progress (see the module docstring)."""
    return progress_target(memory.true_pose[..., :2], true_pose[:, :2], current, config)


def progress_target(
    anchor_xy: jax.Array, position: jax.Array, current: jax.Array, config: OracleTargetConfig
) -> jax.Array:
    """[B] int32 target by the oracle's progress rule for a robot at position [B, 2] among
    anchors at anchor_xy [B, K, 2] (the same frame), from anchor current [B] on: the end of
    the nearest of the `oracle_window` segments ahead, or the one after it once that end is
    within `reach` or passed (the module docstring)."""
    w = config.oracle_window
    tgt = current[:, None] - 1 - jnp.arange(w)[None, :]  # candidate targets, in route order
    ok = tgt >= 0
    t_safe = jnp.maximum(tgt, 0)
    a = jnp.take_along_axis(anchor_xy, (t_safe + 1)[..., None], axis=1)
    b = jnp.take_along_axis(anchor_xy, t_safe[..., None], axis=1)
    d, t = _segment(position, a, b)
    pick = jnp.argmin(jnp.where(ok, d, jnp.inf), axis=-1)
    target = jnp.take_along_axis(t_safe, pick[:, None], axis=1)[:, 0]
    t_pick = jnp.take_along_axis(t, pick[:, None], axis=1)[:, 0]
    end = jnp.take_along_axis(anchor_xy, target[:, None, None], axis=1)[:, 0]
    reached = (jnp.linalg.norm(position - end, axis=-1) <= config.reach) | (t_pick >= 1.0)
    target = jnp.where(reached & (target > 0), target - 1, target)
    return jnp.where(jnp.any(ok, axis=-1), target, 0).astype(jnp.int32)


def oracle_estimate(
    memory: RouteMemory,
    true_pose: jax.Array,
    state: TrackerState,
    config: TrackerConfig = DEFAULT_TRACKER,
    oracle: OracleTargetConfig = DEFAULT_ORACLE_TARGET,
) -> tuple[TrackerState, RouteEstimate]:
    """Route estimate from the simulator's world pose true_pose [B, 3] (Oracle configurations).

    Returns the state with `current` advanced by true progress, and the estimate.
    """
    true_pose = jnp.asarray(true_pose, jnp.float32)
    b = true_pose.shape[0]
    if true_pose.shape != (b, 3) or memory.count.shape[0] != b:
        raise ValueError(f"true_pose must be [B={memory.count.shape[0]}, 3], got {true_pose.shape}")
    target = oracle_target(memory, true_pose, state.current, oracle)
    target = jnp.where(state.active, target, jnp.maximum(state.current - 1, 0))
    current = jnp.where(state.active & (memory.count > 1), target + 1, state.current)
    q = true_geometry(memory, true_pose, target)
    names = decision_names(config)
    ones = jnp.ones((b,), bool)
    est = RouteEstimate(
        current=current.astype(jnp.int32),
        pose=pose2d.compose(pose2d.invert(memory.true_pose[:, 0]), true_pose),
        confidence=jnp.ones((b,), jnp.float32),
        relocalised=ones,
        multimodal=~ones,
        ambiguous=~ones,
        recovering=~ones,
        promoted=current != state.current,
        outcome=jnp.where(state.active, TrackOutcome.ORACLE, TrackOutcome.INACTIVE).astype(
            jnp.int32
        ),
        registrations=jnp.zeros((b,), jnp.int32),
        reliability=jnp.ones((b, 3), jnp.float32),
        guard=reliability.all_trusted(b),
        features=jnp.zeros((b, len(names)), jnp.float32),
        belief=no_belief(b),
        feature_names=names,
        **q,
    )
    new = state.replace(
        current=current.astype(jnp.int32),
        confidence=jnp.where(state.active, 1.0, state.confidence),
        decisions=state.decisions + state.active.astype(jnp.int32),
    )
    return new, est
