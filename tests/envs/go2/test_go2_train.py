"""The PPO trainer end to end at toy size on the CPU: it stops at its time limit after an
evaluation, leaving a loadable policy and the training curve; on either physics route, which
is a setting of the run that a resume keeps."""

from __future__ import annotations

import dataclasses
import json

import jax
import numpy as np
import pytest

from rtnav.envs.go2 import policy_io
from rtnav.envs.go2.commands import CommandConfig
from rtnav.envs.go2.joystick import JoystickConfig
from rtnav.envs.go2.train import settings_differences, settings_from, settings_from_dict, train


@pytest.mark.slow
def test_toy_training_stops_at_its_time_limit_with_a_policy(tmp_path):
    settings = settings_from("toy", max_minutes=1e-3, num_timesteps=4000, num_evals=3)
    record = train(
        settings, tmp_path / "run", curve_path=tmp_path / "curve.json", log=lambda m: None
    )
    assert record["stopped_early"] and record["finished"]
    steps = [p["step"] for p in record["points"]]
    assert steps[0] == 0 and 0 < steps[-1] < 4000
    on_disk = json.loads((tmp_path / "curve.json").read_text())
    assert on_disk["points"] == json.loads(json.dumps(record["points"]))
    assert on_disk["versions"]["brax"] and on_disk["command"]
    policy = policy_io.load_policy(tmp_path / "run" / "policy")
    assert policy.meta.step == steps[-1]
    assert policy.meta.hidden_layer_sizes == settings.ppo.policy_hidden
    action = jax.jit(policy.apply_fn())(policy.params, np.zeros((3, 45), np.float32))
    assert action.shape == (3, 12) and np.all(np.abs(np.asarray(action)) <= 1)
    assert len(list((tmp_path / "run" / "checkpoints").iterdir())) == 2


def test_bad_sizes_are_refused_before_training():
    with pytest.raises(ValueError, match="multiple of num_envs"):
        settings_from("toy", num_envs=5).ppo.validate()
    with pytest.raises(ValueError, match="more than num_timesteps"):
        settings_from("h100", num_timesteps=1000).ppo.validate()
    with pytest.raises(ValueError, match="unknown preset"):
        settings_from("a100")


def test_physics_is_a_run_setting_that_resume_keeps():
    mjx_run = settings_from("toy")
    c_run = settings_from("toy", physics="mujoco", physics_threads=1)
    assert mjx_run.physics == "mjx" and c_run.physics == "mujoco"
    saved = json.loads(json.dumps(dataclasses.asdict(c_run)))
    assert settings_from_dict(saved) == c_run
    assert settings_differences(saved, c_run) == []
    assert settings_differences(saved, mjx_run) == ["physics"]
    # The threads are the machine's business: a resumed run may use others.
    assert settings_differences(saved, dataclasses.replace(c_run, physics_threads=0)) == []
    # A curve written before physics was a setting is an MJX run.
    old = json.loads(json.dumps(dataclasses.asdict(mjx_run)))
    del old["physics"], old["physics_threads"]
    assert settings_differences(old, mjx_run) == []
    assert settings_differences(old, c_run) == ["physics"]
    with pytest.raises(ValueError, match="unknown physics"):
        settings_from("toy", physics="bullet").validate()


def test_cpu_preset_trains_on_mujoco_with_navila_weighted_commands():
    s = settings_from("cpu")
    s.validate()
    assert s.physics == "mujoco" and s.ppo.num_envs <= 512
    assert s.env.commands.navila_prob > CommandConfig().navila_prob
    assert settings_from("cpu", physics="mjx").physics == "mjx"
    # The MJX default task is unchanged.
    assert settings_from("h100").env == JoystickConfig() and settings_from("h100").physics == "mjx"


def test_resume_refuses_another_physics(tmp_path):
    from typer.testing import CliRunner

    from rtnav.cli.locomotion_cmd import app

    run = tmp_path / "run"
    run.mkdir()
    settings = settings_from("toy", physics="mujoco")
    record = {"settings": dataclasses.asdict(settings), "points": []}
    (run / "training_curve.json").write_text(json.dumps(record))
    result = CliRunner().invoke(app, ["train", "--out", str(run), "--resume", "--physics", "mjx"])
    assert result.exit_code == 2
    assert "--physics mujoco" in result.output


