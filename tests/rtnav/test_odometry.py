"""Dead reckoning: against a hand-integrated arc, the analytic arc, and noise statistics."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rtnav.memory import odometry as odo


def hand_integrate(v, seconds, dt=0.02, pose=(0.0, 0.0, 0.0)):
    """float64 loop of the composition rule: move (vx dt, vy dt) in the body frame, then turn."""
    x, y, yaw = pose
    dist = 0.0
    for _ in range(round(seconds / dt)):
        c, s = math.cos(yaw), math.sin(yaw)
        x += c * v[0] * dt - s * v[1] * dt
        y += s * v[0] * dt + c * v[1] * dt
        yaw += v[2] * dt
        dist += math.hypot(v[0], v[1]) * dt
    return np.array([x, y, math.atan2(math.sin(yaw), math.cos(yaw))]), dist


def test_arc_matches_hand_integration_and_analytic_arc():
    cmds = np.array([[0.5, 0.0, math.pi / 6], [0.5, 0.0, -math.pi / 6], [0.3, 0.1, 0.2]])
    odom = odo.init_odometry(3)
    for _ in range(6):  # 3 s in 0.5 s chunks, as the runner calls it
        odom = odo.integrate_command(odom, jnp.asarray(cmds, jnp.float32), 0.5)
    for i, v in enumerate(cmds):
        ref, dist = hand_integrate(v, 3.0)
        np.testing.assert_allclose(np.asarray(odom.pose[i]), ref, atol=2e-5)
        assert float(odom.distance[i]) == pytest.approx(dist, abs=1e-5)
    # Constant twist: the exact arc, to the discretisation error of 0.02 s steps.
    v, w, t = 0.5, math.pi / 6, 3.0
    arc = np.array([v / w * math.sin(w * t), v / w * (1 - math.cos(w * t)), w * t])
    np.testing.assert_allclose(np.asarray(odom.pose[0]), arc, atol=0.01)
    np.testing.assert_allclose(np.asarray(odom.pose[1]), arc * [1, -1, -1], atol=0.01)


def test_turning_in_place_adds_no_distance_and_inactive_rows_stay():
    odom = odo.init_odometry(2)
    cmd = jnp.asarray([[0.0, 0.0, math.pi / 6], [0.5, 0.0, 0.0]], jnp.float32)
    odom = odo.integrate_command(odom, cmd, 1.0, active=jnp.asarray([True, False]))
    np.testing.assert_allclose(np.asarray(odom.pose), [[0, 0, math.pi / 6], [0, 0, 0]], atol=2e-5)
    np.testing.assert_allclose(np.asarray(odom.distance), [0.0, 0.0], atol=1e-7)
    odom = odo.reset_rows(odom.replace(distance=odom.distance + 3.0), jnp.asarray([True, False]))
    np.testing.assert_allclose(np.asarray(odom.distance), [0.0, 3.0])
    np.testing.assert_allclose(np.asarray(odom.pose[0]), 0.0)


def test_to_world_composes_the_start_pose():
    start = jnp.asarray([[2.0, -1.0, math.pi / 2]], jnp.float32)
    world = odo.to_world(jnp.asarray([[1.0, 0.5, 0.1]], jnp.float32), start)
    np.testing.assert_allclose(np.asarray(world[0]), [1.5, 0.0, math.pi / 2 + 0.1], atol=1e-6)


def test_measured_without_noise_equals_commanded():
    quiet = odo.OdometryConfig(
        source=odo.MEASURED, lin_noise=0, yaw_noise=0, lin_scale_std=0, yaw_bias_std=0
    )
    v = jnp.asarray([[0.4, 0.05, 0.3], [0.5, 0.0, -0.2]], jnp.float32)
    a = odo.integrate_command(odo.init_odometry(2), v, 1.5)
    b = odo.integrate(
        odo.init_odometry(2, jax.random.PRNGKey(0), quiet), v * 9, v, 1.5,
        jax.random.PRNGKey(1), quiet,
    )  # fmt: skip
    np.testing.assert_allclose(np.asarray(a.pose), np.asarray(b.pose), atol=1e-6)


def test_measured_noise_statistics():
    """Yaw white noise sigma per 0.02 s step: final yaw std = sigma dt sqrt(n); a per-episode
    linear scale error s: distance = s v t."""
    n_rows, sigma = 4000, 0.5
    cfg = odo.OdometryConfig(
        source=odo.MEASURED, lin_noise=0.0, yaw_noise=sigma, lin_scale_std=0.05, yaw_bias_std=0
    )
    odom = odo.init_odometry(n_rows, jax.random.PRNGKey(3), cfg)
    v = jnp.tile(jnp.asarray([[0.5, 0.0, 0.0]], jnp.float32), (n_rows, 1))
    odom = odo.integrate_measured(odom, v, 2.0, jax.random.PRNGKey(4), cfg)
    yaw = np.asarray(odom.pose[:, 2])
    expect = sigma * 0.02 * math.sqrt(100)
    assert abs(yaw.mean()) < 4 * expect / math.sqrt(n_rows)
    assert np.std(yaw) == pytest.approx(expect, rel=0.06)
    np.testing.assert_allclose(np.asarray(odom.distance), np.asarray(odom.scale) * 1.0, rtol=1e-4)
    assert np.std(np.asarray(odom.scale)) == pytest.approx(0.05, rel=0.06)


def test_bad_input():
    odom = odo.init_odometry(2)
    with pytest.raises(ValueError, match="multiple of dt"):
        odo.integrate_command(odom, jnp.zeros((2, 3)), 0.51)
    with pytest.raises(ValueError, match="cmd must be"):
        odo.integrate_command(odom, jnp.zeros((3, 3)), 0.5)
    with pytest.raises(ValueError, match="source"):
        odo.OdometryConfig(source="gps")
    with pytest.raises(ValueError, match="yaw_noise"):
        odo.OdometryConfig(yaw_noise=-1.0)
    with pytest.raises(ValueError, match="batch"):
        odo.init_odometry(0)
