"""The bookkeeping of distributed runs, without Ray: batches and shards, staged batches and
their commit into a run directory, per-node policy pools."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rtnav.distributed import shards as plan
from rtnav.distributed.driver import settle_staged
from rtnav.distributed.staging import (
    attempts,
    commit_staged,
    record_attempt,
    stage_batch,
    staged_batches,
    staged_dir,
)
from rtnav.distributed.worker import PolicySpec, WorkSpec, node_settings
from rtnav.evaluation.results import RunDir


def _tables(batch: int, n: int = 3):
    """Episode and decision columns of a fake batch (values derived from the batch index)."""
    eps = {
        "batch": np.full(n, batch, np.int64),
        "episode_id": np.arange(n) + 10 * batch,
        "configuration": np.array(["full_oracle"] * n),
        "return_distance": np.linspace(0.5, 2.5, n) + batch,
        "infrastructure_failure": np.zeros(n, bool),
    }
    steps = {"batch": np.full(2 * n, batch, np.int64), "x": np.arange(2 * n, dtype=np.float32)}
    return eps, steps


def test_batches_are_cut_like_the_runner_and_shards_skip_finished_batches():
    episodes = list(range(10))
    cut = plan.batches(episodes, 3)
    assert cut == [[0, 1, 2], [3, 4, 5], [6, 7, 8], [9]]
    assert plan.batch_count(10, 3) == 4
    shards = plan.plan_shards(4, 2, finished=set())
    assert [(s.index, s.batches) for s in shards] == [(0, (0, 1)), (1, (2, 3))]
    # A rerun with batches 0, 1 and 3 done runs shard 1 for batch 2 only.
    shards = plan.plan_shards(4, 2, finished={0, 1, 3})
    assert [(s.index, s.batches) for s in shards] == [(1, (2,))]
    assert plan.plan_shards(4, 1, finished={0, 1, 2, 3}) == []
    with pytest.raises(ValueError, match="batches_per_shard"):
        plan.plan_shards(4, 0, set())


def test_a_batch_is_staged_once_and_a_second_copy_is_dropped(tmp_path):
    eps, steps = _tables(2)
    assert stage_batch(tmp_path, 2, eps, steps, {"episodes": 3})
    other = dict(eps, return_distance=eps["return_distance"] + 100.0)
    assert not stage_batch(tmp_path, 2, other, steps, {"episodes": 3})
    # A writer killed mid-way leaves only a hidden temporary folder: not a staged batch.
    (tmp_path / "staged" / ".batch-00005.dead.tmp").mkdir()
    assert staged_batches(tmp_path) == [2]
    import pyarrow.parquet as pq

    kept = pq.read_table(staged_dir(tmp_path, 2) / "episodes.parquet").column("return_distance")
    np.testing.assert_array_equal(kept.to_numpy(), eps["return_distance"])
    assert list((tmp_path / "staged").glob(".batch-00002*")) == []


def test_committed_batches_are_the_files_a_local_run_writes(tmp_path):
    local = RunDir(tmp_path / "local", {"run": 1}, resume=False)
    staged = RunDir(tmp_path / "dist", {"run": 1}, resume=False)
    for batch in (0, 1):
        eps, steps = _tables(batch)
        local.commit_batch(batch, eps, steps, {"episodes": 3})
        stage_batch(staged.root, batch, eps, steps, {"episodes": 3, "node": "n1", "shard": 0})
        commit_staged(staged, batch)
    assert staged_batches(staged.root) == []
    a, b = local.episode_table(), staged.episode_table()
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    for k, v in local.step_table().items():
        np.testing.assert_array_equal(v, staged.step_table()[k], err_msg=k)
    manifest = json.loads((staged.root / "manifest.json").read_text())
    assert manifest == json.loads((local.root / "manifest.json").read_text())


def test_settling_commits_orphans_and_drops_copies_of_clean_batches(tmp_path):
    run_dir = RunDir(tmp_path, {"run": 1}, resume=False)
    eps0, steps0 = _tables(0)
    run_dir.commit_batch(0, eps0, steps0, {"episodes": 3})
    # Batch 0 staged again (committed, then the driver died before unstaging); batch 1 staged
    # by a worker whose driver died before committing it.
    stage_batch(run_dir.root, 0, eps0, steps0, {"episodes": 3})
    eps1, steps1 = _tables(1)
    stage_batch(run_dir.root, 1, eps1, steps1, {"episodes": 3})
    resumed = RunDir(tmp_path, {"run": 1}, resume=True)
    assert settle_staged(resumed) == [1]
    assert resumed.clean() == {0, 1}
    assert staged_batches(resumed.root) == []
    assert json.loads((tmp_path / "manifest.json").read_text())["batches"]["0"]["attempt"] == 0
    np.testing.assert_array_equal(
        resumed.episode_table()["episode_id"],
        np.concatenate([eps0["episode_id"], eps1["episode_id"]]),
    )


def test_attempt_records_count_the_tries_of_a_shard(tmp_path):
    record_attempt(tmp_path, 3, "node-a", 11)
    record_attempt(tmp_path, 3, "node-b", 12)
    record_attempt(tmp_path, 4, "node-a", 13)
    assert [r["node"] for r in attempts(tmp_path, 3)] == ["node-a", "node-b"]
    assert attempts(tmp_path, 9) == []


def test_each_node_gets_its_own_policy_servers():
    spec = PolicySpec.parse("n1=127.0.0.1:5000+127.0.0.1:5001; 10.0.0.2=gpu2:54321; *=gpu9:1")
    assert spec.servers_for(("n1", "10.0.0.1"), ()) == ("127.0.0.1:5000", "127.0.0.1:5001")
    assert spec.servers_for(("n7", "10.0.0.2"), ()) == ("gpu2:54321",)
    assert spec.servers_for(("n8", "10.0.0.3"), ()) == ("gpu9:1",)
    assert PolicySpec().servers_for(("n1",), ("a:1",)) == ("a:1",)
    with pytest.raises(ValueError, match="NODE="):
        PolicySpec.parse("n1=")
    from rtnav.settings import load

    base = load(None, {"policy": "remote", "remote": {"servers": ("shared:1",)}}).to_dict()
    work = WorkSpec(base, "/tmp/run", policy=spec)
    assert node_settings(work, ("n1",)).remote.servers == ("127.0.0.1:5000", "127.0.0.1:5001")
    assert node_settings(WorkSpec(base, "/tmp/run"), ("n1",)).remote.servers == ("shared:1",)
    # Everything but the servers is the run's.
    assert node_settings(work, ("n1",)).to_dict() | {"remote": None} == base | {"remote": None}
