"""What a run's settings name, built: the engine (body, reliability model, the components'
settings) and the policy (the embedded surrogate, the oracle expert, or a pool of external VLA
servers; a host policy gets RGB frames rendered for it when it needs them).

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

        return SurrogatePolicy()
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
    feature schema: a checkpoint trained on other features raises a ValueError)."""
    from rtnav.reliability.checkpoint import load_reliability, online_model
    from rtnav.reliability.guard import HeuristicReliability
    from rtnav.tracking.tracker_features import decision_schema

    schema = decision_schema(settings.tracker)
    if settings.reliability == "default":
        return online_model(schema)
    if settings.reliability == "heuristic":
        return HeuristicReliability()
    return load_reliability(Path(settings.reliability), schema)


def make_engine(settings: EvalSettings, policy, runner: RunnerConfig | None = None) -> Engine:
    """The runner's engine for these settings with the given policy (settings.body)."""
    from rtnav.envs.bodies.kinematic import KinematicBody

    if settings.body == "go2":
        from rtnav.envs.bodies.go2_body import Go2Body

        body = Go2Body(settings.go2)
    else:
        body = KinematicBody(settings.kinematic)
    return Engine(
        body=body,
        policy=policy,
        lidar=settings.lidar,
        protocol=settings.protocol,
        memory=settings.memory,
        tracker=settings.tracker,
        runner=runner or settings.runner,
        reliability=reliability_model(settings),
        interfaces=settings.interfaces,
        oracle=settings.oracle,
    )
