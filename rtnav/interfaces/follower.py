"""Geometry-only baseline: a reverse-polyline follower on the Outbound breadcrumbs.

The VLA is removed during Return. Each query, per row: project the estimated position onto the
reversed breadcrumb polyline (progress never decreases, and the search looks at most
`search_ahead` m past the current progress so a route passing near itself cannot make the
follower skip ahead), take the point `lookahead` m further along it, and steer at it with
turn-entry/exit hysteresis (enter a turn above entry_deg of heading error, leave it at or below
exit_deg). Commands are fixed: forward `forward_chunks`, turn `turn_chunks`. Near the last
breadcrumb (the Outbound start) the follower requests STOP, which the terminal verifier judges.
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

from rtnav.policies.actions import FORWARD, LEFT, RIGHT, STOP, wrap_angle
from rtnav.reason_codes import Reason


@struct.dataclass
class FollowerConfig:
    """Follower parameters (docs/method.md, "Stuck recovery and the geometry-only follower"); a
    frozen pytree, fields may be [B] arrays."""

    lookahead: float = 0.65  # m along the reversed polyline
    entry_deg: float = 28.0  # heading error that starts a turn
    exit_deg: float = 12.0  # heading error at or below which a turn ends
    forward_chunks: int = 2  # fixed forward command: 50 cm
    # Fixed turn command: 15 degree. A step below 2 x exit_deg cannot jump across the exit
    # band, so the hysteresis never cycles between left and right.
    turn_chunks: int = 1
    stop_radius: float = 0.5  # m from the last breadcrumb that requests STOP
    search_ahead: float = 2.0  # m past the current progress searched for the projection

    def __post_init__(self) -> None:
        checks = {
            "lookahead": (0.0, 100.0),
            "entry_deg": (0.0, 180.0),
            "exit_deg": (0.0, 180.0),
            "forward_chunks": (1, 3),
            "turn_chunks": (1, 3),
            "stop_radius": (0.0, 100.0),
            "search_ahead": (0.0, 1e4),
        }
        for name, (lo, hi) in checks.items():
            v = getattr(self, name)
            if isinstance(v, int | float) and not lo <= v <= hi:
                raise ValueError(f"FollowerConfig.{name} must be in [{lo}, {hi}], got {v}")
        if isinstance(self.entry_deg, int | float) and isinstance(self.exit_deg, int | float):
            if self.exit_deg > self.entry_deg:
                raise ValueError(
                    f"FollowerConfig exit_deg {self.exit_deg} must be <= entry_deg {self.entry_deg}"
                )


DEFAULT_FOLLOWER = FollowerConfig()
"""Paper defaults."""


@struct.dataclass
class FollowerState:
    """Per-row follower state, all [B]."""

    progress: jnp.ndarray  # float32 m along the reversed polyline, non-decreasing
    turning: jnp.ndarray  # int32 0 straight, +1 turning left, -1 turning right


@struct.dataclass
class FollowerDecision:
    """Follower result per row, all [B] (target [B, 2])."""

    kind: jnp.ndarray  # int32 action kind (STOP = request for the verifier)
    chunks: jnp.ndarray  # int32 chunks
    reason: jnp.ndarray  # int32 Reason.FOLLOW_*
    heading_error: jnp.ndarray  # float32 rad, lookahead point bearing (+ left)
    target: jnp.ndarray  # float32 [B, 2] m, lookahead point in the breadcrumb frame
    remaining: jnp.ndarray  # float32 m of polyline left after the progress point


def init_state(batch: int) -> FollowerState:
    """Fresh state for `batch` rows (start of Return)."""
    return FollowerState(
        progress=jnp.zeros((batch,), jnp.float32), turning=jnp.zeros((batch,), jnp.int32)
    )


def reversed_polyline(crumbs: jnp.ndarray, mask: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Valid breadcrumbs in reverse order, padded by repeating the first (home) breadcrumb.

    crumbs [B, K, 2] m, mask [B, K] (valid entries in recording order, anywhere in K) ->
    (points [B, K, 2] from the Outbound end back to the start, count [B] int32).
    """
    mask = jnp.asarray(mask, bool)
    order = jnp.argsort(~mask, axis=-1, stable=True)  # valid entries first, order kept
    compact = jnp.take_along_axis(crumbs, order[..., None], axis=1)
    count = jnp.sum(mask, axis=-1).astype(jnp.int32)
    k = jnp.arange(crumbs.shape[1])
    idx = jnp.clip(count[:, None] - 1 - k[None, :], 0, None)
    return jnp.take_along_axis(compact, idx[..., None], axis=1), count


