"""The schema of a run's settings: each component's frozen config with its defaults (defined
once, in the component's module), overridden from a TOML file and the command line, written
beside the results. This module only describes a run; rtnav.build turns a description into an
engine and a policy, so nothing here imports the runner.

TOML layout: top-level keys of EvalSettings (family, episodes, seed, configurations, policy)
and one table per component, nested where the component is, e.g.

    episodes = 64
    [protocol]
    return_budget_s = 120.0
    [lidar]
    range_noise = 0.02
    [interfaces.verifier]
    max_defers = 2

docs/settings.md lists every table, and the constants that are fixed in code.
"""

from __future__ import annotations

import dataclasses
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path

from rtnav.envs.bodies.go2_body import Go2Config
from rtnav.envs.bodies.kinematic import KinematicConfig
from rtnav.envs.lidar import LidarConfig
from rtnav.evaluation.configurations import PAPER_TABLE, PRESETS, apply_preset
from rtnav.evaluation.runner_config import RunnerConfig
from rtnav.interfaces.decision import InterfacesConfig
from rtnav.memory.route_memory import MemoryConfig
from rtnav.policies.surrogate_params import SurrogateOverrides
from rtnav.protocol import ProtocolConfig
from rtnav.tracking.oracle import OracleTargetConfig
from rtnav.tracking.relocalisation import RelocalisationConfig
from rtnav.tracking.tracker_config import TrackerConfig

POLICIES = ("surrogate", "oracle_expert", "remote")
BODIES = ("kinematic", "go2")


@dataclass(frozen=True)
class RemoteServersConfig:
    """The external policy servers of `policy = "remote"` (rtnav.policies.remote).

    servers: endpoints, "host:port" (navila) or "ws://host:port" (vla-eval); protocol: "navila"
    (NaVILA-Bench's framing) or "vla-eval" (vla-evaluation-harness's model-server protocol);
    rgb: render egocentric frames for the servers (NaVILA needs them; an rtnav serve-policy
    server does not); request_timeout_s and max_attempts: per request, before a row becomes an
    infrastructure failure.
    """

    servers: tuple[str, ...] = ()
    protocol: str = "navila"
    rgb: bool = True
    request_timeout_s: float = 60.0
    max_attempts: int = 4


COHORTS = ("selected", "route_factor", "all")


@dataclass(frozen=True)
class EvalSettings:
    """Everything a `rtnav eval` run depends on."""

    family: str = "office"
    episodes: int = 16
    seed: int = 0
    configurations: tuple[str, ...] = PAPER_TABLE
    # Rule preset of the paper's rows (rtnav.evaluation.configurations.PRESETS): "paper" (their
    # default: the paper's text rule by rule) or "ours" (the project's own rules, each a
    # departure listed in docs/method.md); "ours" renames each paper row NAME to
    # NAME:rules=ours so results say what ran. A row's own `:rules=` override wins.
    rules: str = "paper"
    policy: str = "surrogate"
    # "selected": the paper-style cohort (rtnav.evaluation.cohort.pilot_select): the `episodes`
    # of episodes x 264/50 candidates whose pilot Outbounds, walked by the policy under test on
    # streams of their own, succeeded most (recorded in the run's cohort.json);
    # "route_factor": the former rule the surrogate was fitted on (the routes the surrogate's
    # private difficulty factor finds easiest); "all": the unselected procedural pool.
    cohort: str = "selected"
    # Pilot Outbounds per candidate of the "selected" cohort (its observed history).
    cohort_pilots: int = 1
    # Reliability model of the online rows: "default" (the bundled trained model,
    # rtnav/reliability/reliability_model; an error when none is bundled or it cannot be read),
    # "heuristic" (the hand-written stand-in, only when named), or the path of a checkpoint
    # written by `rtnav reliability train`.
    reliability: str = "default"
    runner: RunnerConfig = field(default_factory=RunnerConfig)
    protocol: ProtocolConfig = field(default_factory=ProtocolConfig)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    # Scans are voxelised once per chunk by the rollout, so the memory takes them as they are.
    memory: MemoryConfig = field(default_factory=lambda: MemoryConfig(voxelise=False))
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    # The Return interfaces: [interfaces.hint], [interfaces.arbiter], [interfaces.verifier],
    # [interfaces.stuck_recovery], [interfaces.follower].
    interfaces: InterfacesConfig = field(default_factory=InterfacesConfig)
    # The Oracle rows' target rule (which anchor the oracle estimate points at).
    oracle: OracleTargetConfig = field(default_factory=OracleTargetConfig)
    kinematic: KinematicConfig = field(default_factory=KinematicConfig)
    # "kinematic": the fast stand-in (planar velocity servos); "go2": the MJX Go2 (settings in
    # [go2]; it walks under its trained policy, an error without one, unless [go2] controller =
    # "gait" names the hand-built trot controller).
    body: str = "kinematic"
    go2: Go2Config = field(default_factory=Go2Config)
    remote: RemoteServersConfig = field(default_factory=RemoteServersConfig)
    # The surrogate's fitted parameters, one by one, for ablations (unset: the shipped fit).
    surrogate: SurrogateOverrides = field(default_factory=SurrogateOverrides)
    # Real-log replays (`rtnav logs replay --config FILE`, benchmarks/bench_real_logs.py): where
    # a revisit's candidates come from (place recognition + the prior's nearest), what they are
    # registered as (the scan onto anchor submaps) and the relocalisation confidence; `rtnav
    # logs replay --former` is the rule before them.
    log_relocalisation: RelocalisationConfig = field(default_factory=RelocalisationConfig)

    def __post_init__(self) -> None:
        if self.policy not in POLICIES:
            raise ValueError(f"unknown policy {self.policy!r}; choose from {', '.join(POLICIES)}")
        if self.policy == "remote" and not self.remote.servers:
            raise ValueError("policy 'remote' needs servers (--servers or [remote] servers)")
        if self.body not in BODIES:
            raise ValueError(f"unknown body {self.body!r}; choose from {', '.join(BODIES)}")
        if self.cohort not in COHORTS:
            raise ValueError(f"unknown cohort {self.cohort!r}; choose from {', '.join(COHORTS)}")
        if self.episodes < 1:
            raise ValueError(f"episodes must be >= 1, got {self.episodes}")
        if self.cohort_pilots < 1:
            raise ValueError(f"cohort_pilots must be >= 1, got {self.cohort_pilots}")
        if self.rules not in PRESETS:
            raise ValueError(f"unknown rules {self.rules!r}; choose from {', '.join(PRESETS)}")
        # Frozen: the preset is resolved into the row names once, here (idempotent).
        object.__setattr__(
            self, "configurations", apply_preset(tuple(self.configurations), self.rules)
        )

    def to_dict(self) -> dict:
        return _plain(dataclasses.asdict(self))


