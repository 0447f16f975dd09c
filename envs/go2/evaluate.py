"""Velocity tracking of a Go2 policy on flat ground at fixed commands (no observation noise).

Each command is held by `batch` rows for `seconds`; the error is the mean over rows and over
control steps after `settle` seconds (start-up transient left out) of |v_xy - cmd_xy| (m/s,
trunk frame) and |w_z - cmd_wz| (rad/s). A row that falls stops counting from then on.
The walker is a learned policy (Go2Policy) or the trot controller (a gait.GaitConfig). The
physics is MJX (`physics="mjx"`, the training task `joystick.Go2Joystick`) or MuJoCo C
(`"mujoco"`, `mujoco_task.Go2JoystickMuJoCo`: the same MJCF, observation and commands with the
host's MuJoCo stepping), so the two simulators' figures come from one code path (sim-to-sim).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from rtnav.envs.go2 import base_state as bs
from rtnav.envs.go2 import gait
from rtnav.envs.go2.commands import NAVILA_COMMANDS
from rtnav.envs.go2.joystick import Go2Joystick, JoystickConfig, NoiseConfig
from rtnav.envs.go2.policy_io import Go2Policy

NAVILA_NAMES = ("forward", "turn_left", "turn_right", "stop")
PHYSICS = ("mjx", "mujoco")

Walker = Go2Policy | gait.GaitConfig


def actor(walker: Walker, env: Go2Joystick):
    """brax State [B] -> actions [B, 12] of the walker (the task's units: offsets from home
    in env.config.action_scale radians)."""
    if isinstance(walker, gait.GaitConfig):
        spec, scale = env.config.spec, env.config.action_scale

        def act(s):
            ps = s.pipeline_state
            targets = gait.batched_targets(
                walker, spec, ps.qpos, ps.qvel, ps.time, s.info["command"]
            )
            return (targets - env.home) / scale

        return act
    apply = walker.apply_fn()
    return lambda s: apply(walker.params, s.obs["state"])


def walker_ctrl_dt(walker: Walker) -> float:
    return walker.ctrl_dt if isinstance(walker, gait.GaitConfig) else walker.meta.ctrl_dt


def quiet_config(base: JoystickConfig | None = None) -> JoystickConfig:
    """The task without observation noise, start offsets or initial velocity."""
    base = base or JoystickConfig()
    return dataclasses.replace(base, noise=NoiseConfig(level=0.0), init_xy=0.0, init_vel=0.0)


def make_env(config: JoystickConfig, physics: str = "mjx", threads: int | None = None):
    """The joystick task on `physics`: "mjx" (Go2Joystick) or "mujoco" (Go2JoystickMuJoCo
    on `threads` host threads, default all cores)."""
    if physics == "mjx":
        return Go2Joystick(config)
    if physics == "mujoco":
        from rtnav.envs.go2.mujoco_task import Go2JoystickMuJoCo

        return Go2JoystickMuJoCo(config, threads=threads)
    raise ValueError(f"physics must be one of {PHYSICS}, not {physics!r}")


def hold_commands(
    policy: Walker,
    commands: np.ndarray,
    steps: int,
    seed: int = 0,
    config: JoystickConfig | None = None,
    physics: str = "mjx",
) -> dict[str, np.ndarray]:
    """Roll out one row per command, each held for `steps` control steps, on `physics`
    ("mjx" or "mujoco", see make_env).

    commands: [B, 3] (vx m/s, vy m/s, wz rad/s). Returns per-step arrays [steps, B, ...]:
    lin_vel [.., 3] trunk frame, ang_vel [.., 3], xy [.., 2] world, yaw [..], fallen [..] bool.
    """
    if physics != "mjx" and isinstance(policy, gait.GaitConfig):
        raise ValueError("the trot controller reads MJX's simulation time: physics must be mjx")
    env = make_env(quiet_config(config), physics)
    act = actor(policy, env)
    cmd = jnp.asarray(commands, jnp.float32)
    b = cmd.shape[0]

    def reset(key, c):
        s = env.reset(key)
        info = {**s.info, "command": c, "steps_until_next_cmd": jnp.int32(2**30)}
        obs = {**s.obs, "state": s.obs["state"].at[-3:].set(c)}
        return s.replace(info=info, obs=obs)

    @jax.jit
    def run(keys, cmd):
        state = jax.vmap(reset)(keys, cmd)

        def one(carry, _):
            s, fallen = carry
            s = jax.vmap(env.step)(s, act(s))
            q, v = s.pipeline_state.qpos, s.pipeline_state.qvel
            fallen = fallen | (s.done > 0)
            out = {
                "lin_vel": jax.vmap(bs.local_linvel)(q, v),
                "ang_vel": jax.vmap(bs.gyro)(v),
                "xy": q[:, :2],
                "yaw": jax.vmap(bs.yaw)(q),
                "fallen": fallen,
            }
            return (s, fallen), out

        _, trace = jax.lax.scan(one, (state, jnp.zeros((b,), bool)), None, length=steps)
        return trace

    keys = jax.random.split(jax.random.PRNGKey(seed), b)
    return jax.tree_util.tree_map(np.asarray, run(keys, cmd))


def tracking_errors(trace: dict[str, np.ndarray], commands: np.ndarray, skip: int) -> dict:
    """Mean linear / angular tracking error per row over steps >= skip while not fallen."""
    alive = ~trace["fallen"][skip:]  # [T, B]
    lin = np.linalg.norm(trace["lin_vel"][skip:, :, :2] - commands[None, :, :2], axis=-1)
    ang = np.abs(trace["ang_vel"][skip:, :, 2] - commands[None, :, 2])
    n = np.maximum(alive.sum(0), 1)
    return {
        "lin_error": (lin * alive).sum(0) / n,
        "ang_error": (ang * alive).sum(0) / n,
        "fallen": trace["fallen"][-1],
    }


def navila_tracking(
    policy: Walker,
    batch: int = 8,
    seconds: float = 4.0,
    settle: float = 1.0,
    seed: int = 0,
    physics: str = "mjx",
) -> dict:
    """Tracking error and falls at NaVILA's four commands (forward, turns, stop), `batch`
    rows each, on `physics` ("mjx" or "mujoco")."""
    table = np.asarray(NAVILA_COMMANDS, np.float32)
    commands = np.repeat(table, batch, axis=0)
    dt = walker_ctrl_dt(policy)
    steps = int(round(seconds / dt))
    skip = int(round(settle / dt))
    trace = hold_commands(policy, commands, steps, seed, physics=physics)
    err = tracking_errors(trace, commands, skip)
    per = {}
    for i, name in enumerate(NAVILA_NAMES):
        rows = slice(i * batch, (i + 1) * batch)
        travelled = trace["xy"][-1, rows] - trace["xy"][0, rows]
        turned = np.unwrap(trace["yaw"][:, rows], axis=0)
        per[name] = {
            "command": table[i].tolist(),
            "lin_error_mps": float(err["lin_error"][rows].mean()),
            "ang_error_radps": float(err["ang_error"][rows].mean()),
            "falls": int(err["fallen"][rows].sum()),
            "distance_m": float(np.linalg.norm(travelled, axis=-1).mean()),
            "yaw_change_rad": float((turned[-1] - turned[0]).mean()),
        }
    every = [per[n] for n in NAVILA_NAMES]
    return {
        "physics": physics,
        "batch": batch,
        "seconds": seconds,
        "settle_s": settle,
        "policy_step": None if isinstance(policy, gait.GaitConfig) else policy.meta.step,
        "controller": "gait" if isinstance(policy, gait.GaitConfig) else "policy",
        "commands": per,
        "mean_lin_error_mps": float(np.mean([p["lin_error_mps"] for p in every])),
        "mean_ang_error_radps": float(np.mean([p["ang_error_radps"] for p in every])),
        "falls": int(sum(p["falls"] for p in every)),
        "navila_targets": {"lin_error_mps": 0.066, "ang_error_radps": 0.113},
        "turn_rate_radps": math.pi / 6,
    }


def chunk_motion(
    poses: np.ndarray, schedule: np.ndarray, fall_chunk: np.ndarray, chunk: float = 0.5
) -> dict:
    """Mean motion per commanded chunk, by command: poses [T + 1, B, 3] (x, y, yaw at the
    start and after each chunk), schedule [T, B, 3], fall_chunk [B] (-1: never fell; chunks
    from the fall on are left out). Forward / lateral metres in the chunk's starting frame,
    yaw change in radians, beside the command times the chunk; chunks whose command is not
    one of NaVILA's four are not counted."""
    table = np.asarray(NAVILA_COMMANDS, np.float32)
    t = schedule.shape[0]
    begin, end = poses[:-1], poses[1:]
    d = end[..., :2] - begin[..., :2]
    cy, sy = np.cos(begin[..., 2]), np.sin(begin[..., 2])
    fwd = cy * d[..., 0] + sy * d[..., 1]
    lat = -sy * d[..., 0] + cy * d[..., 1]
    dyaw = np.angle(np.exp(1j * (end[..., 2] - begin[..., 2])))
    index = np.arange(t)[:, None]
    alive = (fall_chunk[None, :] < 0) | (index < fall_chunk[None, :])
    out = {}
    for i, name in enumerate(NAVILA_NAMES):
        sel = np.all(schedule == table[i], axis=-1) & alive
        n = int(sel.sum())
        out[name] = {
            "chunks": n,
            "commanded_forward_m": float(table[i, 0] * chunk),
            "commanded_yaw_rad": float(table[i, 2] * chunk),
            "forward_m": float(fwd[sel].mean()) if n else None,
            "lateral_m": float(lat[sel].mean()) if n else None,
            "yaw_rad": float(dyaw[sel].mean()) if n else None,
            "yaw_std_rad": float(dyaw[sel].std()) if n else None,
        }
    return out
