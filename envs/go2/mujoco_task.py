"""The Go2 joystick task with MuJoCo C physics: a CPU route for brax PPO.

`Go2JoystickMuJoCo` is `joystick.Go2Joystick` with its two physics hooks replaced: the
commands, observations, rewards and termination are the MJX task's own JAX code, run on the
arrays MuJoCo C returns. Physics runs on the host through `jax.pure_callback`
(vmap_method="broadcast_all": under brax's vmap the callback gets the whole batch at once),
where `HostPhysics` splits the rows over threads (one MjData each; every row has its own
MjModel copy); `mujoco.mj_step` releases the GIL, so the threads step in parallel. The env
is functional, as brax's wrappers need: every row's state travels in `PhysicsState` and the
host keeps none.

Domain randomisation is `randomize.domain_randomizer` unchanged: `sys` is a `ModelParams`
holding the fields it randomises, brax's DomainRandomizationVmapWrapper batches it per
environment, and the callback writes each row's fields into that row's MjModel copy.

Why the results match MJX (tests/envs/go2/test_mujoco_task.py checks it): the same MJCF and
options (pyramidal cone, one Newton iteration, 5 line-search iterations), qacc_warmstart
carried between control steps as mjx.Data carries it (with one solver iteration the warm
start shapes the solution), and mj_step leaves the derived quantities (geom_xpos, cvel,
subtree_com, actuator_force) at the pre-integration state of the last physics step, as
mjx.step does. Differences left: float64 here against MJX's float32, and the two solvers'
line searches.
"""

from __future__ import annotations

import copy
import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from rtnav.envs.go2.joystick import Go2Joystick, JoystickConfig


@struct.dataclass
class ModelParams:
    """The MjModel fields domain randomisation changes (brax's `sys` for this env).

    geom_friction [ngeom, 3], body_mass [nbody] kg, body_inertia [nbody, 3] kg m^2 (principal
    moments), body_ipos [nbody, 3] m (CoM in the body frame); with a leading environment axis
    once randomised. nbody is static (the randomiser reads it)."""

    geom_friction: jax.Array
    body_mass: jax.Array
    body_inertia: jax.Array
    body_ipos: jax.Array
    nbody: int = struct.field(pytree_node=False, default=0)

    @staticmethod
    def of(model: mujoco.MjModel) -> ModelParams:
        """The nominal values of `model`, as float32 JAX arrays."""
        return ModelParams(
            geom_friction=jnp.asarray(model.geom_friction, jnp.float32),
            body_mass=jnp.asarray(model.body_mass, jnp.float32),
            body_inertia=jnp.asarray(model.body_inertia, jnp.float32),
            body_ipos=jnp.asarray(model.body_ipos, jnp.float32),
            nbody=int(model.nbody),
        )


@struct.dataclass
class PhysicsState:
    """One row's MuJoCo state after a control step: what the next step starts from and
    what the task's observation and rewards read (the field names of mjx.Data, so
    Go2Joystick's methods take either).

    qpos [nq] (m, unit quaternion, rad), qvel [nv] (m/s, rad/s), qacc_warmstart [nv] (the
    solver's warm start), actuator_force [nu] N m, geom_xpos [ngeom, 3] m, cvel [nbody, 6]
    (rad/s, m/s about the root subtree CoM), subtree_com [nbody, 3] m."""

    qpos: jax.Array
    qvel: jax.Array
    qacc_warmstart: jax.Array
    actuator_force: jax.Array
    geom_xpos: jax.Array
    cvel: jax.Array
    subtree_com: jax.Array


def subtree_matrix(model: mujoco.MjModel) -> np.ndarray:
    """[nbody, nbody] 0/1: entry (i, j) is 1 when body j lies in body i's subtree."""
    n = model.nbody
    out = np.eye(n)
    for j in range(1, n):
        i = int(model.body_parentid[j])
        while True:
            out[i, j] = 1.0
            if i == 0:
                break
            i = int(model.body_parentid[i])
    return out


