"""The Policy protocol: batched observations in, batched NaVILA actions out.

The runner asks a policy for an action only on rows that need a decision (their action queue
is empty); a jittable policy is evaluated inside the compiled step on all rows and its result
used where needed, a host policy is called once per decision on that sub-batch.
"""

from __future__ import annotations

from typing import Any, Protocol

import jax
from flax import struct

# Phases of a round trip (also the `phase` column of the per-step logs).
OUTBOUND = 0
CONFIRM = 1
RETURN = 2
DONE = 3
PHASE_NAMES = ("outbound", "confirm", "return", "done")


@struct.dataclass
class Observation:
    """What a policy sees at a decision, per row ([B] leading axis).

    phase: [B] int32 (OUTBOUND / RETURN; CONFIRM and DONE rows are not asked).
    leg_step: [B] int32, decisions taken so far in this leg.
    instruction_id: [B] int32, index into the run's instruction table (host policies look
        the text up there; Outbound and Return legs have their own instructions).
    path: [B, W, 2] metres, world frame: the route the current leg's instruction describes
        (the episode's reference path; for Return, the reverse episode's). Padded.
    path_mask: [B, W] bool.
    goal: [B, 2] metres, world frame: where the current leg's instruction ends.
    pose: [B, 3] (x, y, yaw) the simulator's true pose. PRIVILEGED: only behavioural
        surrogates and the oracle expert may read it (a surrogate models a VLA's perception
        with its own error processes on top); real VLAs get images and text instead.
    hint_shown: [B] bool, a route hint is appended to the instruction this step.
    hint_direction: [B] int32 (0 ahead, 1 turn left, 2 turn right) when shown.
    hint_bearing: [B] radians, body frame, + = left; hint_distance: [B] metres to the anchor.
    hint_remaining: [B] metres of route left via the anchor.
    """

    phase: jax.Array
    leg_step: jax.Array
    instruction_id: jax.Array
    path: jax.Array
    path_mask: jax.Array
    goal: jax.Array
    pose: jax.Array
    hint_shown: jax.Array
    hint_direction: jax.Array
    hint_bearing: jax.Array
    hint_distance: jax.Array
    hint_remaining: jax.Array


@struct.dataclass
class Action:
    """kind: [B] int32 (FORWARD, LEFT, RIGHT, STOP of rtnav.policies.actions);
    chunks: [B] int32 in {1, 2, 3} (0 for STOP)."""

    kind: jax.Array
    chunks: jax.Array


class Policy(Protocol):
    """A batched navigation policy.

    jittable: act() is a pure JAX function (fused into the compiled step).
    needs_rgb: the runner must render egocentric frames for it.
    key: one PRNG key per row ([B, 2] raw or [B] typed keys; the runner derives them from what
    each row is) or a single key, which the policy splits per row (rtnav.envs.row_keys). A
    row's draws must come from its own key only, never from its position in the batch.
    """

    name: str
    jittable: bool
    needs_rgb: bool

    def init(self, batch: int, key: jax.Array) -> Any:
        """Per-row policy state (a pytree with leading axis `batch`)."""
        ...

    def reset(self, state: Any, rows: jax.Array, key: jax.Array) -> Any:
        """Start a new leg on rows [B] bool (the Outbound/Return phase change)."""
        ...

    def act(self, state: Any, obs: Observation, key: jax.Array) -> tuple[Any, Action]:
        """One decision for every row of obs."""
        ...
