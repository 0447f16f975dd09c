"""Dead reckoning in SE(2), in the odometry frame of an episode.

The odometry frame has its origin at the episode start: the pose is (0, 0, 0) when the
Outbound leg begins, x along the robot's initial heading, y to its left, yaw CCW + (radians).
A body-frame velocity (vx m/s, vy m/s, wz rad/s) held for `seconds` is integrated by composing
`round(seconds / dt)` constant steps (vx dt, vy dt, wz dt) onto the pose, as the paper's route
memory did with the commanded velocity at dt = 0.02 s. The travelled distance accumulates
hypot(vx, vy) dt per step (turning in place adds nothing).

Two sources:
- "commanded" (the paper): the velocity the policy's action commands; no noise, so its error
  is exactly the body's execution error (lag, slip, command noise, collisions).
- "measured": the body's actual velocity as the runner reads it from the simulator, corrupted
  like a real odometer: a per-episode linear scale error and yaw-rate bias (drawn at
  `init_odometry`) plus white noise on every integration step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
from flax import struct

from rtnav.envs import row_keys
from rtnav.kernels import pose2d

COMMANDED = "commanded"
MEASURED = "measured"


@dataclass(frozen=True)
class OdometryConfig:
    """Dead-reckoning settings. Noise fields apply to the "measured" source only."""

    dt: float = 0.02
    """Integration step in seconds (the paper: 0.02 s, the 50 Hz control rate)."""
    source: str = COMMANDED
    """"commanded" (the paper's dead reckoning) or "measured" (noisy body velocity)."""
    lin_noise: float = 0.02
    """m/s std of white noise added to the measured vx and vy at every step."""
    yaw_noise: float = 0.01
    """rad/s std of white noise added to the measured wz at every step."""
    lin_scale_std: float = 0.01
    """Std of the per-episode relative scale error of the measured linear velocity."""
    yaw_bias_std: float = 0.003
    """rad/s std of the per-episode bias of the measured yaw rate."""

    def __post_init__(self) -> None:
        if not self.dt > 0:
            raise ValueError(f"OdometryConfig.dt must be > 0, got {self.dt}")
        if self.source not in (COMMANDED, MEASURED):
            raise ValueError(
                f"OdometryConfig.source must be 'commanded' or 'measured', got {self.source!r}"
            )
        for name in ("lin_noise", "yaw_noise", "lin_scale_std", "yaw_bias_std"):
            if getattr(self, name) < 0:
                raise ValueError(f"OdometryConfig.{name} must be >= 0, got {getattr(self, name)}")


DEFAULT_ODOMETRY = OdometryConfig()


@struct.dataclass
class Odometry:
    """Dead-reckoning state per row.

    pose: [B, 3] (x m, y m, yaw rad) in the odometry frame (episode start = origin).
    distance: [B] metres of travelled path since the episode start.
    scale: [B] multiplicative error of the measured linear velocity (1 for commanded odometry).
    yaw_bias: [B] rad/s additive error of the measured yaw rate (0 for commanded odometry).
    """

    pose: jax.Array
    distance: jax.Array
    scale: jax.Array
    yaw_bias: jax.Array


def init_odometry(
    batch: int, key: jax.Array | None = None, config: OdometryConfig = DEFAULT_ODOMETRY
) -> Odometry:
    """Odometry at the episode start for `batch` rows; key (one per row, or one split per row)
    draws the measured-source biases."""
    if batch < 1:
        raise ValueError(f"batch must be >= 1, got {batch}")
    scale = jnp.ones((batch,), jnp.float32)
    bias = jnp.zeros((batch,), jnp.float32)
    if key is not None and config.source == MEASURED:
        k_s, k_b = row_keys.split_rows(row_keys.per_row(key, batch), 2)
        scale = scale + config.lin_scale_std * row_keys.normal(k_s)
        bias = config.yaw_bias_std * row_keys.normal(k_b)
    return Odometry(
        pose=jnp.zeros((batch, 3), jnp.float32),
        distance=jnp.zeros((batch,), jnp.float32),
        scale=scale,
        yaw_bias=bias,
    )


def reset_rows(odom: Odometry, rows: jax.Array) -> Odometry:
    """Puts rows [B] bool back at the origin with zero distance (a new episode; biases kept)."""
    rows = jnp.asarray(rows, bool)
    return odom.replace(
        pose=jnp.where(rows[:, None], 0.0, odom.pose),
        distance=jnp.where(rows, 0.0, odom.distance),
    )


def _steps(seconds: float, dt: float) -> int:
    n = round(seconds / dt)
    if n < 1 or not math.isclose(n * dt, seconds, rel_tol=1e-6, abs_tol=1e-9):
        raise ValueError(f"seconds must be a positive multiple of dt={dt}, got {seconds}")
    return int(n)


def _check(odom: Odometry, velocity: jax.Array, name: str) -> jax.Array:
    velocity = jnp.asarray(velocity, jnp.float32)
    b = odom.pose.shape[0]
    if velocity.shape != (b, 3):
        raise ValueError(f"{name} must be [B={b}, 3] (vx, vy, wz), got shape {velocity.shape}")
    return velocity


@partial(jax.jit, static_argnames=("n", "dt"))
def _compose(pose, dist, velocity, noise, n: int, dt: float):
    """n steps of velocity [B, 3] + noise [n or 1, B, 3] composed onto pose [B, 3], dist [B].

    Jitted so that eager callers (one call per chunk) reuse one compiled loop per shape.
    """

    def body(i, carry):
        pose, dist = carry
        v = velocity + noise[jnp.minimum(i, noise.shape[0] - 1)]
        delta = v * dt
        return pose2d.compose(pose, delta), dist + jnp.hypot(v[:, 0], v[:, 1]) * dt

    return jax.lax.fori_loop(0, n, body, (pose, dist))


def _integrate(odom: Odometry, velocity, noise, n: int, dt: float, active) -> Odometry:
    pose, dist = _compose(odom.pose, odom.distance, velocity, noise, n, dt)
    if active is not None:
        active = jnp.asarray(active, bool)
        pose = jnp.where(active[:, None], pose, odom.pose)
        dist = jnp.where(active, dist, odom.distance)
    return odom.replace(pose=pose, distance=dist)


def integrate_command(
    odom: Odometry,
    cmd: jax.Array,
    seconds: float,
    dt: float = DEFAULT_ODOMETRY.dt,
    active: jax.Array | None = None,
) -> Odometry:
    """Dead-reckons the commanded body velocity cmd [B, 3] (vx m/s, vy m/s, wz rad/s) held for
    `seconds` (a multiple of dt), on rows active [B] bool (None: all)."""
    cmd = _check(odom, cmd, "cmd")
    n = _steps(seconds, dt)
    return _integrate(odom, cmd, jnp.zeros((1,) + cmd.shape, jnp.float32), n, dt, active)


def integrate_measured(
    odom: Odometry,
    velocity: jax.Array,
    seconds: float,
    key: jax.Array,
    config: OdometryConfig = DEFAULT_ODOMETRY,
    active: jax.Array | None = None,
) -> Odometry:
    """Integrates a measured body velocity [B, 3] held for `seconds`, with the per-row scale
    and yaw-rate bias of `odom` and white noise from key (stds in `config`)."""
    velocity = _check(odom, velocity, "velocity")
    n = _steps(seconds, config.dt)
    b = velocity.shape[0]
    noise = jnp.swapaxes(row_keys.normal(row_keys.per_row(key, b), (n, 3)), 0, 1) * jnp.asarray(
        [config.lin_noise, config.lin_noise, config.yaw_noise], jnp.float32
    )
    biased = velocity * jnp.stack([odom.scale, odom.scale, jnp.ones_like(odom.scale)], -1)
    biased = biased.at[:, 2].add(odom.yaw_bias)
    return _integrate(odom, biased, noise, n, config.dt, active)


def integrate(
    odom: Odometry,
    cmd: jax.Array,
    measured: jax.Array,
    seconds: float,
    key: jax.Array,
    config: OdometryConfig = DEFAULT_ODOMETRY,
    active: jax.Array | None = None,
) -> Odometry:
    """One chunk of dead reckoning from the configured source: cmd [B, 3] (commanded) or
    measured [B, 3] (the body's actual velocity), both body frame."""
    if config.source == COMMANDED:
        return integrate_command(odom, cmd, seconds, config.dt, active)
    return integrate_measured(odom, measured, seconds, key, config, active)


def to_world(odom_pose: jax.Array, start: jax.Array) -> jax.Array:
    """Odometry-frame poses [..., 3] as world poses, given the episode start poses [..., 3]."""
    return pose2d.compose(start, odom_pose)
