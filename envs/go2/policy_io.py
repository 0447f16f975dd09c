"""The trained Go2 locomotion policy on disk and in a jitted step.

A policy folder holds `params/` (an orbax checkpoint of NumPy arrays: the observation
normaliser of the policy input and the policy MLP's parameters) and `network.json` (layer
sizes, activation, observation layout, action scale, control period, the Go2 facts it was
trained on and the training step). Arrays are saved as NumPy, so a checkpoint written on a
GPU restores on a CPU without device metadata.

The policy is brax's PPO policy network rebuilt from network.json; it is applied
deterministically (the tanh of the Gaussian mean), as brax's deterministic evaluation does.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rtnav.envs.go2.base_state import OBS_SIZE
from rtnav.envs.go2.mjcf import NUM_JOINTS, Go2Spec

FORMAT = "rtnav-go2-policy/1"
NETWORK_JSON = "network.json"
PARAMS_DIR = "params"
OBS_KEY = "state"
OBS_LAYOUT = (
    "gyro[3] rad/s",
    "gravity_body[3]",
    "joint_pos-home[12] rad",
    "joint_vel[12] rad/s",
    "last_action[12]",
    "command[3] (vx m/s, vy m/s, wz rad/s)",
)


@dataclass(frozen=True)
class PolicyMeta:
    """network.json: what rebuilds the network and what the policy expects of its body."""

    hidden_layer_sizes: tuple[int, ...]
    activation: str = "swish"
    distribution: str = "tanh_normal"
    normalize_observations: bool = True
    obs_size: int = OBS_SIZE
    action_size: int = NUM_JOINTS
    action_scale: float = 0.5
    ctrl_dt: float = 0.02
    spec: dict = dataclasses.field(default_factory=lambda: dataclasses.asdict(Go2Spec()))
    step: int = 0
    format: str = FORMAT
    obs_layout: tuple[str, ...] = OBS_LAYOUT

    def __post_init__(self):
        # The JSON form (lists for tuples), so a loaded meta equals the one saved.
        object.__setattr__(self, "spec", json.loads(json.dumps(self.spec)))

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=2) + "\n"

    @staticmethod
    def from_json(text: str) -> PolicyMeta:
        raw = json.loads(text)
        if raw.get("format") != FORMAT:
            raise ValueError(f"not a Go2 policy folder (format {raw.get('format')!r})")
        raw["hidden_layer_sizes"] = tuple(raw["hidden_layer_sizes"])
        raw["obs_layout"] = tuple(raw["obs_layout"])
        return PolicyMeta(**raw)


@dataclass(frozen=True)
class Go2Policy:
    """A loaded policy: meta plus params = (normaliser state, policy MLP params)."""

    meta: PolicyMeta
    params: Any

    def apply_fn(self) -> Callable[[Any, jax.Array], jax.Array]:
        """fn(params, obs [..., 45]) -> action [..., 12] in [-1, 1]; pure and jittable."""
        return make_apply(self.meta)


def _networks(meta: PolicyMeta):
    from brax.training.acme import running_statistics
    from brax.training.agents.ppo import networks as ppo_networks
    from flax import linen

    activation = getattr(linen, meta.activation)
    return ppo_networks.make_ppo_networks(
        {OBS_KEY: (meta.obs_size,)},
        meta.action_size,
        preprocess_observations_fn=(
            running_statistics.normalize if meta.normalize_observations else (lambda x, y: x)
        ),
        policy_hidden_layer_sizes=meta.hidden_layer_sizes,
        activation=activation,
        policy_obs_key=OBS_KEY,
        value_obs_key=OBS_KEY,
        distribution_type=meta.distribution,
    )


def make_apply(meta: PolicyMeta) -> Callable[[Any, jax.Array], jax.Array]:
    from brax.training.agents.ppo import networks as ppo_networks

    nets = _networks(meta)
    make_policy = ppo_networks.make_inference_fn(nets)

    def apply(params, obs: jax.Array) -> jax.Array:
        policy = make_policy(params, deterministic=True)
        action, _ = policy({OBS_KEY: obs}, jax.random.PRNGKey(0))
        return action

    return apply


def initial_policy(meta: PolicyMeta, key: jax.Array) -> Go2Policy:
    """An untrained policy of the given shape (fresh brax initialisation, identity
    normaliser): for tests of the plumbing, never for walking."""
    from brax.training.acme import running_statistics, specs

    nets = _networks(meta)
    norm = running_statistics.init_state({OBS_KEY: specs.Array((meta.obs_size,), jnp.float32)})
    return Go2Policy(meta, (norm, nets.policy_network.init(key)))


def select_normalizer(normalizer, key: str = OBS_KEY):
    """The normaliser state restricted to one observation key (dict fields -> {key: ...})."""
    from brax.training.acme import running_statistics

    def pick(x):
        return {key: x[key]} if isinstance(x, dict) else x

    return running_statistics.RunningStatisticsState(
        count=normalizer.count,
        mean=pick(normalizer.mean),
        summed_variance=pick(normalizer.summed_variance),
        std=pick(normalizer.std),
    )


def numpy_tree(params) -> dict:
    """(normaliser state, policy params) as nested dicts of NumPy arrays (save_policy's tree)."""
    normalizer, policy = params
    to_np = functools.partial(jax.tree_util.tree_map, lambda x: np.asarray(jax.device_get(x)))
    count = normalizer.count
    # brax counts observations in a UInt64 (hi, lo) pair; store it as a plain mapping.
    count = {"hi": count.hi, "lo": count.lo} if hasattr(count, "hi") else {"value": count}
    return {
        "normalizer": {
            "count": to_np(count),
            "mean": to_np(dict(normalizer.mean)),
            "summed_variance": to_np(dict(normalizer.summed_variance)),
            "std": to_np(dict(normalizer.std)),
        },
        "policy": to_np(plain_tree(policy)),
    }


def plain_tree(tree):
    """Nested dicts (flax FrozenDicts unfrozen) so orbax stores plain mappings."""
    if hasattr(tree, "items"):
        return {k: plain_tree(v) for k, v in tree.items()}
    return tree


def save_policy(folder: str | Path, policy: Go2Policy) -> Path:
    """Write policy to folder (replaced atomically: written beside it, then renamed)."""
    import orbax.checkpoint as ocp

    folder = Path(folder).absolute()
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = folder.with_name(folder.name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    ocp.PyTreeCheckpointer().save(tmp / PARAMS_DIR, numpy_tree(policy.params))
    (tmp / NETWORK_JSON).write_text(policy.meta.to_json())
    old = folder.with_name(folder.name + ".old")
    if folder.exists():
        if old.exists():
            shutil.rmtree(old)
        os.replace(folder, old)
    os.replace(tmp, folder)
    if old.exists():
        shutil.rmtree(old)
    return folder


def load_policy(folder: str | Path) -> Go2Policy:
    """Read a policy folder written by save_policy (CPU or any device)."""
    folder = Path(folder).absolute()
    meta_path = folder / NETWORK_JSON
    if not meta_path.is_file() or not (folder / PARAMS_DIR).is_dir():
        raise FileNotFoundError(
            f"{folder} is not a Go2 policy folder (needs {NETWORK_JSON} and {PARAMS_DIR}/)"
        )
    meta = PolicyMeta.from_json(meta_path.read_text())
    # Restored as NumPy: no device or sharding from the machine that saved it.
    raw = restore_numpy(folder / PARAMS_DIR)
    normalizer = normalizer_from_tree(raw["normalizer"])
    policy = jax.tree_util.tree_map(jnp.asarray, raw["policy"])
    _check_shapes(meta, policy)
    return Go2Policy(meta, (normalizer, policy))


def restore_numpy(folder: str | Path) -> dict:
    """An orbax folder restored as nested dicts of NumPy arrays (no device metadata)."""
    import orbax.checkpoint as ocp

    ckptr = ocp.PyTreeCheckpointer()
    md = ckptr.metadata(Path(folder).absolute())
    tree = md.item_metadata.tree if hasattr(md, "item_metadata") else md  # orbax < 0.12
    args = jax.tree_util.tree_map(lambda _: ocp.RestoreArgs(restore_type=np.ndarray), tree)
    return ckptr.restore(Path(folder).absolute(), restore_args=args)


def normalizer_from_tree(n: dict):
    """brax's RunningStatisticsState from the mapping numpy_tree wrote."""
    from brax.training.acme import running_statistics

    count = n["count"]
    if "hi" in count:
        from brax.training import types as brax_types

        count = brax_types.UInt64(hi=jnp.asarray(count["hi"]), lo=jnp.asarray(count["lo"]))
    else:
        count = jnp.asarray(count["value"])
    as_jnp = functools.partial(jax.tree_util.tree_map, jnp.asarray)
    return running_statistics.RunningStatisticsState(
        count=count,
        mean=as_jnp(dict(n["mean"])),
        summed_variance=as_jnp(dict(n["summed_variance"])),
        std=as_jnp(dict(n["std"])),
    )


def _check_shapes(meta: PolicyMeta, policy_params) -> None:
    kernels = [
        np.shape(v["kernel"])
        for _, v in sorted(policy_params["params"].items(), key=lambda kv: _layer_index(kv[0]))
        if isinstance(v, dict) and "kernel" in v
    ]
    sizes = [meta.obs_size, *meta.hidden_layer_sizes]
    if not kernels or kernels[0][0] != sizes[0]:
        raise ValueError(f"policy input size {kernels[:1]} does not match obs_size {sizes[0]}")
    got = [k[1] for k in kernels[:-1]]
    if got != list(meta.hidden_layer_sizes):
        raise ValueError(f"policy hidden sizes {got} differ from network.json {sizes[1:]}")


def _layer_index(name: str) -> int:
    tail = name.rsplit("_", 1)[-1]
    return int(tail) if tail.isdigit() else 10**6


def bundled_policy_dir() -> Path:
    """Where the committed policy lives inside the package (envs/go2/policy)."""
    return Path(str(resources.files("rtnav.envs.go2") / "policy"))


def has_bundled_policy() -> bool:
    d = bundled_policy_dir()
    return (d / NETWORK_JSON).is_file() and (d / PARAMS_DIR).is_dir()
