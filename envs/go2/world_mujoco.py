"""The Go2 body's chunks in MuJoCo C: the batched world's rows walked by the trained policy
with the host's MuJoCo stepping, the sim-to-sim counterpart of rtnav.envs.bodies.go2_body.

Each row compiles its own scene's MJCF with the Go2 in it (the text rtnav.envs.world.
build_world compiles: scene_mjcf with the body's mjcf_parts, so scene geoms are ids
0..pad_to-1 and the MJCF options are the same) and keeps its own MjData, so the solver's warm
start carries over between steps as mjx.Data carries it in the MJX body. Per control step
(50 Hz) the policy runs in JAX on the host for the whole batch (the MJX body's observation,
base_state.policy_observation), then every row takes n_sub mujoco.mj_step calls on a thread
pool (mj_step releases the GIL). Falls and scene contacts are counted as the MJX body counts
them: a row falls when base_state.fall_reason says so (or MuJoCo C resets a diverged state:
FALL_NAN) and then freezes; a contact is a physics step with a penetrating contact (dist < 0)
between a scene box and the robot.

Differences from the MJX body left on purpose: float64 against float32, scene coordinates
as the MJCF text rounds them (6 significant digits, within 0.1 mm), MuJoCo C's collision (all
scene boxes near the robot; MJX tests the `max_geom_pairs` nearest) and solver line search.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from rtnav.envs.go2 import base_state as bs
from rtnav.envs.go2 import policy_io
from rtnav.envs.go2.mjcf import NUM_JOINTS, Go2Spec, home_joints, standing_height, world_parts
from rtnav.envs.scenes.scene import Scene
from rtnav.envs.scenes.scene_mjcf import scene_mjcf
from rtnav.envs.world import padded_geom_count

# A row starts at this simulation time: mj_step resets a diverged state to time 0, so a time
# below the one before the step shows a reset.
_START_TIME = 1.0


@dataclass(frozen=True)
class WalkResult:
    """What a walk of T chunks over B rows leaves.

    poses [T + 1, B, 3]: (x m, y m, yaw rad) at the start and after each chunk;
    fallen [B] bool; fall_reason [B] int32 (base_state.FALL_*); fall_chunk [B] int32 (the
    chunk a row fell in, -1 if none); contacts [B] int32 (physics steps in contact with a
    scene box); seconds: wall time of the chunks (host physics plus the policy)."""

    poses: np.ndarray
    fallen: np.ndarray
    fall_reason: np.ndarray
    fall_chunk: np.ndarray
    contacts: np.ndarray
    seconds: float


def row_models(
    scenes: Sequence[Scene], spec: Go2Spec, pad_to: int | None = None
) -> list[mujoco.MjModel]:
    """One compiled MjModel per row: the row's scene padded to pad_to boxes (default: as
    build_world pads the batch) with the Go2 of `spec` (identical scenes share a model)."""
    pad_to = padded_geom_count(scenes) if pad_to is None else pad_to
    parts = world_parts(spec)
    cache: dict[tuple[str, int], mujoco.MjModel] = {}
    out = []
    for s in scenes:
        key = (s.family, int(s.seed))
        if key not in cache:
            xml = scene_mjcf(s, pad_to, *parts, name="rtnav_world")
            cache[key] = mujoco.MjModel.from_xml_string(xml)
        out.append(cache[key])
    return out


class MuJoCoWorldWalk:
    """The Go2 of `spec` in `scenes` (one row each) on MuJoCo C; see the module docstring.

    policy: the Go2Policy walking every row (its Go2Spec must match `spec`); chunk: seconds
    per command chunk; threads: host threads stepping rows (default all cores)."""

    def __init__(
        self,
        scenes: Sequence[Scene],
        policy: policy_io.Go2Policy,
        spec: Go2Spec | None = None,
        chunk: float = 0.5,
        fall: bs.FallLimits | None = None,
        pad_to: int | None = None,
        threads: int | None = None,
    ):
        self.spec = spec or Go2Spec()
        self.pad_to = padded_geom_count(scenes) if pad_to is None else pad_to
        self.models = row_models(scenes, self.spec, self.pad_to)
        m = self.models[0]
        if m.nq != 7 + NUM_JOINTS or m.nu != NUM_JOINTS:
            raise ValueError("the world model does not hold the Go2 (qpos/actuators differ)")
        self.policy = policy
        self.fall = fall or bs.FallLimits()
        self.ctrl_dt = float(policy.meta.ctrl_dt)
        self.action_scale = float(policy.meta.action_scale)
        n_ctrl, n_sub = chunk / self.ctrl_dt, self.ctrl_dt / m.opt.timestep
        if abs(n_ctrl - round(n_ctrl)) > 1e-6 or abs(n_sub - round(n_sub)) > 1e-6:
            raise ValueError("chunk must be whole policy steps and ctrl_dt whole physics steps")
        self.n_ctrl, self.n_sub = int(round(n_ctrl)), int(round(n_sub))
        self.threads = max(1, int(threads or os.cpu_count() or 1))
        self._home = np.asarray(home_joints(self.spec), np.float64)
        self._decide = _decide_fn(policy, self._home, self.action_scale, self.fall)

    def walk(self, starts: np.ndarray, schedule: np.ndarray) -> WalkResult:
        """Walk every row from starts [B, 3] (x, y, yaw) through schedule [T, B, 3] (one
        body-frame command (vx m/s, vy m/s, wz rad/s) per chunk)."""
        starts = np.asarray(starts, np.float64)
        schedule = np.asarray(schedule, np.float32)
        b = starts.shape[0]
        if len(self.models) != b or schedule.shape[1:] != (b, 3):
            raise ValueError(f"need starts [{len(self.models)}, 3] and a schedule [T, B, 3]")
        datas = [mujoco.MjData(m) for m in self.models]
        z = standing_height(self.spec)
        for d, (x, y, yaw) in zip(datas, starts, strict=True):
            d.qpos[:] = np.concatenate(
                [[x, y, z, np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)], self._home]
            )
            d.ctrl[:] = self._home
            d.time = _START_TIME
        last = np.zeros((b, NUM_JOINTS), np.float32)
        reason = np.zeros(b, np.int32)
        fall_chunk = np.full(b, -1, np.int32)
        contacts = np.zeros(b, np.int32)
        poses = [self._poses(datas)]
        chunks = [c for c in np.array_split(np.arange(b), self.threads) if c.size]
        qpos, qvel = self._state(datas)
        jax.block_until_ready(self._decide(self.policy.params, qpos, qvel, last, schedule[0],
                                           reason))  # compiled before the clock starts  # fmt: skip
        t0 = time.perf_counter()
        with ThreadPoolExecutor(len(chunks), thread_name_prefix="go2-world") as pool:
            for t, cmd in enumerate(schedule):
                for k in range(self.n_ctrl):
                    qpos, qvel = self._state(datas)
                    now, targets, action = (np.asarray(x) for x in self._decide(
                        self.policy.params, qpos, qvel, last, cmd, reason))  # fmt: skip
                    # The state tested here is the previous control step's outcome (at the
                    # very first step, the start).
                    fell_in = t if k or not t else t - 1
                    fall_chunk = np.where((reason == 0) & (now != 0), fell_in, fall_chunk)
                    reason = now.astype(np.int32)
                    moving = reason == bs.FALL_NONE
                    last = np.where(moving[:, None], action, last)
                    jobs = [pool.submit(self._step_rows, rows, datas, targets, moving)
                            for rows in chunks]  # fmt: skip
                    for job in jobs:
                        touched, diverged = job.result()
                        contacts += touched
                        fresh = diverged & (reason == bs.FALL_NONE)
                        fall_chunk = np.where(fresh, t, fall_chunk)
                        reason = np.where(fresh, bs.FALL_NAN, reason).astype(np.int32)
                poses.append(self._poses(datas))
            # The state after the last physics step gets its own fall test.
            qpos, qvel = self._state(datas)
            now = np.asarray(self._decide(self.policy.params, qpos, qvel, last,
                                          schedule[-1], reason)[0])  # fmt: skip
            fall_chunk = np.where((reason == 0) & (now != 0), len(schedule) - 1, fall_chunk)
            reason = now.astype(np.int32)
        seconds = time.perf_counter() - t0
        return WalkResult(
            poses=np.stack(poses),
            fallen=reason != bs.FALL_NONE,
            fall_reason=reason,
            fall_chunk=fall_chunk,
            contacts=contacts,
            seconds=seconds,
        )

    def _step_rows(
        self, rows: np.ndarray, datas: list, targets: np.ndarray, moving: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """n_sub physics steps of each moving row in `rows`; returns (contact steps [B],
        diverged [B]) with zeros outside `rows`."""
        touched = np.zeros(len(datas), np.int32)
        diverged = np.zeros(len(datas), bool)
        g = self.pad_to
        for i in rows:
            if not moving[i]:
                continue
            m, d = self.models[i], datas[i]
            d.ctrl[:] = targets[i]
            q0, v0 = d.qpos.copy(), d.qvel.copy()
            for _ in range(self.n_sub):
                before = d.time
                mujoco.mj_step(m, d)
                if d.time < before:  # reset by mj_step: the state diverged
                    d.qpos[:], d.qvel[:] = q0, v0  # keep the last finite state, as MJX's body
                    diverged[i] = True
                    break
                n = d.ncon
                if n:
                    con = d.contact
                    scene = (con.geom[:n, 0] < g) | (con.geom[:n, 1] < g)
                    touched[i] += int(np.any((con.dist[:n] < 0) & scene))
        return touched, diverged

    @staticmethod
    def _state(datas: list) -> tuple[np.ndarray, np.ndarray]:
        qpos = np.stack([d.qpos for d in datas]).astype(np.float32)
        qvel = np.stack([d.qvel for d in datas]).astype(np.float32)
        return qpos, qvel

    @staticmethod
    def _poses(datas: list) -> np.ndarray:
        q = np.stack([d.qpos for d in datas])
        w, x, y, z = q[:, 3], q[:, 4], q[:, 5], q[:, 6]
        yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        return np.stack([q[:, 0], q[:, 1], yaw], axis=1)


def _decide_fn(policy: policy_io.Go2Policy, home: np.ndarray, scale: float, fall: bs.FallLimits):
    """Jitted (params, qpos [B, 19], qvel [B, 18], last [B, 12], cmd [B, 3], reason [B]) ->
    (reason [B]: the first fall code so far, targets [B, 12] rad, action [B, 12])."""
    apply = policy.apply_fn()
    home_j = jnp.asarray(home, jnp.float32)

    @jax.jit
    def decide(params, qpos, qvel, last, cmd, reason):
        now = jax.vmap(lambda q, v: bs.fall_reason(q, v, fall))(qpos, qvel)
        reason = jnp.where(reason != bs.FALL_NONE, reason, now)
        obs = jax.vmap(bs.policy_observation, in_axes=(0, 0, 0, 0, None))(
            qpos, qvel, last, cmd, home_j
        )
        action = apply(params, obs)
        return reason, home_j + scale * action, action

    return decide
