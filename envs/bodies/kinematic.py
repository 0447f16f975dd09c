"""The kinematic body: a planar base (x, y, yaw) driven by velocity servos in MJX.

The base is a 0.30 m sphere on two slide joints and a yaw hinge, so MJX's contact solver keeps
it out of walls while velocity actuators track the command with a first-order lag
(time constant = mass / kv). Each chunk's executed velocity carries seeded noise: a
multiplicative gain error and an additive offset per axis, drawn once per chunk (drift).

It is a STAND-IN for a legged robot: no legs, contact gait, slip or falls. Its lag and noise
defaults are the fit to the trained Go2's velocity response in kinematic_calibration.json
(`rtnav locomotion calibrate --write-defaults`). `description` says so wherever results are
read.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
from mujoco import mjx

from rtnav.envs import row_keys
from rtnav.envs.bodies.body import BodyState
from rtnav.envs.bodies.kinematic_calibration import FIT
from rtnav.envs.scenes.scene_mjcf import SCENE_CONAFFINITY
from rtnav.envs.world import World, default_row_batch, map_rows, row_model


@dataclass(frozen=True)
class KinematicConfig:
    """Kinematic base parameters (NaVILA units: 0.5 s chunks, 0.5 m/s, pi/6 rad/s)."""

    radius: float = 0.30  # m, collision radius against the scene
    base_height: float = 0.28  # m, base frame above the floor (Go2 trunk height)
    mass: float = 15.0  # kg
    lag: float = FIT.lag  # s, first-order velocity time constant (kinematic_calibration.json)
    dt: float = 0.05  # s, physics step. The paper's 50 Hz is the Go2 policy's rate; this
    # velocity-servo stand-in tracks the same first-order response at 20 Hz: at the fitted
    # lag a 25 cm chunk from rest travels 0.22502 m against 0.22501 m at 50 Hz and 0.22500 m
    # exactly (0.2009 / 0.2005 / 0.2003 m at lag 0.10 s), for 2.2x less physics per chunk.
    chunk: float = 0.5  # s, one command chunk
    gain_noise: float = FIT.gain_noise  # relative std of executed / commanded speed, per chunk
    lin_noise: float = FIT.lin_noise  # m/s std of a planar velocity offset per chunk (fitted)
    yaw_noise: float = FIT.yaw_noise  # rad/s std of a yaw-rate offset per chunk (fitted)
    max_geom_pairs: int = 24  # broad phase: nearest scene boxes tested for contact
    row_batch: int | None = -1  # rows vectorised together (None: all; -1: backend default)

    @property
    def substeps(self) -> int:
        return int(round(self.chunk / self.dt))


class KinematicBody:
    """Planar velocity-servoed base; see the module docstring."""

    name = "kinematic"
    controller = None  # velocity servos, no walker
    description = (
        "kinematic stand-in (a planar base on velocity servos in MJX, not a legged robot; its "
        "lag and noise fitted to the trained Go2's velocity response)"
    )

    def __init__(self, config: KinematicConfig | None = None):
        self.config = config or KinematicConfig()

    def mjcf_parts(self) -> tuple[str, str, str]:
        c = self.config
        kv_lin = c.mass / c.lag
        inertia = 0.5 * c.mass * c.radius**2
        kv_yaw = inertia / c.lag
        body = f"""    <body name="base" pos="0 0 {c.base_height}">
      <joint name="x" type="slide" axis="1 0 0" damping="0"/>
      <joint name="y" type="slide" axis="0 1 0" damping="0"/>
      <joint name="yaw" type="hinge" axis="0 0 1" damping="0"/>
      <inertial pos="0 0 0" mass="{c.mass}" diaginertia="{inertia} {inertia} {inertia}"/>
      <geom name="base" type="sphere" size="{c.radius}" contype="{SCENE_CONAFFINITY}"
            conaffinity="0" condim="1" rgba="0.2 0.4 0.9 1"/>
    </body>"""
        option = (
            f'  <option timestep="{c.dt}" gravity="0 0 0" integrator="implicitfast" '
            f'cone="pyramidal" iterations="4" ls_iterations="8">\n'
            f'    <flag eulerdamp="disable"/>\n  </option>\n'
            f'  <custom><numeric name="max_geom_pairs" data="{c.max_geom_pairs}"/></custom>'
        )
        tail = f"""  <actuator>
    <velocity name="vx" joint="x" kv="{kv_lin}"/>
    <velocity name="vy" joint="y" kv="{kv_lin}"/>
    <velocity name="wz" joint="yaw" kv="{kv_yaw}"/>
  </actuator>"""
        return body, option, tail

    def base_body_name(self) -> str:
        return "base"

    def init(self, world: World, starts: jax.Array, key: jax.Array) -> BodyState:
        """starts: [B, 3] (x, y, yaw). The base starts at rest."""
        del key  # the start is exact; noise enters through the commands
        starts = jnp.asarray(starts, jnp.float32)

        def one(geoms, start):
            m = row_model(world.model, geoms)
            d = mjx.make_data(m)
            d = d.replace(qpos=start)
            return mjx.forward(m, d)

        data = jax.vmap(one)(world.geoms, starts)
        b = starts.shape[0]
        return BodyState(
            data=data,
            contacts=jnp.zeros((b,), jnp.int32),
            fallen=jnp.zeros((b,), bool),
            fall_reason=jnp.zeros((b,), jnp.int32),
        )

    def step(self, world: World, state: BodyState, cmd: jax.Array, key: jax.Array) -> BodyState:
        """cmd: [B, 3] body-frame (vx m/s, vy m/s, wz rad/s), held for one chunk; key: one per
        row ([B] keys) or a single key (split per row, envs.row_keys)."""
        c = self.config
        b = cmd.shape[0]
        k_gain, k_lin, k_yaw = row_keys.split_rows(row_keys.per_row(key, b), 3)
        gain = 1.0 + c.gain_noise * row_keys.normal(k_gain, (3,))
        offset = jnp.concatenate(
            [
                c.lin_noise * row_keys.normal(k_lin, (2,)),
                c.yaw_noise * row_keys.normal(k_yaw, (1,)),
            ],
            axis=1,
        )
        moving = jnp.any(cmd != 0, axis=1, keepdims=True)
        executed = jnp.where(moving, cmd * gain + offset, 0.0)

        def one(geoms, d, v):
            m = row_model(world.model, geoms)

            def substep(carry, _):
                d, touched = carry
                yaw = d.qpos[2]
                cy, sy = jnp.cos(yaw), jnp.sin(yaw)
                ctrl = jnp.stack([cy * v[0] - sy * v[1], sy * v[0] + cy * v[1], v[2]])
                d = mjx.step(m, d.replace(ctrl=ctrl))
                contact = jnp.any(d._impl.contact.dist < 0)
                return (d, touched + contact.astype(jnp.int32)), None

            (d, touched), _ = jax.lax.scan(substep, (d, jnp.int32(0)), None, length=c.substeps)
            return d, touched

        rb = default_row_batch() if c.row_batch == -1 else c.row_batch
        data, touched = map_rows(one, world.geoms, state.data, executed, row_batch=rb)
        return state.replace(data=data, contacts=state.contacts + touched)

    def pose(self, state: BodyState) -> jax.Array:
        return state.data.qpos[:, :3]

    def sensor_origin(self, state: BodyState, mount: jax.Array) -> tuple[jax.Array, jax.Array]:
        """mount: [3] metres in the base frame (x forward, z up from the base frame)."""
        c = self.config
        x, y, yaw = state.data.qpos[:, 0], state.data.qpos[:, 1], state.data.qpos[:, 2]
        cy, sy = jnp.cos(yaw), jnp.sin(yaw)
        pos = jnp.stack(
            [
                x + cy * mount[0] - sy * mount[1],
                y + sy * mount[0] + cy * mount[1],
                jnp.full_like(x, c.base_height + mount[2]),
            ],
            axis=1,
        )
        zero, one = jnp.zeros_like(cy), jnp.ones_like(cy)
        rot = jnp.stack(
            [
                jnp.stack([cy, -sy, zero], axis=1),
                jnp.stack([sy, cy, zero], axis=1),
                jnp.stack([zero, zero, one], axis=1),
            ],
            axis=1,
        )
        return pos, rot
