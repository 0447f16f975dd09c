"""The Go2 body: the MJX Go2 walking under its trained velocity policy in a batched world.

Per 0.5 s command chunk every row runs 25 control steps (50 Hz) of 4 physics steps (0.005 s);
the policy (rtnav.envs.go2.policy_io) sees the observation it was trained on, with the chunk's
command. Go2Config.controller picks the walker: "policy" (the learned policy, the default; an
error when there is none: no silent fallback) or "gait" (the hand-built trot controller of
rtnav.envs.go2.gait, a stand-in for a trained policy, only when asked for by name). The body's
`controller` and `description` say which one runs. The trunk carries the LiDAR (sensor_origin uses
its full 3-D pose, so the scan tilts with the trunk). Contacts between the trunk spheres and
the scene's boxes are counted per physics step. A row falls when its trunk drops below
FallLimits.min_height, tilts past FallLimits.min_up_z or the physics goes non-finite: the row
freezes at the last finite state, `fallen` turns True and `fall_reason` holds the
base_state.FALL_* code (1 low, 2 tilt, 3 NaN); other rows go on.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from mujoco import mjx

from rtnav.envs.bodies.body import BodyState
from rtnav.envs.go2 import base_state as bs
from rtnav.envs.go2 import gait, policy_io
from rtnav.envs.go2.mjcf import (
    NUM_JOINTS,
    TRUNK,
    Go2Spec,
    home_joints,
    standing_height,
    world_parts,
)
from rtnav.envs.world import World, default_row_batch, map_rows, row_model

CONTROLLERS = ("policy", "gait")


@dataclass(frozen=True)
class Go2Config:
    """Go2 body settings (NaVILA units: 0.5 s chunks)."""

    spec: Go2Spec = field(default_factory=Go2Spec)
    chunk: float = 0.5  # s, one command chunk
    fall: bs.FallLimits = field(default_factory=bs.FallLimits)
    policy_dir: str | None = None  # None: the policy bundled in rtnav/envs/go2/policy
    # "policy": the learned policy (bundled, or policy_dir; an error without one); "gait": the
    # hand-built trot controller, a stand-in for a trained policy (only when named).
    controller: str = "policy"
    gait: gait.GaitConfig = field(default_factory=gait.GaitConfig)
    row_batch: int | None = -1  # rows vectorised together (None: all; -1: backend default)
    # True: the sensor keeps the trunk's position and heading but stays level (a gimballed
    # LiDAR); False: it tilts with the trunk, as a rigid mount does, and a single-ring scan
    # may then see the floor far away when the trunk pitches down.
    level_sensor: bool = False


@struct.dataclass
class Go2State(BodyState):
    """BodyState plus last_action: [B, 12], the policy's previous output (it observes it);
    under the trot controller, its joint targets minus home over the action scale."""

    last_action: jax.Array


class Go2Body:
    """See the module docstring. `policy` overrides config.policy_dir (tests, calibration)."""

    name = "go2"

    def __init__(self, config: Go2Config | None = None, policy: policy_io.Go2Policy | None = None):
        self.config = config or Go2Config()
        c = self.config
        if c.controller not in CONTROLLERS:
            raise ValueError(f"controller must be one of {CONTROLLERS}, not {c.controller!r}")
        folder = Path(c.policy_dir) if c.policy_dir else policy_io.bundled_policy_dir()
        use_gait = c.controller == "gait"
        self.controller = "gait" if use_gait else "policy"
        if use_gait:
            self.policy = None
            self.ctrl_dt = c.gait.ctrl_dt
            # last_action keeps the policy's units, so a state reads the same either way.
            self.action_scale = policy_io.PolicyMeta.__dataclass_fields__["action_scale"].default
            self.description = (
                "Go2 (MJX) walking with the hand-built trot controller (a stand-in for a trained "
                "locomotion policy)"
            )
        else:
            if policy is None:
                try:
                    policy = policy_io.load_policy(folder)
                except FileNotFoundError as err:
                    raise FileNotFoundError(
                        f"no Go2 locomotion policy at {folder}: train one with `rtnav "
                        "locomotion train --export envs/go2/policy` (or pass policy_dir, or "
                        "use controller='gait')"
                    ) from err
            trained_on = policy.meta.spec
            if {k: _plain(v) for k, v in dataclasses.asdict(c.spec).items()} != {
                k: _plain(v) for k, v in trained_on.items()
            }:
                diff = policy_io.spec_differences(trained_on, c.spec)
                raise ValueError(
                    "the Go2 policy was trained on a different Go2Spec than this body's: "
                    + "; ".join(diff[:3])
                    + (f" (and {len(diff) - 3} more)" if len(diff) > 3 else "")
                )
            self.policy = policy
            self.ctrl_dt = policy.meta.ctrl_dt
            self.action_scale = policy.meta.action_scale
            self._apply = policy.apply_fn()
            self.description = "Go2 (MJX) walking with its learned locomotion policy"
        self._home = jnp.asarray(home_joints(c.spec), jnp.float32)
        n_ctrl = c.chunk / self.ctrl_dt
        n_sub = self.ctrl_dt / c.spec.timestep
        if abs(n_ctrl - round(n_ctrl)) > 1e-6 or abs(n_sub - round(n_sub)) > 1e-6:
            raise ValueError("chunk must be whole policy steps and ctrl_dt whole physics steps")
        self.n_ctrl, self.n_sub = int(round(n_ctrl)), int(round(n_sub))

    def _targets(self, params, d, last: jax.Array, v: jax.Array) -> tuple[jax.Array, jax.Array]:
        """(joint targets [12] rad, action [12]) of one row at one control step."""
        if self.controller == "gait":
            c = self.config
            targets = gait.gait_targets(c.gait, c.spec, d.qpos, d.qvel, d.time, v)
            return targets, (targets - self._home) / self.action_scale
        obs = bs.policy_observation(d.qpos, d.qvel, last, v, self._home)
        action = self._apply(params, obs[None])[0]
        return self._home + self.action_scale * action, action

    def mjcf_parts(self) -> tuple[str, str, str]:
        return world_parts(self.config.spec)

    def base_body_name(self) -> str:
        return TRUNK

    def _check_world(self, world: World) -> None:
        # (Static fields only: the world may be traced here.)
        if world.model.nq != 7 + NUM_JOINTS or world.model.nu != NUM_JOINTS:
            raise ValueError("world was not built with the Go2 body (qpos/actuators differ)")

    def init(self, world: World, starts: jax.Array, key: jax.Array) -> Go2State:
        """starts: [B, 3] (x, y, yaw). The Go2 starts in its home pose, feet on the floor."""
        del key  # the start is exact
        self._check_world(world)
        starts = jnp.asarray(starts, jnp.float32)
        z = standing_height(self.config.spec)

        def one(geoms, start):
            m = row_model(world.model, geoms)
            half = 0.5 * start[2]
            qpos = jnp.concatenate(
                [
                    jnp.stack([start[0], start[1], jnp.float32(z)]),
                    jnp.stack([jnp.cos(half), 0.0 * half, 0.0 * half, jnp.sin(half)]),
                    self._home,
                ]
            )
            d = mjx.make_data(m)
            d = d.replace(qpos=qpos, ctrl=self._home)
            return mjx.kinematics(m, d)

        data = jax.vmap(one)(world.geoms, starts)
        b = starts.shape[0]
        return Go2State(
            data=data,
            contacts=jnp.zeros((b,), jnp.int32),
            fallen=jnp.zeros((b,), bool),
            fall_reason=jnp.zeros((b,), jnp.int32),
            last_action=jnp.zeros((b, NUM_JOINTS), jnp.float32),
        )

    def step(self, world: World, state: Go2State, cmd: jax.Array, key: jax.Array) -> Go2State:
        """cmd: [B, 3] body-frame (vx m/s, vy m/s, wz rad/s), held for one chunk."""
        params = None if self.policy is None else self.policy.params
        return self.step_with(params, world, state, cmd, key)

    def step_with(
        self, params, world: World, state: Go2State, cmd: jax.Array, key: jax.Array
    ) -> Go2State:
        """step() with explicit policy params (same network shape): one compiled step then
        serves several policies. The trot controller ignores params (pass None)."""
        del key  # the policy is deterministic; the physics brings its own variation
        c = self.config
        g = world.num_scene_geoms
        cmd = jnp.asarray(cmd, jnp.float32)

        def one(geoms, d, last, reason, v):
            m = row_model(world.model, geoms)

            def control(carry, _):
                d, last, reason, touched = carry
                targets, action = self._targets(params, d, last, v)

                def physics(carry, _):
                    d, touched = carry
                    d = mjx.step(m, d.replace(ctrl=targets))
                    con = d._impl.contact
                    scene = (con.geom[:, 0] < g) | (con.geom[:, 1] < g)
                    hit = jnp.any((con.dist < 0) & scene)
                    return (d, touched + hit.astype(jnp.int32)), None

                (d_new, touched_new), _ = jax.lax.scan(
                    physics, (d, touched), None, length=self.n_sub
                )
                now = bs.fall_reason(d_new.qpos, d_new.qvel, c.fall)
                down = reason != bs.FALL_NONE
                # A fallen row keeps its last state (finite) and its first reason.
                d = jax.tree_util.tree_map(lambda a, b: jnp.where(down, a, b), d, d_new)
                reason = jnp.where(down, reason, now)
                last = jnp.where(down, last, action)
                touched = jnp.where(down, touched, touched_new)
                return (d, last, reason, touched), None

            (d, last, reason, touched), _ = jax.lax.scan(
                control, (d, last, reason, jnp.int32(0)), None, length=self.n_ctrl
            )
            return d, last, reason, touched

        rb = default_row_batch() if c.row_batch == -1 else c.row_batch
        data, last, reason, touched = map_rows(
            one, world.geoms, state.data, state.last_action, state.fall_reason, cmd, row_batch=rb
        )
        return state.replace(
            data=data,
            contacts=state.contacts + touched,
            fallen=reason != bs.FALL_NONE,
            fall_reason=reason,
            last_action=last,
        )

    def pose(self, state: BodyState) -> jax.Array:
        """[B, 3] (x, y, yaw) of the trunk frame."""
        q = state.data.qpos
        return jnp.concatenate([q[:, :2], jax.vmap(bs.yaw)(q)[:, None]], axis=1)

    def sensor_origin(self, state: BodyState, mount: jax.Array) -> tuple[jax.Array, jax.Array]:
        """mount: [3] metres in the trunk frame; the sensor turns (and, unless level_sensor,
        tilts) with the trunk."""
        q = state.data.qpos
        rot = jax.vmap(bs.rotation)(q[:, 3:7])
        pos = q[:, :3] + jnp.einsum("bij,j->bi", rot, jnp.asarray(mount, jnp.float32))
        if self.config.level_sensor:
            yaw = jax.vmap(bs.yaw)(q)
            cy, sy, zero, one = jnp.cos(yaw), jnp.sin(yaw), jnp.zeros_like(yaw), jnp.ones_like(yaw)
            rot = jnp.stack(
                [
                    jnp.stack([cy, -sy, zero], axis=1),
                    jnp.stack([sy, cy, zero], axis=1),
                    jnp.stack([zero, zero, one], axis=1),
                ],
                axis=1,
            )
        return pos, rot


def _plain(v):
    """Tuples and lists compare equal after JSON (network.json stores lists)."""
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return float(v) if isinstance(v, (int, float, np.floating)) else v
