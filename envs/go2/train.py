"""Train the Go2 velocity policy with brax PPO on the joystick task, on MJX or MuJoCo C.

`TrainSettings.physics` picks the physics of the same task: "mjx" (joystick.Go2Joystick, for
accelerators) or "mujoco" (mujoco_task.Go2JoystickMuJoCo: MuJoCo C on host threads, for CPUs).
Both give the same observation, action scale and control period, so a policy trained on
either loads through policy_io and runs in the MJX body.

Outputs under `out`:
  policy/              the latest policy (policy_io format), replaced at every evaluation, so
                       a run stopped at any point leaves a loadable policy
  checkpoints/<step>/  full PPO parameters (normaliser, policy, value) of the last few evals
  training_curve.json  one point per evaluation (steps, reward, wall seconds, ...), device,
                       versions, the command and the resolved configuration, one `segments`
                       entry per start or resume; rewritten at every evaluation (also
                       written to `curve_path` when given)

`resume=True` continues the run in `out` from its newest checkpoint, on any device: CPU time
in several sessions and a short GPU lease add up to one run. The physics route is one of the
run's settings: a resumed run keeps it (a run saved before the setting existed was "mjx").

`max_minutes` bounds the wall time including compilation: after each evaluation the run
stops when one more training epoch would cross it, keeping the policy just saved.
Hyperparameters follow MuJoCo Playground's Go1 joystick PPO settings, sized for one H100
(preset "h100"); preset "cpu" sizes the run for two CPU cores on MuJoCo C.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import platform
import shutil
import sys
import time
import types
import typing
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import jax
import numpy as np

from rtnav.envs.go2 import brax_compat, policy_io
from rtnav.envs.go2.commands import CommandConfig
from rtnav.envs.go2.joystick import Go2Joystick, JoystickConfig
from rtnav.envs.go2.randomize import RandomizationConfig, domain_randomizer

PHYSICS = ("mjx", "mujoco")
PACKAGES = (
    "jax", "jaxlib", "mujoco", "mujoco-mjx", "brax", "flax", "optax", "orbax-checkpoint", "numpy",
)  # fmt: skip


@dataclass(frozen=True)
class PPOConfig:
    """brax.training.agents.ppo.train arguments (defaults: one H100). num_timesteps is an
    upper bound: TrainSettings.max_minutes usually ends the run first, at an evaluation."""

    num_timesteps: int = 100_000_000
    num_envs: int = 8192
    num_evals: int = 16
    num_eval_envs: int = 128
    episode_length: int = 1000
    unroll_length: int = 20
    batch_size: int = 256
    num_minibatches: int = 32
    num_updates_per_batch: int = 4
    discounting: float = 0.97
    learning_rate: float = 3e-4
    entropy_cost: float = 1e-2
    max_grad_norm: float = 1.0
    clipping_epsilon: float = 0.3
    reward_scaling: float = 1.0
    normalize_observations: bool = True
    action_repeat: int = 1
    policy_hidden: tuple[int, ...] = (128, 128, 128, 128)
    value_hidden: tuple[int, ...] = (256, 256, 256, 256, 256)
    seed: int = 0

    def validate(self) -> None:
        if min(self.num_envs, self.batch_size, self.num_minibatches, self.unroll_length) < 1:
            raise ValueError("num_envs, batch_size, num_minibatches, unroll_length must be >= 1")
        if (self.batch_size * self.num_minibatches) % self.num_envs:
            raise ValueError(
                f"batch_size * num_minibatches ({self.batch_size * self.num_minibatches}) must be "
                f"a multiple of num_envs ({self.num_envs})"
            )
        per_step = self.batch_size * self.num_minibatches * self.unroll_length
        if per_step > self.num_timesteps:
            raise ValueError(
                f"one PPO step uses batch_size * num_minibatches * unroll_length = {per_step} env "
                f"steps, more than num_timesteps = {self.num_timesteps}; lower them (e.g. "
                "--preset toy) or raise --num-timesteps"
            )
        if self.num_evals < 2:
            raise ValueError("num_evals must be >= 2 (checkpoints are written at evaluations)")


# NaVILA's commands most of the time (forward 0.5 m/s, turns +-pi/6 rad/s, stop, switching
# every 0.5-4 s) and narrower ranges around them otherwise: fewer behaviours to learn in the
# few environment steps two CPU cores give. The MJX default task keeps CommandConfig().
CPU_COMMANDS = CommandConfig(
    vx_range=(-0.2, 0.8),
    vy_range=(-0.2, 0.2),
    wz_range=(-0.8, 0.8),
    keep_prob=(0.9, 0.2, 0.5),
    navila_prob=0.7,
)

PRESETS: dict[str, dict[str, Any]] = {
    "h100": {},
    # A CPU smoke run: every stage of the pipeline, in about a minute on two cores.
    "toy": dict(
        num_timesteps=2_000,
        num_envs=8,
        num_evals=2,
        num_eval_envs=4,
        episode_length=50,
        unroll_length=10,
        batch_size=8,
        num_minibatches=4,
        num_updates_per_batch=1,
        policy_hidden=(32, 32),
        value_hidden=(32, 32),
    ),
    # Two CPU cores on MuJoCo C (physics "mujoco"), about two hours: 256 environments, the
    # h100 minibatch shape (256 unrolls of 20 steps) and policy network, a smaller critic.
    # num_timesteps is sized from the measured training speed (envs/go2/README.md) so the
    # run ends near --max-minutes 110; one evaluation (and checkpoint) per 1M steps.
    "cpu": dict(
        num_timesteps=25_000_000,
        num_envs=256,
        num_evals=26,
        num_eval_envs=32,
        num_minibatches=8,
        value_hidden=(256, 256, 256),
    ),
}


# Task-side settings of a preset (TrainSettings fields other than ppo; `commands` replaces
# JoystickConfig.commands); a preset missing here keeps TrainSettings' defaults.
PRESET_TASK: dict[str, dict[str, Any]] = {
    "cpu": {"physics": "mujoco", "commands": CPU_COMMANDS},
}


@dataclass(frozen=True)
class TrainSettings:
    ppo: PPOConfig = field(default_factory=PPOConfig)
    env: JoystickConfig = field(default_factory=JoystickConfig)
    randomization: RandomizationConfig | None = field(default_factory=RandomizationConfig)
    max_minutes: float = 8.0  # wall-clock limit including compilation
    keep_checkpoints: int = 3
    physics: str = "mjx"  # one of PHYSICS
    physics_threads: int = 0  # MuJoCo C threads, 0: all cores (machine-side, may change)

    def validate(self) -> None:
        if self.physics not in PHYSICS:
            raise ValueError(f"unknown physics {self.physics!r}; choose from {list(PHYSICS)}")
        if self.physics_threads < 0:
            raise ValueError("physics_threads must be >= 0 (0: all cores)")
        self.ppo.validate()


def make_env(settings: TrainSettings) -> Go2Joystick:
    """The task on the settings' physics: Go2Joystick (MJX) or Go2JoystickMuJoCo."""
    if settings.physics == "mujoco":
        from rtnav.envs.go2.mujoco_task import Go2JoystickMuJoCo

        return Go2JoystickMuJoCo(settings.env, threads=settings.physics_threads or None)
    return Go2Joystick(settings.env)


