"""Round-trip episode-configurations per minute of the batched runner (paper defaults:
512 points, 24 recovery seeds, 16 ICP iterations), kinematic body, embedded surrogate.

    python -m benchmarks.bench_eval --episodes 16 --configs language_only,...,geometry_only

Times one warm-up batch (compile included) and then `--batches` timed batches of the same
shape, and counts the ICP point pairs the online rows evaluated, to set the measured rate
against the device's brute-force floor. `--compare "A;B;..."` times each group of
configurations that way in turn on the same episodes (each its own compile) and reports CPU
seconds per Return decision of each, e.g. the paper preset against the project's rules:

    python -m benchmarks.bench_eval --compare "online;online:near_seeds=on;online_ours" \
        --batches 2 --out benchmarks/results/paper_preset_cost_cpu.json
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from benchmarks.common import environment, write_result
from rtnav.build import make_engine
from rtnav.compile_cache import enable_compilation_cache
from rtnav.evaluation.configurations import PAPER_TABLE, resolve
from rtnav.evaluation.episode_pool import episode_pool
from rtnav.evaluation.runner import run_batch
from rtnav.kernels.icp_config import resolve_nn_method
from rtnav.policies.surrogate import SurrogatePolicy
from rtnav.settings import EvalSettings


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=16, help="episodes per batch")
    ap.add_argument("--batches", type=int, default=1, help="timed batches after the warm-up")
    ap.add_argument("--configs", default=",".join(PAPER_TABLE))
    ap.add_argument("--family", default="office")
    ap.add_argument("--nn-method", default=None, help="ICP nearest-neighbour search "
                    "(stream, dense, pallas; default: the settings' own)")  # fmt: skip
    ap.add_argument(
        "--compare", default=None, help='groups of --configs separated by ";", timed in turn'
    )
    ap.add_argument("--out", default=None, help="JSON path (default results/eval_<backend>.json)")
    args = ap.parse_args()
    enable_compilation_cache()
    env = environment()
    s = EvalSettings()
    if args.nn_method:
        icp_cfg = replace(s.tracker.icp, nn_method=args.nn_method)
        s = replace(s, tracker=replace(s.tracker, icp=icp_cfg))
    engine = make_engine(s, SurrogatePolicy(), replace(s.runner, batch_episodes=args.episodes))
    pool, scenes = episode_pool(args.family, args.episodes * (1 + args.batches), 0)
    groups = args.compare.split(";") if args.compare else [args.configs]
    variants = [_time_group(engine, s, resolve(g), pool, scenes, args) for g in groups]
    result = {
        "benchmark": "eval",
        "family": args.family,
        "nn_method": resolve_nn_method(s.tracker.icp.nn_method),
        "episodes_per_batch": args.episodes,
        "timed_batches": args.batches,
        **(variants[0] if not args.compare else {"variants": variants}),
        "note": "pairs count P x P per pass (P = capacity); the kernel skips padded points, "
        "so this is an upper bound on the work done; seconds_per_return_decision = the timed "
        "batches' wall time (Outbound, which is the same leg in every variant, and Return) "
        "over their Return decisions",
        "environment": env,
    }
    out = args.out or f"benchmarks/results/eval_{env['backend']}.json"
    write_result(out, result)
    for v in variants:
        print(
            f"{'+'.join(v['configurations'])}: {v['episode_configurations_per_minute']:.1f} "
            f"episode-configurations/min, {v['seconds_per_return_decision'] * 1e3:.1f} ms per "
            f"Return decision (warm-up batch {v['warmup_batch_s']:.0f} s)"
        )
    print(f"wrote {out}")


def _time_group(engine, s: EvalSettings, configs, pool, scenes, args) -> dict:
    """One warm-up batch and args.batches timed batches of `configs` on pool's episodes."""
    per = args.episodes
    t0 = time.perf_counter()
    run_batch(engine, pool[:per], scenes, configs, 0)
    warm = time.perf_counter() - t0
    timed, regs, decisions = [], 0, 0
    for b in range(args.batches):
        t0 = time.perf_counter()
        eps, steps = run_batch(engine, pool[per * (b + 1) : per * (b + 2)], scenes, configs, b + 1)
        timed.append(time.perf_counter() - t0)
        regs += int(steps["registrations"].sum())
        decisions += int((steps["leg"] == "return").sum())
    icp = s.tracker.icp
    p = s.memory.points
    # One registration x seed: (iterations + 1) correspondence passes over P x P pairs.
    pairs = regs * (icp.max_iterations + 1) * p * p
    seconds = float(np.sum(timed))
    return {
        "configurations": [c.name for c in configs],
        "warmup_batch_s": warm,
        "timed_batch_s": timed,
        "episode_configurations_per_minute": per * len(configs) * args.batches / (seconds / 60.0),
        "return_decisions": decisions,
        "seconds_per_return_decision": seconds / max(decisions, 1),
        "icp_seed_registrations": regs,
        "icp_seed_registrations_per_return_decision": regs / max(decisions, 1),
        "icp_point_pairs_upper_bound": pairs,
        "icp_flops_upper_bound": 5 * pairs,
    }


if __name__ == "__main__":
    main()
