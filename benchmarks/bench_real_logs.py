"""Route-memory relocalisation on real 2-D LiDAR logs (CARMEN, corrected poses).

    python -m benchmarks.bench_real_logs --data-dir DIR   # DIR holds <name>-corrected.log.gz

Each log is replayed as a route (`rtnav.logs.replay`: anchors every 1.0 m, revisits within
1.0 m and >= 60 s later, the tracker's recovery registration from an odometry prior). The
three corrected logs record their corrected pose as odometry, so the prior is the corrected
pose plus the documented random-walk drift (`rtnav.envs.lidar_logs.drift`) times a scale: the
headline scale (1.0 by default) gets the full summary (`rtnav.logs.summary`: per direction,
success within 0.3 m / 5 deg, error quantiles, the relocalisation confidence's AUROC / Brier /
ECE and reliability diagram, raw and Platt re-calibrated on the held-out time half, the
reliability models' heads) and a picture; every scale of --drift-scales gets a short row
(the prior's quality decides much of the outcome, so the sweep is part of the result).
The relocalisation rule is the replay's default (`rtnav.tracking.relocalisation`: place
recognition + the prior's nearest anchors, the scan onto anchor submaps, the agreement
confidence); the former rule (the prior's 28 nearest, anchors onto the scan, the tracker's
confidence) is replayed beside it at each scale of --former-scales on the same logs and drift
seeds, the A/B of the result ("former_sweep", and "former_summary" at the headline scale).
Models: the heuristic stand-in always (labelled as such), plus each --model
'module:attribute[:argument]' (e.g. a trained model's loader and its checkpoint path), by
default the bundled ones (BUNDLED).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

from benchmarks.common import environment, write_result
from rtnav.compile_cache import enable_compilation_cache
from rtnav.envs.lidar_logs.carmen import read_carmen
from rtnav.envs.lidar_logs.drift import DriftConfig
from rtnav.logs.outputs import config_dict, load_model
from rtnav.logs.replay import DEFAULT_REPLAY, replay_log
from rtnav.logs.summary import summarise
from rtnav.reliability.guard import HeuristicReliability
from rtnav.tracking.relocalisation import FORMER_RELOCALISATION

LOGS = ("intel", "aces", "infinite-corridor")
LOG_MODELS = ("rtnav.reliability.checkpoint:load_log_reliability",)
"""The bundled simulated-log reliability model, the one the AUROC target is set for."""
BUNDLED = (
    "rtnav.reliability.checkpoint:load_log_reliability",
    "rtnav.reliability.checkpoint:load_default_reliability",
)
"""Models scored when no --model is given: the simulated-log model (trained on simulated
logs under the log sensor) and the tracker's default model (trained on tracking decisions)."""
ROOT = Path(__file__).resolve().parents[1]


def _sweep_row(summary: dict, scale: float, seconds: float) -> dict:
    row = {"drift_scale": scale, "seconds": round(seconds, 1)}
    for d, e in summary["directions"].items():
        row[d] = dict(
            revisits=e["revisits"], success_rate=e["success_rate"],
            relocalised_rate=e["relocalised_rate"], error_t_p50_m=e["error_t_m"]["p50"],
            prior_error_t_p50_m=e["prior_error_t_m"]["p50"],
            window_hit_rate=e["window_hit_rate"],
            confidence_auroc=e["confidence"]["raw"]["auroc"],
        )  # fmt: skip
    return row


def _met(value, floor: float) -> dict:
    return dict(value=value, met=None if value is None else value >= floor)


def _targets(logs: dict, models: list[str], headline: float) -> dict:
    """The issue's targets per log: same-direction success >= 0.99 at drift x1 and >= 0.95 at
    x2, reverse >= 0.50 at x1 (intel, aces), the relocalisation confidence's AUROC (bad vs good
    relocalisation, all revisits) >= 0.85 at the headline drift, the simulated-log model's
    (LOG_MODELS) bearing AUROC >= 0.85 there, and each other model's bearing AUROC."""
    out = {}
    for name, entry in logs.items():
        by_scale = {r["drift_scale"]: r for r in entry["sweep"]}
        for scale, floor in ((1.0, 0.99), (2.0, 0.95)):
            if scale in by_scale:
                out[f"{name}_same_success_x{scale:g}_ge_{floor}"] = _met(
                    by_scale[scale]["same"]["success_rate"], floor
                )
        if 1.0 in by_scale and name in ("intel", "aces"):
            out[f"{name}_reverse_success_x1_ge_0.5"] = _met(
                by_scale[1.0]["reverse"]["success_rate"], 0.5
            )
        summary = entry.get("summary")
        if summary:
            auc = summary["directions"]["all"]["confidence"]["raw"]["auroc"]
            out[f"{name}_confidence_auroc_x{headline:g}_ge_0.85"] = _met(auc, 0.85)
            for m in models:
                auc = summary["directions"]["all"]["models"][m]["bearing"]["raw"]["auroc"]
                if m in LOG_MODELS:  # the target is the simulated-log model's
                    out[f"{name}_{m}_bearing_auroc_x{headline:g}_ge_0.85"] = _met(auc, 0.85)
                else:  # reported beside it, no target
                    out[f"{name}_{m}_bearing_auroc_x{headline:g}"] = dict(value=auc)
    return out


