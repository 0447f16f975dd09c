"""Policy folders: save/load round trip (NumPy arrays, no device metadata), shape checks, the
body's refusal of a policy trained on another Go2, one-line refusals of malformed or foreign
folders (issue 28), and the params checksums."""

from __future__ import annotations

import dataclasses
import json

import jax
import numpy as np
import pytest

from rtnav.envs.bodies.go2_body import Go2Body, Go2Config
from rtnav.envs.go2 import policy_io
from rtnav.envs.go2.mjcf import Go2Spec


@pytest.fixture(scope="module")
def policy() -> policy_io.Go2Policy:
    meta = policy_io.PolicyMeta(hidden_layer_sizes=(24, 16), step=1234)
    return policy_io.initial_policy(meta, jax.random.PRNGKey(4))


def test_round_trip_gives_the_same_actions(policy, tmp_path):
    folder = policy_io.save_policy(tmp_path / "p", policy)
    assert not (folder / "params" / "_sharding").exists()  # nothing tied to a device
    loaded = policy_io.load_policy(folder)
    assert loaded.meta == policy.meta
    obs = np.random.default_rng(0).normal(size=(5, 45)).astype(np.float32)
    a = np.asarray(jax.jit(policy.apply_fn())(policy.params, obs))
    b = np.asarray(jax.jit(loaded.apply_fn())(loaded.params, obs))
    np.testing.assert_array_equal(a, b)
    assert a.shape == (5, 12) and np.all(np.abs(a) < 1)
    # Saving again replaces the folder whole.
    policy_io.save_policy(folder, loaded)
    assert sorted(p.name for p in folder.iterdir()) == ["network.json", "params"]


def test_bad_folders_are_refused(policy, tmp_path):
    with pytest.raises(FileNotFoundError, match="not a Go2 policy folder"):
        policy_io.load_policy(tmp_path)
    folder = policy_io.save_policy(tmp_path / "p", policy)
    meta = json.loads((folder / "network.json").read_text())
    meta["hidden_layer_sizes"] = [24, 32]
    (folder / "network.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="hidden sizes"):
        policy_io.load_policy(folder)
    meta["format"] = "something-else"
    (folder / "network.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="format"):
        policy_io.load_policy(folder)


def test_body_refuses_a_policy_of_another_go2(policy):
    other = dataclasses.replace(
        policy.meta, spec=dataclasses.asdict(dataclasses.replace(Go2Spec(), kp=50.0))
    )
    with pytest.raises(
        ValueError, match=r"different Go2Spec than this body's: kp: 35.0 \(policy\) vs 50.0"
    ):
        Go2Body(Go2Config(spec=dataclasses.replace(Go2Spec(), kp=50.0)), policy=policy)
    with pytest.raises(
        ValueError, match=r"different Go2Spec than this body's: kp: 50.0 \(policy\) vs 35.0"
    ):
        Go2Body(policy=policy_io.Go2Policy(other, policy.params))
    Go2Body(policy=policy)  # the same facts are accepted


def test_missing_bundled_policy_names_the_training_command(tmp_path):
    with pytest.raises(FileNotFoundError, match="rtnav locomotion train"):
        Go2Body(Go2Config(policy_dir=str(tmp_path / "none")))


# ---------------------------------------------------------------------------- bad input


def _edit_meta(folder, edit):
    path = folder / "network.json"
    meta = json.loads(path.read_text())
    edited = edit(meta)
    path.write_text(json.dumps(meta if edited is None else edited))
    return path


def _one_line_refusal(folder, match: str) -> str:
    with pytest.raises(ValueError, match=match) as err:
        policy_io.load_policy(folder)
    text = str(err.value)
    assert "\n" not in text and str(folder) in text, text
    return text


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda m: m.__delitem__("hidden_layer_sizes"), "key 'hidden_layer_sizes' is missing"),
        (lambda m: m.__delitem__("spec"), "key 'spec' is missing"),
        (lambda m: m.__setitem__("hidden_layer_sizes", 5), "'hidden_layer_sizes' must be a non-em"),
        (lambda m: m.__setitem__("hidden_layer_sizes", [24, True]), "'hidden_layer_sizes' must"),
        (lambda m: m.__setitem__("obs_layout", None), "key 'obs_layout' must be a list"),
        (lambda m: m.__setitem__("ctrl_dt", float("nan")), "'ctrl_dt' must be a positive finite"),
        (lambda m: m.__setitem__("activation", "__class__"), "'activation' must be one of celu"),
        (lambda m: m.__setitem__("distribution", "beta"), "'distribution' must be one of"),
        (lambda m: m.__setitem__("step", -1), "key 'step' must be an integer >= 0"),
        (lambda m: m.__setitem__("extra", 1), "unknown key 'extra'"),
        (lambda m: [m], "top level must be an object, got list"),
        (lambda m: m.__setitem__("params_sha256", {"params/x": "00"}), "params_sha256"),
    ],
)
def test_a_malformed_network_json_names_the_file_and_key(policy, tmp_path, edit, match):
    folder = policy_io.save_policy(tmp_path / "p", policy)
    path = _edit_meta(folder, edit)
    assert str(path) in _one_line_refusal(folder, match)