@pytest.mark.slow
def test_toy_training_on_mujoco_c_resumes_with_its_physics(tmp_path):
    """brax's PPO drives the MuJoCo C task unchanged; the curve records the route, a resume
    continues it, and the policy has the MJX task's observation and action layout."""
    run = tmp_path / "run"
    settings = settings_from(
        "toy", physics="mujoco", max_minutes=1e-3, num_timesteps=4000, num_evals=3
    )
    first = train(settings, run, log=lambda m: None)
    assert first["stopped_early"] and first["settings"]["physics"] == "mujoco"
    assert first["segments"][0]["physics"] == "mujoco"
    resumed = train(dataclasses.replace(settings, max_minutes=10.0), run, log=lambda m: None,
                    resume=True)  # fmt: skip
    steps = [p["step"] for p in resumed["points"]]
    assert steps[-1] >= 4000 and len(resumed["segments"]) == 2
    policy = policy_io.load_policy(run / "policy")
    assert policy.meta.obs_size == 45 and policy.meta.action_size == 12
    assert policy.meta.ctrl_dt == settings.env.ctrl_dt
    assert policy.meta.action_scale == settings.env.action_scale
    action = jax.jit(policy.apply_fn())(policy.params, np.zeros((2, 45), np.float32))
    assert action.shape == (2, 12)


def test_replicated_state_shares_braxs_pmap_mesh():
    """brax_compat's stand-in for jax.device_put_replicated places its copies on a mesh named
    like brax PPO's pmap axis, so one jitted program holding a host callback (the MuJoCo C
    task's physics) can take them beside brax's pmapped outputs; another name is refused."""
    from brax.training.agents.ppo import train as ppo_train

    from rtnav.envs.go2 import brax_compat

    assert brax_compat.PMAP_AXIS == ppo_train._PMAP_AXIS_NAME
    devices = jax.local_devices()[:1]
    tree = {"w": np.arange(3.0, dtype=np.float32), "n": np.int32(2)}
    copies = brax_compat._device_put_replicated(tree, devices)
    np.testing.assert_array_equal(np.asarray(copies["w"]), tree["w"][None])
    assert np.asarray(copies["n"]).tolist() == [2]
    pmapped = jax.pmap(lambda t: t + 1.0, axis_name=ppo_train._PMAP_AXIS_NAME, devices=devices)(
        copies["w"]
    )

    def with_callback(a, b):
        shape = jax.ShapeDtypeStruct(a.shape, a.dtype)
        return jax.pure_callback(lambda u: np.asarray(u) * 2, shape, a + b)

    out = jax.jit(with_callback)(copies["w"], pmapped)
    np.testing.assert_allclose(np.asarray(out), [[2.0, 6.0, 10.0]])
    other = jax.pmap(lambda t: t, axis_name="other", devices=devices)(np.asarray(copies["w"]))
    with pytest.raises(ValueError, match="mesh"):
        jax.jit(with_callback)(other, pmapped)


@pytest.mark.slow
def test_mjx_toy_route_trains_from_the_command_line(tmp_path):
    """`rtnav locomotion train --preset toy` on the MJX route: brax's PPO epoch (pmapped over
    brax_compat's axis) runs, the curve records MJX physics and the policy loads. Slow (about
    2.5 CPU minutes of compilation); test_replicated_state_shares_braxs_pmap_mesh checks the
    axis by default."""
    from typer.testing import CliRunner

    from rtnav.cli.locomotion_cmd import app

    run = tmp_path / "run"
    args = ["train", "--out", str(run), "--preset", "toy", "--num-timesteps", "800"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    curve = json.loads((run / "training_curve.json").read_text())
    assert curve["settings"]["physics"] == "mjx" and curve["segments"][0]["physics"] == "mjx"
    steps = [p["step"] for p in curve["points"]]
    assert steps[0] == 0 and steps[-1] >= 800
    policy = policy_io.load_policy(run / "policy")
    assert policy.meta.step == steps[-1] and policy.meta.obs_size == 45
