"""Go2 body behind the Body interface: shapes, poses and sensor frames against MuJoCo C,
falls that end only their own row (with a reason code, NaN included), wall contacts, LiDAR;
and, once a trained policy is bundled, the issue's walking checks on it.

One compiled chunk step (body.step_with, params as an argument) serves every test here.
States are edited with .at[] so the edited arrays keep the placement of jit outputs (a
NumPy round trip would compile the step again).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from rtnav.envs import lidar
from rtnav.envs.bodies.go2_body import Go2Body, Go2State
from rtnav.envs.go2 import base_state as bs
from rtnav.envs.go2 import policy_io
from rtnav.envs.world import build_world
from tests.envs.go2.go2_fixtures import ROOM, SKIP_NO_POLICY, empty_room, standing_policy

B = 2
STARTS = np.array([[2.0, 3.0, 0.3], [4.0, 2.5, -2.0]], np.float32)
FEET = ("FR_foot", "FL_foot", "RR_foot", "RL_foot")


@pytest.fixture(scope="module")
def stand() -> policy_io.Go2Policy:
    return standing_policy()


@pytest.fixture(scope="module")
def body(stand) -> Go2Body:
    return Go2Body(policy=stand)


@pytest.fixture(scope="module")
def world(body):
    return build_world([empty_room(0), empty_room(1)], body)


@pytest.fixture(scope="module")
def fns(body):
    return jax.jit(body.init), jax.jit(body.step_with)


def _start(fns, world, starts):
    return fns[0](world, jnp.asarray(starts, jnp.float32), jax.random.PRNGKey(0))


def test_interface_and_frames_match_mujoco(body, world, fns):
    w, spec = world
    state = _start(fns, w, STARTS)
    assert isinstance(state, Go2State)
    assert state.contacts.shape == (B,) and state.fallen.shape == (B,)
    assert state.fall_reason.shape == (B,) and state.last_action.shape == (B, 12)
    np.testing.assert_allclose(np.asarray(body.pose(state)), STARTS, atol=1e-5)
    mount = np.array([0.1, 0.0, 0.12], np.float32)
    pos, rot = body.sensor_origin(state, jnp.asarray(mount))
    m = spec.mj_model
    trunk = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "trunk")
    feet = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f) for f in FEET]
    for i in range(B):
        d = mujoco.MjData(m)
        d.qpos[:] = np.asarray(state.data.qpos[i])
        mujoco.mj_kinematics(m, d)
        r = d.xmat[trunk].reshape(3, 3)
        np.testing.assert_allclose(np.asarray(rot[i]), r, atol=1e-5)
        np.testing.assert_allclose(np.asarray(pos[i]), d.xpos[trunk] + r @ mount, atol=1e-5)
        np.testing.assert_allclose(d.geom_xpos[feet, 2], 0.022, atol=1e-6)


def test_standing_and_a_fall_that_ends_only_its_row(body, world, fns, stand):
    w, _ = world
    step = fns[1]
    state = _start(fns, w, STARTS)
    # Row 1 starts rolled over by 80 deg: it falls in its first policy step.
    a = np.deg2rad(80) / 2
    qpos = state.data.qpos.at[1, 3:7].set(jnp.array([np.cos(a), np.sin(a), 0.0, 0.0]))
    state = state.replace(data=state.data.replace(qpos=qpos))
    cmd = jnp.zeros((B, 3))
    s1 = step(stand.params, w, state, cmd, jax.random.PRNGKey(1))
    assert list(np.asarray(s1.fallen)) == [False, True]
    assert list(np.asarray(s1.fall_reason)) == [bs.FALL_NONE, bs.FALL_TILT]
    s2 = step(stand.params, w, s1, cmd, jax.random.PRNGKey(2))
    # The fallen row stays frozen with its first reason; the standing one stays up in place.
    np.testing.assert_array_equal(np.asarray(s2.data.qpos[1]), np.asarray(s1.data.qpos[1]))
    assert int(s2.fall_reason[1]) == bs.FALL_TILT
    assert not bool(s2.fallen[0])
    pose = np.asarray(body.pose(s2))
    assert np.linalg.norm(pose[0, :2] - STARTS[0, :2]) < 0.1
    assert float(s2.data.qpos[0, 2]) > 0.18
    assert int(s2.contacts[0]) == 0


def test_nan_physics_is_a_fall_with_its_own_code(body, world, fns, stand):
    w, _ = world
    state = _start(fns, w, STARTS)
    state = state.replace(data=state.data.replace(qvel=state.data.qvel.at[0, 7].set(jnp.nan)))
    s1 = fns[1](stand.params, w, state, jnp.zeros((B, 3)), jax.random.PRNGKey(1))
    assert list(np.asarray(s1.fall_reason)) == [bs.FALL_NAN, bs.FALL_NONE]
    assert list(np.asarray(s1.fallen)) == [True, False]
    assert np.all(np.isfinite(np.asarray(body.pose(s1))[1]))


def test_trunk_against_a_wall_counts_contacts(body, world, fns, stand):
    w, _ = world
    # Row 0's front trunk sphere (x + 0.12 m, r 0.16 m) starts 4 cm into the east wall.
    starts = np.array([[ROOM - 0.1 - 0.28 + 0.04, 3.0, 0.0], [3.0, 3.0, 0.0]], np.float32)
    state = _start(fns, w, starts)
    s1 = fns[1](stand.params, w, state, jnp.zeros((B, 3)), jax.random.PRNGKey(1))
    c = np.asarray(s1.contacts)
    assert c[0] > 0 and c[1] == 0
    # The wall pushes the trunk back out, never further in.
    assert float(body.pose(s1)[0, 0]) < starts[0, 0] + 1e-3


def test_lidar_rides_on_the_trunk(body, world, fns):
    w, _ = world
    starts = np.array([[1.5, 3.0, 0.0], [3.0, 1.1, np.pi / 2]], np.float32)
    state = _start(fns, w, starts)
    cfg = lidar.LidarConfig(num_beams=4, range_noise=0.0)
    ranges = np.asarray(lidar.scan(w, body, state, jax.random.PRNGKey(1), cfg).ranges)
    # Beams at 0, 90, 180, 270 deg from the heading reach the inner wall faces (0.1 and
    # ROOM - 0.1 m); the robot's own geoms do not block them.
    lo, hi = 0.1, ROOM - 0.1
    np.testing.assert_allclose(ranges[0], [hi - 1.5, hi - 3.0, 1.5 - lo, 3.0 - lo], atol=1e-3)
    np.testing.assert_allclose(ranges[1], [hi - 1.1, 3.0 - lo, 1.1 - lo, hi - 3.0], atol=1e-3)


@pytest.fixture(scope="module")
def trained():
    if not policy_io.has_bundled_policy():
        pytest.skip(SKIP_NO_POLICY)
    policy = policy_io.load_policy(policy_io.bundled_policy_dir())
    Go2Body(policy=policy)  # refuses a policy trained on another Go2Spec
    return policy


def _hold(fns, w, policy, starts, cmd, chunks):
    state = _start(fns, w, starts)
    c = jnp.tile(jnp.asarray(cmd, jnp.float32), (B, 1)) if np.ndim(cmd) == 1 else jnp.asarray(cmd)
    for t in range(chunks):
        state = fns[1](policy.params, w, state, c, jax.random.PRNGKey(t))
    return state


def test_committed_policy_walks_forward_at_half_a_metre_per_second(body, world, fns, trained):
    w, _ = world
    starts = np.array([[1.5, 3.0, 0.0], [3.0, 1.5, np.pi / 2]], np.float32)
    state = _hold(fns, w, trained, starts, [0.5, 0.0, 0.0], chunks=4)  # 2 s
    assert not np.asarray(state.fallen).any()
    pose = np.asarray(body.pose(state))
    heading = np.stack([np.cos(starts[:, 2]), np.sin(starts[:, 2])], axis=1)
    along = np.sum((pose[:, :2] - starts[:, :2]) * heading, axis=1)
    assert np.all((0.8 <= along) & (along <= 1.2)), along


def test_committed_policy_turns_45_degrees(body, world, fns, trained):
    w, _ = world
    starts = np.array([[3.0, 3.0, 0.0], [3.0, 3.0, 1.0]], np.float32)
    w_z = np.pi / 6  # 1.5 s of NaVILA's turn rate: 45 deg
    cmd = np.array([[0.0, 0.0, w_z], [0.0, 0.0, -w_z]], np.float32)
    state = _hold(fns, w, trained, starts, cmd, chunks=3)
    assert not np.asarray(state.fallen).any()
    turned = np.rad2deg(np.angle(np.exp(1j * (np.asarray(body.pose(state))[:, 2] - starts[:, 2]))))
    assert 35 <= turned[0] <= 55 and -55 <= turned[1] <= -35, turned
