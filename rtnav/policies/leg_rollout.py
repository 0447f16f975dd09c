"""One leg of a jittable policy in closed loop with a body: a harness for policy tests and
quick calibration runs (the round-trip runner is the full protocol; this is one leg only).

Every 0.5 s chunk, rows whose action queue is empty take a decision (the policy is evaluated
on all rows and its state kept only where a decision was taken, as the runner does); the
queued action's chunk command drives the body. A row is done at its first STOP. Hints, when
switched on per row, are exact: the bearing, distance and remaining route to the point
`hint_lookahead` m ahead on the leg's path from the true pose (a simulator-side oracle hint).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from rtnav.envs import row_keys
from rtnav.envs.bodies.body import Body
from rtnav.envs.world import World
from rtnav.policies import path_geometry as pg
from rtnav.policies.actions import FORWARD, LEFT, STOP, bearing_class, chunk_command
from rtnav.policies.policy import Observation, Policy


@dataclass(frozen=True)
class RolloutConfig:
    """Leg length and hint geometry."""

    chunks: int = 100  # 0.5 s chunks of the leg (paper Outbound budget: 50 s)
    hint_lookahead: float = 1.0  # m along the path ahead of the true progress
    hint_search: float = 3.0  # m past the progress searched when projecting the true pose


@struct.dataclass
class PolicyLegResult:
    """Outcome per row, leading axis B (trajectories [B, T, ...] with T = chunks)."""

    policy_state: Any
    final_pose: jax.Array  # [B, 3]
    stopped: jax.Array  # [B] bool, the policy issued STOP
    decisions: jax.Array  # [B] int32
    poses: jax.Array  # [B, T, 3] pose at the start of each chunk
    kinds: jax.Array  # [B, T] int32 action kind decided at that chunk, -1 if none


def pad_paths(paths: Sequence[np.ndarray], width: int) -> tuple[jax.Array, jax.Array]:
    """Host: waypoint lists [W_i, 2] m -> (path [B, width, 2] padded with the last point,
    mask [B, width] bool)."""
    out = np.zeros((len(paths), width, 2), np.float32)
    mask = np.zeros((len(paths), width), bool)
    for i, p in enumerate(paths):
        p = np.asarray(p, np.float32)
        if p.ndim != 2 or p.shape[1] != 2 or not 2 <= p.shape[0] <= width:
            raise ValueError(f"path {i} must be [2..{width}, 2], got shape {p.shape}")
        out[i, : len(p)], out[i, len(p) :], mask[i, : len(p)] = p, p[-1], True
    return jnp.asarray(out), jnp.asarray(mask)


def path_hint(
    line: pg.Polyline, pose: jax.Array, progress: jax.Array, lookahead: float, search: float
) -> tuple[jax.Array, tuple[jax.Array, jax.Array, jax.Array, jax.Array]]:
    """Exact hint fields from the true pose [B, 3]: (progress [B], (direction [B] int32
    0 ahead / 1 left / 2 right, bearing [B] rad + left, distance [B] m, remaining [B] m))."""
    s, _ = pg.project(line, pose[:, :2], progress, progress + search)
    s = jnp.maximum(progress, s)
    s_target = jnp.minimum(s + lookahead, line.total)
    bearing, distance = pg.body_bearing(pose, pg.point_at(line, s_target))
    remaining = distance + line.total - s_target
    cls = bearing_class(bearing)
    direction = jnp.where(cls == FORWARD, 0, jnp.where(cls == LEFT, 1, 2)).astype(jnp.int32)
    return s, (direction, bearing, distance, remaining)


def make_leg_rollout(policy: Policy, body: Body, config: RolloutConfig | None = None):
    """Jitted fn(world, policy_state, starts [B, 3], path [B, W, 2], path_mask [B, W],
    phase [B] int32, hints_on [B] bool, key) -> PolicyLegResult; key: one per row, or a single key
    split per row (rtnav.envs.row_keys). The body starts at rest at
    `starts` (x, y, yaw); the goal is the path's end."""
    if not policy.jittable:
        raise ValueError(f"policy {policy.name!r} is not jittable")
    cfg = config or RolloutConfig()

    def rollout(
        world: World,
        policy_state: Any,
        starts: jax.Array,
        path: jax.Array,
        path_mask: jax.Array,
        phase: jax.Array,
        hints_on: jax.Array,
        key: jax.Array,
    ) -> PolicyLegResult:
        b = path.shape[0]
        keys = row_keys.per_row(key, b)
        line = pg.polyline(path, path_mask)
        goal = pg.point_at(line, line.total)
        zeros = jnp.zeros((b,), jnp.int32)

        def tick(carry, t):
            pstate, bstate, q_kind, q_left, n_dec, stopped, h_prog = carry
            pose = body.pose(bstate)
            h_prog, (h_dir, h_bear, h_dist, h_rem) = path_hint(
                line, pose, h_prog, cfg.hint_lookahead, cfg.hint_search
            )
            obs = Observation(
                phase=phase,
                leg_step=n_dec,
                instruction_id=zeros,
                path=path,
                path_mask=path_mask,
                goal=goal,
                pose=pose,
                hint_shown=hints_on,
                hint_direction=h_dir,
                hint_bearing=h_bear,
                hint_distance=h_dist,
                hint_remaining=h_rem,
            )
            new_state, act = policy.act(pstate, obs, row_keys.fold_rows(keys, t))
            need = (q_left == 0) & ~stopped
            pstate = jax.tree_util.tree_map(
                lambda n, o: jnp.where(need.reshape((b,) + (1,) * (n.ndim - 1)), n, o),
                new_state,
                pstate,
            )
            q_kind = jnp.where(need, act.kind, q_kind)
            q_left = jnp.where(need, act.chunks, q_left)
            n_dec = n_dec + need.astype(jnp.int32)
            stopped = stopped | (need & (act.kind == STOP))
            moving = (q_left > 0) & ~stopped
            cmd = jnp.where(moving[:, None], chunk_command(q_kind), 0.0)
            q_left = jnp.where(moving, q_left - 1, q_left)
            # Body noise draws from its own stream, apart from the policy's keys.
            bstate = body.step(world, bstate, cmd, row_keys.fold_rows(keys, cfg.chunks + t))
            decided = jnp.where(need, act.kind, -1).astype(jnp.int32)
            return (pstate, bstate, q_kind, q_left, n_dec, stopped, h_prog), (pose, decided)

        # Initialised inside the same compiled function: one compile instead of two.
        body_state = body.init(world, starts, row_keys.fold_rows(keys, 2 * cfg.chunks))
        carry = (
            policy_state,
            body_state,
            zeros,
            zeros,
            zeros,
            jnp.zeros((b,), bool),
            jnp.zeros((b,), jnp.float32),
        )
        carry, (poses, kinds) = jax.lax.scan(tick, carry, jnp.arange(cfg.chunks))
        pstate, bstate, _, _, n_dec, stopped, _ = carry
        return PolicyLegResult(
            policy_state=pstate,
            final_pose=body.pose(bstate),
            stopped=stopped,
            decisions=n_dec,
            poses=jnp.swapaxes(poses, 0, 1),
            kinds=kinds.T,
        )

    return jax.jit(rollout)