def follow(
    state: FollowerState,
    crumbs: jnp.ndarray,
    crumb_mask: jnp.ndarray,
    pose: jnp.ndarray,
    config: FollowerConfig = DEFAULT_FOLLOWER,
) -> tuple[FollowerDecision, FollowerState]:
    """One Return query per row (jittable).

    crumbs [B, K, 2] m: Outbound breadcrumbs in recording order + crumb_mask [B, K]; pose
    [B, 3] (x m, y m, yaw rad): the estimated robot pose in the breadcrumbs' frame.
    """
    crumbs = jnp.asarray(crumbs, jnp.float32)
    pose = jnp.asarray(pose, jnp.float32)
    if crumbs.ndim != 3 or crumbs.shape[-1] != 2:
        raise ValueError(f"crumbs must be [B, K, 2], got shape {crumbs.shape}")
    if pose.shape != (crumbs.shape[0], 3):
        raise ValueError(f"pose must be [{crumbs.shape[0]}, 3], got shape {pose.shape}")
    crumb_mask = jnp.asarray(crumb_mask, bool)
    if crumbs.shape[1] < 2:  # one breadcrumb still makes a (zero-length) segment
        crumbs = jnp.concatenate([crumbs, crumbs], axis=1)
        crumb_mask = jnp.concatenate([crumb_mask, jnp.zeros_like(crumb_mask)], axis=1)

    pts, count = reversed_polyline(crumbs, crumb_mask)
    a, b = pts[:, :-1], pts[:, 1:]  # segments [B, K-1, 2]
    d = b - a
    seg_len = jnp.linalg.norm(d, axis=-1)
    cum = jnp.concatenate(
        [jnp.zeros_like(seg_len[:, :1]), jnp.cumsum(seg_len, axis=-1)], axis=-1
    )  # [B, K]
    total = cum[:, -1]

    # Projection onto segments not behind the progress and at most search_ahead beyond it.
    xy, yaw = pose[:, :2], pose[:, 2]
    safe_len2 = jnp.maximum(seg_len**2, 1e-12)
    t = jnp.clip(jnp.sum((xy[:, None] - a) * d, axis=-1) / safe_len2, 0.0, 1.0)
    proj = a + t[..., None] * d
    gap = jnp.linalg.norm(xy[:, None] - proj, axis=-1)
    s = state.progress[:, None]
    window = (cum[:, 1:] >= s - 1e-6) & (
        cum[:, :-1] <= s + jnp.asarray(config.search_ahead)[..., None]
    )
    best = jnp.argmin(jnp.where(window, gap, jnp.inf), axis=-1)
    s_proj = jnp.take_along_axis(cum[:, :-1] + t * seg_len, best[:, None], axis=1)[:, 0]
    progress = jnp.clip(jnp.maximum(state.progress, s_proj), 0.0, total)

    # Lookahead point on the polyline.
    s_look = jnp.minimum(progress + config.lookahead, total)
    j = jnp.clip(_count_at_most(cum, s_look) - 1, 0, seg_len.shape[1] - 1)
    a_j = jnp.take_along_axis(a, j[:, None, None], axis=1)[:, 0]
    d_j = jnp.take_along_axis(d, j[:, None, None], axis=1)[:, 0]
    len_j = jnp.take_along_axis(seg_len, j[:, None], axis=1)[:, 0]
    cum_j = jnp.take_along_axis(cum, j[:, None], axis=1)[:, 0]
    frac = jnp.where(len_j > 0, (s_look - cum_j) / jnp.maximum(len_j, 1e-12), 0.0)
    target = a_j + jnp.clip(frac, 0.0, 1.0)[:, None] * d_j

    to_target = target - xy
    heading_error = wrap_angle(jnp.arctan2(to_target[:, 1], to_target[:, 0]) - yaw)
    abs_err = jnp.abs(heading_error)
    side = jnp.where(heading_error >= 0, 1, -1).astype(jnp.int32)
    straight = state.turning == 0
    enter = straight & (abs_err > jnp.deg2rad(jnp.asarray(config.entry_deg, jnp.float32)))
    keep = ~straight & (abs_err > jnp.deg2rad(jnp.asarray(config.exit_deg, jnp.float32)))
    turning = jnp.where(enter | keep, side, 0).astype(jnp.int32)

    home = pts[:, -1]
    at_home = jnp.linalg.norm(xy - home, axis=-1) <= config.stop_radius
    no_route = count == 0
    arrived = ~no_route & at_home & (progress >= total - config.lookahead)

    R = Reason
    reason = jnp.select(
        [no_route, arrived, turning > 0, turning < 0],
        [R.FOLLOW_NO_ROUTE, R.FOLLOW_ARRIVED, R.FOLLOW_TURN_LEFT, R.FOLLOW_TURN_RIGHT],
        R.FOLLOW_FORWARD,
    ).astype(jnp.int32)
    stop = no_route | arrived
    kind = jnp.where(
        stop, STOP, jnp.where(turning > 0, LEFT, jnp.where(turning < 0, RIGHT, FORWARD))
    )
    chunks = jnp.where(
        stop,
        0,
        jnp.where(
            turning != 0,
            jnp.asarray(config.turn_chunks, jnp.int32),
            jnp.asarray(config.forward_chunks, jnp.int32),
        ),
    )
    decision = FollowerDecision(
        kind=kind.astype(jnp.int32),
        chunks=jnp.broadcast_to(chunks, kind.shape).astype(jnp.int32),
        reason=reason,
        heading_error=heading_error.astype(jnp.float32),
        target=target.astype(jnp.float32),
        remaining=(total - progress).astype(jnp.float32),
    )
    new_state = FollowerState(
        progress=progress.astype(jnp.float32), turning=jnp.where(stop, 0, turning).astype(jnp.int32)
    )
    return decision, new_state


def _count_at_most(sorted_rows: jnp.ndarray, values: jnp.ndarray) -> jnp.ndarray:
    """Per-row searchsorted(side='right'): count of entries <= value. [B, K], [B] -> [B] int32."""
    return jnp.sum(sorted_rows <= values[:, None], axis=-1).astype(jnp.int32)
