"""A/B of configuration rows on the same episodes: a rule of the paper against its departure
(or ablation), each pair in one run so both Returns start from the same Outbound.

    rtnav eval --configs online,online:defer_accepts=on,online:stuck_commanded=on \\
        --episodes 48 --seed 0 --out runs/ab
    python -m benchmarks.bench_ab --run runs/ab \\
        --pairs "online~online:defer_accepts=on,online~online:stuck_commanded=on" \\
        --out benchmarks/results/paper_rules_ab_cpu.json

Per row: Outbound count, SR and AR of the Return given Outbound, failures that ended on an
executed STOP (`let_through_stops`, the paper's 18 of 22) and the verifier's reason on each
one's last Return decision (which rule let the STOP through), the decision figures of
benchmarks.bench_belief (authorised fraction, override correctness, registrations per
decision); per pair (A = the paper's rule, B = the other): the paired exact McNemar test on
the Returns whose Outbound succeeded, with the discordant counts and a 95 % interval of the SR
difference; the reliability model's AUROC for a bad pose on the row's Return decisions
(reliability_figures). The run's resolved settings and its policy are copied into the result.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from benchmarks.bench_belief import _tables, decision_figures, paired_gap_ci
from benchmarks.common import environment, write_result


def row_figures(episodes: dict, steps: dict, name: str) -> dict:
    from rtnav.evaluation import metrics
    from rtnav.evaluation.table1 import table_one

    (row,) = table_one(episodes, [name])
    sel = episodes["configuration"] == name
    lt = metrics.let_through_stops(
        episodes["outbound_success"][sel].astype(bool),
        episodes["return_success"][sel].astype(bool),
        episodes["return_end_reason"][sel],
        episodes["infrastructure_failure"][sel].astype(bool),
    )
    return {
        "outbound": row["outbound"],
        "episodes": row["episodes"],
        "sr": row["sr"],
        "ar": row["ar"],
        "successes": row["successes"],
        "failed_returns": lt.n_failed,
        "failures_ending_on_a_stop": lt.n_on_stop,
        "failures_ending_on_a_stop_by_verifier_reason": stop_reasons(episodes, steps, name),
        **decision_figures(steps, name),
        **reliability_figures(steps, name),
    }


def stop_reasons(episodes: dict, steps: dict, name: str) -> dict[str, int]:
    """The verifier's reason (name) on the last Return decision of each of the row's failed
    Returns that ended on a STOP (Outbound succeeded, no infrastructure failure)."""
    from rtnav.protocol import END_STOP
    from rtnav.reason_codes import Reason

    sel = episodes["configuration"] == name
    failed = (
        sel
        & episodes["outbound_success"].astype(bool)
        & ~episodes["return_success"].astype(bool)
        & ~episodes["infrastructure_failure"].astype(bool)
        & (episodes["return_end_reason"] == END_STOP)
    )
    wanted = set(episodes["episode_id"][failed].tolist())
    rows = (steps["leg"] == "return") & (steps["configuration"] == name)
    ids, t, reason = steps["episode_id"][rows], steps["t"][rows], steps["verifier_reason"][rows]
    last: dict = {}
    for e, tt, r in zip(ids.tolist(), t.tolist(), reason.tolist(), strict=True):
        if e in wanted and (e not in last or tt >= last[e][0]):
            last[e] = (tt, r)
    counts: dict[str, int] = {}
    for _, r in last.values():
        counts[Reason(int(r)).name] = counts.get(Reason(int(r)).name, 0) + 1
    return dict(sorted(counts.items()))


def reliability_figures(steps: dict, name: str) -> dict:
    """How the reliability model ranks the row's Return route estimates: AUROC of 1 - r_pose
    for a bad pose (|bearing error| > 30 deg or |distance error| > 0.5 m against the
    simulator's truth, train_reliability.labels), over decisions with a finite estimate."""
    from rtnav.reliability.calibration_metrics import auroc
    from rtnav.train_reliability.labels import labels_from_errors

    sel = (steps["leg"] == "return") & (steps["configuration"] == name)
    keys = ("bearing", "true_bearing", "distance", "true_distance", "r_pose")
    cols = {k: np.asarray(steps[k][sel], np.float64) for k in keys}
    ok = np.all([np.isfinite(v) for v in cols.values()], axis=0)
    if not ok.any():
        return {"reliability_rows": 0}
    d = cols["bearing"][ok] - cols["true_bearing"][ok]
    bearing_err = np.degrees(np.abs(np.angle(np.exp(1j * d))))
    bad = labels_from_errors(bearing_err, cols["distance"][ok] - cols["true_distance"][ok])[:, 0]
    return {
        "reliability_rows": int(ok.sum()),
        "bad_pose_fraction": float(bad.mean()),
        "reliability_auroc_bad_pose": auroc(1.0 - cols["r_pose"][ok], bad),
    }


def pair_figures(episodes: dict, a: str, b: str) -> dict:
    from rtnav.evaluation import metrics

    def ordered(name):
        sel = episodes["configuration"] == name
        order = np.argsort(episodes["episode_id"][sel])
        return {k: episodes[k][sel][order] for k in ("episode_id", "outbound_success",
                                                     "return_success")}  # fmt: skip

    ra, rb = ordered(a), ordered(b)
    if not np.array_equal(ra["episode_id"], rb["episode_id"]):
        raise SystemExit(f"rows {a} and {b} do not hold the same episodes")
    test = metrics.paired_return_test(
        ra["outbound_success"].astype(bool), ra["return_success"].astype(bool),
        rb["outbound_success"].astype(bool), rb["return_success"].astype(bool),
    )  # fmt: skip
    return {
        "a": a,
        "b": b,
        "returns": test.n,
        "a_only": test.only_a,
        "b_only": test.only_b,
        "mcnemar_p": test.p_value,
        "sr_gap_a_minus_b_ci95": paired_gap_ci(test.only_a, test.only_b, test.n),
    }


def _pairs(text: str, names: list[str]) -> list[tuple[str, str]]:
    """'A~B,C~D' (A: the paper's rule) -> [(A, B), ...]; names must be rows of the run."""
    out = []
    for item in filter(None, (t.strip() for t in text.split(","))):
        a, sep, b = item.partition("~")
        if not sep or a not in names or b not in names:
            raise SystemExit(f"pair {item!r} is not A~B with both rows in the run ({names})")
        out.append((a, b))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", required=True, help="run directory of rtnav eval")
    ap.add_argument("--pairs", required=True, help="A~B,...: A the paper's rule, B the other")
    ap.add_argument("--out", required=True, help="JSON result")
    ap.add_argument("--note", default="", help="what the pairs measure (kept in the result)")
    args = ap.parse_args()
    root = Path(args.run)
    episodes, steps = _tables(root)
    names = list(dict.fromkeys(episodes["configuration"].tolist()))
    pairs = _pairs(args.pairs, names)
    config = json.loads((root / "config.json").read_text())
    result = {
        "benchmark": "paired A/B of configuration rows",
        "note": args.note,
        "run": str(root),
        "policy": config.get("policy"),
        "body": config.get("body"),
        "settings": config,
        "rows": {n: row_figures(episodes, steps, n) for n in names},
        "pairs": [pair_figures(episodes, a, b) for a, b in pairs],
        "environment": environment(),
    }
    path = write_result(args.out, result)
    for p in result["pairs"]:
        ra, rb = result["rows"][p["a"]], result["rows"][p["b"]]
        print(
            f"{p['a']} vs {p['b']}: SR {ra['sr']:.3f} vs {rb['sr']:.3f} over {p['returns']} "
            f"Returns, discordant {p['a_only']}/{p['b_only']}, p = {p['mcnemar_p']:.3g}; "
            f"failures ending on a STOP {ra['failures_ending_on_a_stop']}/{ra['failed_returns']}"
            f" vs {rb['failures_ending_on_a_stop']}/{rb['failed_returns']}"
        )
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
