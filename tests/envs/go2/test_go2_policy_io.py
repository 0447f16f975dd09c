"""Policy folders: save/load round trip (NumPy arrays, no device metadata), shape checks, the
body's refusal of a policy trained on another Go2."""

from __future__ import annotations

import dataclasses
import json

import jax
import numpy as np
import pytest

from rtnav.envs.bodies.go2_body import Go2Body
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
    with pytest.raises(ValueError, match="different Go2Spec"):
        Go2Body(policy=policy_io.Go2Policy(other, policy.params))
    Go2Body(policy=policy)  # the same facts are accepted


def test_missing_bundled_policy_names_the_training_command(tmp_path):
    from rtnav.envs.bodies.go2_body import Go2Config

    with pytest.raises(FileNotFoundError, match="rtnav locomotion train"):
        Go2Body(Go2Config(policy_dir=str(tmp_path / "none")))
