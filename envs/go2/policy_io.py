"""The trained Go2 locomotion policy on disk and in a jitted step.

A policy folder holds `params/` (an orbax checkpoint of NumPy arrays: the observation
normaliser of the policy input and the policy MLP's parameters) and `network.json` (layer
sizes, activation, observation layout, action scale, control period, the Go2 facts it was
trained on, the training step and the SHA-256 of every file under params/). Arrays are saved as
NumPy, so a checkpoint written on a GPU restores on a CPU without device metadata.

Loading refuses, in one line naming the folder and the mismatch, a folder whose network.json
is malformed, whose network, observation or Go2Spec fields are not this build's, whose params
differ from the checksums network.json records, or whose params do not fit its network. A
folder written before checksums were recorded (no params_sha256) loads unverified.

The policy is brax's PPO policy network rebuilt from network.json; it is applied
deterministically (the tanh of the Gaussian mean), as brax's deterministic evaluation does.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import logging
import math
import os
import shutil
import sys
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
CHECKSUMS_KEY = "params_sha256"  # network.json: {"params/<file>": SHA-256 hex} of every file
DISTRIBUTIONS = ("tanh_normal", "normal")  # brax PPO's distribution types
# flax.linen's elementwise activations (network.json names one; getattr(linen, name) builds it).
ACTIVATIONS = (
    "celu", "elu", "gelu", "hard_sigmoid", "hard_silu", "hard_swish", "hard_tanh", "leaky_relu",
    "log_sigmoid", "relu", "relu6", "selu", "sigmoid", "silu", "soft_sign", "softplus", "swish",
    "tanh",
)  # fmt: skip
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
    def from_json(text: str, where: str | Path = NETWORK_JSON) -> PolicyMeta:
        """The meta of a network.json text; every field is required and typed, an unknown
        key is refused (the checksums entry is read by recorded_checksums); a one-line
        ValueError starting with `where` (the file) names the key otherwise."""
        return PolicyMeta.from_dict(_parse_json(text, where), where)

    @staticmethod
    def from_dict(raw: Any, where: str | Path = NETWORK_JSON) -> PolicyMeta:
        """from_json of the parsed document."""
        if not isinstance(raw, dict):
            raise ValueError(f"{where}: top level must be an object, got {type(raw).__name__}")
        if raw.get("format") != FORMAT:
            raise ValueError(
                f"{where}: not a Go2 policy folder (format {raw.get('format')!r}, "
                f"this build reads {FORMAT!r})"
            )
        fields = {f.name for f in dataclasses.fields(PolicyMeta)}
        unknown = sorted(set(raw) - fields - {CHECKSUMS_KEY}, key=str)
        if unknown:
            raise ValueError(f"{where}: unknown key {unknown[0]!r}; known: {', '.join(fields)}")
        missing = [f for f in fields if f not in raw]
        if missing:
            raise ValueError(f"{where}: key {missing[0]!r} is missing")
        values = {k: _META_CHECKS[k](raw[k], f"{where}: key {k!r}") for k in fields}
        return PolicyMeta(**values)


def _parse_json(text: str, where: str | Path) -> Any:
    try:
        return json.loads(text)
    except RecursionError:
        raise ValueError(f"{where}: not valid JSON (nested too deeply)") from None
    except json.JSONDecodeError as err:
        raise ValueError(f"{where}: not valid JSON ({err})") from None


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _check(ok: bool, v: Any, name: str, want: str) -> None:
    if not ok:
        raise ValueError(f"{name} must be {want}, got {json.dumps(v)[:60]}")


def _sizes(v: Any, name: str) -> tuple[int, ...]:
    ok = isinstance(v, list) and len(v) > 0 and all(_is_int(x) and x > 0 for x in v)
    _check(ok, v, name, "a non-empty list of positive integers")
    return tuple(v)


def _positive_int(v: Any, name: str) -> int:
    _check(_is_int(v) and v > 0, v, name, "a positive integer")
    return v


def _positive_number(v: Any, name: str) -> float:
    ok = (_is_int(v) or isinstance(v, float)) and math.isfinite(v) and v > 0
    _check(ok, v, name, "a positive finite number")
    return float(v)


def _choice(options: tuple[str, ...]) -> Callable[[Any, str], str]:
    def check(v: Any, name: str) -> str:
        _check(v in options, v, name, f"one of {', '.join(options)}")
        return v

    return check


def _flag(v: Any, name: str) -> bool:
    _check(isinstance(v, bool), v, name, "true or false")
    return v


def _step(v: Any, name: str) -> int:
    _check(_is_int(v) and v >= 0, v, name, "an integer >= 0")
    return v


def _spec(v: Any, name: str) -> dict:
    _check(isinstance(v, dict), v, name, "an object of Go2Spec fields")
    return v


def _layout(v: Any, name: str) -> tuple[str, ...]:
    ok = isinstance(v, list) and all(isinstance(x, str) for x in v)
    _check(ok, v, name, "a list of strings")
    return tuple(v)


_META_CHECKS: dict[str, Callable[[Any, str], Any]] = {
    "hidden_layer_sizes": _sizes,
    "activation": _choice(ACTIVATIONS),
    "distribution": _choice(DISTRIBUTIONS),
    "normalize_observations": _flag,
    "obs_size": _positive_int,
    "action_size": _positive_int,
    "action_scale": _positive_number,
    "ctrl_dt": _positive_number,
    "spec": _spec,
    "step": _step,
    "format": _choice((FORMAT,)),
    "obs_layout": _layout,
}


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
    """Write policy to folder (replaced atomically: written beside it, then renamed), with
    the SHA-256 of every params file in network.json."""
    import orbax.checkpoint as ocp

    folder = Path(folder).absolute()
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = folder.with_name(folder.name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    ocp.PyTreeCheckpointer().save(tmp / PARAMS_DIR, numpy_tree(policy.params))
    (tmp / NETWORK_JSON).write_text(policy.meta.to_json())
    write_checksums(tmp)
    old = folder.with_name(folder.name + ".old")
    if folder.exists():
        if old.exists():
            shutil.rmtree(old)
        os.replace(folder, old)
    os.replace(tmp, folder)
    if old.exists():
        shutil.rmtree(old)
    return folder


def params_checksums(folder: str | Path) -> dict[str, str]:
    """{"params/<file>": SHA-256 hex} of every file under folder/params (sorted, POSIX)."""
    folder = Path(folder)
    files = sorted(p for p in (folder / PARAMS_DIR).rglob("*") if p.is_file())
    return {p.relative_to(folder).as_posix(): _sha256(p) for p in files}


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_checksums(folder: str | Path) -> Path:
    """Record params_checksums(folder) in folder/network.json (its other keys unchanged);
    also brings a folder written before checksums were recorded up to date. Returns the
    network.json path."""
    path = Path(folder) / NETWORK_JSON
    raw = _parse_json(path.read_text(encoding="utf-8"), path)
    PolicyMeta.from_dict(raw, path)  # only a valid network.json gets checksums
    raw[CHECKSUMS_KEY] = params_checksums(folder)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(raw, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return path


def recorded_checksums(raw: dict, where: str | Path = NETWORK_JSON) -> dict[str, str] | None:
    """The params checksums a parsed network.json records (None: written before checksums
    were recorded); a malformed entry is a one-line ValueError."""
    sums = raw.get(CHECKSUMS_KEY)
    if sums is None and CHECKSUMS_KEY not in raw:
        return None
    ok = isinstance(sums, dict) and all(
        isinstance(k, str) and k.startswith(f"{PARAMS_DIR}/") and ".." not in k.split("/")
        and isinstance(v, str) and len(v) == 64 and all(c in "0123456789abcdef" for c in v)
        for k, v in sums.items()
    )  # fmt: skip
    if not ok or not sums:
        raise ValueError(
            f"{where}: key {CHECKSUMS_KEY!r} must map params/<file> to SHA-256 hex digests"
        )
    return sums


def verify_checksums(folder: Path, sums: dict[str, str]) -> None:
    """Every recorded params file is there with its recorded SHA-256; a one-line ValueError
    naming the first file that is missing or differs."""
    for rel, want in sums.items():
        path = folder / rel
        if not path.is_file():
            raise ValueError(f"{path}: missing ({NETWORK_JSON} records its checksum)")
        if _sha256(path) != want:
            raise ValueError(
                f"{path}: damaged (its SHA-256 differs from the one {NETWORK_JSON} records)"
            )


def load_policy(folder: str | Path) -> Go2Policy:
    """Read a policy folder written by save_policy (CPU or any device); every refusal is a
    one-line ValueError naming the folder or file and the mismatch (FileNotFoundError where
    there is no policy folder)."""
    folder = Path(folder).absolute()
    meta_path = folder / NETWORK_JSON
    if not meta_path.is_file() or not (folder / PARAMS_DIR).is_dir():
        raise FileNotFoundError(
            f"{folder} is not a Go2 policy folder (needs {NETWORK_JSON} and {PARAMS_DIR}/)"
        )
    try:
        text = meta_path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as err:
        raise ValueError(f"{meta_path}: not UTF-8 text (byte {err.start})") from None
    raw = _parse_json(text, meta_path)
    meta = PolicyMeta.from_dict(raw, meta_path)
    sums = recorded_checksums(raw, meta_path)
    check_compatible(meta, folder)
    if sums is not None:
        verify_checksums(folder, sums)  # before orbax reads anything
    # Restored as NumPy: no device or sharding from the machine that saved it.
    tree = restore_numpy(folder / PARAMS_DIR)
    try:
        normalizer = normalizer_from_tree(tree["normalizer"])
        policy = jax.tree_util.tree_map(jnp.asarray, tree["policy"])
    except (KeyError, TypeError, AttributeError, ValueError) as err:
        raise ValueError(
            f"{folder / PARAMS_DIR}: not the (normalizer, policy) tree of a Go2 policy "
            f"({type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''})"
        ) from None
    _check_shapes(meta, normalizer, policy, folder)
    return Go2Policy(meta, (normalizer, policy))


def check_compatible(meta: PolicyMeta, folder: str | Path = "") -> None:
    """Refuse (one-line ValueError naming the mismatch) a policy this build cannot drive: another
    observation size or layout, another action size, or Go2Spec fields of another version of
    the Go2 MJCF (its values may differ: the body compares them with its own)."""
    where = f"{folder}: " if str(folder) else ""
    if meta.obs_size != OBS_SIZE:
        raise ValueError(
            f"{where}the policy observes {meta.obs_size} values, this build's Go2 observation "
            f"has {OBS_SIZE}"
        )
    if tuple(meta.obs_layout) != OBS_LAYOUT:
        diff = next(
            (
                i
                for i, (a, b) in enumerate(zip(meta.obs_layout, OBS_LAYOUT, strict=False))
                if a != b
            ),
            min(len(meta.obs_layout), len(OBS_LAYOUT)),
        )
        got = meta.obs_layout[diff] if diff < len(meta.obs_layout) else "(nothing)"
        want = OBS_LAYOUT[diff] if diff < len(OBS_LAYOUT) else "(nothing)"
        raise ValueError(
            f"{where}observation layout differs at entry {diff}: the policy's {got!r}, "
            f"this build's {want!r}"
        )
    if meta.action_size != NUM_JOINTS:
        raise ValueError(
            f"{where}the policy drives {meta.action_size} joints, the Go2 has {NUM_JOINTS}"
        )
    ours = json.loads(json.dumps(dataclasses.asdict(Go2Spec())))
    missing = [k for k in ours if k not in meta.spec]
    extra = sorted((k for k in meta.spec if k not in ours), key=str)
    if missing or extra:
        what = f"lacks {missing[0]!r}" if missing else f"has {extra[0]!r}, unknown here"
        raise ValueError(
            f"{where}trained on another version of the Go2 MJCF: its spec {what} "
            f"({len(missing)} field(s) missing, {len(extra)} unknown)"
        )
    for k, default in ours.items():
        if not _same_form(meta.spec[k], default):
            raise ValueError(
                f"{where}spec field {k!r} is {json.dumps(meta.spec[k])[:60]}, not of the "
                f"form of this build's Go2Spec ({json.dumps(default)})"
            )


def _same_form(v: Any, like: Any) -> bool:
    """v has the JSON form of like: a finite number where like is one, a list of the same
    length with elements of the same form where like is a list."""
    if isinstance(like, list):
        return (
            isinstance(v, list)
            and len(v) == len(like)
            and all(_same_form(a, b) for a, b in zip(v, like, strict=True))
        )
    if isinstance(like, bool) or not isinstance(like, int | float):
        return type(v) is type(like)
    if isinstance(like, int) and not isinstance(like, bool):
        return _is_int(v)
    return (_is_int(v) or isinstance(v, float)) and math.isfinite(v)


def spec_differences(trained_on: dict, spec: Go2Spec) -> list[str]:
    """'field: policy's value vs body's value' for each Go2Spec field that differs (empty:
    the same facts; lists and tuples, ints and floats compare by value)."""
    ours = json.loads(json.dumps(dataclasses.asdict(spec)))
    keys = list(ours) + [k for k in trained_on if k not in ours]
    return [
        f"{k}: {json.dumps(trained_on.get(k))} (policy) vs {json.dumps(ours.get(k))} (body)"
        for k in keys
        if trained_on.get(k) != ours.get(k)
    ]


def restore_numpy(folder: str | Path) -> dict:
    """An orbax folder restored as nested dicts of NumPy arrays (no device metadata); one
    that orbax cannot read is a one-line ValueError naming the folder."""
    import orbax.checkpoint as ocp

    folder = Path(folder).absolute()
    _quiet_closed_loop_callbacks()
    ckptr = ocp.PyTreeCheckpointer()
    with _absl_quiet():
        try:
            md = ckptr.metadata(folder)
            item = md.item_metadata if hasattr(md, "item_metadata") else md  # orbax < 0.12: md
            tree = item.tree if item is not None and hasattr(item, "tree") else item
        except Exception as err:  # orbax raises many kinds; the folder is unreadable
            raise ValueError(f"{folder}: not a readable orbax checkpoint ({_first(err)})") from None
        if tree is None:
            raise ValueError(
                f"{folder}: not a readable orbax checkpoint (its tree metadata cannot be read)"
            )
        try:
            args = jax.tree_util.tree_map(lambda _: ocp.RestoreArgs(restore_type=np.ndarray), tree)
            return ckptr.restore(folder, restore_args=args)
        except Exception as err:
            raise ValueError(f"{folder}: cannot restore the arrays ({_first(err)})") from None


def _first(err: BaseException) -> str:
    text = str(err).strip()
    return f"{type(err).__name__}: {text.splitlines()[0][:200]}" if text else type(err).__name__


class _absl_quiet:
    """Hold orbax's absl warnings back while it reads a folder (a failed read becomes our own
    one-line error; the warnings would only repeat it on stderr)."""

    def __enter__(self):
        self.logger = logging.getLogger("absl")
        self.level = self.logger.level
        self.logger.setLevel(logging.CRITICAL)

    def __exit__(self, *exc):
        self.logger.setLevel(self.level)


def _quiet_closed_loop_callbacks() -> None:
    """Drop tensorstore's late callbacks into the event loop orbax closed after a failed read.

    Once orbax gives up on a damaged folder it closes its asyncio loop while tensorstore still
    has reads in flight; each finishing read calls loop.call_soon_threadsafe, whose
    RuntimeError('Event loop is closed') reaches sys.unraisablehook and prints a traceback
    (after our own error, sometimes after the load returned). Only that exception, raised by
    asyncio's closed-loop check, is dropped; everything else goes to the previous hook.
    Installed once per process."""
    if getattr(sys.unraisablehook, "_rtnav_closed_loop_filter", False):
        return
    previous = sys.unraisablehook

    def hook(unraisable) -> None:
        err = unraisable.exc_value
        tb = unraisable.exc_traceback
        while tb is not None and tb.tb_next is not None:
            tb = tb.tb_next
        closed_check = tb is not None and tb.tb_frame.f_code.co_name == "_check_closed"
        if isinstance(err, RuntimeError) and str(err) == "Event loop is closed" and closed_check:
            return
        previous(unraisable)

    hook._rtnav_closed_loop_filter = True  # type: ignore[attr-defined]
    sys.unraisablehook = hook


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


def _check_shapes(meta: PolicyMeta, normalizer, policy_params, folder: Path) -> None:
    """The params fit network.json's network: hidden sizes first (the usual mismatch), then
    every array of the policy MLP and the normaliser against a freshly built network's."""
    where = f"{folder / PARAMS_DIR}: "
    layers = policy_params.get("params") if isinstance(policy_params, dict) else None
    if not isinstance(layers, dict):
        raise ValueError(f"{where}the policy params have no 'params' mapping of layers")
    kernels = [
        np.shape(v["kernel"])
        for _, v in sorted(layers.items(), key=lambda kv: _layer_index(kv[0]))
        if isinstance(v, dict) and "kernel" in v
    ]
    sizes = [meta.obs_size, *meta.hidden_layer_sizes]
    if not kernels or len(kernels[0]) != 2 or kernels[0][0] != sizes[0]:
        raise ValueError(
            f"{where}policy input size {kernels[:1]} does not match obs_size {sizes[0]}"
        )
    got = [k[1] if len(k) == 2 else k for k in kernels[:-1]]
    if got != list(meta.hidden_layer_sizes):
        raise ValueError(
            f"{where}policy hidden sizes {got} differ from {NETWORK_JSON}'s {sizes[1:]}"
        )
    want = jax.eval_shape(_networks(meta).policy_network.init, jax.random.PRNGKey(0))
    _same_shapes(plain_tree(want), policy_params, f"{where}policy", "")
    for name in ("mean", "std", "summed_variance"):
        shape = np.shape(getattr(normalizer, name).get(OBS_KEY))
        if shape != (meta.obs_size,):
            raise ValueError(
                f"{where}normalizer {name} has shape {shape}, the network needs ({meta.obs_size},)"
            )


