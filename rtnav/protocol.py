"""The round-trip protocol: phases, budgets and leg outcomes (docs/method.md, "Protocol").

Phases per row: OUTBOUND -> CONFIRM (in-place 360 deg scan) -> RETURN -> DONE. Outbound and
Return run as separate batched legs with the Outbound fork between them: each episode's
Outbound runs once and every configuration's Return starts from that identical end state.
A leg ends on an executed STOP (success if within `success_radius` of the leg's goal; for the
Return leg the goal is the Outbound start s0), on its time budget, or after too long without
motion. A row whose Outbound fails never returns and counts only in Outbound metrics. A row
whose policy could not be reached (END_INFRASTRUCTURE) has no navigation outcome at all.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax.numpy as jnp
from flax import struct

# Leg end reasons (the `end_reason` column of the episode table).
END_RUNNING = 0
END_STOP = 1  # a STOP was executed
END_BUDGET = 2  # the leg's time budget ran out
END_MOTIONLESS = 3  # too long without motion
END_FALLEN = 4  # the body fell (Go2) or produced a NaN
END_NOT_STARTED = 5  # Return of a row whose Outbound failed
# No policy server answered the row's decision: not a navigation outcome (neither success nor
# failure); metrics and reports leave such rows out and `rtnav eval --resume` reruns the batch.
END_INFRASTRUCTURE = 6
END_NAMES = ("running", "stop", "budget", "motionless", "fallen", "not_started", "infrastructure")


CHUNK_SECONDS = 0.5  # s: one action chunk (NaVILA's execution of an action step)
FORWARD_SPEED = 0.5  # m/s: body vx while an action moves forward
TURN_RATE = math.pi / 6  # rad/s: |wz| while an action turns


@dataclass(frozen=True)
class ProtocolConfig:
    """Budgets and success rule (the paper's settings)."""

    chunk_seconds: float = CHUNK_SECONDS  # one action chunk
    outbound_budget_s: float = 50.0  # 2,500 control steps at 50 Hz
    return_budget_s: float = 100.0
    motionless_s: float = 20.0  # 1,000 control steps at 50 Hz without motion end a leg
    motion_epsilon: float = 0.02  # m (or the equivalent 0.02 rad) per chunk counts as motion
    success_radius: float = 3.0  # m: a valid STOP within this of the leg's goal
    confirm_turn_deg: float = 360.0  # in-place scan after the Outbound STOP (paper's text)
    turn_rate: float = TURN_RATE  # rad/s of the confirm scan

    def chunks(self, seconds: float) -> int:
        return int(round(seconds / self.chunk_seconds))

    @property
    def confirm_chunks(self) -> int:
        per_chunk = math.degrees(self.turn_rate * self.chunk_seconds)
        return int(round(self.confirm_turn_deg / per_chunk))


@struct.dataclass
class LegStatus:
    """Per-row leg bookkeeping, all [B].

    active: the row still acts in this leg. chunks: chunks spent in the leg. still: consecutive
    chunks without motion. end_reason: END_* once inactive. stopped: the leg ended on a STOP.
    path_length: metres travelled in the leg. min_goal_distance: closest approach to the goal.
    """

    active: jnp.ndarray
    chunks: jnp.ndarray
    still: jnp.ndarray
    end_reason: jnp.ndarray
    stopped: jnp.ndarray
    path_length: jnp.ndarray
    min_goal_distance: jnp.ndarray


def start_leg(active: jnp.ndarray, goal_distance: jnp.ndarray) -> LegStatus:
    """active [B] bool: rows that take part in the leg; goal_distance [B] m at its start."""
    b = active.shape[0]
    zeros = jnp.zeros((b,), jnp.int32)
    return LegStatus(
        active=active,
        chunks=zeros,
        still=zeros,
        end_reason=jnp.where(active, END_RUNNING, END_NOT_STARTED).astype(jnp.int32),
        stopped=jnp.zeros((b,), bool),
        path_length=jnp.zeros((b,), jnp.float32),
        min_goal_distance=goal_distance.astype(jnp.float32),
    )


def after_chunk(
    status: LegStatus,
    stop_executed: jnp.ndarray,
    moved: jnp.ndarray,
    turned: jnp.ndarray,
    goal_distance: jnp.ndarray,
    budget_chunks: int | jnp.ndarray,
    fallen: jnp.ndarray,
    config: ProtocolConfig,
    infrastructure: jnp.ndarray | None = None,
) -> LegStatus:
    """Account one chunk of every row. stop_executed [B]: a STOP was executed at this chunk's
    decision; moved [B] m and turned [B] rad in this chunk; goal_distance [B] m after it;
    budget_chunks: the leg's budget, one for all rows or [B]. infrastructure [B] bool or None:
    the row's decision got no action from any policy server; it ends with END_INFRASTRUCTURE,
    ahead of every other reason (its real outcome is unknown)."""
    act = status.active
    chunks = status.chunks + act.astype(jnp.int32)
    motion = (moved > config.motion_epsilon) | (jnp.abs(turned) > config.motion_epsilon)
    still = jnp.where(act & ~motion & ~stop_executed, status.still + 1, 0)
    out_of_time = chunks >= budget_chunks
    motionless = still >= config.chunks(config.motionless_s)
    conditions = [stop_executed, fallen, out_of_time, motionless]
    reasons = [END_STOP, END_FALLEN, END_BUDGET, END_MOTIONLESS]
    if infrastructure is not None:
        conditions, reasons = [infrastructure, *conditions], [END_INFRASTRUCTURE, *reasons]
    reason = jnp.select(conditions, reasons, END_RUNNING)
    ends = act & (reason != END_RUNNING)
    return LegStatus(
        active=act & ~ends,
        chunks=chunks,
        still=still.astype(jnp.int32),
        end_reason=jnp.where(ends, reason, status.end_reason).astype(jnp.int32),
        stopped=status.stopped | (act & stop_executed),
        path_length=status.path_length + jnp.where(act, moved, 0.0),
        min_goal_distance=jnp.where(
            act, jnp.minimum(status.min_goal_distance, goal_distance), status.min_goal_distance
        ),
    )


def leg_success(status: LegStatus, final_goal_distance: jnp.ndarray, config: ProtocolConfig):
    """(success, arrival) [B]: a valid STOP within the radius; ending within it at all."""
    inside = final_goal_distance <= config.success_radius
    ended = status.end_reason != END_NOT_STARTED
    return status.stopped & inside & ended, inside & ended
