"""Go2 joystick task on MJX: track body-frame velocity commands (vx, vy, wz) at 50 Hz.

A brax `Env` (reset/step on one row; brax's wrappers vmap it and handle episodes), trainable
with brax.training.agents.ppo.train. Actions are 12 joint-target offsets from the home pose
in units of `action_scale` radians; the servos run at the physics step (0.005 s, 4 per
control step). Observations: `state` [45] (policy: gyro, gravity in the trunk frame, joint
offsets and rates, last action, command; with uniform sensor noise) and `privileged_state`
[98] (critic only: `state` plus the clean signals, trunk velocity, joint torques and foot
contacts). An episode ends when the trunk falls (base_state.fall_reason).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import Env, State
from mujoco import mjx

from rtnav.envs.go2 import base_state as bs
from rtnav.envs.go2 import rewards as rw
from rtnav.envs.go2.commands import CommandConfig, sample_command, sample_hold_steps
from rtnav.envs.go2.mjcf import (
    FOOT_GEOMS,
    NUM_JOINTS,
    TRUNK,
    Go2Spec,
    home_joints,
    home_qpos,
    joint_ranges,
    training_mjcf,
)

PRIVILEGED_SIZE = bs.OBS_SIZE + 3 + 3 + 3 + NUM_JOINTS * 3 + 4 + 4
CONTACT_MARGIN = 0.01  # m above the foot radius that still counts as touching the floor


@dataclass(frozen=True)
class NoiseConfig:
    """Uniform observation noise: U(-1, 1) * level * scale (rad/s, unit vector, rad, rad/s)."""

    level: float = 1.0
    gyro: float = 0.2
    gravity: float = 0.05
    joint_pos: float = 0.03
    joint_vel: float = 1.5


@dataclass(frozen=True)
class JoystickConfig:
    spec: Go2Spec = field(default_factory=Go2Spec)
    ctrl_dt: float = 0.02  # s, policy period (50 Hz)
    action_scale: float = 0.5  # rad per unit action
    rewards: rw.RewardConfig = field(default_factory=rw.RewardConfig)
    commands: CommandConfig = field(default_factory=CommandConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    fall: bs.FallLimits = field(default_factory=bs.FallLimits)
    init_xy: float = 0.5  # m, start offset U(-s, s)
    init_vel: float = 0.5  # m/s and rad/s, initial trunk velocity U(-s, s)
    impl: str = "jax"  # mjx.put_model implementation

    @property
    def n_substeps(self) -> int:
        n = int(round(self.ctrl_dt / self.spec.timestep))
        if n < 1 or abs(n * self.spec.timestep - self.ctrl_dt) > 1e-9:
            raise ValueError("ctrl_dt must be a whole number of physics steps")
        return n


def foot_velocity(data: mjx.Data, calf_bodies: np.ndarray, foot_geoms: np.ndarray) -> jax.Array:
    """[4, 3] world velocity of each foot centre, m/s.

    cvel holds each body's (angular, linear) velocity about the subtree CoM of the kinematic
    tree's root (the trunk, body 1), so a point p moves at lin + ang x (p - subtree_com[1]).
    """
    cvel = data.cvel[calf_bodies]
    p = data.geom_xpos[foot_geoms] - data.subtree_com[1]
    return cvel[:, 3:] + jnp.cross(cvel[:, :3], p)


class Go2Joystick(Env):
    """See the module docstring. `sys` is the mjx.Model (brax's randomisation wrapper swaps it)."""

    def __init__(self, config: JoystickConfig | None = None):
        self.config = config or JoystickConfig()
        c = self.config
        self.mj_model = mujoco.MjModel.from_xml_string(training_mjcf(c.spec))
        self.sys = mjx.put_model(self.mj_model, impl=c.impl)
        self.n_substeps = c.n_substeps
        self.home = jnp.asarray(home_joints(c.spec), jnp.float32)
        self._init_q = jnp.asarray(home_qpos(c.spec), jnp.float32)
        ranges = jnp.asarray(joint_ranges(c.spec), jnp.float32)
        self._soft_lo, self._soft_hi = rw.soft_limits(ranges, c.rewards.soft_limit_factor)
        self._pose_w = jnp.tile(jnp.asarray(c.rewards.pose_weights, jnp.float32), 4)
        gid = [mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in FOOT_GEOMS]
        self.foot_geoms = np.asarray(gid)
        self.calf_bodies = np.asarray(self.mj_model.geom_bodyid[self.foot_geoms])
        self.trunk_id = mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_BODY, TRUNK)

    @property
    def observation_size(self) -> dict[str, tuple[int, ...]]:
        return {"state": (bs.OBS_SIZE,), "privileged_state": (PRIVILEGED_SIZE,)}

    @property
    def action_size(self) -> int:
        return NUM_JOINTS

    @property
    def backend(self) -> str:
        return "mjx"

    @property
    def dt(self) -> float:
        return self.config.ctrl_dt

    def reset(self, rng: jax.Array) -> State:
        c = self.config
        rng, k_xy, k_yaw, k_vel, k_cmd, k_hold, k_obs = jax.random.split(rng, 7)
        qpos = self._init_q
        qpos = qpos.at[0:2].add(jax.random.uniform(k_xy, (2,), minval=-c.init_xy, maxval=c.init_xy))
        heading = jax.random.uniform(k_yaw, (), minval=-math.pi, maxval=math.pi)
        qpos = qpos.at[3:7].set(jnp.array([jnp.cos(heading / 2), 0.0, 0.0, jnp.sin(heading / 2)]))
        qvel = jnp.zeros(self.mj_model.nv, jnp.float32)
        qvel = qvel.at[0:6].set(
            jax.random.uniform(k_vel, (6,), minval=-c.init_vel, maxval=c.init_vel)
        )
        data = self._initial_data(qpos, qvel)
        info = {
            "rng": rng,
            "command": sample_command(k_cmd, c.commands),
            "steps_until_next_cmd": sample_hold_steps(k_hold, c.commands, c.ctrl_dt),
            "last_act": jnp.zeros(NUM_JOINTS, jnp.float32),
            "feet_air_time": jnp.zeros(4, jnp.float32),
            "last_contact": jnp.zeros(4, bool),
        }
        metrics = {f"reward/{k}": jnp.zeros(()) for k in c.rewards.scales.as_dict()}
        contact = self._contact(data)
        obs = self._observation(data, info, contact, k_obs)
        return State(data, obs, jnp.zeros(()), jnp.zeros(()), metrics, info)

    def step(self, state: State, action: jax.Array) -> State:
        c = self.config
        info = state.info
        targets = self.home + c.action_scale * action
        data = self._physics(state.pipeline_state, targets)

        contact = self._contact(data)
        contact_filt = contact | info["last_contact"]
        first_contact = (info["feet_air_time"] > 0.0) & contact_filt
        air_time = info["feet_air_time"] + c.ctrl_dt
        done = bs.fall_reason(data.qpos, data.qvel, c.fall) != bs.FALL_NONE

        terms = self._terms(data, action, info, contact, first_contact, air_time, done)
        reward = rw.total(terms, c.rewards.scales, c.ctrl_dt)

        rng, k_cmd, k_hold, k_obs = jax.random.split(info["rng"], 4)
        due = info["steps_until_next_cmd"] <= 1
        new_info = {
            **info,
            "rng": rng,
            "command": jnp.where(due, sample_command(k_cmd, c.commands), info["command"]),
            "steps_until_next_cmd": jnp.where(
                due,
                sample_hold_steps(k_hold, c.commands, c.ctrl_dt),
                info["steps_until_next_cmd"] - 1,
            ),
            "last_act": action,
            "feet_air_time": air_time * ~contact,
            "last_contact": contact,
        }
        obs = self._observation(data, new_info, contact, k_obs)
        # A non-finite row ends now; keep NaNs out of the observation normaliser and the loss.
        obs = jax.tree_util.tree_map(lambda x: jnp.nan_to_num(x, posinf=0.0, neginf=0.0), obs)
        reward = jnp.nan_to_num(reward)
        # Keep keys wrappers added (brax's eval wrapper stores "reward" here).
        metrics = {
            **state.metrics,
            **{f"reward/{k}": jnp.nan_to_num(v) for k, v in terms.items()},
        }
        return state.replace(
            pipeline_state=data,
            obs=obs,
            reward=reward,
            done=done.astype(jnp.float32),
            metrics=metrics,
            info=new_info,
        )

    # The two physics hooks; a subclass swaps the backend (mujoco_task.Go2JoystickMuJoCo) and
    # keeps everything else: commands, observation, rewards, termination.

    def _initial_data(self, qpos: jax.Array, qvel: jax.Array) -> mjx.Data:
        """The state an episode starts from: qpos [19], qvel [18], home targets; kinematics
        only (the first observation needs the feet, not forces)."""
        data = mjx.make_data(self.sys)
        data = data.replace(qpos=qpos, qvel=qvel, ctrl=self.home)
        return mjx.kinematics(self.sys, data)

    def _physics(self, data: mjx.Data, targets: jax.Array) -> mjx.Data:
        """n_substeps physics steps holding the joint targets [12] (rad)."""

        def substep(d, _):
            return mjx.step(self.sys, d.replace(ctrl=targets)), None

        data, _ = jax.lax.scan(substep, data, None, length=self.n_substeps)
        return data

    def _contact(self, data: mjx.Data) -> jax.Array:
        """[4] bool: foot centre within the foot radius + CONTACT_MARGIN of the floor."""
        z = data.geom_xpos[self.foot_geoms, 2]
        return z < self.config.spec.foot_radius + CONTACT_MARGIN

    def _terms(self, data, action, info, contact, first_contact, air_time, done):
        c = self.config.rewards
        cmd = info["command"]
        q = bs.joint_pos(data.qpos)
        vel = bs.local_linvel(data.qpos, data.qvel)
        w = bs.gyro(data.qvel)
        force = data.actuator_force
        return {
            "tracking_lin_vel": rw.tracking_lin_vel(cmd, vel, c.tracking_sigma),
            "tracking_ang_vel": rw.tracking_ang_vel(cmd, w, c.tracking_sigma),
            "lin_vel_z": rw.lin_vel_z(data.qvel[0:3]),
            "ang_vel_xy": rw.ang_vel_xy(w),
            "orientation": rw.orientation(bs.gravity_in_body(data.qpos)),
            "pose": rw.pose(q, self.home, self._pose_w),
            "stand_still": rw.stand_still(cmd, q, self.home, c.still_command),
            "termination": rw.termination(done),
            "torques": rw.torques(force),
            "action_rate": rw.action_rate(action, info["last_act"]),
            "energy": rw.energy(bs.joint_vel(data.qvel), force),
            "feet_slip": rw.feet_slip(
                contact, foot_velocity(data, self.calf_bodies, self.foot_geoms)
            ),
            "feet_air_time": rw.feet_air_time(
                air_time, first_contact, cmd, c.air_time_target, c.still_command
            ),
            "dof_pos_limits": rw.dof_pos_limits(q, self._soft_lo, self._soft_hi),
        }

    def _observation(self, data, info, contact, key) -> dict[str, jax.Array]:
        n = self.config.noise
        k = jax.random.split(key, 4)

        def noisy(x, kk, scale):
            return x + (2 * jax.random.uniform(kk, x.shape) - 1) * n.level * scale

        gyro = bs.gyro(data.qvel)
        grav = bs.gravity_in_body(data.qpos)
        dq = bs.joint_pos(data.qpos) - self.home
        qd = bs.joint_vel(data.qvel)
        state = jnp.concatenate(
            [
                noisy(gyro, k[0], n.gyro),
                noisy(grav, k[1], n.gravity),
                noisy(dq, k[2], n.joint_pos),
                noisy(qd, k[3], n.joint_vel),
                info["last_act"],
                info["command"],
            ]
        )
        privileged = jnp.concatenate(
            [
                state,
                gyro,
                grav,
                bs.local_linvel(data.qpos, data.qvel),
                dq,
                qd,
                data.actuator_force,
                contact.astype(jnp.float32),
                info["feet_air_time"],
            ]
        )
        return {"state": state, "privileged_state": privileged}