class _TimeUp(Exception):
    """Raised from the progress callback to end training early (the policy is saved)."""


def environment_record() -> dict:
    devices = jax.devices()
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {
        "backend": jax.default_backend(),
        "device_kind": devices[0].device_kind,
        "device_count": len(devices),
        "host_cpus": os.cpu_count(),
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "versions": versions,
        "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
        "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def _write_json(path: Path, obj: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, default=_json_default) + "\n")
    os.replace(tmp, path)


def _json_default(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if hasattr(x, "item"):
        return x.item()
    raise TypeError(f"not JSON serialisable: {type(x)}")


def _scalar_metrics(metrics: dict) -> dict[str, float]:
    out = {}
    for k, v in metrics.items():
        a = np.asarray(v)
        if a.size == 1 and np.issubdtype(a.dtype, np.number):
            out[k] = float(a)
    return out


def policy_meta(settings: TrainSettings, step: int) -> policy_io.PolicyMeta:
    return policy_io.PolicyMeta(
        hidden_layer_sizes=tuple(settings.ppo.policy_hidden),
        normalize_observations=settings.ppo.normalize_observations,
        action_scale=settings.env.action_scale,
        ctrl_dt=settings.env.ctrl_dt,
        spec=dataclasses.asdict(settings.env.spec),
        step=int(step),
    )


def latest_checkpoint(out: str | Path) -> tuple[int, Path] | None:
    """(environment step, folder) of the newest complete checkpoint under out/checkpoints."""
    folder = Path(out) / "checkpoints"
    if not folder.is_dir():
        return None
    steps = sorted(
        d for d in folder.iterdir() if d.is_dir() and d.name.isdigit() and any(d.iterdir())
    )
    return (int(steps[-1].name), steps[-1]) if steps else None


def load_checkpoint(path: str | Path):
    """(normaliser state, policy params, value params) of a checkpoint written by _save_full,
    in the form brax's ppo.train takes as restore_params."""
    raw = policy_io.restore_numpy(path)
    as_jnp = functools.partial(jax.tree_util.tree_map, jax.numpy.asarray)
    return (policy_io.normalizer_from_tree(raw["normalizer"]), as_jnp(raw["policy"]),
            as_jnp(raw["value"]))  # fmt: skip


_MAY_CHANGE = ("max_minutes", "keep_checkpoints", "physics_threads")


def _comparable(settings_dict: dict) -> dict:
    """Settings that must agree for a resumed run to be the same run (the wall-clock limit,
    the number of checkpoints kept and the physics threads may change between segments).
    A run saved before `physics` was a setting ran on MJX."""
    out = {"physics": "mjx", **settings_dict}
    return {k: v for k, v in out.items() if k not in _MAY_CHANGE}


def settings_differences(saved: dict, settings: TrainSettings) -> list[str]:
    """Dotted names of the settings that differ between a saved run and `settings`."""
    now = json.loads(json.dumps(_comparable(dataclasses.asdict(settings)), default=_json_default))
    return _diff(_comparable(saved), now, "")


def _diff(a, b, prefix: str) -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            out += _diff(a.get(k), b.get(k), f"{prefix}{k}.")
        return out
    return [] if a == b else [prefix.rstrip(".")]


def _resume_state(settings: TrainSettings, out: Path):
    """(record, done steps, restore params) of the run in `out`; ValueError when there is
    nothing to resume or the settings differ from the run's."""
    curve = out / "training_curve.json"
    found = latest_checkpoint(out)
    if not curve.is_file() or found is None:
        raise ValueError(f"{out} has no training_curve.json and checkpoint to resume from")
    record = json.loads(curve.read_text())
    differ = settings_differences(record.get("settings", {}), settings)
    if differ:
        raise ValueError(
            f"--resume with settings that differ from the run in {out}: {', '.join(differ)}"
        )
    step, path = found
    record["points"] = [q for q in record["points"] if q["step"] <= step]
    return record, step, load_checkpoint(path)


def segment_ppo_kwargs(p: PPOConfig, done: int, segment: int) -> dict:
    """brax ppo.train arguments for a segment that starts at `done` environment steps:
    the remaining steps, as many evaluations as keep the run's evaluation spacing, and a
    seed of its own (seed, segment) so a resumed segment does not replay the first's draws."""
    kwargs = dataclasses.asdict(p)
    for k in ("policy_hidden", "value_hidden"):
        kwargs.pop(k)
    if segment == 0:
        return kwargs
    remaining = p.num_timesteps - done
    spacing = p.num_timesteps / (p.num_evals - 1)
    kwargs["num_timesteps"] = remaining
    kwargs["num_evals"] = max(2, int(np.ceil(remaining / spacing)) + 1)
    kwargs["seed"] = int(jax.random.randint(
        jax.random.fold_in(jax.random.PRNGKey(p.seed), segment), (), 0, 2**31 - 1
    ))  # fmt: skip
    return kwargs


def train(
    settings: TrainSettings,
    out: str | Path,
    curve_path: str | Path | None = None,
    log=print,
    resume: bool = False,
) -> dict:
    """Run PPO; returns the final curve record (also on disk). See the module docstring.

    resume: continue the run in `out` from its newest checkpoint (normaliser, policy and
    value parameters; the optimiser's moments start afresh, as brax's restore does), with the
    same settings except max_minutes; the curve goes on from the checkpoint's step."""
    from brax.training.agents.ppo import networks as ppo_networks
    from brax.training.agents.ppo import train as ppo

    brax_compat.install()
    settings.validate()
    t0 = time.time()
    out = Path(out)
    p = settings.ppo
    done, restore, previous = 0, None, None
    if resume:
        previous, done, restore = _resume_state(settings, out)
        if done >= p.num_timesteps:
            log(f"{out} already trained {done:,d} of {p.num_timesteps:,d} steps; nothing to do")
            return previous
    (out / "checkpoints").mkdir(parents=True, exist_ok=True)
    env = make_env(settings)
    eval_env = make_env(settings)
    randomization_fn = (
        domain_randomizer(env.mj_model, settings.randomization)
        if settings.randomization is not None
        else None
    )
    network_factory = functools.partial(
        ppo_networks.make_ppo_networks,
        policy_hidden_layer_sizes=p.policy_hidden,
        value_hidden_layer_sizes=p.value_hidden,
        policy_obs_key="state",
        value_obs_key="privileged_state",
    )
    environment = environment_record()
    segment = {
        "start_step": done,
        **{k: environment[k] for k in ("backend", "device_kind", "device_count", "command")},
        "physics": settings.physics,
        **_physics_record(env),
        "utc": environment["utc"],
    }
    if previous is None:
        record = {
            "what": "Go2 joystick PPO training curve (rtnav.envs.go2.train)",
            **environment,
            "settings": dataclasses.asdict(settings),
            "points": [],
            "segments": [segment],
        }
    else:
        record = {**previous, "segments": [*previous.get("segments", []), segment]}
        record["settings"] = dataclasses.asdict(settings)
    record.update(finished=False, stopped_early=False)
    wall_before = record["points"][-1]["wall_s"] if record["points"] else 0.0
    curve_files = [out / "training_curve.json"] + ([Path(curve_path)] if curve_path else [])

    def flush():
        for f in curve_files:
            _write_json(f, record)

    flush()
    last = {"t": t0, "epoch_s": 0.0, "step": 0}

    def policy_params_fn(step, make_policy, params):
        del make_policy
        step = step + done
        normalizer, policy_params, value_params = params
        exported = policy_io.Go2Policy(
            policy_meta(settings, step), (policy_io.select_normalizer(normalizer), policy_params)
        )
        policy_io.save_policy(out / "policy", exported)
        _save_full(out / "checkpoints", step, params, settings.keep_checkpoints)
        record["latest_policy_step"] = int(step)

    def progress_fn(step, metrics):
        step = step + done
        now = time.time()
        if step > last["step"]:
            last["epoch_s"] = now - last["t"]
        last["t"], last["step"] = now, step
        m = _scalar_metrics(metrics)
        point = {
            "step": int(step),
            "wall_s": round(wall_before + now - t0, 2),  # summed over the run's segments
            "reward": m.get("eval/episode_reward"),
            "reward_std": m.get("eval/episode_reward_std"),
            "episode_length": m.get("eval/avg_episode_length"),
            "train_sps": m.get("training/sps"),
            "metrics": m,
        }
        if not (record["points"] and record["points"][-1]["step"] == point["step"]):
            record["points"].append(point)  # a resumed segment re-evaluates its start: once
        flush()
        reward = point["reward"] if point["reward"] is not None else float("nan")
        log(
            f"step {step:>12,d}  reward {reward:8.3f}"
            f"  ep_len {point['episode_length'] or 0:7.1f}  wall {now - t0:7.1f} s"
            + (f"  sps {point['train_sps']:,.0f}" if point["train_sps"] else "")
        )
        budget = settings.max_minutes * 60.0
        if step > done and (now - t0) + last["epoch_s"] > budget and step < p.num_timesteps:
            raise _TimeUp

    kwargs = segment_ppo_kwargs(p, done, len(record["segments"]) - 1)
    if restore is not None:
        kwargs.update(restore_params=restore, restore_value_fn=True)
        log(f"resuming {out} at step {done:,d} (segment {len(record['segments'])})")
    try:
        ppo.train(
            environment=env,
            eval_env=eval_env,
            wrap_env=True,
            randomization_fn=randomization_fn,
            network_factory=network_factory,
            deterministic_eval=True,
            progress_fn=progress_fn,
            policy_params_fn=policy_params_fn,
            **kwargs,
        )
    except _TimeUp:
        record["stopped_early"] = True
        log(f"time limit {settings.max_minutes} min: stopped, latest policy kept")
    record["finished"] = True
    record["total_wall_s"] = round(wall_before + time.time() - t0, 2)
    flush()
    return record


def _physics_record(env: Go2Joystick) -> dict:
    """For the MuJoCo C route: its threads and its host physics speed on this machine now
    (a few seconds of random actions, before training starts)."""
    if not hasattr(env, "host"):
        return {}
    from rtnav.envs.go2.mujoco_task import physics_speed

    return {"physics_threads": env.host.threads, "physics_speed": physics_speed(env)}


def _save_full(folder: Path, step: int, params, keep: int) -> None:
    """Full (normaliser, policy, value) parameters as NumPy in an orbax folder per step."""
    import orbax.checkpoint as ocp

    normalizer, policy_params, value_params = params
    tree = {
        "normalizer": policy_io.numpy_tree((normalizer, policy_params))["normalizer"],
        "policy": jax.tree_util.tree_map(np.asarray, policy_io.plain_tree(policy_params)),
        "value": jax.tree_util.tree_map(np.asarray, policy_io.plain_tree(value_params)),
    }
    target = folder / f"{int(step):012d}"
    if target.exists():
        shutil.rmtree(target)
    ocp.PyTreeCheckpointer().save(target.absolute(), tree)
    steps = sorted(d for d in folder.iterdir() if d.is_dir() and d.name.isdigit())
    for old in steps[:-keep]:
        shutil.rmtree(old)


def settings_from_dict(raw: dict) -> TrainSettings:
    """TrainSettings from its dataclasses.asdict form (a run's training_curve.json)."""
    return _build(TrainSettings, raw)


def _build(cls, raw):
    hints = typing.get_type_hints(cls)
    values = {}
    for f in dataclasses.fields(cls):
        if f.name in raw:
            values[f.name] = _value(hints[f.name], raw[f.name])
    return cls(**values)


def _value(hint, raw):
    if raw is None:
        return None
    union = typing.get_origin(hint) in (typing.Union, types.UnionType)
    options = typing.get_args(hint) if union else (hint,)
    for option in options:
        if dataclasses.is_dataclass(option):
            return _build(option, raw)
    if any(typing.get_origin(o) is tuple for o in options):
        return _tuples(raw)
    return raw


def _tuples(raw):
    return tuple(_tuples(x) for x in raw) if isinstance(raw, list) else raw


def settings_from(
    preset: str = "h100",
    max_minutes: float | None = None,
    randomize: bool = True,
    physics: str | None = None,
    physics_threads: int | None = None,
    **ppo_overrides,
) -> TrainSettings:
    """Settings of a preset with explicit overrides (None values are ignored; physics None
    is the preset's: "mujoco" for "cpu", else "mjx")."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose from {sorted(PRESETS)}")
    values = {**PRESETS[preset], **{k: v for k, v in ppo_overrides.items() if v is not None}}
    ppo_cfg = PPOConfig(**values)
    base = TrainSettings()
    task = PRESET_TASK.get(preset, {})
    env = base.env
    if "commands" in task:
        env = dataclasses.replace(env, commands=task["commands"])
    return TrainSettings(
        ppo=ppo_cfg,
        env=env,
        randomization=base.randomization if randomize else None,
        max_minutes=base.max_minutes if max_minutes is None else max_minutes,
        physics=physics or task.get("physics", base.physics),
        physics_threads=base.physics_threads if physics_threads is None else physics_threads,
    )
