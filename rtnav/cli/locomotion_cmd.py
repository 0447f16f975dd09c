"""`rtnav locomotion ...`: train the Go2 velocity policy (brax PPO on MJX or MuJoCo C) and
evaluate it.

Training on one H100 (about 8 minutes including compilation; see envs/go2/README.md):

    rtnav locomotion train --out runs/go2 --curve benchmarks/results/go2_training.json \\
        --export envs/go2/policy

On two CPU cores (MuJoCo C physics, about two hours):

    rtnav locomotion train --preset cpu --out runs/go2_cpu --max-minutes 110 \\
        --curve benchmarks/results/go2_training_cpu.json

CPU smoke run of the whole pipeline: `rtnav locomotion train --out /tmp/go2 --preset toy`.
`--resume` continues a run from its newest checkpoint, on whichever device is at hand, with
the run's physics.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import typer

from rtnav.cli.errors import fail

app = typer.Typer(
    help="Go2 locomotion: train the velocity-tracking policy (brax PPO on MJX or MuJoCo C), "
    "evaluate it.",
    no_args_is_help=True,
)

TRAIN_HELP = """Train with brax PPO; --out gets policy/ (latest policy, replaced at every
evaluation), checkpoints/ and training_curve.json (also copied to --curve). Stops by itself
before --max-minutes of wall time. --export copies the final policy folder (e.g. to
envs/go2/policy, the bundled location). --physics picks the simulator of the same task: mjx
(accelerators; default) or mujoco (MuJoCo C on CPU threads; the default of --preset cpu, sized
for two cores and about two hours). Either route's policy runs in the MJX body."""

CALIBRATE_HELP = """Fit the kinematic body's lag, gain and offset noise to the Go2's velocity
response under random NaVILA command sequences (flat floor, the trained policy); writes the
fit, the measurement summary and the KinematicConfig line as JSON. --write-defaults also
rewrites envs/bodies/kinematic_calibration.json, the file KinematicConfig's lag and noise
defaults come from (the learned policy only; a fit with warnings is refused)."""

EVAL_HELP = """Velocity tracking of a policy on flat ground at NaVILA's commands (forward
0.5 m/s, turns +-pi/6 rad/s, stop): mean linear / angular error and falls, as JSON. --physics
mujoco runs the same task on MuJoCo C (the sim-to-sim check)."""


def _one_line(text: str) -> str:
    return " ".join(text.split())


def _say(msg: str) -> None:
    typer.echo(msg, err=True)


@app.command("train", help=_one_line(TRAIN_HELP))
def train_command(
    out: Path = typer.Option(..., help="run directory"),
    preset: str = typer.Option(
        "h100",
        help="h100 (defaults for one H100), cpu (two CPU cores, MuJoCo C, NaVILA-weighted "
        "commands, about two hours) or toy (CPU smoke)",
    ),
    physics: str = typer.Option(
        None,
        help="mjx or mujoco (MuJoCo C on CPU threads); default: mujoco for --preset cpu, "
        "else mjx. With --resume: the run's own (a different one is refused)",
    ),
    physics_threads: int = typer.Option(
        None, help="MuJoCo C threads (default 0: all cores); may change on --resume"
    ),
    num_timesteps: int = typer.Option(
        None, help="environment steps at most (h100: 100M, cpu: 25M)"
    ),
    num_envs: int = typer.Option(None, help="parallel environments (h100: 8192, cpu: 256)"),
    num_evals: int = typer.Option(None, help="evaluations = checkpoints (h100: 16, cpu: 26)"),
    num_eval_envs: int = typer.Option(
        None, help="environments per evaluation (h100: 128, cpu: 32)"
    ),
    episode_length: int = typer.Option(None, help="control steps per episode (h100: 1000)"),
    unroll_length: int = typer.Option(None, help="PPO unroll length (h100: 20)"),
    batch_size: int = typer.Option(None, help="PPO minibatch size in unrolls (h100: 256)"),
    num_minibatches: int = typer.Option(None, help="(h100: 32, cpu: 8)"),
    num_updates_per_batch: int = typer.Option(None, help="(h100: 4)"),
    learning_rate: float = typer.Option(None, help="(h100: 3e-4)"),
    entropy_cost: float = typer.Option(None, help="(h100: 1e-2)"),
    discounting: float = typer.Option(None, help="(h100: 0.97)"),
    seed: int = typer.Option(None, help="(default 0)"),
    max_minutes: float = typer.Option(None, help="wall-clock limit incl. compile (default 8)"),
    randomize: bool = typer.Option(True, help="domain randomisation (friction, mass, CoM)"),
    curve: Path = typer.Option(None, help="also write the training curve JSON here"),
    export: Path = typer.Option(None, help="copy the final policy folder here"),
    resume: bool = typer.Option(
        False,
        help="continue the run in --out from its newest checkpoint with its saved settings "
        "and physics (only --max-minutes and --physics-threads may change); any device",
    ),
) -> None:
    from rtnav.envs.go2 import train as go2_train

    if resume:
        settings = _resume_settings(go2_train, out, max_minutes, locals())
        _train_and_export(go2_train, settings, out, curve, export, resume=True)
        return
    try:
        settings = go2_train.settings_from(
            preset,
            max_minutes=max_minutes,
            randomize=randomize,
            physics=physics,
            physics_threads=physics_threads,
            num_timesteps=num_timesteps,
            num_envs=num_envs,
            num_evals=num_evals,
            num_eval_envs=num_eval_envs,
            episode_length=episode_length,
            unroll_length=unroll_length,
            batch_size=batch_size,
            num_minibatches=num_minibatches,
            num_updates_per_batch=num_updates_per_batch,
            learning_rate=learning_rate,
            entropy_cost=entropy_cost,
            discounting=discounting,
            seed=seed,
        )
        settings.validate()
    except (ValueError, TypeError) as err:
        fail(str(err))
    if (out / "checkpoints").is_dir() and any((out / "checkpoints").iterdir()):
        fail(f"{out} already holds a training run: pass --resume to continue it, or another --out")
    _train_and_export(go2_train, settings, out, curve, export, resume=False)


