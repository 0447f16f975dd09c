"""The driver of a distributed evaluation (`rtnav eval --ray ADDRESS`).

    run_distributed(run_dir, settings, episodes, scenes, address="auto")

1. Batches staged by an earlier run but not committed (the driver died) are committed now;
   staged copies of batches the manifest already holds clean are dropped.
2. The batches not clean in the RunDir manifest are grouped into shards (rtnav.distributed.shards);
   shards with nothing left are skipped, so a rerun does only what is missing.
3. Each shard is one Ray task: on a GPU cluster `num_gpus=devices or 1` (a fresh process per
   task, Ray's default for GPU tasks, so CUDA_VISIBLE_DEVICES holds for JAX), otherwise
   `num_cpus=1`. `max_retries` is Ray's own retry of a task whose worker process or node died;
   an exception raised by the shard itself (a configuration error, say) is not retried.
4. As each shard finishes, the driver commits its staged batches into the RunDir: the same
   episodes/steps Parquet files and manifest entries a local run writes, so table1, `--resume`
   and every reader work unchanged (a local run can resume a distributed one and back).

`shards.json` in the run directory is the shard manifest: per shard its batches, whether all
are committed, the nodes that ran it and the number of attempts (from the attempt records of
rtnav.distributed.staging).

Addresses: "local" starts a Ray instance on this machine for the run (and stops it after);
"auto" joins the cluster `ray start` runs here; "ray://host:10001" or "host:6379" join a
remote one. Every node needs rtnav installed and the run directory on a shared file system.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from rtnav.distributed import shards as plan
from rtnav.distributed.staging import (
    attempts,
    commit_staged,
    drop_staged,
    staged_batches,
)
from rtnav.distributed.worker import PolicySpec, WorkSpec, run_shard
from rtnav.evaluation.results import RunDir, write_json

SHARD_MANIFEST = "shards.json"


class ShardsFailed(RuntimeError):
    """Some shards failed after Ray's retries; every other shard's batches are committed."""


@dataclass
class DistributedReport:
    """What one call ran: shards submitted, batches committed, failures (shard -> error)."""

    shards: int = 0
    committed: list[int] = field(default_factory=list)
    failed: dict[int, str] = field(default_factory=dict)
    nodes: dict[int, str] = field(default_factory=dict)


def connect(address: str, runtime_env: dict | None = None) -> bool:
    """Join (or for "local" start) Ray; False when this process was connected already."""
    try:
        import ray
    except ImportError as err:
        raise ValueError('--ray needs Ray: pip install -e ".[distributed]"') from err
    if ray.is_initialized():
        return False
    kwargs: dict = {"runtime_env": runtime_env} if runtime_env else {}
    if address == "local":
        ray.init(include_dashboard=False, **kwargs)
    else:
        ray.init(address=address, **kwargs)
    return True


def shard_options(devices: int | None, max_retries: int) -> dict:
    """Ray task options of one shard on the connected cluster (GPU if it has any)."""
    import ray

    if ray.cluster_resources().get("GPU", 0) > 0:
        return {"num_gpus": devices or 1, "max_calls": 1, "max_retries": max_retries}
    return {"num_cpus": 1, "max_retries": max_retries}


def _shard_task(spec: WorkSpec, shard: int, batches: list, scenes: dict) -> dict:
    return run_shard(spec, shard, batches, scenes)


def settle_staged(run_dir: RunDir) -> list[int]:
    """Commit batches staged but not yet committed clean; drop staged copies of clean ones.
    Returns the batches committed."""
    clean = run_dir.clean()
    committed = []
    for index in staged_batches(run_dir.root):
        if index in clean:
            drop_staged(run_dir.root, index)
        else:
            commit_staged(run_dir, index)
            committed.append(index)
    return committed


def _shard_manifest(run_dir: RunDir, n_batches: int, per_shard: int, report) -> None:
    clean = run_dir.clean()
    shards = {}
    for k in range(-(-n_batches // per_shard)):
        members = list(range(k * per_shard, min((k + 1) * per_shard, n_batches)))
        records = attempts(run_dir.root, k)
        shards[str(k)] = {
            "batches": members,
            "done": all(i in clean for i in members),
            "attempts": len(records),
            "nodes": sorted({r["node"] for r in records}),
            **({"error": report.failed[k]} if k in report.failed else {}),
        }
    write_json(run_dir.root / SHARD_MANIFEST, {"batches_per_shard": per_shard, "shards": shards})


def run_distributed(
    run_dir: RunDir,
    settings,
    episodes: list,
    scenes: dict,
    *,
    address: str = "auto",
    devices: int | None = None,
    batches_per_shard: int = 1,
    max_retries: int = 3,
    policy: PolicySpec | None = None,
    runtime_env: dict | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> DistributedReport:
    """Evaluate `episodes` (the run's pool; scenes by seed) on a Ray cluster into `run_dir`
    (module docstring). settings: the run's EvalSettings. devices: local devices each shard
    splits its batches over (GPUs per task on a GPU cluster). progress(done, total) is called
    as shards finish. Raises ShardsFailed after committing everything else if a shard
    failed for good."""
    import ray

    report = DistributedReport()
    cut = plan.batches(episodes, settings.runner.batch_episodes)
    report.committed += settle_staged(run_dir)
    shards = plan.plan_shards(len(cut), batches_per_shard, run_dir.clean())
    started = False
    try:
        if shards:
            started = connect(address, runtime_env)
            task = ray.remote(**shard_options(devices, max_retries))(_shard_task)
            out = str(Path(run_dir.root).resolve())
            spec = WorkSpec(settings.to_dict(), out, devices, policy or PolicySpec())
            scenes_ref = ray.put(scenes)
            pending = {
                task.remote(spec, s.index, [(i, cut[i]) for i in s.batches], scenes_ref): s
                for s in shards
            }
            report.shards = len(pending)
            try:
                while pending:
                    (ref,), _ = ray.wait(list(pending), num_returns=1)
                    shard = pending.pop(ref)
                    try:
                        info = ray.get(ref)
                    except Exception as err:  # retries exhausted, or the shard raised
                        report.failed[shard.index] = f"{type(err).__name__}: {err}"
                    else:
                        report.nodes[shard.index] = info["node"]
                        done = set(staged_batches(run_dir.root))
                        for index in shard.batches:
                            if index in done:
                                commit_staged(run_dir, index)
                                report.committed.append(index)
                    _shard_manifest(run_dir, len(cut), batches_per_shard, report)
                    if progress is not None:
                        progress(report.shards - len(pending), report.shards)
            except BaseException:
                for ref in pending:
                    ray.cancel(ref, force=True)
                raise
    finally:
        _shard_manifest(run_dir, len(cut), batches_per_shard, report)
        if started:
            ray.shutdown()
    if report.failed:
        lines = "; ".join(f"shard {k}: {v.splitlines()[0]}" for k, v in report.failed.items())
        raise ShardsFailed(
            f"{len(report.failed)} shard(s) failed after {max_retries} retries ({lines}); the "
            "other shards are saved: rerun with --resume to run only what is missing"
        )
    return report


def eval_on_ray(
    settings,
    resolved: dict,
    episodes: list,
    scenes: dict,
    out: Path,
    resume: bool,
    *,
    address: str,
    devices: int | None = None,
    batches_per_shard: int = 1,
    node_servers: str | None = None,
) -> RunDir:
    """`rtnav eval --ray ADDRESS`: the run directory (the resolved config of a local run, so
    either can resume the other) filled by run_distributed. A shard that failed for good is
    reported on stderr and its batches stay unsaved (`rtnav eval` then writes the tables of
    the rest and exits 3)."""
    import sys

    from tqdm import tqdm

    from rtnav import build

    pools = PolicySpec.parse(node_servers or "")
    resolved = dict(resolved, reliability_model=build.reliability_model(settings).name)
    run_dir = RunDir(out, resolved, resume)
    bar = tqdm(unit="shard", desc="eval (ray)")

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.n = done
        bar.refresh()

    try:
        run_distributed(
            run_dir,
            settings,
            episodes,
            scenes,
            address=address,
            devices=devices,
            batches_per_shard=batches_per_shard,
            policy=pools,
            progress=progress,
        )
    except ShardsFailed as err:
        print(f"rtnav: {err}", file=sys.stderr)
    finally:
        bar.close()
    return run_dir
