"""The policy a run's settings name: the embedded surrogate, the oracle expert, or a pool of
external VLA servers (a host policy; with RGB frames rendered for it when it needs them)."""

from __future__ import annotations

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