# Options that shape the run; with --resume they come from the run's saved settings.
_RUN_OPTIONS = (
    "num_timesteps", "num_envs", "num_evals", "num_eval_envs", "episode_length",
    "unroll_length", "batch_size", "num_minibatches", "num_updates_per_batch",
    "learning_rate", "entropy_cost", "discounting", "seed",
)  # fmt: skip


def _resume_settings(go2_train, out: Path, max_minutes, given: dict):
    curve = out / "training_curve.json"
    if not curve.is_file():
        fail(f"--resume: {curve} not found (start the run without --resume)")
    try:
        saved = json.loads(curve.read_text())["settings"]
        settings = go2_train.settings_from_dict(saved)
    except (ValueError, KeyError, TypeError) as err:
        fail(f"--resume: {curve} is not a readable training curve ({err})")
    changed = [
        k for k in _RUN_OPTIONS
        if given.get(k) is not None and given[k] != getattr(settings.ppo, k)
    ]  # fmt: skip
    if given.get("physics") is not None and given["physics"] != settings.physics:
        fail(
            f"--resume: the run in {out} trains on --physics {settings.physics}, not "
            f"{given['physics']}; drop --physics or start another --out"
        )
    if given.get("preset") not in (None, "h100") or changed:
        fail(
            "--resume keeps the run's settings; drop "
            + ", ".join(f"--{k.replace('_', '-')}" for k in changed or ["preset"])
        )
    if go2_train.latest_checkpoint(out) is None:
        fail(f"--resume: {out}/checkpoints holds no checkpoint yet")
    import dataclasses

    if max_minutes is not None:
        settings = dataclasses.replace(settings, max_minutes=max_minutes)
    if given.get("physics_threads") is not None:
        settings = dataclasses.replace(settings, physics_threads=given["physics_threads"])
    return settings


def _train_and_export(go2_train, settings, out: Path, curve, export, resume: bool) -> None:
    import jax

    _say(
        f"training on {jax.devices()[0].device_kind} ({jax.default_backend()}), physics "
        f"{settings.physics}: {settings.ppo.num_timesteps:,d} steps, {settings.ppo.num_envs} "
        f"envs, limit {settings.max_minutes} min -> {out}"
    )
    try:
        record = go2_train.train(settings, out, curve_path=curve, log=_say, resume=resume)
    except ValueError as err:
        fail(str(err))
    policy = out / "policy"
    if export is not None:
        if export.exists():
            shutil.rmtree(export)
        shutil.copytree(policy, export)
        _say(f"policy exported to {export}")
    last = record["points"][-1] if record["points"] else {}
    _say(
        f"done in {record['total_wall_s']:.0f} s; last eval step {last.get('step')}, "
        f"reward {last.get('reward')}; policy {policy}"
    )


