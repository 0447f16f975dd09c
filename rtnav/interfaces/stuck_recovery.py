"""Stuck recovery: a Return-only fallback that turns round and drives out of a stagnation.

Per row, one `recover` call per Return query (docs/method.md, "Stuck recovery and the geometry-only
follower"):
  detect   >= still_queries consecutive queries each with < still_motion m of net motion, the
           believed home distance > min_home_distance and the VLA not stopping, and attempts
           left (else STUCK_EXHAUSTED): start an attempt (STUCK_TRIGGERED);
  TURNING  turn in 45 degree steps towards yaw_at_trigger + 180 degree until within
           turn_tolerance_deg; the first step turns to the next anchor's side and later steps
           keep that direction (both ways are equally long at 180 degree) until the yaw changed
           < flip_yaw_deg on flip_queries consecutive queries, which flips it
           (STUCK_TURN_FLIPPED);
  DRIVING  drive forward until >= drive_progress m net progress from where driving began;
  FACING   turn towards the next anchor until |bearing| <= face_tolerance_deg (or no finite
           bearing), then STUCK_DONE.
An attempt ends after attempt_queries queries (STUCK_TIMEOUT); a VLA STOP ends it at once and
is passed through (STUCK_ABORTED_STOP). The module never writes STOP: its output is STOP only
when the VLA's is. It never touches relocalisation or reliability state.
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

from rtnav.policies.actions import FORWARD, LEFT, RIGHT, STOP, action_toward, wrap_angle
from rtnav.reason_codes import Reason

IDLE, TURNING, DRIVING, FACING = 0, 1, 2, 3
"""Recovery modes."""


@struct.dataclass
class StuckConfig:
    """Stuck-recovery parameters (docs/method.md); a frozen pytree, fields may be [B] arrays."""

    still_queries: int = 8  # consecutive low-motion queries that make a row stuck
    still_motion: float = 0.15  # m; net motion per query below this is "no motion"
    min_home_distance: float = 5.0  # m; only when the believed home is farther than this
    max_attempts: int = 5  # attempts per episode
    attempt_queries: int = 12  # queries per attempt before it is abandoned
    turn_chunks: int = 3  # 45 degree turn steps
    turn_tolerance_deg: float = 25.0  # turning ends within this of yaw + 180 degree
    flip_yaw_deg: float = 12.0  # a turn step that changed yaw less than this made no progress
    flip_queries: int = 2  # consecutive no-progress turn steps that flip the direction
    drive_chunks: int = 2  # forward 50 cm per driving query
    drive_progress: float = 0.8  # m of net progress that ends driving
    face_tolerance_deg: float = 15.0  # facing ends when the next anchor is within this

    def __post_init__(self) -> None:
        checks = {
            "still_queries": (1, 10_000),
            "still_motion": (0.0, 100.0),
            "min_home_distance": (0.0, 1e4),
            "max_attempts": (0, 10_000),
            "attempt_queries": (1, 10_000),
            "turn_chunks": (1, 3),
            "turn_tolerance_deg": (0.0, 180.0),
            "flip_yaw_deg": (0.0, 180.0),
            "flip_queries": (1, 10_000),
            "drive_chunks": (1, 3),
            "drive_progress": (0.0, 100.0),
            "face_tolerance_deg": (0.0, 180.0),
        }
        for name, (lo, hi) in checks.items():
            v = getattr(self, name)
            if isinstance(v, int | float) and not lo <= v <= hi:
                raise ValueError(f"StuckConfig.{name} must be in [{lo}, {hi}], got {v}")


DEFAULT_STUCK = StuckConfig()
"""Paper defaults."""


@struct.dataclass
class StuckState:
    """Per-row stuck-recovery state, leading axis [B]."""

    still: jnp.ndarray  # int32 consecutive low-motion queries (0 during an attempt)
    mode: jnp.ndarray  # int32 IDLE / TURNING / DRIVING / FACING
    attempts: jnp.ndarray  # int32 attempts started this episode
    queries: jnp.ndarray  # int32 queries spent in the current attempt
    target_yaw: jnp.ndarray  # float32 rad, yaw at trigger + pi
    turn_dir: jnp.ndarray  # int32 +1 left, -1 right
    flipped: jnp.ndarray  # bool: the direction was flipped in this attempt
    no_turn: jnp.ndarray  # int32 consecutive turn steps without yaw progress
    drive_start: jnp.ndarray  # float32 [B, 2] m, position where driving began
    last_pose: jnp.ndarray  # float32 [B, 3] (x m, y m, yaw rad) at the previous query
    has_last: jnp.ndarray  # bool: last_pose is set


@struct.dataclass
class StuckDecision:
    """Stuck-recovery result per row, all [B]."""

    kind: jnp.ndarray  # int32 executed action kind
    chunks: jnp.ndarray  # int32 executed chunks
    active: jnp.ndarray  # bool: the recovery's action replaced the VLA action
    reason: jnp.ndarray  # int32 Reason.STUCK_*


def init_state(batch: int) -> StuckState:
    """Fresh state for `batch` rows (start of Return)."""
    zi = jnp.zeros((batch,), jnp.int32)
    zb = jnp.zeros((batch,), bool)
    return StuckState(
        still=zi,
        mode=zi,
        attempts=zi,
        queries=zi,
        target_yaw=jnp.zeros((batch,), jnp.float32),
        turn_dir=jnp.ones((batch,), jnp.int32),
        flipped=zb,
        no_turn=zi,
        drive_start=jnp.zeros((batch, 2), jnp.float32),
        last_pose=jnp.zeros((batch, 3), jnp.float32),
        has_last=zb,
    )


def recover(
    state: StuckState,
    pose: jnp.ndarray,
    vla_kind: jnp.ndarray,
    vla_chunks: jnp.ndarray,
    home_distance: jnp.ndarray,
    next_bearing: jnp.ndarray,
    enabled: jnp.ndarray | None = None,
    config: StuckConfig = DEFAULT_STUCK,
) -> tuple[StuckDecision, StuckState]:
    """One Return query per row (jittable); rules in the module docstring.

    pose [B, 3] (x m, y m, yaw rad): the row's motion source (odometry or dead reckoning, the
    caller's choice); vla_kind, vla_chunks [B]; home_distance [B] m: believed distance home;
    next_bearing [B] rad body frame (+ left): bearing to the next anchor; enabled [B] (None:
    True). Returns (decision, new state).
    """
    pose = jnp.asarray(pose, jnp.float32)
    if pose.ndim != 2 or pose.shape[-1] != 3:
        raise ValueError(f"pose must be [B, 3], got shape {pose.shape}")
    vla_kind = jnp.asarray(vla_kind, jnp.int32)
    vla_chunks = jnp.asarray(vla_chunks, jnp.int32)
    on = jnp.ones(vla_kind.shape, bool) if enabled is None else jnp.asarray(enabled, bool)
    xy, yaw = pose[:, :2], pose[:, 2]
    stop_req = vla_kind == STOP
    deg = jnp.deg2rad

    # Detection runs only outside an attempt.
    motion = jnp.linalg.norm(xy - state.last_pose[:, :2], axis=-1)
    still_now = state.has_last & (motion < config.still_motion)
    idle = state.mode == IDLE
    still = jnp.where(idle & still_now, state.still + 1, 0)
    stuck = (
        idle
        & (still >= config.still_queries)
        & (jnp.asarray(home_distance, jnp.float32) > config.min_home_distance)
        & ~stop_req
    )
    trigger = on & stuck & (state.attempts < config.max_attempts)
    exhausted = on & stuck & ~trigger

    # A new attempt: aim at yaw + pi; the first step goes towards the next anchor's side.
    next_ok = jnp.isfinite(next_bearing)
    side = jnp.where(next_ok & (jnp.asarray(next_bearing) < 0), -1, 1).astype(jnp.int32)
    target_yaw = jnp.where(trigger, wrap_angle(yaw + jnp.pi), state.target_yaw)
    mode = jnp.where(trigger, TURNING, state.mode)
    queries = jnp.where(trigger, 0, state.queries) + jnp.where(mode != IDLE, 1, 0)
    flipped = jnp.where(trigger, False, state.flipped)
    no_turn = jnp.where(trigger, 0, state.no_turn)
    turn_dir = jnp.where(trigger, side, state.turn_dir)
    attempts = state.attempts + trigger.astype(jnp.int32)
    active = on & (mode != IDLE)

    aborted = active & stop_req
    timeout = active & ~aborted & (queries > config.attempt_queries)
    running = active & ~aborted & ~timeout

    # TURNING: finished within tolerance, else step (flipping after repeated no-progress).
    err = wrap_angle(target_yaw - yaw)
    turned = jnp.abs(err) <= deg(jnp.asarray(config.turn_tolerance_deg, jnp.float32))
    turning = running & (mode == TURNING) & ~turned
    stepped_before = turning & ~trigger & state.has_last
    yaw_change = jnp.abs(wrap_angle(yaw - state.last_pose[:, 2]))
    no_progress = stepped_before & (yaw_change < deg(jnp.asarray(config.flip_yaw_deg, jnp.float32)))
    no_turn = jnp.where(turning, jnp.where(no_progress, no_turn + 1, 0), no_turn)
    flip = turning & (no_turn >= config.flip_queries)
    turn_dir = jnp.where(flip, -turn_dir, turn_dir)
    flipped = flipped | flip
    no_turn = jnp.where(flip, 0, no_turn)

    # DRIVING: begins the query turning ends; ends on enough net progress.
    start_drive = running & (mode == TURNING) & turned
    drive_start = jnp.where(start_drive[:, None], xy, state.drive_start)
    mode = jnp.where(start_drive, DRIVING, mode)
    progress = jnp.linalg.norm(xy - drive_start, axis=-1)
    driven = running & (mode == DRIVING) & (progress >= config.drive_progress)
    driving = running & (mode == DRIVING) & ~driven

    # FACING: begins the query driving ends; ends when the next anchor is in front.
    mode = jnp.where(driven, FACING, mode)
    facing_all = running & (mode == FACING)
    faced = facing_all & (
        ~next_ok
        | (jnp.abs(jnp.where(next_ok, next_bearing, 0.0)) <= deg(config.face_tolerance_deg))
    )
    facing = facing_all & ~faced
    face_kind, face_chunks = action_toward(
        jnp.where(next_ok, next_bearing, 0.0), config.face_tolerance_deg
    )

    ended = aborted | timeout | faced
    mode = jnp.where(ended | ~on, IDLE, mode)

    turn_kind = jnp.where(turn_dir > 0, LEFT, RIGHT)
    kind = jnp.select([turning, driving, facing], [turn_kind, FORWARD, face_kind], vla_kind)
    chunks = jnp.select(
        [turning, driving, facing],
        [jnp.asarray(config.turn_chunks, jnp.int32), jnp.asarray(config.drive_chunks), face_chunks],
        vla_chunks,
    )
    R = Reason
    reason = jnp.select(
        [~on, exhausted, aborted, timeout, faced, trigger, flip, turning, driving, facing],
        [
            R.STUCK_OFF,
            R.STUCK_EXHAUSTED,
            R.STUCK_ABORTED_STOP,
            R.STUCK_TIMEOUT,
            R.STUCK_DONE,
            R.STUCK_TRIGGERED,
            R.STUCK_TURN_FLIPPED,
            R.STUCK_TURNING,
            R.STUCK_DRIVING,
            R.STUCK_FACING,
        ],
        R.STUCK_IDLE,
    ).astype(jnp.int32)

    replaced = turning | driving | facing
    new_state = StuckState(
        still=jnp.where(on & (mode == IDLE) & ~ended, still, 0).astype(jnp.int32),
        mode=mode.astype(jnp.int32),
        attempts=attempts.astype(jnp.int32),
        queries=jnp.where(mode == IDLE, 0, queries).astype(jnp.int32),
        target_yaw=target_yaw.astype(jnp.float32),
        turn_dir=turn_dir.astype(jnp.int32),
        flipped=flipped,
        no_turn=no_turn.astype(jnp.int32),
        drive_start=drive_start.astype(jnp.float32),
        last_pose=pose,
        has_last=jnp.ones_like(state.has_last),
    )
    decision = StuckDecision(
        kind=kind.astype(jnp.int32),
        chunks=chunks.astype(jnp.int32),
        active=replaced,
        reason=reason,
    )
    return decision, new_state
