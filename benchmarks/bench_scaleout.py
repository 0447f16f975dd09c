"""Scale-out of round-trip evaluation: episode-configurations per minute with the rows of a
batch split over 1, 2, 4 local devices (rtnav.evaluation.sharding) and with batches spread over 1,
2 Ray workers on this host (rtnav.distributed), as ratios to one device / one worker.

    python -m benchmarks.bench_scaleout --devices 1,2,4 --workers 1,2

Devices: each count runs in a child process (on a CPU host with
XLA_FLAGS=--xla_force_host_platform_device_count=N, so the CPU is split into N devices): one
warm-up batch (compiling), then `--batches` timed batches. Workers: a local Ray instance with
`num_cpus=W`; a warm-up round of W shards (each worker compiles, or loads the compilation cache
the device runs filled), then W x `--batches` timed shards of one batch each; the timed figure
is the driver's wall time for them (task start, result staging and commit included).
On a GPU host the device counts must not exceed the GPUs and each worker takes one GPU.
A count may be listed twice (--devices 1,2,4,1) to bracket drift in the host's load; each leg
records the 1-minute load average at its start and end.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from importlib import metadata
from pathlib import Path

from benchmarks.common import environment, parse_ints, write_result


def _settings(args):
    from rtnav import settings as settings_mod

    s = settings_mod.load(
        args.config,
        {
            "policy": args.policy,
            "configurations": tuple(args.configs.split(",")),
            "family": "office",
        },
    )
    return replace(s, runner=replace(s.runner, batch_episodes=args.episodes))


def _pool(s, batches: int, offset: int = 0):
    from rtnav.evaluation.episode_pool import episode_pool

    n = s.runner.batch_episodes
    pool, scenes = episode_pool(s.family, n * (offset + batches), s.seed)
    return pool[n * offset :], scenes


def child(args) -> dict:
    """One device count, in this process (XLA_FLAGS set by the parent)."""
    import jax

    from rtnav.build import make_engine, make_policy
    from rtnav.compile_cache import enable_compilation_cache
    from rtnav.evaluation.configurations import resolve
    from rtnav.evaluation.runner import run_batch
    from rtnav.evaluation.sharding import RowPlacement

    enable_compilation_cache()
    s = _settings(args)
    engine = make_engine(s, make_policy(s.policy, s))
    engine.placement = RowPlacement.local(args.child)
    configs = resolve(list(s.configurations))
    pool, scenes = _pool(s, 1 + args.batches)
    n = s.runner.batch_episodes
    t0 = time.perf_counter()
    run_batch(engine, pool[:n], scenes, configs, 0)
    warm = time.perf_counter() - t0
    timed = []
    for b in range(1, 1 + args.batches):
        t0 = time.perf_counter()
        run_batch(engine, pool[n * b : n * (b + 1)], scenes, configs, b)
        timed.append(time.perf_counter() - t0)
    rate = n * len(configs) * args.batches / (sum(timed) / 60.0)
    # Compiled variants of the leg blocks: more than one per block means batches retraced.
    fns = [f for f in engine._blocks.values()] + [f for _, f in engine._placed.values()]
    return {
        "devices": args.child,
        "visible_devices": jax.device_count(),
        "warmup_batch_s": warm,
        "timed_batch_s": timed,
        "episode_configurations_per_minute": rate,
        "block_variants": [f._cache_size() for f in fns],
    }


def device_leg(args, count: int) -> dict:
    env = dict(os.environ)
    if count > 1 and not args.gpu:
        env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={count}"
    cmd = [sys.executable, "-m", "benchmarks.bench_scaleout", "--child", str(count)]
    cmd += _common_args(args)
    load = os.getloadavg()[0]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"device leg {count} failed:\n{proc.stderr[-4000:]}")
    return {**json.loads(proc.stdout.strip().splitlines()[-1]), "load_1min": [load, *_load()]}


def _load() -> list[float]:
    return [os.getloadavg()[0]]


def _common_args(args) -> list[str]:
    out = ["--episodes", str(args.episodes), "--batches", str(args.batches)]
    out += ["--configs", args.configs, "--policy", args.policy]
    return out + (["--config", str(args.config)] if args.config else [])


def worker_leg(args, workers: int) -> dict:
    import ray

    from rtnav.distributed.driver import run_distributed
    from rtnav.evaluation.results import RunDir

    s = _settings(args)
    n = s.runner.batch_episodes
    c = len(s.configurations)
    load = os.getloadavg()[0]
    ray.init(num_cpus=workers, include_dashboard=False)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            figures = {}
            for phase, offset, count in (("warmup", 0, workers), ("timed", workers, None)):
                count = count or workers * args.batches
                pool, scenes = _pool(s, count, offset)
                run_dir = RunDir(Path(tmp) / phase, {"bench": phase}, resume=False)
                t0 = time.perf_counter()
                report = run_distributed(run_dir, s, pool, scenes, address="local")
                seconds = time.perf_counter() - t0
                figures[phase] = {
                    "batches": count,
                    "seconds": seconds,
                    "episode_configurations_per_minute": n * c * count / (seconds / 60.0),
                    "nodes": sorted(set(report.nodes.values())),
                }
    finally:
        ray.shutdown()
    return {"workers": workers, **figures, "load_1min": [load, *_load()]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--devices", default="1,2,4", help="device counts (comma-separated)")
    ap.add_argument("--workers", default="1,2", help="Ray worker counts (comma-separated)")
    ap.add_argument("--episodes", type=int, default=4, help="episodes per batch")
    ap.add_argument("--batches", type=int, default=2, help="timed batches (per worker)")
    ap.add_argument("--configs", default="language_only,full_oracle")
    ap.add_argument("--policy", default="oracle_expert")
    ap.add_argument("--config", type=Path, default=None, help="TOML settings file")
    ap.add_argument("--gpu", action="store_true", help="device counts are real GPUs")
    ap.add_argument("--out", default=None, help="JSON path (default results/scaleout_<backend>)")
    ap.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child is not None:
        print(json.dumps(child(args)))
        return
    env = environment()
    devices = [device_leg(args, d) for d in parse_ints(args.devices)]
    workers = [worker_leg(args, w) for w in parse_ints(args.workers)]
    base_d = devices[0]["episode_configurations_per_minute"]
    for d in devices:
        d["ratio_to_first"] = d["episode_configurations_per_minute"] / base_d
    base_w = workers[0]["timed"]["episode_configurations_per_minute"] if workers else 1.0
    for w in workers:
        w["ratio_to_first"] = w["timed"]["episode_configurations_per_minute"] / base_w
    try:
        ray_version = metadata.version("ray")
    except metadata.PackageNotFoundError:
        ray_version = None
    result = {
        "benchmark": "scaleout",
        "settings": {
            "episodes_per_batch": args.episodes,
            "timed_batches": args.batches,
            "configurations": args.configs.split(","),
            "policy": args.policy,
            "config_file": str(args.config) if args.config else None,
        },
        "devices": devices,
        "ray_workers": workers,
        "ray": ray_version,
        "environment": env,
    }
    out = args.out or f"benchmarks/results/scaleout_{env['backend']}.json"
    write_result(out, result)
    for d in devices:
        print(f"{d['devices']} devices: {d['episode_configurations_per_minute']:.1f} ep-cfg/min "
              f"(x{d['ratio_to_first']:.2f})")  # fmt: skip
    for w in workers:
        print(f"{w['workers']} Ray workers: {w['timed']['episode_configurations_per_minute']:.1f} "
              f"ep-cfg/min (x{w['ratio_to_first']:.2f})")  # fmt: skip
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
