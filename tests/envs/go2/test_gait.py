"""The Go2 trot controller: leg IK against the MJCF's forward kinematics in MuJoCo C, the gait
clock's phase and duty, stance feet that sweep at the commanded ground speed, and the issue's
walking checks (0.5 m/s for 2 s, a 45 deg turn, stop) in MuJoCo C and, slow, in the MJX body.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from rtnav.envs.bodies.go2_body import Go2Body, Go2Config
from rtnav.envs.go2 import gait, gait_mujoco
from rtnav.envs.go2.mjcf import (
    LEG_SIGNS,
    LEGS,
    Go2Spec,
    home_joints,
    home_qpos,
    joint_ranges,
    training_mjcf,
)
from rtnav.envs.world import build_world
from tests.envs.go2.go2_fixtures import empty_room

SPEC = Go2Spec()
CFG = gait.GaitConfig()
TURN = np.pi / 6  # rad/s, NaVILA's turn rate: 1.5 s of it is 45 deg


def _feet_in_hip_frames(m, d) -> np.ndarray:
    """[4, 3] foot centres relative to each leg's hip body, in the trunk frame (trunk level)."""
    out = []
    for leg in LEGS:
        hip = d.xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{leg}_hip")]
        foot = d.geom_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{leg}_foot")]
        out.append(foot - hip)
    return np.asarray(out)


def test_ik_inverts_mujoco_forward_kinematics_over_the_workspace():
    m = mujoco.MjModel.from_xml_string(training_mjcf(SPEC))
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    lim = joint_ranges(SPEC)
    sy = jnp.asarray([LEG_SIGNS[leg][1] for leg in LEGS], jnp.float32)
    ik = jax.jit(lambda p: gait.leg_ik(SPEC, p, sy))
    worst = 0.0
    for _ in range(60):
        # Walking workspace: abduction +-0.4, hip pitch home +-0.8, knee inside its range.
        q = home_joints(SPEC) + rng.uniform(-1, 1, 12) * np.tile([0.4, 0.8, 0.0], 4)
        q[2::3] = rng.uniform(lim[2, 0] + 0.05, lim[2, 1] - 0.05, 4)
        d.qpos[:] = np.concatenate([[0, 0, 1.0, 1, 0, 0, 0], q])
        mujoco.mj_kinematics(m, d)
        feet = _feet_in_hip_frames(m, d)
        np.testing.assert_allclose(
            np.asarray(gait.leg_fk(SPEC, jnp.asarray(q.reshape(4, 3)), sy)), feet, atol=1e-5
        )
        q_ik = np.asarray(ik(jnp.asarray(feet[None], jnp.float32)))[0]
        d.qpos[7:] = q_ik.reshape(-1)
        mujoco.mj_kinematics(m, d)
        worst = max(worst, float(np.abs(_feet_in_hip_frames(m, d) - feet).max()))
    assert worst < 1e-3, worst


def test_phases_pair_the_diagonals_and_stance_lasts_duty():
    t = jnp.arange(2000) * (3 * CFG.period / 2000)
    ph = np.asarray(jax.vmap(lambda s: gait.leg_phases(CFG, s))(t))
    assert np.all((ph >= 0) & (ph < 1))
    fr, fl, rr, rl = ph.T
    np.testing.assert_allclose(fr, rl, atol=1e-6)  # diagonal pairs step together
    np.testing.assert_allclose(fl, rr, atol=1e-6)
    np.testing.assert_allclose(np.mod(fl - fr, 1.0), 0.5, atol=1e-4)  # half a cycle apart
    stance = ph < CFG.duty
    np.testing.assert_allclose(stance.mean(axis=0), CFG.duty, atol=2e-3)
    # duty > 0.5: at least one diagonal pair is always down.
    assert np.all(stance[:, 0] | stance[:, 1])


def _level_state(height: float) -> tuple[jax.Array, jax.Array]:
    q = jnp.asarray(home_qpos(SPEC), jnp.float32).at[2].set(height)
    return q, jnp.zeros(18, jnp.float32)


def test_stance_feet_sweep_back_at_the_hips_commanded_ground_speed():
    # Feedforward off: the targets are then pure IK of the foot plan, so FK recovers it.
    cfg = gait.GaitConfig(weight_feedforward=0.0, raibert_gain=0.0)
    q, v = _level_state(cfg.height)
    cmd = jnp.asarray([0.4, 0.1, 0.5], jnp.float32)
    dt = 0.01
    sy = jnp.asarray([LEG_SIGNS[leg][1] for leg in LEGS], jnp.float32)

    @jax.jit
    def feet(t):
        tg = gait.gait_targets(cfg, SPEC, q, v, t, cmd).reshape(4, 3)
        return gait.leg_fk(SPEC, tg, sy)

    hx, hy = SPEC.hip_offset
    signs = np.asarray([LEG_SIGNS[leg] for leg in LEGS], np.float64)
    hip_v = np.stack(
        [
            cfg.vel_scale * 0.4 - cfg.yaw_scale * 0.5 * signs[:, 1] * hy,
            cfg.vel_scale * 0.1 + cfg.yaw_scale * 0.5 * signs[:, 0] * hx,
        ],
        axis=1,
    )
    t_mid = 0.5 * cfg.duty * cfg.period  # mid-stance of FR and RL
    rate = (np.asarray(feet(t_mid + dt)) - np.asarray(feet(t_mid - dt))) / (2 * dt)
    for i in (0, 3):  # FR, RL in stance
        np.testing.assert_allclose(rate[i, :2], -hip_v[i], atol=2e-3)
        assert abs(rate[i, 2]) < 1e-3  # stance feet stay at one height
    # The other pair is in swing: lifted above the stance feet.
    f = np.asarray(feet(t_mid))
    assert f[1, 2] > f[0, 2] + 0.5 * cfg.swing_height


