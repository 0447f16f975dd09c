"""What a run's settings name, built: the engine (body, reliability model, the components'
settings) and the policy (the embedded surrogate, the oracle expert, or a pool of external VLA
servers; a host policy gets RGB frames rendered for it when it needs them), and the record of
the stand-ins that actually ran (`stand_ins`), written wherever results are read.

rtnav.settings only describes a run; this module turns a description into running parts.
"""

from __future__ import annotations

from pathlib import Path

from rtnav.evaluation.runner import Engine
from rtnav.evaluation.runner_config import RunnerConfig
from rtnav.settings import EvalSettings


def make_policy(name: str, settings: EvalSettings | None = None):
    """A fresh policy by name. "remote" reads settings.remote (servers, protocol, rgb, ...)
    and returns an open RemotePolicy: close it (or use it as a context manager) when done."""
    if name == "surrogate":
        from rtnav.policies.surrogate import SurrogatePolicy

        return SurrogatePolicy(overrides=settings.surrogate if settings is not None else None)
    if name == "oracle_expert":
        from rtnav.policies.oracle_expert import OracleExpert

        return OracleExpert()
    if name == "remote":
        from rtnav.policies.remote.remote_policy import RemotePolicy

        return RemotePolicy(remote_config(settings))
    raise ValueError(f"unknown policy {name!r} (known: surrogate, oracle_expert, remote)")


def remote_config(settings: EvalSettings | None):
    """The RemoteConfig of settings.remote, validated (endpoints, protocol) without connecting:
    `rtnav eval` calls it before building the episode pool so a bad endpoint fails at once."""
    if settings is None:
        raise ValueError("policy 'remote' needs settings (servers, protocol)")
    from rtnav.policies.remote.pool import PoolConfig
    from rtnav.policies.remote.remote_policy import RemoteConfig

    r = settings.remote
    pool = PoolConfig(request_timeout_s=r.request_timeout_s, max_attempts=r.max_attempts)
    return RemoteConfig(servers=r.servers, protocol=r.protocol, pool=pool, needs_rgb=r.rgb)


def frame_provider(policy):
    """The RGB frame provider of a policy that declares `needs_rgb` (None otherwise)."""
    if not getattr(policy, "needs_rgb", False):
        return None
    from rtnav.envs.render import RgbFrames

    return RgbFrames()


def reliability_model(settings: EvalSettings):
    """The ReliabilityModel `settings.reliability` names (checked against the tracker's
    feature schema: a checkpoint trained on other features raises a ValueError). "default" is
    the bundled trained model and nothing else: a missing or unreadable one raises
    CheckpointError (a ValueError); the heuristic stand-in runs only when named."""
    from rtnav.reliability.checkpoint import load_reliability, online_model
    from rtnav.reliability.guard import HeuristicReliability
    from rtnav.tracking.tracker_features import decision_schema

    schema = decision_schema(settings.tracker)
    if settings.reliability == "default":
        return online_model(schema)
    if settings.reliability == "heuristic":
        return HeuristicReliability()
    return load_reliability(Path(settings.reliability), schema)


def reliability_source(settings: EvalSettings) -> str:
    """Where the model of `reliability_model(settings)` comes from, in words."""
    if settings.reliability == "default":
        return "the bundled trained model (rtnav/reliability/reliability_model)"
    if settings.reliability == "heuristic":
        return (
            "the hand-written heuristic stand-in (rtnav.reliability.guard.HeuristicReliability), "
            "not a trained model"
        )
    return f"the checkpoint {Path(settings.reliability).absolute()}"


def make_body(settings: EvalSettings):
    """The body settings.body names. The Go2 walks under its trained locomotion policy unless
    the trot controller is asked for by name ([go2] controller = "gait"); without a policy it
    is a FileNotFoundError naming the fixes, never the trot controller in its place."""
    from rtnav.envs.bodies.kinematic import KinematicBody

    if settings.body != "go2":
        return KinematicBody(settings.kinematic)
    from rtnav.envs.bodies.go2_body import Go2Body

    try:
        return Go2Body(settings.go2)
    except FileNotFoundError as err:
        first = str(err).split(":", 1)[0] if str(err) else "no Go2 locomotion policy"
        raise FileNotFoundError(
            f"body go2 needs a trained locomotion policy ({first}): train one with `rtnav "
            "locomotion train --export envs/go2/policy`, set [go2] policy_dir, or ask for the "
            'hand-built trot controller by name: [go2] controller = "gait"'
        ) from err


def describe_policy(policy) -> dict:
    """{"name", "description", "fitted"} of a built policy (its own attributes: `fitted` is what
    its parameters were fitted to, None when nothing was)."""
    name = getattr(policy, "name", type(policy).__name__)
    return {
        "name": name,
        "description": getattr(policy, "description", name),
        "fitted": getattr(policy, "fitted", None),
    }


def stand_ins(settings: EvalSettings, policy: dict, body, reliability) -> dict:
    """What actually ran, for every place results are read (config.json, summary.json, Table I,
    REPORT.md): the policy (`describe_policy`), the body and its controller as built, and the
    reliability model as loaded (its name and where it came from)."""
    return {
        "policy": {k: policy[k] for k in ("name", "description")},
        "body": {
            "name": body.name,
            "controller": getattr(body, "controller", None),
            "description": getattr(body, "description", body.name),
        },
        "reliability_model": {
            "name": reliability.name,
            "source": reliability_source(settings),
        },
        "fitted": policy["fitted"],
    }


def make_engine(
    settings: EvalSettings,
    policy,
    runner: RunnerConfig | None = None,
    *,
    body=None,
    reliability=None,
) -> Engine:
    """The runner's engine for these settings with the given policy (settings.body), or with
    the body and reliability model already built from them (`make_body`, `reliability_model`)."""
    return Engine(
        body=body if body is not None else make_body(settings),
        policy=policy,
        lidar=settings.lidar,
        protocol=settings.protocol,
        memory=settings.memory,
        tracker=settings.tracker,
        runner=runner or settings.runner,
        reliability=reliability if reliability is not None else reliability_model(settings),
        interfaces=settings.interfaces,
        oracle=settings.oracle,
    )