@app.command("eval", help=_one_line(EVAL_HELP))
def eval_command(
    policy: Path = typer.Option(None, help="policy folder (default: the bundled policy)"),
    batch: int = typer.Option(8, help="rows per command"),
    seconds: float = typer.Option(4.0, help="seconds each command is held"),
    settle: float = typer.Option(1.0, help="seconds left out of the error at the start"),
    seed: int = typer.Option(0),
    physics: str = typer.Option("mjx", help="mjx (the MJX task) or mujoco (MuJoCo C)"),
    out: Path = typer.Option(None, help="write the JSON here (default: stdout)"),
) -> None:
    from rtnav.envs.go2 import evaluate, policy_io

    if physics not in evaluate.PHYSICS:
        fail(f"--physics must be one of {', '.join(evaluate.PHYSICS)}, not {physics!r}")

    folder = policy or policy_io.bundled_policy_dir()
    try:
        loaded = policy_io.load_policy(folder)
    except (FileNotFoundError, ValueError) as err:
        fail(f"{err} (train one with `rtnav locomotion train`)")
    if batch < 1 or seconds <= settle or settle < 0:
        fail("need batch >= 1 and seconds > settle >= 0")
    result = evaluate.navila_tracking(
        loaded, batch=batch, seconds=seconds, settle=settle, seed=seed, physics=physics
    )
    text = json.dumps(result, indent=2) + "\n"
    if out is None:
        typer.echo(text)
    else:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text)
        _say(f"wrote {out}")


@app.command("calibrate", help=_one_line(CALIBRATE_HELP))
def calibrate_command(
    policy: Path = typer.Option(None, help="policy folder (default: the bundled policy)"),
    rows: int = typer.Option(32, help="parallel rows"),
    chunks: int = typer.Option(40, help="0.5 s command chunks per row"),
    seed: int = typer.Option(0),
    out: Path = typer.Option(None, help="write the JSON here (default: stdout)"),
    controller: str = typer.Option(
        "policy",
        help="policy (the learned policy: an error without one) or gait (the hand-built trot "
        "controller, a stand-in, only when named)",
    ),
    write_defaults: bool = typer.Option(
        False,
        help="also write the fit to envs/bodies/kinematic_calibration.json, the source of the "
        "kinematic body's lag / gain_noise / lin_noise / yaw_noise defaults",
    ),
) -> None:
    from rtnav.envs.go2 import calibrate, gait, policy_io

    if controller not in ("policy", "gait"):
        fail(f"--controller must be policy or gait, not {controller!r}")
    if write_defaults and controller != "policy":
        fail("--write-defaults fits the kinematic body to the learned policy: drop --controller")
    folder = policy or policy_io.bundled_policy_dir()
    if controller == "gait":
        loaded = gait.GaitConfig()
    else:
        try:
            loaded = policy_io.load_policy(folder)
        except (FileNotFoundError, ValueError) as err:
            first = str(err).splitlines()[0] if str(err) else type(err).__name__
            fail(f"{first} (train one with `rtnav locomotion train`, or --controller gait)")
    if rows < 1 or chunks < 2:
        fail("need rows >= 1 and chunks >= 2")
    result = calibrate.calibrate(loaded, rows=rows, chunks=chunks, seed=seed)
    if write_defaults and result["warnings"]:
        fail("not writing the kinematic defaults: " + "; ".join(result["warnings"]))
    text = json.dumps(result, indent=2) + "\n"
    if out is None and not write_defaults:
        typer.echo(text)
    elif out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text)
        _say(f"wrote {out}: {result['kinematic_config_line']}")
    if write_defaults:
        from rtnav.envs.bodies import kinematic_calibration as kc

        command = f"rtnav locomotion calibrate --rows {rows} --chunks {chunks} --seed {seed}"
        command += (f" --policy {policy}" if policy else "") + " --write-defaults"
        where = "the bundled policy (envs/go2/policy)" if policy is None else str(policy)
        record = kc.record_of(result, command, where, _environment())
        path = kc.write(record)
        _say(f"wrote {path}: {result['kinematic_config_line']}")


def _environment() -> dict:
    """Device and package versions of this run (recorded beside a fit)."""
    import platform
    from importlib import metadata

    import jax

    versions = {}
    for name in ("jax", "mujoco", "mujoco-mjx", "brax", "flax", "numpy"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {
        "backend": jax.default_backend(),
        "device_kind": jax.devices()[0].device_kind,
        "platform": platform.platform(),
        "versions": versions,
    }