def test_zero_command_stands_still_with_all_feet_down():
    q, v = _level_state(CFG.height)
    tg = jax.jit(lambda t: gait.gait_targets(CFG, SPEC, q, v, t, jnp.zeros(3)))
    first = np.asarray(tg(0.0))
    for t in np.linspace(0.0, CFG.period, 7):
        np.testing.assert_allclose(np.asarray(tg(t)), first, atol=1e-6)


# The walking checks, in MuJoCo C on the training model (cheap reference).


def test_mujoco_c_forward_half_a_metre_per_second_for_two_seconds():
    run = gait_mujoco.walk(gait_mujoco.hold([0.5, 0.0, 0.0], 2.0))
    assert not run["fallen"].any()
    assert 0.8 <= np.linalg.norm(run["pose"][-1, :2]) <= 1.2, run["pose"][-1]


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_mujoco_c_turn_45_degrees_then_stop_holds_still(sign):
    hold, stop = gait_mujoco.hold([0.0, 0.0, sign * TURN], 1.5), gait_mujoco.hold([0, 0, 0], 1.5)
    run = gait_mujoco.walk(np.concatenate([hold, stop]))
    assert not run["fallen"].any()
    yaw = np.rad2deg(np.unwrap(run["pose"][:, 2]))
    turned = sign * yaw[len(hold) - 1]
    assert 35 <= turned <= 55, turned
    # Stopped: after settling for 0.5 s, the last second moves < 3 cm and < 3 deg.
    settle = len(hold) + 25
    assert np.linalg.norm(run["pose"][-1, :2] - run["pose"][settle, :2]) < 0.03
    assert abs(yaw[-1] - yaw[settle]) < 3.0


# The same checks in the MJX body (B = 2, one compiled chunk step): slow on 2 CPU cores.


@pytest.fixture(scope="module")
def mjx_body():
    body = Go2Body(Go2Config(controller="gait"))
    world, _ = build_world([empty_room(0), empty_room(1)], body)
    return body, world, jax.jit(body.init), jax.jit(body.step)


def test_the_trot_controller_runs_only_when_named():
    from rtnav.envs.go2 import policy_io

    if policy_io.has_bundled_policy():
        assert Go2Body().controller == "policy"
    else:
        with pytest.raises(FileNotFoundError):
            Go2Body()
    body = Go2Body(Go2Config(controller="gait"))
    assert body.controller == "gait" and "trot controller" in body.description
    with pytest.raises(ValueError, match="controller"):
        Go2Body(Go2Config(controller="walk"))


@pytest.mark.slow
def test_mjx_body_walks_turns_and_stops(mjx_body):
    body, world, init, step = mjx_body
    starts = jnp.asarray([[1.5, 3.0, 0.0], [3.0, 3.0, 0.5]], jnp.float32)
    state = init(world, starts, jax.random.PRNGKey(0))
    fwd, turn, stop = [0.5, 0.0, 0.0], [0.0, 0.0, TURN], [0.0, 0.0, 0.0]
    poses = []
    for t, cmds in enumerate([[fwd, turn]] * 3 + [[fwd, stop]] + [[stop, stop]] * 3):
        state = step(world, state, jnp.asarray(cmds, jnp.float32), jax.random.PRNGKey(t))
        poses.append(np.asarray(body.pose(state)))
    assert not np.asarray(state.fallen).any()
    s = np.asarray(starts)
    moved = poses[3][0, :2] - s[0, :2]  # 2 s forward
    assert 0.8 <= np.linalg.norm(moved) <= 1.2, moved
    turned = np.rad2deg(np.angle(np.exp(1j * (poses[2][1, 2] - s[1, 2]))))  # 1.5 s turning
    assert 35 <= turned <= 55, turned
    # Stopped: the last chunk (0.5 s) moves < 2 cm and < 2 deg on both rows.
    step_xy = np.linalg.norm(poses[-1][:, :2] - poses[-2][:, :2], axis=1)
    step_yaw = np.rad2deg(np.abs(np.angle(np.exp(1j * (poses[-1][:, 2] - poses[-2][:, 2])))))
    assert np.all(step_xy < 0.02) and np.all(step_yaw < 2.0), (step_xy, step_yaw)


def test_eval_settings_build_the_go2_body_when_asked():
    from rtnav import build, settings

    s = settings.load(None, {"body": "go2", "go2": {"controller": "gait", "gait": {"period": 0.5}}})
    engine = build.make_engine(s, policy=None)
    assert isinstance(engine.body, Go2Body) and engine.body.controller == "gait"
    assert engine.body.config.gait.period == 0.5
    with pytest.raises(ValueError, match="unknown body"):
        settings.load(None, {"body": "wheels"})
