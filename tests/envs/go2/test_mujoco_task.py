"""The MuJoCo C route of the Go2 joystick task against the MJX task (the reference), and its
per-environment domain randomisation against plain MuJoCo runs of each row's model."""

from __future__ import annotations

import copy
import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from brax.envs.wrappers.training import DomainRandomizationVmapWrapper

from rtnav.envs.go2.joystick import Go2Joystick, JoystickConfig
from rtnav.envs.go2.mujoco_task import Go2JoystickMuJoCo, ModelParams, PhysicsState
from rtnav.envs.go2.mujoco_task import subtree_matrix as subtree_matrix_of
from rtnav.envs.go2.randomize import domain_randomizer

FIELDS = ("geom_friction", "body_mass", "body_inertia", "body_ipos")


@pytest.fixture(scope="module")
def c_env() -> Go2JoystickMuJoCo:
    return Go2JoystickMuJoCo(JoystickConfig(), threads=2)


def _randomised(env, n: int, seed: int):
    """brax's per-environment wrapper around env with n randomised models (the training
    route's own randomisation), and the keys that drew them."""
    keys = jax.random.split(jax.random.PRNGKey(seed), n)
    fn = functools.partial(domain_randomizer(env.mj_model), rng=keys)
    return DomainRandomizationVmapWrapper(env, fn), keys


def _subtree_masses(model: mujoco.MjModel, mass: np.ndarray) -> np.ndarray:
    """Each body's subtree mass, accumulated leaf to root (as MuJoCo's compiler does)."""
    out = np.array(mass, np.float64)
    for b in range(model.nbody - 1, 0, -1):
        out[model.body_parentid[b]] += out[b]
    return out


def _reference_step(env, params: dict, qpos, qvel, warm, ctrl) -> mujoco.MjData:
    """One control step of one row on a fresh MjModel carrying that row's fields."""
    m = copy.deepcopy(env.mj_model)
    for name in FIELDS:
        getattr(m, name)[:] = params[name]
    m.body_subtreemass[:] = _subtree_masses(m, params["body_mass"])
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:], d.qacc_warmstart[:], d.ctrl[:] = qpos, qvel, warm, ctrl
    mujoco.mj_step(m, d, env.n_substeps)
    return d


def test_subtree_matrix_sums_the_compiled_subtree_masses(c_env):
    m = c_env.mj_model
    np.testing.assert_allclose(m.body_mass @ subtree_matrix_of(m).T, m.body_subtreemass)
    np.testing.assert_allclose(_subtree_masses(m, m.body_mass), m.body_subtreemass)


def test_each_row_steps_with_its_own_randomised_model(c_env):
    """Six rows from one state and one action, each with its own randomised fields, over two
    threads: every row equals a plain MuJoCo step of its own model, and the rows differ from
    each other (the fields take effect and do not leak between rows)."""
    n = 6
    wrapped, _ = _randomised(c_env, n, seed=3)
    params = {k: np.asarray(getattr(wrapped._sys_v, k)) for k in FIELDS}
    assert np.ptp(params["geom_friction"][:, 0, 0]) > 0.05  # the floor's friction varies
    rng = np.random.default_rng(0)
    q0 = np.asarray(c_env._init_q, np.float64)
    q0[2] -= 0.01  # feet pressed into the floor: friction and masses matter
    qpos = np.tile(q0, (n, 1)).astype(np.float32)
    qvel = np.tile(rng.normal(0, 0.5, c_env.mj_model.nv), (n, 1)).astype(np.float32)
    warm = np.zeros_like(qvel)
    ctrl = np.tile(np.asarray(c_env.home) + rng.uniform(-0.3, 0.3, 12), (n, 1))
    ctrl = ctrl.astype(np.float32)
    out = PhysicsState(*c_env.host.step(*params.values(), qpos, qvel, warm, ctrl))
    for i in range(n):
        ref = _reference_step(
            c_env, {k: v[i] for k, v in params.items()}, qpos[i], qvel[i], warm[i], ctrl[i]
        )
        np.testing.assert_allclose(out.qpos[i], ref.qpos, atol=1e-6)
        np.testing.assert_allclose(out.qvel[i], ref.qvel, atol=1e-5)
        np.testing.assert_allclose(out.qacc_warmstart[i], ref.qacc_warmstart, rtol=1e-5, atol=1e-3)
        np.testing.assert_allclose(out.actuator_force[i], ref.actuator_force, atol=1e-5)
        np.testing.assert_allclose(out.cvel[i], ref.cvel, atol=1e-5)
        np.testing.assert_allclose(out.subtree_com[i], ref.subtree_com, atol=1e-6)
    spread = np.abs(out.qvel - out.qvel[:1]).max(axis=1)[1:]
    assert (spread > 1e-3).all()
    # Other fields (the rows' swapped) rebuild the row models: the results swap too.
    order = np.arange(n)[::-1]
    swapped = [v[order] for v in params.values()]
    again = PhysicsState(*c_env.host.step(*swapped, qpos, qvel, warm, ctrl))
    np.testing.assert_array_equal(again.qvel, out.qvel[order])


