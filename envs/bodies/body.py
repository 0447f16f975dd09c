"""The body interface every robot body implements (kinematic base now, Go2 later).

A body contributes its MJCF fragment to the world's model and advances all rows of a batch by
one 0.5 s command chunk in one jitted call. Commands are body-frame velocities (vx, vy, wz) in
m/s and rad/s, as NaVILA's mid-level actions.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import jax
from flax import struct
from mujoco import mjx

if TYPE_CHECKING:
    from rtnav.envs.world import World


@struct.dataclass
class BodyState:
    """Batched state of a body in a world.

    data: mjx.Data with leading axis B.
    contacts: [B] int32, physics steps so far with a body-scene contact.
    fallen: [B] bool, the row's body is no longer usable (a fall or a NaN); it stops moving.
    fall_reason: [B] int32, 0 while not fallen; the body's own codes otherwise.
    """

    data: mjx.Data
    contacts: jax.Array
    fallen: jax.Array
    fall_reason: jax.Array


class Body(Protocol):
    """What a body provides to the world, the LiDAR and the runner."""

    name: str

    def mjcf_parts(self) -> tuple[str, str, str]:
        """(worldbody fragment, <option> element, tail after </worldbody>) of the body."""
        ...

    def base_body_name(self) -> str:
        """Name of the MJCF body whose geoms the LiDAR must ignore (the robot itself)."""
        ...

    def init(self, world: World, starts: jax.Array, key: jax.Array) -> BodyState:
        """starts: [B, 3] (x, y, yaw) world metres / radians."""
        ...

    def step(self, world: World, state: BodyState, cmd: jax.Array, key: jax.Array) -> BodyState:
        """Advance every row by one command chunk. cmd: [B, 3] body-frame (vx, vy, wz)."""
        ...

    def pose(self, state: BodyState) -> jax.Array:
        """[B, 3] planar base pose (x, y, yaw) in the world frame."""
        ...

    def sensor_origin(self, state: BodyState, mount: jax.Array) -> tuple[jax.Array, jax.Array]:
        """World pose of a sensor mounted at `mount` [3] metres in the base frame.

        Returns (position [B, 3], rotation [B, 3, 3] whose columns are the sensor axes).
        """
        ...
