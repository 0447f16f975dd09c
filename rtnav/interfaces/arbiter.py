"""Hint-action arbiter (D2): override a VLA action that conflicts with the route bearing.

Per row, in order of precedence (each step's reason code in brackets):
  arbitration off / non-finite estimate [ARB_OFF]; confidence gate not passed [ARB_WITHHELD];
  target anchor within `min_target_distance` [ARB_TOO_CLOSE]; VLA proposed STOP [ARB_VLA_STOP_KEPT]
  (a STOP is never overridden into motion); no conflict [ARB_CONSISTENT]; conflict with the
  corridor along the bearing blocked [ARB_CONFLICT_NOT_TRAVERSABLE]; conflict, corridor free,
  reliability guard refused [ARB_GUARD_BLOCKED]; otherwise [ARB_OVERRIDDEN], executing the fixed
  replacement of the desired class (forward 75 cm, turn left/right 45 degree).
Only ARB_OVERRIDDEN changes the action.
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

from rtnav.policies.actions import FORWARD, LEFT, RIGHT, STOP, bearing_class
from rtnav.reason_codes import Reason


@struct.dataclass
class ArbiterConfig:
    """D2 parameters (docs/method.md, "Interfaces"); a frozen pytree, fields may be [B] arrays."""

    forward_deg: float = 15.0  # |bearing| <= this: desired class is forward
    conflict_deg: float = 30.0  # forward proposal conflicts with a turn target only beyond this
    # Ours (paper: 0): a turn towards the target's side conflicts with a forward target only at
    # |bearing| <= forward_deg - this: a dead band where an estimate within its own error of
    # the class boundary leaves the VLA's turn alone (the paper's forward proposals have one,
    # 15-30 deg). A turn away from the target conflicts as in the paper.
    turn_margin_deg: float = 0.0
    corridor_length: float = 1.0  # m; the corridor is min(target distance, this) long
    corridor_half_width: float = 0.42  # m; 0.30 m body half-width + 0.12 m margin
    min_target_distance: float = 0.35  # m; arbitration off within this of the target anchor
    z_min: float = -0.10  # m body frame; LiDAR points below are ignored (floor)
    z_max: float = 1.50  # m body frame; points above are ignored (overhangs)
    forward_chunks: int = 3  # replacement for a forward target: move forward 75 cm
    turn_chunks: int = 3  # replacement for a turn target: turn left/right 45 degree

    def __post_init__(self) -> None:
        checks = {
            "forward_deg": (0.0, 180.0),
            "conflict_deg": (0.0, 180.0),
            "turn_margin_deg": (0.0, 180.0),
            "corridor_length": (0.0, 100.0),
            "corridor_half_width": (0.0, 100.0),
            "min_target_distance": (0.0, 100.0),
            "forward_chunks": (1, 3),
            "turn_chunks": (1, 3),
        }
        for name, (lo, hi) in checks.items():
            v = getattr(self, name)
            if isinstance(v, int | float) and not lo <= v <= hi:
                raise ValueError(f"ArbiterConfig.{name} must be in [{lo}, {hi}], got {v}")
        if isinstance(self.z_min, int | float) and isinstance(self.z_max, int | float):
            if self.z_min >= self.z_max:
                raise ValueError(f"ArbiterConfig z_min {self.z_min} must be < z_max {self.z_max}")


DEFAULT_ARBITER = ArbiterConfig()
"""Paper defaults."""


@struct.dataclass
class ArbiterDecision:
    """Arbiter result per row, all [B]."""

    kind: jnp.ndarray  # int32 executed action kind
    chunks: jnp.ndarray  # int32 executed chunks
    overridden: jnp.ndarray  # bool: the replacement action was executed
    conflict: jnp.ndarray  # bool: VLA action conflicts with the bearing class (ungated)
    blocked: jnp.ndarray  # bool: a LiDAR point lies in the corridor (ungated)
    desired: jnp.ndarray  # int32 desired class (FORWARD/LEFT/RIGHT) = replacement kind
    reason: jnp.ndarray  # int32 Reason.ARB_*


def _col(x) -> jnp.ndarray:
    # Per-row ([B]) or scalar config value, broadcastable against [B, N].
    return jnp.asarray(x, jnp.float32)[..., None]


def conflicts(
    vla_kind: jnp.ndarray, bearing: jnp.ndarray, config: ArbiterConfig = DEFAULT_ARBITER
) -> jnp.ndarray:
    """Conflict of a VLA action with a body-frame bearing (rad, + left). [B] -> [B] bool.

    Opposite turns and any turn for a forward target conflict, except a turn towards the
    target's side at |bearing| > forward_deg - turn_margin_deg (paper: 0); a forward proposal
    conflicts with a turn target only when |bearing| >= conflict_deg. STOP never conflicts.
    """
    vla_kind = jnp.asarray(vla_kind, jnp.int32)
    bearing = jnp.asarray(bearing, jnp.float32)
    desired = bearing_class(bearing, config.forward_deg)
    turn = (vla_kind == LEFT) | (vla_kind == RIGHT)
    opposite = ((vla_kind == LEFT) & (desired == RIGHT)) | ((vla_kind == RIGHT) & (desired == LEFT))
    wide = jnp.abs(bearing) >= jnp.deg2rad(jnp.asarray(config.conflict_deg, jnp.float32))
    forward_vs_turn = (vla_kind == FORWARD) & (desired != FORWARD) & wide
    inner = jnp.asarray(config.forward_deg, jnp.float32) - jnp.asarray(
        config.turn_margin_deg, jnp.float32
    )
    towards = ((vla_kind == LEFT) & (bearing > 0)) | ((vla_kind == RIGHT) & (bearing < 0))
    narrow = jnp.abs(bearing) <= jnp.deg2rad(inner)
    turn_vs_forward = turn & (desired == FORWARD) & (narrow | ~towards)
    return opposite | turn_vs_forward | forward_vs_turn


def corridor_blocked(
    bearing: jnp.ndarray,
    distance: jnp.ndarray,
    points: jnp.ndarray,
    points_mask: jnp.ndarray,
    z: jnp.ndarray | None = None,
    config: ArbiterConfig = DEFAULT_ARBITER,
) -> jnp.ndarray:
    """Any valid LiDAR point inside the corridor along the bearing. -> [B] bool.

    bearing, distance [B] (rad, m); points [B, N, 2] m body frame; points_mask [B, N];
    z [B, N] m body frame (multi-channel sensor; points outside [z_min, z_max] ignored). The
    corridor starts at the robot, runs min(distance, corridor_length) along the bearing and is
    corridor_half_width wide on each side (boundaries inclusive).
    """
    points = jnp.asarray(points, jnp.float32)
    if points.ndim != 3 or points.shape[-1] != 2:
        raise ValueError(f"points must be [B, N, 2], got shape {points.shape}")
    b = jnp.asarray(bearing, jnp.float32)[:, None]
    c, s = jnp.cos(b), jnp.sin(b)
    x, y = points[..., 0], points[..., 1]
    along = c * x + s * y
    across = -s * x + c * y
    length = jnp.minimum(_col(distance), _col(config.corridor_length))
    inside = (
        (along >= 0.0) & (along <= length) & (jnp.abs(across) <= _col(config.corridor_half_width))
    )
    valid = jnp.asarray(points_mask, bool)
    if z is not None:
        z = jnp.asarray(z, jnp.float32)
        valid = valid & (z >= _col(config.z_min)) & (z <= _col(config.z_max))
    return jnp.any(inside & valid, axis=-1)


def arbitrate(
    vla_kind: jnp.ndarray,
    vla_chunks: jnp.ndarray,
    bearing: jnp.ndarray,
    distance: jnp.ndarray,
    points: jnp.ndarray,
    points_mask: jnp.ndarray,
    authorised: jnp.ndarray,
    guard_ok: jnp.ndarray | None = None,
    enabled: jnp.ndarray | None = None,
    z: jnp.ndarray | None = None,
    config: ArbiterConfig = DEFAULT_ARBITER,
) -> ArbiterDecision:
    """Arbitrate one Return decision per row (jittable); precedence in the module docstring.

    vla_kind, vla_chunks [B] int; bearing [B] rad body frame (+ left) and distance [B] m to the
    target anchor; points [B, N, 2] body frame + points_mask [B, N] (+ optional z [B, N]);
    authorised [B]: confidence gate passed; guard_ok [B]: reliability guard passed (None: True);
    enabled [B]: the row's configuration arbitrates (None: True).
    """
    vla_kind = jnp.asarray(vla_kind, jnp.int32)
    vla_chunks = jnp.asarray(vla_chunks, jnp.int32)
    bearing = jnp.asarray(bearing, jnp.float32)
    distance = jnp.asarray(distance, jnp.float32)
    ones = jnp.ones(vla_kind.shape, bool)
    on = (
        (ones if enabled is None else jnp.asarray(enabled, bool))
        & jnp.isfinite(bearing)
        & jnp.isfinite(distance)
    )
    trusted = ones if guard_ok is None else jnp.asarray(guard_ok, bool)
    safe_bearing = jnp.where(on, bearing, 0.0)
    safe_distance = jnp.where(on, distance, 0.0)

    desired = bearing_class(safe_bearing, config.forward_deg)
    conflict = conflicts(vla_kind, safe_bearing, config) & on
    blocked = corridor_blocked(safe_bearing, safe_distance, points, points_mask, z, config)
    too_close = safe_distance <= jnp.asarray(config.min_target_distance, jnp.float32)

    R = Reason
    reason = jnp.select(
        [
            ~on,
            ~jnp.asarray(authorised, bool),
            too_close,
            vla_kind == STOP,
            ~conflict,
            blocked,
            ~trusted,
        ],
        [
            R.ARB_OFF,
            R.ARB_WITHHELD,
            R.ARB_TOO_CLOSE,
            R.ARB_VLA_STOP_KEPT,
            R.ARB_CONSISTENT,
            R.ARB_CONFLICT_NOT_TRAVERSABLE,
            R.ARB_GUARD_BLOCKED,
        ],
        R.ARB_OVERRIDDEN,
    ).astype(jnp.int32)
    overridden = reason == R.ARB_OVERRIDDEN
    replacement_chunks = jnp.where(
        desired == FORWARD,
        jnp.asarray(config.forward_chunks, jnp.int32),
        jnp.asarray(config.turn_chunks, jnp.int32),
    )
    return ArbiterDecision(
        kind=jnp.where(overridden, desired, vla_kind).astype(jnp.int32),
        chunks=jnp.where(overridden, replacement_chunks, vla_chunks).astype(jnp.int32),
        overridden=overridden,
        conflict=conflict,
        blocked=blocked,
        desired=desired,
        reason=reason,
    )


def override_agrees(
    replacement_kind: jnp.ndarray,
    true_bearing: jnp.ndarray,
    config: ArbiterConfig = DEFAULT_ARBITER,
) -> jnp.ndarray:
    """Post-hoc: is a (candidate) replacement in the true directional class of the simulator's
    bearing to the target anchor? Mask with `overridden` (or ARB_GUARD_BLOCKED rows) to score
    executed (or refused) overrides. [B], [B] -> [B] bool."""
    true_class = bearing_class(true_bearing, config.forward_deg)
    return jnp.asarray(replacement_kind, jnp.int32) == true_class