def test_randomised_fields_are_the_mjx_routes(c_env):
    """domain_randomizer gives the MuJoCo route's ModelParams the MJX route's draws."""
    mjx_env = Go2Joystick(c_env.config)
    c_wrapped, _ = _randomised(c_env, 8, seed=1)
    m_wrapped, _ = _randomised(mjx_env, 8, seed=1)
    assert isinstance(c_wrapped._sys_v, ModelParams)
    for name in FIELDS:
        got, want = getattr(c_wrapped._sys_v, name), getattr(m_wrapped._sys_v, name)
        assert got.shape == want.shape and got.shape[0] == 8
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want), err_msg=name)


def test_a_diverged_row_is_nan_and_ends_its_episode(c_env):
    """MuJoCo C resets a diverged state by itself; the route reports it as MJX does (NaN,
    FALL_NAN), so the episode ends with a finite observation."""
    state = jax.jit(c_env.reset)(jax.random.PRNGKey(0))
    d = state.pipeline_state
    blown = d.replace(qvel=d.qvel.at[6:].set(1e12))
    out = jax.jit(c_env.step)(state.replace(pipeline_state=blown), jnp.zeros(12))
    assert np.isnan(np.asarray(out.pipeline_state.qpos)).all()
    assert float(out.done) == 1.0
    assert np.isfinite(np.asarray(out.obs["state"])).all()
    assert np.isfinite(float(out.reward))


def test_reset_matches_mjx(c_env):
    """Same keys, same first state and observation (commands, noise, feet from kinematics)."""
    mjx_env = Go2Joystick(c_env.config)
    keys = jax.random.split(jax.random.PRNGKey(5), 4)
    want = jax.jit(jax.vmap(mjx_env.reset))(keys)
    got = jax.jit(jax.vmap(c_env.reset))(keys)
    for k in ("state", "privileged_state"):
        np.testing.assert_allclose(np.asarray(got.obs[k]), np.asarray(want.obs[k]), atol=1e-6)
    np.testing.assert_allclose(
        np.asarray(got.pipeline_state.geom_xpos), np.asarray(want.pipeline_state.geom_xpos),
        atol=1e-6,
    )  # fmt: skip
    for k in ("command", "steps_until_next_cmd", "rng"):
        np.testing.assert_array_equal(np.asarray(got.info[k]), np.asarray(want.info[k]))


@pytest.mark.slow
def test_one_control_step_matches_mjx(c_env):
    """From the same randomised models, state and action (the MJX task's state after eight
    random-action steps, so feet are on and off the floor), one control step of each route.

    Most rows agree to float32 precision. A row whose foot meets the floor during the step
    can differ by more: contact onset, and the single Newton iteration's line search, differ
    between float64 MuJoCo C and float32 MJX. Measured over 32 rows: median row error about
    1e-5 rad/s, worst rows 0.03-0.16 rad/s in a joint rate, 1.3 mm in qpos."""
    n, warmup = 32, 8
    mjx_env = Go2Joystick(c_env.config)
    m_wrapped, keys = _randomised(mjx_env, n, seed=1)
    c_wrapped, _ = _randomised(c_env, n, seed=1)
    actions = 0.6 * jax.random.uniform(
        jax.random.PRNGKey(2), (warmup + 1, n, 12), minval=-1, maxval=1
    )

    @jax.jit
    def mjx_run(keys, actions):
        s = m_wrapped.reset(keys)
        s, _ = jax.lax.scan(lambda s, a: (m_wrapped.step(s, a), None), s, actions[:-1])
        return s, m_wrapped.step(s, actions[-1])

    before, after_mjx = mjx_run(keys, actions)
    c_start = jax.jit(c_wrapped.reset)(keys)
    d = before.pipeline_state
    start = PhysicsState(
        qpos=d.qpos, qvel=d.qvel, qacc_warmstart=d.qacc_warmstart,
        actuator_force=d.actuator_force, geom_xpos=d.geom_xpos, cvel=d.cvel,
        subtree_com=d.subtree_com,
    )  # fmt: skip
    c_state = c_start.replace(
        pipeline_state=start, obs=before.obs, info=before.info, metrics=before.metrics
    )
    after_c = jax.jit(c_wrapped.step)(c_state, actions[-1])

    def rows(a, b):
        return np.abs(np.asarray(a) - np.asarray(b)).reshape(n, -1).max(axis=1)

    pm, pc = after_mjx.pipeline_state, after_c.pipeline_state
    checks = {
        "qpos": (rows(pm.qpos, pc.qpos), 1e-5, 5e-3),
        "qvel": (rows(pm.qvel, pc.qvel), 1e-3, 0.5),
        "obs": (rows(after_mjx.obs["state"], after_c.obs["state"]), 1e-3, 0.5),
        "privileged": (
            rows(after_mjx.obs["privileged_state"], after_c.obs["privileged_state"]),
            1e-3,
            1.0,
        ),
        "reward": (rows(after_mjx.reward, after_c.reward), 1e-6, 1e-4),
    }
    for name, (err, typical, worst) in checks.items():
        assert np.median(err) < typical, (name, np.median(err))
        assert np.mean(err < typical) >= 0.6, (name, np.sort(err))
        assert err.max() < worst, (name, err.max())
    np.testing.assert_array_equal(np.asarray(after_mjx.done), np.asarray(after_c.done))
