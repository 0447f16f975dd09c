"""What a shard task runs on its worker (plain Python; rtnav.distributed.driver wraps it in a
Ray task).

A worker gets data only: the run's settings as a plain dict (EvalSettings.to_dict()), the
shard's episodes and the scenes, the run directory's path, and a PolicySpec. It builds its own
engine and policy from them, so nothing live (a compiled function, a policy holding sockets to
its servers) ever crosses a process boundary. Each finished batch is staged at once
(rtnav.distributed.staging), so a retried shard resumes after its last staged batch.

Host policies (policy "remote") talk to a pool of servers. `PolicySpec.pools` gives each node
its own pool, keyed by the node's Ray node id, IP address or host name ("*" for the rest);
without it every worker uses `[remote] servers` as written, resolved on the worker:
"127.0.0.1:PORT" endpoints are then each host's own servers.
"""

from __future__ import annotations

import dataclasses
import json
import os
import socket
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from rtnav.distributed.staging import record_attempt, stage_batch, staged_dir

ANY_NODE = "*"


@dataclass(frozen=True)
class PolicySpec:
    """Per-node policy servers of a multi-host run: pools: (node, endpoints) pairs, node a
    Ray node id, an IP address, a host name, or "*" for every other node."""

    pools: tuple[tuple[str, tuple[str, ...]], ...] = ()

    def servers_for(self, node: Sequence[str], default: tuple[str, ...]) -> tuple[str, ...]:
        """The endpoints of the worker whose node is known by the names `node` (most specific
        first): the first pool naming one of them, else "*", else `default`."""
        table = dict(self.pools)
        for name in (*node, ANY_NODE):
            if name in table:
                return tuple(table[name])
        return tuple(default)

    @classmethod
    def parse(cls, text: str) -> PolicySpec:
        """From "NODE=host:port+host:port;NODE2=..." (NODE as in `pools`)."""
        pools = []
        for item in filter(None, (x.strip() for x in text.split(";"))):
            node, sep, servers = item.partition("=")
            endpoints = tuple(s.strip() for s in servers.split("+") if s.strip())
            if not sep or not node.strip() or not endpoints:
                raise ValueError(f"node pool {item!r}: expected NODE=host:port[+host:port...]")
            pools.append((node.strip(), endpoints))
        return cls(tuple(pools))


@dataclass(frozen=True)
class WorkSpec:
    """Everything a shard task needs besides its episodes: settings (EvalSettings.to_dict()),
    out (the shared run directory), devices (local devices a batch is split over; None: all
    the task sees), policy (per-node server pools)."""

    settings: dict
    out: str
    devices: int | None = None
    policy: PolicySpec = PolicySpec()

    def key(self) -> str:
        return json.dumps([self.settings, self.devices, self.policy.pools], sort_keys=True)


def node_names() -> tuple[str, ...]:
    """This worker's node, most specific name first: Ray node id (inside Ray), IP address,
    host name."""
    names: list[str] = []
    try:
        import ray

        if ray.is_initialized():
            names += [ray.get_runtime_context().get_node_id(), ray.util.get_node_ip_address()]
    except ImportError:
        pass
    host = socket.gethostname()
    try:
        names.append(socket.gethostbyname(host))
    except OSError:
        pass
    return tuple(dict.fromkeys([*names, host]))


def node_settings(spec: WorkSpec, node: Sequence[str]):
    """The EvalSettings of a worker on `node` (node_names()): the run's, with that node's
    policy servers."""
    from rtnav import settings as settings_mod

    s = settings_mod.load(None, spec.settings)
    remote = getattr(s, "remote", None)
    if remote is not None and spec.policy.pools:
        servers = spec.policy.servers_for(node, tuple(remote.servers))
        s = dataclasses.replace(s, remote=dataclasses.replace(remote, servers=servers))
    return s


def build_policy(spec: WorkSpec, node: Sequence[str]):
    """(settings, policy) of a worker on `node`: the policy made here, from the spec."""
    from rtnav.build import make_policy

    s = node_settings(spec, node)
    return s, make_policy(s.policy, s)


# Engines of jittable policies, kept across the shards a reused worker process runs (their
# compiled steps are the expensive part); host policies hold connections and are built per
# shard.
_ENGINES: dict = {}


def _engine(spec: WorkSpec, node: Sequence[str]):
    from rtnav import build
    from rtnav.build import frame_provider
    from rtnav.evaluation.sharding import RowPlacement

    cached = _ENGINES.get(spec.key())
    if cached is not None:
        return cached, False
    s, policy = build_policy(spec, node)
    engine = build.make_engine(s, policy)
    engine.frames = frame_provider(policy)
    engine.placement = RowPlacement.local(spec.devices)
    if policy.jittable:
        _ENGINES[spec.key()] = engine
    return engine, not policy.jittable


def run_shard(spec: WorkSpec, shard: int, batches: list[tuple[int, list]], scenes: dict) -> dict:
    """Run one shard: batches: (batch index, its episodes) pairs; each batch already staged
    (by an earlier attempt) is skipped, each new one staged when it finishes. Returns what
    ran where: {"shard", "node", "pid", "ran", "skipped", "seconds"}."""
    from rtnav.compile_cache import enable_compilation_cache
    from rtnav.evaluation.configurations import resolve
    from rtnav.evaluation.runner import run_batch

    tic = time.perf_counter()
    names, pid = node_names(), os.getpid()
    node = names[0]
    root = Path(spec.out)
    record_attempt(root, shard, node, pid)
    enable_compilation_cache()
    configs = resolve(list(spec.settings["configurations"]))
    ran, skipped = [], []
    todo = [(i, eps) for i, eps in batches if not staged_dir(root, i).is_dir()]
    skipped = [i for i, _ in batches if staged_dir(root, i).is_dir()]
    if todo:
        engine, owned = _engine(spec, names)
        try:
            for index, episodes in todo:
                eps, steps = run_batch(engine, episodes, scenes, configs, index)
                info = {"episodes": len(episodes), "node": node, "shard": shard}
                if stage_batch(root, index, eps, steps, info):
                    ran.append(index)
                else:
                    skipped.append(index)
        finally:
            if owned:
                for closing in (engine.policy, engine.frames):
                    if hasattr(closing, "close"):
                        closing.close()
    return {
        "shard": shard,
        "node": node,
        "pid": pid,
        "ran": ran,
        "skipped": sorted(skipped),
        "seconds": time.perf_counter() - tic,
    }
