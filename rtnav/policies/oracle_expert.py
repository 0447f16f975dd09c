"""Oracle expert: a privileged pure-pursuit follower of the instruction's path, for tests.

Each decision it projects the true pose onto `obs.path` within a window ahead of its progress
(progress never decreases, so a route passing near itself cannot make it skip ahead), aims at
the point `lookahead` m further along, turns in 15/30/45 degree steps while that point's
bearing exceeds `turn_deg`, otherwise moves forward 25/50/75 cm, and stops within
`stop_radius` of the goal. It reads `obs.pose`, which only privileged policies may.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
from flax import struct

from rtnav.policies import path_geometry as pg
from rtnav.policies.actions import DEFAULT_VOCABULARY, MAX_CHUNKS, STOP, action_toward
from rtnav.policies.policy import Action, Observation


@dataclass(frozen=True)
class ExpertConfig:
    """Oracle expert parameters."""

    lookahead: float = 0.8  # m along the path ahead of the progress point
    turn_deg: float = 15.0  # lookahead bearing above which the expert turns in place
    stop_radius: float = 1.0  # m from the goal at which it stops
    search_ahead: float = 3.0  # m past the progress searched when projecting the pose

    def __post_init__(self) -> None:
        for name in ("lookahead", "stop_radius", "search_ahead"):
            if not getattr(self, name) > 0:
                raise ValueError(f"ExpertConfig.{name} must be > 0, got {getattr(self, name)}")
        if not 0 < self.turn_deg < 180:
            raise ValueError(f"ExpertConfig.turn_deg must be in (0, 180), got {self.turn_deg}")


@struct.dataclass
class OracleState:
    """progress: [B] float32 m along the current leg's path, non-decreasing within a leg."""

    progress: jax.Array


def forward_chunks(goal_distance: jnp.ndarray, stop_radius: float) -> jnp.ndarray:
    """Forward chunks that do not carry the robot far past the stop radius: [B] m -> [B] int32."""
    step = DEFAULT_VOCABULARY.forward_step
    n = jnp.floor((goal_distance - stop_radius) / step) + 1
    return jnp.clip(n, 1, MAX_CHUNKS).astype(jnp.int32)


class OracleExpert:
    """Privileged path follower (Policy protocol; jittable, no RGB)."""

    name = "oracle_expert"
    description = (
        "oracle expert (follows the reference path from the simulator's pose; a test policy, "
        "not a VLA)"
    )
    fitted = None  # nothing fitted to the paper's figures
    jittable = True
    needs_rgb = False

    def __init__(self, config: ExpertConfig | None = None):
        self.config = config or ExpertConfig()

    def init(self, batch: int, key: jax.Array) -> OracleState:
        del key  # deterministic
        return OracleState(progress=jnp.zeros((batch,), jnp.float32))

    def reset(self, state: OracleState, rows: jax.Array, key: jax.Array) -> OracleState:
        del key
        return OracleState(progress=jnp.where(rows, 0.0, state.progress).astype(jnp.float32))

    def act(
        self, state: OracleState, obs: Observation, key: jax.Array
    ) -> tuple[OracleState, Action]:
        del key
        c = self.config
        line = pg.polyline(obs.path, obs.path_mask)
        pose = jnp.asarray(obs.pose, jnp.float32)
        s, _ = pg.project(line, pose[:, :2], state.progress, state.progress + c.search_ahead)
        progress = jnp.maximum(state.progress, s)
        target = pg.point_at(line, progress + c.lookahead)
        bearing, _ = pg.body_bearing(pose, target)
        goal_distance = jnp.linalg.norm(obs.goal - pose[:, :2], axis=-1)
        kind, chunks = action_toward(
            bearing, c.turn_deg, forward_chunks(goal_distance, c.stop_radius)
        )
        stop = goal_distance <= c.stop_radius
        kind = jnp.where(stop, STOP, kind).astype(jnp.int32)
        chunks = jnp.where(stop, 0, chunks).astype(jnp.int32)
        return OracleState(progress=progress.astype(jnp.float32)), Action(kind=kind, chunks=chunks)