class HostPhysics:
    """Steps batches of rows in MuJoCo C on `threads` threads (default: all cores).

    Each row steps on its own MjModel copy carrying its randomised fields; the copies are
    rebuilt only when the fields change (they are fixed per environment for a whole run, so
    in training once). Each thread owns one MjData, which any of the copies can use."""

    def __init__(self, model: mujoco.MjModel, n_substeps: int, threads: int | None = None):
        self.n_substeps = int(n_substeps)
        self.threads = max(1, int(threads or os.cpu_count() or 1))
        self._nominal = _copy_model(model)
        self._datas = [mujoco.MjData(model) for _ in range(self.threads)]
        self._subtree = subtree_matrix(model)
        self._row_models: list[mujoco.MjModel] = []
        self._row_fields: tuple[np.ndarray, ...] | None = None
        self._pool = ThreadPoolExecutor(self.threads, thread_name_prefix="go2-mujoco")
        self._lock = threading.Lock()
        self.nq, self.nv, self.nu = model.nq, model.nv, model.nu
        self.ngeom, self.nbody = model.ngeom, model.nbody
        # mj_step resets a diverged state to qpos0 and time 0 by itself; a row starts at
        # this time so that a reset in any substep shows as a time below it.
        self._start_time = 1.0

    def step(
        self,
        friction: np.ndarray,
        mass: np.ndarray,
        inertia: np.ndarray,
        ipos: np.ndarray,
        qpos: np.ndarray,
        qvel: np.ndarray,
        warmstart: np.ndarray,
        ctrl: np.ndarray,
    ) -> tuple[np.ndarray, ...]:
        """n_substeps physics steps of every row holding ctrl; any leading batch shape.

        Arguments: the ModelParams fields [..., ngeom, 3], [..., nbody], [..., nbody, 3] x2,
        then qpos [..., nq], qvel [..., nv], warmstart [..., nv], ctrl [..., nu] (joint
        targets, rad). Returns the PhysicsState fields in order, float32, same batch shape;
        a row that diverged comes back as NaN (as MJX returns it)."""
        batch = np.shape(qpos)[:-1]
        n = int(np.prod(batch, dtype=np.int64))
        # pure_callback may hand over jax Arrays: index NumPy, not a device array, per row.
        fields = tuple(
            np.asarray(x).reshape((n,) + tail)
            for x, tail in zip(
                (friction, mass, inertia, ipos),
                ((self.ngeom, 3), (self.nbody,), (self.nbody, 3), (self.nbody, 3)),
                strict=True,
            )
        )
        state = tuple(np.asarray(x).reshape(n, -1) for x in (qpos, qvel, warmstart, ctrl))
        out = self._outputs(n)
        chunks = [c for c in np.array_split(np.arange(n), self.threads) if c.size]
        # One batch at a time: the row models and thread datas are shared state.
        with self._lock:
            models = self._models_for(fields)
            try:
                jobs = [self._pool.submit(self._step_rows, t, c, models, state, out)
                        for t, c in enumerate(chunks)]  # fmt: skip
            except RuntimeError:  # the pool is shut down at interpreter exit
                jobs = []
                for t, c in enumerate(chunks):
                    self._step_rows(t, c, models, state, out)
            for job in jobs:
                job.result()
        return tuple(x.reshape(batch + x.shape[1:]) for x in out)

    def kinematics(self, qpos: np.ndarray) -> np.ndarray:
        """geom_xpos [..., ngeom, 3] m of qpos [..., nq] (nominal model: randomised fields do
        not move geoms)."""
        batch = np.shape(qpos)[:-1]
        flat = np.asarray(qpos).reshape(-1, self.nq)
        out = np.empty((flat.shape[0], self.ngeom, 3), np.float32)
        with self._lock:
            d = self._datas[0]
            for i, q in enumerate(flat):
                d.qpos[:] = q
                mujoco.mj_kinematics(self._nominal, d)
                out[i] = d.geom_xpos
        return out.reshape(batch + (self.ngeom, 3))

    def _models_for(self, fields: tuple[np.ndarray, ...]) -> list[mujoco.MjModel]:
        """One MjModel per row carrying the row's (friction, mass, inertia, ipos)."""
        cached = self._row_fields
        if cached is not None and all(
            a.shape == b.shape and np.array_equal(a, b) for a, b in zip(cached, fields, strict=True)
        ):
            return self._row_models
        friction, mass, inertia, ipos = fields
        # MJX sums the (randomised) masses into subtree masses on every step; MuJoCo C reads
        # body_subtreemass from the model, so it is updated with the masses.
        subtree_mass = mass.astype(np.float64) @ self._subtree.T
        n = mass.shape[0]
        models = self._row_models[:n]
        models += [_copy_model(self._nominal) for _ in range(n - len(models))]
        for i, m in enumerate(models):
            m.geom_friction[:] = friction[i]
            m.body_mass[:] = mass[i]
            m.body_inertia[:] = inertia[i]
            m.body_ipos[:] = ipos[i]
            m.body_subtreemass[:] = subtree_mass[i]
        self._row_models = models
        self._row_fields = tuple(np.array(x) for x in fields)
        return models

    def _outputs(self, n: int) -> tuple[np.ndarray, ...]:
        f32 = np.float32
        return (
            np.empty((n, self.nq), f32),
            np.empty((n, self.nv), f32),
            np.empty((n, self.nv), f32),
            np.empty((n, self.nu), f32),
            np.empty((n, self.ngeom, 3), f32),
            np.empty((n, self.nbody, 6), f32),
            np.empty((n, self.nbody, 3), f32),
        )

    def _step_rows(
        self, thread: int, idx: np.ndarray, models: list, state: tuple, out: tuple
    ) -> None:
        d = self._datas[thread]
        qpos_in, qvel_in, warm_in, ctrl_in = state
        qpos, qvel, warm, force, xpos, cvel, com = out
        t0 = self._start_time
        for i in idx:
            d.qpos[:] = qpos_in[i]
            d.qvel[:] = qvel_in[i]
            d.qacc_warmstart[:] = warm_in[i]
            d.ctrl[:] = ctrl_in[i]
            d.time = t0
            mujoco.mj_step(models[i], d, self.n_substeps)
            if d.time < t0:  # reset by mj_step: bad qpos, qvel or qacc
                for x in out:
                    x[i] = np.nan
                continue
            qpos[i] = d.qpos
            qvel[i] = d.qvel
            warm[i] = d.qacc_warmstart
            force[i] = d.actuator_force
            xpos[i] = d.geom_xpos
            cvel[i] = d.cvel
            com[i] = d.subtree_com