def test_network_json_that_is_not_json_is_one_line(policy, tmp_path):
    folder = policy_io.save_policy(tmp_path / "p", policy)
    (folder / "network.json").write_text('{"format": ')
    _one_line_refusal(folder, "network.json: not valid JSON")
    (folder / "network.json").write_bytes(b'{"format": "\xff"}')
    _one_line_refusal(folder, "network.json: not UTF-8")
    (folder / "network.json").write_text("[" * 100_000 + "]" * 100_000)
    _one_line_refusal(folder, "nested too deeply")


def _saved(tmp_path, name, **meta_changes):
    meta = policy_io.PolicyMeta(hidden_layer_sizes=(24, 16), **meta_changes)
    return policy_io.save_policy(
        tmp_path / name, policy_io.initial_policy(meta, jax.random.PRNGKey(1))
    )


def test_a_policy_for_another_observation_or_body_is_refused_on_load(tmp_path):
    """Issue 28: another observation size, layout, action size or MJCF version (Go2Spec
    field set), each saved consistently (params fit network.json), is refused naming it."""
    _one_line_refusal(_saved(tmp_path, "obs", obs_size=48), "observes 48 values.*has 45")
    layout = ("gyro[3] rad/s", "gravity_body[3]", "joint_pos[12] rad", *policy_io.OBS_LAYOUT[3:])
    text = _one_line_refusal(_saved(tmp_path, "layout", obs_layout=layout), "layout differs")
    assert "entry 2" in text and "joint_pos[12] rad" in text
    _one_line_refusal(_saved(tmp_path, "act", action_size=8), "drives 8 joints")
    older = {k: v for k, v in dataclasses.asdict(Go2Spec()).items() if k != "armature"}
    text = _one_line_refusal(_saved(tmp_path, "v0", spec=older), "another version of the Go2 MJCF")
    assert "'armature'" in text
    newer = {**dataclasses.asdict(Go2Spec()), "tendon_stiffness": 3.0}
    _one_line_refusal(_saved(tmp_path, "v2", spec=newer), "has 'tendon_stiffness'")
    odd = {**dataclasses.asdict(Go2Spec()), "trunk_size": [0.3, 0.1]}
    _one_line_refusal(_saved(tmp_path, "form", spec=odd), "spec field 'trunk_size'")
    # Other values of the same fields load (the body compares them with its own).
    other = dataclasses.asdict(dataclasses.replace(Go2Spec(), kp=50.0))
    assert policy_io.load_policy(_saved(tmp_path, "kp", spec=other)).meta.spec["kp"] == 50.0


def test_params_of_another_network_shape_are_refused(policy, tmp_path):
    """Params that do not fit network.json's network: hidden sizes named, and any other
    array (checked against a freshly built network's shapes) named by its path."""
    folder = policy_io.save_policy(tmp_path / "p", policy)
    _edit_meta(folder, lambda m: m.__setitem__("hidden_layer_sizes", [24, 16, 16]))
    _one_line_refusal(folder, r"hidden sizes \[24, 16\] differ from network.json's \[24, 16, 16\]")
    normalizer, params = policy.params
    layers = {k: dict(v) for k, v in params["params"].items()}
    last = max(layers, key=policy_io._layer_index)
    layers[last]["bias"] = np.zeros(25, np.float32)  # an output layer of another size
    folder = policy_io.save_policy(
        tmp_path / "q", policy_io.Go2Policy(policy.meta, (normalizer, {"params": layers}))
    )
    _one_line_refusal(folder, rf"policy: /params/{last}/bias has shape \(25,\), the network needs")