def _plain(x):
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_plain(v) for v in x]
    return x


def _replace(obj, values: dict, where: str):
    """A copy of dataclass obj with values (nested tables recurse); unknown keys raise."""
    names = {f.name: f for f in dataclasses.fields(obj)}
    hints = _hints(type(obj))
    changes = {}
    for key, value in values.items():
        if key not in names:
            raise ValueError(f"unknown setting {where}{key!r}; known: {', '.join(names)}")
        current = getattr(obj, key)
        if dataclasses.is_dataclass(current):
            if not isinstance(value, dict):
                raise ValueError(f"setting {where}{key} must be a table")
            changes[key] = _replace(current, value, f"{where}{key}.")
        else:
            changes[key] = _typed(current, value, f"{where}{key}", hints.get(key))
    return dataclasses.replace(obj, **changes)


def _hints(cls) -> dict:
    """The field annotations of a dataclass, resolved ({} where they cannot be)."""
    try:
        return typing.get_type_hints(cls)
    except Exception:  # an annotation naming what its module does not import: no hints
        return {}


_SCALARS = (bool, int, float, str)


def _element_hints(hint, n: int, name: str) -> list:
    """The annotated type of each of n list elements (None: not known), for a
    tuple[X, ...] or tuple[X, Y] annotation; a fixed-length tuple checks the length."""
    if typing.get_origin(hint) is not tuple:
        return [None] * n
    args = typing.get_args(hint)
    if len(args) == 2 and args[1] is Ellipsis:
        return [args[0]] * n
    if args and args != ((),):
        if n != len(args):
            raise ValueError(f"setting {name} must be a list of {len(args)} values, got {n}")
        return list(args)
    return [None] * n


def _sample(hint):
    """A default-like value of an annotated type (what _typed compares against), or None."""
    if hint in _SCALARS:
        return hint()
    if typing.get_origin(hint) is tuple:
        return ()
    return None


def _typed(current, value, name: str, hint=None):
    """value as the type of the default `current` (list elements each, as the field's
    annotation `hint` or the default's elements say); ValueError naming the setting, and the
    element, otherwise (a TOML string is never read as a bool or a number)."""
    if value is None and type(None) in typing.get_args(hint):
        return None  # an optional setting left unset (a settings dict, never TOML, holds None)
    if current is None:
        # An optional setting (X | None) that is given must be an X.
        given = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(given) == 1 and _sample(given[0]) is not None:
            return _typed(_sample(given[0]), value, name, given[0])
        return value
    kind = type(current)
    if isinstance(current, tuple):
        if not isinstance(value, list | tuple):
            raise ValueError(f"setting {name} must be a list, got {value!r}")
        # Each element as its annotated type, else as the default's elements are.
        hints = _element_hints(hint, len(value), name)
        like = [_sample(h) if h is not None else current[min(i, len(current) - 1)] if current
                else None for i, h in enumerate(hints)]  # fmt: skip
        return tuple(
            _typed(c, v, f"{name}[{i}]", h)
            for i, (c, v, h) in enumerate(zip(like, value, hints, strict=True))
        )
    if isinstance(current, bool):
        ok = isinstance(value, bool)
    elif isinstance(current, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif isinstance(current, float):
        ok = isinstance(value, int | float) and not isinstance(value, bool)
    elif isinstance(current, str):
        ok = isinstance(value, str)
    else:
        return value
    if not ok:
        raise ValueError(f"setting {name} must be {kind.__name__}, got {value!r}")
    return kind(value)


def _merged(base: dict, over: dict) -> dict:
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merged(out[key], value)
        else:
            out[key] = value
    return out


def load(path: Path | None = None, overrides: dict | None = None) -> EvalSettings:
    """Defaults <- TOML file at path <- overrides, merged before anything is validated (a
    file's value that only the command line completes is no error); ValueError names the
    setting that is wrong."""
    data = {}
    if path is not None:
        try:
            data = tomllib.loads(Path(path).read_bytes().decode("utf-8"))  # TOML is UTF-8
        except UnicodeDecodeError as err:
            raise ValueError(
                f"{path}: not a UTF-8 text file (byte {err.start} is {err.object[err.start]:#04x})"
            ) from None
        except tomllib.TOMLDecodeError as err:
            raise ValueError(f"{path}: not valid TOML ({err})") from None
        except OSError as err:
            raise ValueError(f"{path}: cannot read the settings file ({err.strerror})") from None
    if overrides:
        data = _merged(data, {k: v for k, v in overrides.items() if v is not None})
    return _replace(EvalSettings(), data, "")
