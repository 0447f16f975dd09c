"""Reliability model: training time on synthetic rows and offline threshold-sweep time.

Training: `rtnav.train_reliability.fit_model.train` with the default settings (3 grouped
calibration folds + the final fit, each three heads of boosted trees, or with `--model mlp`
an ensemble of three 64-32 MLPs with auxiliary targets and early stopping; Platt, the paper's
threshold rule with 1,000 episode bootstrap resamples) on `--rows` synthetic decisions of
`--features` columns (341 = the tracker's decision feature count), timed end to end in this process
including JIT compilation (the persistent compilation cache is not enabled). Sweep:
`sweep.sweep` over `--triples` threshold triples (a cubic grid) and the same rows, by both of
its methods (the default 3-D cumulative histogram, and the direct row x triple comparison it
falls back to for scattered triples), each timed cold (first call, with any compile) and warm
(median of repeats). Also reported: the held-out
AUROC / ECE of the trained model on the synthetic process (a sanity check of the pipeline,
not a claim about real data). Targets (issue): train <= 120 s on 2 CPU cores for 100k rows;
sweep of 1,000 triples over 100k rows <= 5 s.

    python -m benchmarks.bench_reliability --rows 100000 --features 341 --triples 1000
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import asdict, replace

import numpy as np

from benchmarks.common import environment, write_result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=100_000, help="synthetic decisions")
    ap.add_argument("--features", type=int, default=341, help="feature columns")
    ap.add_argument("--triples", type=int, default=1000, help="threshold triples (a cube)")
    ap.add_argument("--repeats", type=int, default=3, help="warm sweep repeats")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--model", choices=("trees", "mlp"), default=None, help="model kind")
    ap.add_argument("--out", default=None, help="JSON path (default results/reliability_<be>.json)")
    args = ap.parse_args()

    from rtnav.train_reliability.fit_model import default_config, train
    from rtnav.train_reliability.predict import predict_p_bad, predict_reliability
    from rtnav.train_reliability.probability_metrics import head_metrics
    from rtnav.train_reliability.sweep import sweep, threshold_grid
    from rtnav.train_reliability.synthetic import synthetic_rows

    env = environment()
    t0 = time.perf_counter()
    rows = synthetic_rows(args.rows, args.features, seed=args.seed)
    t_data = time.perf_counter() - t0
    config = default_config()
    if args.model is not None:
        config = replace(config, model=args.model)
    t0 = time.perf_counter()
    result = train(rows, config)
    t_train = time.perf_counter() - t0
    held = rows.take(result.test)
    p_held = predict_p_bad(result.model, held.features, rows.schema.names)
    quality = {
        h: {k: head_metrics(p_held[:, i], held.bad[:, i])[k] for k in ("auroc", "ece")}
        for i, h in enumerate(("pose", "bearing", "distance"))
    }
    print(f"train: {t_train:.1f} s on {result.report['rows']['train']} rows", flush=True)

    r_all = predict_reliability(result.model, rows.features, rows.schema.names)
    side = max(1, round(args.triples ** (1 / 3)))
    axis = np.linspace(0.5, 0.95, side)
    grid = threshold_grid(axis, axis, axis)
    timings = {}
    for method in ("histogram", "direct"):
        t0 = time.perf_counter()
        sweep(r_all, rows.bad, grid, method=method)
        cold = time.perf_counter() - t0
        warm = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            sweep(r_all, rows.bad, grid, method=method)
            warm.append(time.perf_counter() - t0)
        timings[method] = {"cold_s": cold, "warm_s": warm, "warm_median_s": statistics.median(warm)}
        print(f"sweep ({method}): {len(grid)} triples x {len(rows)} rows: cold {cold:.3f} s, "
              f"warm {statistics.median(warm):.3f} s", flush=True)  # fmt: skip

    out = args.out or f"benchmarks/results/reliability_{env['backend']}.json"
    write_result(
        out,
        {
            "benchmark": "reliability",
            "what": "train (3 grouped calibration folds + final fit + Platt + threshold rule) "
            "on synthetic rows; vectorised threshold sweep over the same rows",
            "environment": env,
            "rows": len(rows),
            "features": args.features,
            "train_config": config.to_dict(),
            "train": {
                "seconds": t_train,
                "synthetic_data_s": t_data,
                "rows_train": result.report["rows"]["train"],
                "rows_held_out": result.report["rows"]["test"],
                "model": result.report["model"],
                "final_fit": result.report["final_fit"],
                "fold_fits": result.report["fold_fits"],
                "target_s": 120.0,
                "held_out_synthetic": quality,
            },
            "sweep": {
                "triples": len(grid),
                "rows": len(rows),
                "default_method": "histogram",
                **timings,
                "target_s": 5.0,
            },
            "synthetic_process": asdict(rows.schema) | {"names": len(rows.schema.names)},
        },
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