def test_checksums_are_recorded_and_verified(policy, tmp_path):
    import hashlib

    folder = policy_io.save_policy(tmp_path / "p", policy)
    recorded = json.loads((folder / "network.json").read_text())["params_sha256"]
    files = sorted(p for p in (folder / "params").rglob("*") if p.is_file())
    assert recorded == {
        p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest() for p in files
    }
    data = max(files, key=lambda p: p.stat().st_size)  # the arrays' data file
    original = data.read_bytes()
    flipped = bytearray(original)
    flipped[len(flipped) // 2] ^= 1
    data.write_bytes(bytes(flipped))
    text = _one_line_refusal(folder, "damaged")
    assert text.startswith(str(data)), text
    data.write_bytes(original)
    policy_io.load_policy(folder)
    (folder / "params" / "_METADATA").unlink()
    assert _one_line_refusal(folder, "missing").startswith(str(folder / "params" / "_METADATA"))


def test_a_folder_written_before_checksums_loads_and_can_get_them(policy, tmp_path):
    folder = policy_io.save_policy(tmp_path / "p", policy)
    _edit_meta(folder, lambda m: m.__delitem__("params_sha256"))
    loaded = policy_io.load_policy(folder)
    for a, b in zip(jax.tree_util.tree_leaves(loaded.params),
                    jax.tree_util.tree_leaves(policy.params), strict=True):  # fmt: skip
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    params_before = {p: p.read_bytes() for p in (folder / "params").rglob("*") if p.is_file()}
    policy_io.write_checksums(folder)
    assert {p: p.read_bytes() for p in params_before} == params_before  # params untouched
    assert "params_sha256" in json.loads((folder / "network.json").read_text())
    assert policy_io.load_policy(folder).meta == policy.meta


def test_the_bundled_policy_records_and_passes_its_checksums():
    if not policy_io.has_bundled_policy():
        pytest.skip("no bundled policy")
    folder = policy_io.bundled_policy_dir()
    recorded = json.loads((folder / "network.json").read_text())["params_sha256"]
    assert recorded == policy_io.params_checksums(folder)
    policy_io.load_policy(folder)


_QUIET_PROBE = """
import gc, sys, time
from rtnav.envs.go2 import policy_io
for _ in range(3):
    try:
        policy_io.load_policy(sys.argv[1])
    except ValueError as err:
        print(err)
time.sleep(0.5)  # late callbacks of tensorstore's reads arrive after the error
gc.collect()
class Other:
    def __del__(self):
        raise KeyError("another unraisable error")
Other()  # not orbax's: still reported
"""


@pytest.mark.parametrize("damage", ["_METADATA", "manifest.ocdbt"])
def test_unverified_damaged_orbax_files_are_one_line_and_quiet(policy, tmp_path, damage):
    """Without checksums (an older folder) orbax itself meets the damage: one line naming the
    folder, and neither orbax's warnings nor its closed-loop tracebacks on stderr (a fresh
    process: pytest catches unraisable errors itself), while other unraisable errors still
    print."""
    import subprocess
    import sys

    folder = policy_io.save_policy(tmp_path / "p", policy)
    _edit_meta(folder, lambda m: m.__delitem__("params_sha256"))
    path = folder / "params" / damage
    data = path.read_bytes()
    path.write_bytes(b"{" if damage == "_METADATA" else data[: len(data) // 2] + b"\xff" * 8)
    res = subprocess.run(
        [sys.executable, "-c", _QUIET_PROBE, str(folder)],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    lines = res.stdout.strip().splitlines()
    assert len(lines) == 3 and all(ln.startswith(f"{folder}/params: ") for ln in lines), lines
    err = "\n".join(ln for ln in res.stderr.splitlines() if "warp" not in ln)  # brax's import
    assert "Event loop is closed" not in err and "absl" not in err, err
    assert "another unraisable error" in err, err