def _copy_model(model: mujoco.MjModel) -> mujoco.MjModel:
    """An independent MjModel with the same values (each thread writes its own fields)."""
    return copy.deepcopy(model)


class Go2JoystickMuJoCo(Go2Joystick):
    """Go2Joystick on MuJoCo C (see the module docstring). `sys` is a ModelParams; `threads`
    is the number of physics threads (default: all cores)."""

    def __init__(self, config: JoystickConfig | None = None, threads: int | None = None):
        super().__init__(config)
        self.host = HostPhysics(self.mj_model, self.n_substeps, threads)
        self.sys = ModelParams.of(self.mj_model)

    @property
    def backend(self) -> str:
        return "mujoco"

    def _initial_data(self, qpos: jax.Array, qvel: jax.Array) -> PhysicsState:
        """As MJX's reset: kinematics only, so forces, velocities and warm start are zero."""
        m = self.mj_model
        xpos = jax.pure_callback(
            self.host.kinematics,
            jax.ShapeDtypeStruct((m.ngeom, 3), jnp.float32),
            qpos,
            vmap_method="broadcast_all",
        )
        zeros = _unstepped_fields(m)
        return PhysicsState(qpos=qpos, qvel=qvel, geom_xpos=xpos, **zeros)

    def _physics(self, data: PhysicsState, targets: jax.Array) -> PhysicsState:
        """n_substeps MuJoCo C steps of this row (a batch under vmap) on the host."""
        m, p = self.mj_model, self.sys
        f32 = jnp.float32
        shapes = PhysicsState(
            qpos=jax.ShapeDtypeStruct((m.nq,), f32),
            qvel=jax.ShapeDtypeStruct((m.nv,), f32),
            qacc_warmstart=jax.ShapeDtypeStruct((m.nv,), f32),
            actuator_force=jax.ShapeDtypeStruct((m.nu,), f32),
            geom_xpos=jax.ShapeDtypeStruct((m.ngeom, 3), f32),
            cvel=jax.ShapeDtypeStruct((m.nbody, 6), f32),
            subtree_com=jax.ShapeDtypeStruct((m.nbody, 3), f32),
        )
        out = jax.pure_callback(
            self.host.step,
            tuple(jax.tree_util.tree_leaves(shapes)),
            *(p.geom_friction, p.body_mass, p.body_inertia, p.body_ipos),
            *(data.qpos, data.qvel, data.qacc_warmstart, targets.astype(f32)),
            vmap_method="broadcast_all",
        )
        return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(shapes), out)


def _unstepped_fields(model: mujoco.MjModel) -> dict[str, jax.Array]:
    """Zero warm start, forces and velocities of a state that has not stepped yet."""
    return {
        "qacc_warmstart": jnp.zeros(model.nv, jnp.float32),
        "actuator_force": jnp.zeros(model.nu, jnp.float32),
        "cvel": jnp.zeros((model.nbody, 6), jnp.float32),
        "subtree_com": jnp.zeros((model.nbody, 3), jnp.float32),
    }


def physics_speed(
    env: Go2JoystickMuJoCo,
    rows: int = 256,
    control_steps: int = 50,
    action: float = 0.5,
    seed: int = 0,
) -> dict[str, float]:
    """The host physics' speed alone (no JAX): `rows` rows from the home pose under uniform
    random actions in [-action, action] for `control_steps` control steps. Returns control
    steps per second (environment steps), physics steps per second (x n_substeps), the
    threads, rows, seconds and how many rows fell (trunk below 0.15 m or diverged)."""
    rng = np.random.default_rng(seed)
    m, p = env.mj_model, env.sys
    home = np.asarray(env.home, np.float32)
    fields = [np.broadcast_to(np.asarray(x), (rows,) + x.shape) for x in
              (p.geom_friction, p.body_mass, p.body_inertia, p.body_ipos)]  # fmt: skip
    qpos = np.tile(np.asarray(env._init_q, np.float32), (rows, 1))
    qvel = np.zeros((rows, m.nv), np.float32)
    warm = np.zeros((rows, m.nv), np.float32)
    t0 = time.perf_counter()
    for _ in range(control_steps):
        a = rng.uniform(-action, action, (rows, m.nu)).astype(np.float32)
        ctrl = home + env.config.action_scale * a
        qpos, qvel, warm, *_ = env.host.step(*fields, qpos, qvel, warm, ctrl)
    seconds = time.perf_counter() - t0
    control = rows * control_steps / seconds
    return {
        "control_steps_per_s": round(control, 1),
        "physics_steps_per_s": round(control * env.n_substeps, 1),
        "threads": env.host.threads,
        "rows": rows,
        "control_steps": control_steps,
        "seconds": round(seconds, 3),
        "fallen_rows": int(np.sum(~(qpos[:, 2] >= 0.15))),
    }