def _same_shapes(want, got, where: str, path: str) -> None:
    """got has want's tree of arrays with want's shapes; ValueError naming the first array
    that is missing, extra or shaped otherwise."""
    if isinstance(want, dict):
        if not isinstance(got, dict):
            raise ValueError(f"{where}: {path or 'the tree'} is not a mapping")
        for k in want:
            if k not in got:
                raise ValueError(f"{where}: {path}/{k} is missing")
            _same_shapes(want[k], got[k], where, f"{path}/{k}")
        extra = sorted(set(got) - set(want), key=str)
        if extra:
            raise ValueError(f"{where}: {path}/{extra[0]} is not part of the network")
        return
    if np.shape(got) != tuple(want.shape):
        raise ValueError(
            f"{where}: {path} has shape {np.shape(got)}, the network needs {tuple(want.shape)}"
        )


def _layer_index(name: str) -> int:
    tail = name.rsplit("_", 1)[-1]
    return int(tail) if tail.isdigit() else 10**6


def bundled_policy_dir() -> Path:
    """Where the committed policy lives inside the package (envs/go2/policy)."""
    return Path(str(resources.files("rtnav.envs.go2") / "policy"))


def has_bundled_policy() -> bool:
    d = bundled_policy_dir()
    return (d / NETWORK_JSON).is_file() and (d / PARAMS_DIR).is_dir()
