"""A/B of a run-wide setting: two `rtnav eval` runs of the same episodes, the second with the
setting changed (a setting that is not a per-row rule cannot share one run).

    rtnav eval --episodes 32 --configs online_ours --out runs/ab_place_off
    rtnav eval --episodes 32 --configs online_ours \\
        --config examples/tracker/recovery_place.toml --out runs/ab_place_on
    python -m benchmarks.bench_settings_ab --base runs/ab_place_off --other runs/ab_place_on \\
        --out benchmarks/results/recovery_place_ab_cpu.json

Per shared configuration: the paired Return SR (rtnav.reproduce.ablations: exact McNemar on
the episodes whose Outbound succeeded in both runs, 95 % bootstrap interval), and per run the
decision figures of benchmarks.bench_belief (authorised fraction, override correctness,
registrations per decision) with the Return decisions that ran a recovery registration (more
registrations than the tracking call's two candidates with every tracking seed). The settings
that differ, both runs' wall time from their manifests and the environment are recorded.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from benchmarks.bench_belief import _tables, decision_figures
from benchmarks.common import environment, write_result


def recovery_decisions(steps: dict, name: str, tracking_registrations: int) -> dict:
    """Return decisions of `name` and those with more registrations than tracking alone."""
    sel = (steps["leg"] == "return") & (steps["configuration"] == name)
    reg = np.asarray(steps["registrations"][sel])
    return {
        "return_decisions": int(sel.sum()),
        "recovery_decisions": int((reg > tracking_registrations).sum()),
        "registrations": int(reg.sum()),
    }


def _seconds(root: Path) -> float | None:
    batches = json.loads((root / "manifest.json").read_text())["batches"].values()
    secs = [b.get("seconds") for b in batches]
    return None if not secs or None in secs else float(sum(secs))


def main(argv: list[str] | None = None) -> dict:
    from rtnav.reproduce import ablations
    from rtnav.tracking.tracker_config import DEFAULT_TRACKER

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", type=Path, required=True, help="run without the change")
    ap.add_argument("--other", type=Path, required=True, help="run with the change")
    ap.add_argument("--out", type=Path, required=True, help="result JSON")
    args = ap.parse_args(argv)
    record = ablations.compare(args.base, [args.other], gap=None)
    (ab,) = record["ablations"]
    # A tracking call registers 2 candidates with at most the paper's 24 seeds.
    tracking = 2 * DEFAULT_TRACKER.tracking_yaw_seeds
    runs = {}
    for label, root in (("base", args.base), ("other", args.other)):
        _, steps = _tables(root)
        names = [r["a"] for r in ab["rows"]]
        runs[label] = {
            "run": str(root), "wall_s": _seconds(root),
            "rows": {n: {**decision_figures(steps, n),
                         **recovery_decisions(steps, n, tracking)} for n in names},
        }  # fmt: skip
    result = {
        "benchmark": "settings_ab", "changed": ab["changed"], "stand_ins": ab["stand_ins"],
        "paired": ab["rows"],
        "runs": runs, "environment": environment(),
    }  # fmt: skip
    write_result(args.out, result)
    return result


if __name__ == "__main__":
    main()