def _bundled(spec: str) -> bool:
    from rtnav.reliability import checkpoint as lr

    path = lr.LOG_CHECKPOINT if spec.endswith("load_log_reliability") else lr.DEFAULT_CHECKPOINT
    return path.is_dir()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--data-dir",
        required=True,
        help="folder of the CARMEN logs, <name>-corrected.log.gz (intel, aces, infinite-corridor "
        "of the public Radish/CARMEN collection)",
    )
    ap.add_argument("--logs", default=",".join(LOGS), help="names: <name>-corrected.log.gz")
    ap.add_argument("--drift-scales", default="0,0.25,0.5,1,2")
    ap.add_argument("--headline", type=float, default=1.0, help="drift scale of the summary")
    ap.add_argument("--seed", type=int, default=0, help="seed of the random-walk drift")
    ap.add_argument(
        "--model", action="append", default=[],
        help="module:attribute[:arg] (repeatable; default: the bundled models)",
    )  # fmt: skip
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/real_logs.json"))
    ap.add_argument("--figures", default=str(ROOT / "benchmarks/results/real_logs"))
    ap.add_argument("--progress", action="store_true")
    ap.add_argument(
        "--former-scales", default="1,2",
        help="drift scales replayed with the former rule too (the A/B; empty: none)",
    )  # fmt: skip
    ap.add_argument("--window", default=DEFAULT_REPLAY.window, help="nearest or sequence")
    ap.add_argument(
        "--nearest", type=int, default=DEFAULT_REPLAY.nearest, help="candidates of nearest"
    )
    args = ap.parse_args()
    enable_compilation_cache()
    scales = sorted({float(s) for s in args.drift_scales.split(",")} | {args.headline})
    former_scales = {float(s) for s in args.former_scales.split(",") if s.strip()}
    models = {"heuristic_standin": HeuristicReliability()}
    specs = args.model or [s for s in BUNDLED if _bundled(s)]
    models.update({spec: load_model(spec) for spec in specs})
    env = environment()
    t_all = time.perf_counter()
    logs = {}
    names = [n.strip() for n in args.logs.split(",") if n.strip()]
    for name in names:
        path = Path(args.data_dir) / f"{name}-corrected.log.gz"
        log = read_carmen(path)
        entry = {"file": path.name, "sweep": [], "former_sweep": []}
        runs = [(scale, False) for scale in scales]
        runs += [(scale, True) for scale in sorted(former_scales)]
        for scale, former in runs:
            cfg = replace(
                DEFAULT_REPLAY,
                drift=DriftConfig(scale=scale, seed=args.seed),
                window=args.window,
                nearest=args.nearest,
            )
            if former:
                cfg = replace(cfg, relocalisation=FORMER_RELOCALISATION)
                t0 = time.perf_counter()
                result = replay_log(log, cfg, progress=args.progress)
                took = time.perf_counter() - t0
                headline = scale == args.headline
                summary = summarise(result, models if headline else None)
                entry["former_sweep"].append(_sweep_row(summary, scale, took))
                if headline:
                    entry["former_summary"] = summary
                    entry["former_config"] = config_dict(cfg)
                same = summary["directions"]["same"]["success_rate"]
                print(f"{name} drift x{scale} (former rule): {took:.1f} s, same {same}", flush=True)
                continue
            t0 = time.perf_counter()
            result = replay_log(log, cfg, progress=args.progress)
            took = time.perf_counter() - t0
            headline = scale == args.headline
            summary = summarise(result, models if headline else None)
            entry["sweep"].append(_sweep_row(summary, scale, took))
            print(f"{name} drift x{scale}: {took:.1f} s, same-direction success "
                  f"{summary['directions']['same']['success_rate']}", flush=True)  # fmt: skip
            if headline:
                entry["summary"] = summary
                entry["config"] = config_dict(cfg)
                if args.figures:
                    from rtnav.envs.lidar_logs.sensor import scan_points, sensor_config
                    from rtnav.logs.picture import anchor_map, draw_replay

                    pts, msk = scan_points(log, sensor_config(log, max_range=cfg.max_range))
                    png = draw_replay(result, Path(args.figures) / f"{name}.png",
                                      anchor_map(result, pts, msk))  # fmt: skip
                    entry["figure"] = (
                        str(png.relative_to(ROOT)) if png.is_relative_to(ROOT) else str(png)
                    )
        logs[name] = entry
        result = dict(
            benchmark="real_logs",
            environment=env,
            headline_drift_scale=args.headline,
            drift_scales=scales,
            former_drift_scales=sorted(former_scales),
            models={k: getattr(m, "name", k) for k, m in models.items()},
            logs=logs,
            targets=_targets(logs, [m for m in models if m != "heuristic_standin"], args.headline),
            seconds=round(time.perf_counter() - t_all, 1),
            complete=len(logs) == len(names),
        )
        # Written after every log (complete: false until the last), so a cut-off run keeps
        # the logs it finished.
        path = write_result(args.out, result)
    print(f"wrote {path} in {result['seconds']} s")


if __name__ == "__main__":
    main()
