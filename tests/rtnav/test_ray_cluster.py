"""Distributed evaluation on a real Ray cluster on this host: a head node without CPUs and two
worker nodes of one CPU each, started by the test (ray.cluster_utils.Cluster).

Default: each worker builds its own policy from the spec and asks its own pool of servers.
Slow: `rtnav eval --ray` writes the tables of a local run, and a worker killed mid-shard gets
its shard retried with nothing lost or duplicated."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

ray = pytest.importorskip("ray")

from ray.cluster_utils import Cluster  # noqa: E402
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy  # noqa: E402

from rtnav.distributed.staging import attempts, staged_batches  # noqa: E402
from rtnav.distributed.worker import PolicySpec, WorkSpec  # noqa: E402
from tests.rtnav import scaleout_runs  # noqa: E402
from tests.rtnav.remote_fixtures import ServerProcess  # noqa: E402

# The tasks below are this module's functions: ship them by value (workers need not import
# the tests package).
ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    cache = scaleout_runs.cache_env(tmp_path_factory.getbasetemp())["RTNAV_JAX_CACHE"]
    env = {"RTNAV_JAX_CACHE": cache}
    c = Cluster(
        initialize_head=True,
        head_node_args={"num_cpus": 0, "include_dashboard": False, "env_vars": env},
    )
    nodes = [c.add_node(num_cpus=1, env_vars=env) for _ in range(2)]
    c.wait_for_nodes()
    ray.init(address=c.address)
    yield c, [n.node_id for n in nodes]
    ray.shutdown()
    c.shutdown()


def _ask_servers(spec: WorkSpec):
    """On a worker: build the policy from the spec and ask it for one decision of two rows."""
    import numpy as np

    from rtnav.distributed.worker import build_policy, node_names
    from rtnav.policies.policy import Observation

    b = 2
    z = np.zeros((b,), np.float32)
    path = np.repeat(np.stack([np.linspace(0, 5, 6), np.zeros(6)], -1)[None], b, 0)
    obs = Observation(
        phase=np.zeros((b,), np.int32), leg_step=np.zeros((b,), np.int32),
        instruction_id=np.zeros((b,), np.int32), path=path.astype(np.float32),
        path_mask=np.ones((b, 6), bool), goal=path[:, -1].astype(np.float32),
        pose=np.zeros((b, 3), np.float32), hint_shown=np.zeros((b,), bool),
        hint_direction=np.zeros((b,), np.int32), hint_bearing=z, hint_distance=z,
        hint_remaining=z,
    )  # fmt: skip
    _, policy = build_policy(spec, node_names())
    with policy:
        d = policy.decide(obs, ["walk forward to the door"] * b)
        answered = [policy.config.servers[i] for i in np.asarray(d.server)]
    return node_names()[0], answered, np.asarray(d.infra_failed).tolist()


def test_each_worker_builds_its_own_policy_and_asks_its_own_servers(cluster):
    _, nodes = cluster
    servers = [ServerProcess(), ServerProcess()]
    try:
        from rtnav.settings import load

        settings = load(
            None,
            {"policy": "remote", "remote": {"servers": ("127.0.0.1:9",), "rgb": False}},
        ).to_dict()
        pools = PolicySpec(tuple((n, (s.endpoint,)) for n, s in zip(nodes, servers, strict=True)))
        spec = WorkSpec(settings, out="unused", policy=pools)
        json.dumps([spec.settings, spec.policy.pools])  # plain data: nothing live is shipped
        task = ray.remote(num_cpus=1)(_ask_servers)
        refs = [
            task.options(scheduling_strategy=NodeAffinitySchedulingStrategy(n, soft=False)).remote(
                spec
            )
            for n in nodes
        ]
        got = ray.get(refs, timeout=240)
    finally:
        for s in servers:
            s.close()
    for node, server, (ran_on, answered, failed) in zip(nodes, servers, got, strict=True):
        assert ran_on == node
        assert answered == [server.endpoint] * 2
        assert failed == [False, False]


def _rerun_args(base, out, address):
    return scaleout_runs.eval_args(base, out) + ["--ray", address]


@pytest.mark.slow
def test_ray_run_writes_the_tables_of_a_local_run_and_a_rerun_skips_it(cluster, tmp_path_factory):
    c, _ = cluster
    base = tmp_path_factory.getbasetemp()
    reference = scaleout_runs.reference_run(base)
    out = tmp_path_factory.mktemp("ray") / "run"
    env = scaleout_runs.cache_env(base)
    scaleout_runs.run_cli(_rerun_args(base, out, c.address), env)
    scaleout_runs.assert_same_tables(out, reference)
    shards = json.loads((out / "shards.json").read_text())["shards"]
    assert {k: v["done"] for k, v in shards.items()} == {"0": True, "1": True}
    assert sorted(len(attempts(out, int(k))) for k in shards) == [1, 1]
    # Rerun: every shard finished, nothing is submitted again.
    scaleout_runs.run_cli(_rerun_args(base, out, c.address) + ["--resume"], env)
    assert sorted(len(attempts(out, int(k))) for k in shards) == [1, 1]
    scaleout_runs.assert_same_tables(out, reference)


@pytest.mark.slow
def test_a_worker_killed_mid_shard_is_retried_with_nothing_lost_or_duplicated(
    cluster, tmp_path_factory
):
    c, _ = cluster
    base = tmp_path_factory.getbasetemp()
    reference = scaleout_runs.reference_run(base)
    out = tmp_path_factory.mktemp("ray-kill") / "run"
    driver = subprocess.Popen(
        [sys.executable, "-m", "rtnav.cli.main", *_rerun_args(base, out, c.address)],
        env=scaleout_runs.cache_env(base),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        deadline = time.monotonic() + 300
        while not attempts(out, 1):
            assert driver.poll() is None, driver.stdout.read()
            assert time.monotonic() < deadline, "shard 1 never started"
            time.sleep(0.02)
        victim = attempts(out, 1)[0]["pid"]
        os.kill(victim, signal.SIGKILL)  # a Ray worker process of this test's cluster
        output, _ = driver.communicate(timeout=600)
    finally:
        if driver.poll() is None:
            driver.kill()
    assert driver.returncode == 0, output
    tries = attempts(out, 1)
    assert len(tries) == 2 and tries[0]["pid"] == victim != tries[1]["pid"]
    scaleout_runs.assert_same_tables(out, reference)
    manifest = json.loads((out / "manifest.json").read_text())["batches"]
    assert sorted(manifest) == ["0", "1"]
    assert all(v["attempt"] == 0 for v in manifest.values())  # each committed once
    assert staged_batches(out) == []
    eps, _ = scaleout_runs.tables(out)
    assert len(np.unique(eps["episode_id"])) == len(eps["episode_id"]) == scaleout_runs.EPISODES
    shard = json.loads((out / "shards.json").read_text())["shards"]["1"]
    assert shard["done"] and shard["attempts"] == 2
