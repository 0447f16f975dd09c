"""Wall time of the reproduction study from nothing (`rtnav reproduce`): cohorts, the batched
and one-way runs, and the report, with a fresh JAX compilation cache so every compile counts.

    python -m benchmarks.bench_reproduce                 # the full study (the GPU acceptance)
    python -m benchmarks.bench_reproduce --small         # the CPU variant

Writes results/reproduce_<backend>[_small].json: per-phase seconds (study.json's timings), the
report stage, the total, the study's sizes and the environment.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from benchmarks.common import environment, write_result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--small", action="store_true", help="the --small variant")
    ap.add_argument("--episodes", type=int, default=None, help="M-cohort episodes")
    ap.add_argument("--body", default="kinematic")
    ap.add_argument("--keep", default=None, help="study directory to keep (default: temporary)")
    ap.add_argument("--out", default=None, help="JSON path (default results/reproduce_*.json)")
    args = ap.parse_args()
    # A fresh cache directory: the benchmark measures a study from nothing, compiles included.
    cache = tempfile.mkdtemp(prefix="rtnav-jax-")
    os.environ["RTNAV_JAX_CACHE"] = cache
    from rtnav.compile_cache import enable_compilation_cache
    from rtnav.reproduce import run_and_report
    from rtnav.reproduce.bodies import parse_bodies
    from rtnav.reproduce.study_plan import StudyConfig, small

    enable_compilation_cache()
    config = small() if args.small else StudyConfig()
    if args.episodes is not None:
        config = replace(config, episodes=args.episodes)
    if args.small:
        config = replace(config, batch_episodes=config.cohort_size)
    study_dir = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="rtnav-repro-"))
    env = environment()
    tic = time.perf_counter()
    result = run_and_report(config, study_dir, parse_bodies(args.body))
    total = time.perf_counter() - tic
    study = json.loads((study_dir / "study.json").read_text())
    phases = dict(study["timings"])
    phases["report_s"] = total - sum(phases.values())
    backend = env["backend"]
    name = f"reproduce_{backend}{'_small' if args.small else ''}.json"
    path = args.out or Path(__file__).parent / "results" / name
    out = {
        "benchmark": "reproduce",
        "variant": "small" if args.small else "full",
        "total_s": total,
        "phases_s": phases,
        "study": config.to_dict(),
        "configurations_run": [c["name"] for c in study["plan"]["configurations"]]
        + [c["name"] for c in study["plan"]["sweep"]],
        "unavailable": study["plan"]["unavailable"],
        "bodies": study["plan"]["bodies"],
        "report": str(result["written"]["report_md"]),
        "load_average_after": list(os.getloadavg()),
        "environment": env,
    }
    print(json.dumps({"total_s": round(total, 1), "phases_s": phases}, indent=1))
    write_result(path, out)


if __name__ == "__main__":
    main()
