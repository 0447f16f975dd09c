"""A LiDAR cast with mjx.ray on every row of a batched world.

Single-channel mode (default): one horizontal ring of beams at the mount height, the 2-D scan
of the kinematic and Go2 bodies. Multi-channel mode (channels > 1): rings spread evenly over
+-vertical_fov/2 whose hits are kept when their base-frame height lies in [z_min, z_max] and
then projected to 2-D, as the paper's anchors were built from a 32-channel sensor.
Beams are cast counter-clockwise from the sensor's +x axis (beam 0 straight ahead) unless the
field of view is narrower than 360 deg, in which case they span [-fov/2, +fov/2]; with
`beam_endpoint=False` they are fov/num_beams apart from -fov/2 and stop one step short of
+fov/2, the convention of 2-D laser logs (180 beams: -90, -89, .., +89 deg; see
`rtnav.envs.lidar_logs.sensor.sensor_config`). `first_beam_deg` (default None: the layouts
above) starts the beams at that angle instead, with the same spacing (fov/(num_beams - 1) with
the endpoint below 360 deg, else fov/num_beams), for a log whose beams are not centred.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from mujoco import mjx

from rtnav.envs import row_keys
from rtnav.envs.bodies.body import Body, BodyState
from rtnav.envs.world import World, default_row_batch, map_rows, row_model


@dataclass(frozen=True)
class LidarConfig:
    """Sensor model. Angles in degrees, distances in metres, heights in the base frame."""

    num_beams: int = 360  # per channel
    fov_deg: float = 360.0  # horizontal field of view
    max_range: float = 20.0
    min_range: float = 0.05
    mount: tuple[float, float, float] = (0.0, 0.0, 0.12)  # base frame (x fwd, y left, z up)
    range_noise: float = 0.01  # std of additive Gaussian range noise
    dropout: float = 0.0  # probability that a valid return is lost
    channels: int = 1
    vertical_fov_deg: float = 30.0  # total, multi-channel mode only
    z_min: float = -0.20  # multi-channel: keep hits with base-frame z in [z_min, z_max]
    z_max: float = 1.80
    row_batch: int | None = -1  # rows cast together (None: all; -1: backend default)
    beam_endpoint: bool = True  # fov < 360: last beam at +fov/2 (True) or one step short of it
    first_beam_deg: float | None = None  # angle of beam 0 (None: -fov/2, or 0 for 360 deg)

    def __post_init__(self):
        if self.num_beams < 1 or self.channels < 1:
            raise ValueError("LiDAR needs at least one beam and one channel")
        if not 0.0 < self.fov_deg <= 360.0:
            raise ValueError(f"LiDAR fov_deg must be in (0, 360], got {self.fov_deg}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"LiDAR dropout must be in [0, 1), got {self.dropout}")
        if self.range_noise < 0.0 or self.max_range <= self.min_range:
            raise ValueError("LiDAR needs range_noise >= 0 and max_range > min_range")

    @property
    def num_points(self) -> int:
        return self.num_beams * self.channels


def beam_angles(cfg: LidarConfig) -> jax.Array:
    """[num_beams] azimuths in radians in the sensor frame."""
    if cfg.first_beam_deg is not None:
        span = cfg.num_beams - 1 if cfg.beam_endpoint and cfg.fov_deg < 360.0 else cfg.num_beams
        deg = cfg.first_beam_deg + cfg.fov_deg / max(span, 1) * np.arange(cfg.num_beams)
        return jnp.asarray(np.deg2rad(deg), jnp.float32)  # float64 angles, as a log's
    if cfg.fov_deg >= 360.0:
        return jnp.arange(cfg.num_beams, dtype=jnp.float32) * (2 * math.pi / cfg.num_beams)
    half = math.radians(cfg.fov_deg) / 2
    if not cfg.beam_endpoint:
        step = math.radians(cfg.fov_deg) / cfg.num_beams
        return (-half + step * jnp.arange(cfg.num_beams, dtype=jnp.float32)).astype(jnp.float32)
    if cfg.num_beams == 1:
        return jnp.zeros((1,), jnp.float32)
    return jnp.linspace(-half, half, cfg.num_beams, dtype=jnp.float32)


def channel_elevations(cfg: LidarConfig) -> jax.Array:
    """[channels] elevations in radians (0 for the single-channel sensor)."""
    if cfg.channels == 1:
        return jnp.zeros((1,), jnp.float32)
    half = math.radians(cfg.vertical_fov_deg) / 2
    return jnp.linspace(-half, half, cfg.channels, dtype=jnp.float32)


def beam_directions(cfg: LidarConfig) -> jax.Array:
    """[channels * num_beams, 3] unit directions in the sensor frame, channel-major."""
    az = beam_angles(cfg)[None, :]
    el = channel_elevations(cfg)[:, None]
    d = jnp.stack(
        [jnp.cos(el) * jnp.cos(az), jnp.cos(el) * jnp.sin(az), jnp.sin(el) + 0.0 * az], axis=-1
    )
    return d.reshape(-1, 3)


@struct.dataclass
class Scan:
    """One scan per row.

    ranges: [B, M] metres along each beam (M = channels * num_beams), max_range where invalid.
    points: [B, M, 2] metres, base frame (x forward, y left), zero where invalid.
    z: [B, M] metres, base-frame height of each hit.
    mask: [B, M] bool, valid returns (hit, in range, not dropped, inside the z band).
    """

    ranges: jax.Array
    points: jax.Array
    z: jax.Array
    mask: jax.Array


def true_ranges(world: World, body: Body, state: BodyState, cfg: LidarConfig) -> jax.Array:
    """[B, M] noise-free distances to the first scene surface, -1 where nothing is hit."""
    pos, rot = body.sensor_origin(state, jnp.asarray(cfg.mount, jnp.float32))
    dirs = beam_directions(cfg)

    def one(geoms, d, p, r):
        m = row_model(world.model, geoms)
        world_dirs = dirs @ r.T

        def cast(v):
            dist, _ = mjx.ray(m, d, p, v, flg_static=True, bodyexclude=world.base_body_id)
            return dist

        return jax.vmap(cast)(world_dirs)

    rb = default_row_batch() if cfg.row_batch == -1 else cfg.row_batch
    return map_rows(one, world.geoms, state.data, pos, rot, row_batch=rb)


def scan(
    world: World, body: Body, state: BodyState, key: jax.Array, cfg: LidarConfig = LidarConfig()
) -> Scan:
    """Cast every beam of every row; noise and dropout drawn from key (one per row, or a
    single key split per row: envs.row_keys)."""
    raw = true_ranges(world, body, state, cfg)
    k_noise, k_drop = row_keys.split_rows(row_keys.per_row(key, raw.shape[0]), 2)
    hit = (raw >= cfg.min_range) & (raw <= cfg.max_range)
    noisy = raw + cfg.range_noise * row_keys.normal(k_noise, raw.shape[1:])
    kept = row_keys.uniform(k_drop, raw.shape[1:]) >= cfg.dropout
    dirs = beam_directions(cfg)
    mount = jnp.asarray(cfg.mount, jnp.float32)
    rng = jnp.where(hit, noisy, cfg.max_range)
    xyz = mount + rng[..., None] * dirs
    mask = hit & kept & (noisy > 0)
    if cfg.channels > 1:
        mask &= (xyz[..., 2] >= cfg.z_min) & (xyz[..., 2] <= cfg.z_max)
    points = jnp.where(mask[..., None], xyz[..., :2], 0.0)
    return Scan(ranges=jnp.where(mask, rng, cfg.max_range), points=points, z=xyz[..., 2], mask=mask)
