"""The temporal route belief against the paper's online tracker (issue targets), from a run.

    rtnav eval --configs full_oracle,online,online_belief --episodes 16 --out runs/belief
    python -m benchmarks.bench_belief --run runs/belief --cost-batch 16

(`--run` repeated pools several runs, e.g. one per seed: the figures below over all their
Returns, each run's figures under `per_run`.) From the run's tables, per configuration
(Return decisions only):
- authorised: share of Return decisions whose hint was shown (relocalisation gate and guard
  passed; the hint and the arbiter share that authorisation);
- overrides and their correctness (with a Clopper-Pearson 95 % interval): is the
  replacement (the estimated bearing's class) in the true directional class of the estimated
  target's true bearing (the paper's post-hoc check, `true_bearing`), and, stricter, of the
  target by true progress (`true_target_bearing`: a wrong anchor index counts against the
  override); also the check on the executed `kind` as rtnav.evaluation.table1 prints it (stuck
  recovery or the verifier may replace an override after it);
- anchor-index error: estimated target minus the target by true progress (median of |err|,
  share of 0); bearing error: |estimated - true bearing| to the target where the index is
  right and the target is beyond the arbiter's 0.35 m (median, 90th percentile, degrees);
- SR_ret|out (Table I) and its gap to full_oracle (paired McNemar p on the common Outbound,
  the discordant counts and a Wald 95 % interval of the paired difference).
Then the per-decision cost on this machine: the paper-style tracker's and the belief
tracker's jitted decision on the same synthetic batch (paper defaults: K = 64 anchors of 512
points, 16 ICP iterations), median wall time of `--reps` calls after a warm-up, and the
registrations (candidate x seed) each costs; and, once per Return, the belief's measurement of
the memory's edges (rtnav.tracking.edge_refinement) on that batch.
Results: benchmarks/results/belief_<backend>.json.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from benchmarks.common import environment, write_result

TARGETS = {
    "authorised_fraction_min": 0.85,
    "override_correct_min": 0.98,
    "median_anchor_index_error": 0,
    "sr_gap_to_full_oracle_max": 0.05,
    "cost_ratio_max": 2.0,
}
"""The issue's targets (cost: on the GPU; this script measures the machine it runs on)."""


def _tables(root: Path) -> tuple[dict, dict]:
    from rtnav.evaluation.results import read_tables

    batches = sorted(int(p.stem.split("-")[1]) for p in (root / "episodes").glob("*.parquet"))
    if not batches:
        raise SystemExit(f"{root}: no finished batches (run rtnav eval --out {root} first)")
    return read_tables(root / "episodes", batches), read_tables(root / "steps", batches)


def decision_figures(steps: dict, name: str) -> dict:
    """Per-configuration figures of the decision table's Return rows."""
    from rtnav.interfaces.arbiter import DEFAULT_ARBITER, override_agrees
    from rtnav.policies.actions import bearing_class
    from rtnav.reason_codes import Reason

    sel = (steps["leg"] == "return") & (steps["configuration"] == name)
    n = int(sel.sum())
    if n == 0:
        return {"return_decisions": 0}
    shown = steps["hint_reason"][sel] == int(Reason.HINT_SHOWN)
    over = steps["overridden"][sel].astype(bool)
    # The override's replacement is the estimated bearing's class (action_arbiter: `desired`);
    # the executed `kind` may differ when stuck recovery or the verifier acted after it.
    replacement = np.asarray(bearing_class(steps["bearing"][sel], DEFAULT_ARBITER.forward_deg))
    agree = np.asarray(override_agrees(replacement, steps["true_bearing"][sel]))
    executed = np.asarray(override_agrees(steps["kind"][sel], steps["true_bearing"][sel]))
    out = {
        "return_decisions": n,
        "authorised_fraction": float(shown.mean()),
        "hint_withheld_low_confidence": float(
            (steps["hint_reason"][sel] == int(Reason.HINT_WITHHELD_LOW_CONFIDENCE)).mean()
        ),
        "hint_withheld_guard": float(
            (steps["hint_reason"][sel] == int(Reason.HINT_WITHHELD_GUARD)).mean()
        ),
        "overrides": int(over.sum()),
        "override_correct": float((agree & over).sum() / over.sum()) if over.any() else None,
        "override_correct_executed_kind": (
            float((executed & over).sum() / over.sum()) if over.any() else None
        ),
    }
    if over.any():
        from scipy.stats import binomtest

        ci = binomtest(int((agree & over).sum()), int(over.sum())).proportion_ci(0.95)
        out["override_correct_ci95"] = [float(ci.low), float(ci.high)]  # Clopper-Pearson
    if "true_target_bearing" in steps:
        strict = np.asarray(override_agrees(replacement, steps["true_target_bearing"][sel]))
        out["override_correct_true_target"] = (
            float((strict & over).sum() / over.sum()) if over.any() else None
        )
    if "true_anchor_index" in steps:
        err = steps["anchor_index"][sel].astype(int) - steps["true_anchor_index"][sel].astype(int)
        out["anchor_index_error_median_abs"] = float(np.median(np.abs(err)))
        out["anchor_index_error_zero_fraction"] = float((err == 0).mean())
        out["anchor_index_error_mean"] = float(err.mean())
        out["anchor_index_error_ahead_fraction"] = float((err < 0).mean())  # lead: target ahead
    if "true_anchor_index" in steps and "true_distance" in steps:
        # The estimate's own geometry where its target is the true one and arbitration acts.
        right = (steps["anchor_index"][sel] == steps["true_anchor_index"][sel]) & (
            steps["true_distance"][sel] > DEFAULT_ARBITER.min_target_distance
        )
        d = steps["bearing"][sel][right] - steps["true_bearing"][sel][right]
        err = np.degrees(np.abs(np.angle(np.exp(1j * d))))
        if err.size:
            out["bearing_error_deg_median"] = float(np.median(err))
            out["bearing_error_deg_q90"] = float(np.quantile(err, 0.9))
    if "belief_gate" in steps and np.isfinite(steps["belief_gate"][sel]).any():
        out["belief_gate_fraction"] = float(np.nanmean(steps["belief_gate"][sel]))
        out["belief_mode_mass_median"] = float(np.nanmedian(steps["belief_mode_mass"][sel]))
        out["belief_multimodal_fraction"] = float(np.nanmean(steps["belief_modes"][sel] > 1))
    out["registrations_per_decision"] = float(steps["registrations"][sel].mean())
    return out


def pooled(tables: list[tuple[dict, dict]]) -> tuple[dict, dict]:
    """Several runs' (episode, decision) tables as one, episode ids made unique per run (run
    i's ids + i x 10^7) so pairs stay within a run's common Outbound."""

    def cat(parts: list[dict]) -> dict:
        parts = [
            {**t, "episode_id": t["episode_id"].astype(np.int64) + i * 10**7}
            for i, t in enumerate(parts)
        ]
        return {
            k: np.concatenate([t[k] for t in parts]) for k in set.intersection(*map(set, parts))
        }

    return cat([e for e, _ in tables]), cat([s for _, s in tables])


def run_figures(episodes: dict, steps: dict) -> dict:
    """Table I rows and decision figures of every configuration in a run's tables (or in
    several runs' tables `pooled`: every run's Returns counted once, pairs within each run)."""
    from rtnav.evaluation import metrics
    from rtnav.evaluation.table1 import table_one

    names = list(dict.fromkeys(episodes["configuration"].tolist()))
    rows = {r["configuration"]: r for r in table_one(episodes, names)}
    out = {}
    for name in names:
        r = rows[name]
        out[name] = {
            "outbound": r["outbound"],
            "episodes": r["episodes"],
            "sr": r["sr"],
            "ar": r["ar"],
            "successes": r["successes"],
            **decision_figures(steps, name),
        }
    if "full_oracle" in out:
        ref = episodes["configuration"] == "full_oracle"
        order_ref = np.argsort(episodes["episode_id"][ref])
        for name in names:
            if name == "full_oracle":
                continue
            sel = episodes["configuration"] == name
            order = np.argsort(episodes["episode_id"][sel])
            if not np.array_equal(
                episodes["episode_id"][ref][order_ref], episodes["episode_id"][sel][order]
            ):
                continue
            test = metrics.paired_return_test(
                episodes["outbound_success"][ref][order_ref].astype(bool),
                episodes["return_success"][ref][order_ref].astype(bool),
                episodes["outbound_success"][sel][order].astype(bool),
                episodes["return_success"][sel][order].astype(bool),
            )
            out[name]["sr_gap_to_full_oracle"] = out["full_oracle"]["sr"] - out[name]["sr"]
            out[name]["p_vs_full_oracle"] = test.p_value
            out[name]["paired_vs_full_oracle"] = {
                "returns": test.n,
                "full_oracle_only": test.only_a,
                "this_only": test.only_b,
                "gap_ci95": paired_gap_ci(test.only_a, test.only_b, test.n),
            }
    return out


def paired_gap_ci(only_ref: int, only_this: int, n: int, z: float = 1.96) -> list[float] | None:
    """Wald 95 % interval of the paired SR difference (reference minus this) from the
    discordant counts of n pairs: (b - c) / n +- z sqrt(b + c - (b - c)^2 / n) / n."""
    if n == 0:
        return None
    d = (only_ref - only_this) / n
    half = z * np.sqrt(max(only_ref + only_this - (only_ref - only_this) ** 2 / n, 0.0)) / n
    return [float(d - half), float(d + half)]


OFFICE_ANCHORS = (9, 21)
"""Anchors per memory of the synthetic rows, [lo, hi): the office benchmark's Returns start
from 9-20 recorded anchors (median 15; seed 1, 41 Returns) of the 64 slots."""


def _synthetic(batch: int, seed: int, anchors: tuple[int, int] = OFFICE_ANCHORS):
    """A batch of Return rows: memories of a straight-and-turning walk through random boxes
    (K = 64 slots, anchors [lo, hi) of 512 points each), odometry a little past the last
    anchor, and the scan of the current pose (the same point cloud at the anchor nearest it,
    jittered)."""
    import jax.numpy as jnp

    from rtnav.memory import odometry
    from rtnav.memory import route_memory as rm

    rng = np.random.default_rng(seed)
    cfg = rm.MemoryConfig()
    k, p = cfg.capacity, cfg.points
    mem = rm.init_memory(batch, cfg)
    count = rng.integers(*anchors, size=batch).astype(np.int32)
    yaw = np.cumsum(rng.normal(0, 0.15, size=(batch, k)), axis=1)
    step = np.stack([np.cos(yaw), np.sin(yaw)], -1)
    xy = np.concatenate([np.zeros((batch, 1, 2)), np.cumsum(step[:, :-1], axis=1)], axis=1)
    pose = np.concatenate([xy, yaw[..., None]], -1).astype(np.float32)
    cum = np.arange(k, dtype=np.float32)[None].repeat(batch, 0)
    pts = rng.uniform(-6, 6, size=(batch, k, p, 2)).astype(np.float32)
    valid = np.arange(k)[None] < count[:, None]
    mem = mem.replace(
        pose=jnp.asarray(pose), true_pose=jnp.asarray(pose), cumdist=jnp.asarray(cum),
        count=jnp.asarray(count), points=jnp.asarray(pts),
        mask=jnp.asarray(np.broadcast_to(valid[..., None], (batch, k, p)).copy()),
    )  # fmt: skip
    here = count - 3
    scan = pts[np.arange(batch), here] + rng.normal(0, 0.02, size=(batch, p, 2)).astype(np.float32)
    odom = odometry.init_odometry(batch)
    odom = odom.replace(
        pose=jnp.asarray(pose[np.arange(batch), here]),
        distance=jnp.asarray(cum[np.arange(batch), here]),
    )
    return mem, odom, jnp.asarray(scan), jnp.ones((batch, p), bool), count


def decision_cost(
    batch: int, reps: int, seed: int = 0, anchors: tuple[int, int] = OFFICE_ANCHORS
) -> dict:
    """Median seconds per jitted decision of both trackers on the same synthetic batch."""
    import jax
    import jax.numpy as jnp

    from rtnav.tracking import belief_tracker, edge_refinement
    from rtnav.tracking import paper_tracker as route_tracker
    from rtnav.tracking.tracker_config import DEFAULT_TRACKER

    mem, odom, scan, mask, count = _synthetic(batch, seed, anchors)
    rows = jnp.ones((batch,), bool)
    state = route_tracker.init_tracker(mem, odom, rows, DEFAULT_TRACKER)
    # Both trackers mid-route: the state at the anchor the odometry is near.
    here = jnp.asarray(count - 3)
    state = state.replace(current=here)
    state = state.replace(
        belief=state.belief.replace(
            log_prob=jnp.where(
                jnp.arange(mem.capacity)[None] == here[:, None], 0.0, -jnp.inf
            ).astype(jnp.float32)
        )
    )
    # Mid-route: the belief rows' edges were measured at their first decision (timed below).
    state = state.replace(anchors_refined=rows)
    trackers = (("paper_tracker", route_tracker.track), ("belief_tracker", belief_tracker.track))
    out = {"batch": batch, "anchors_per_row": [int(count.min()), int(count.max())]}
    for phase, st in (("tracking", state), ("recovery", state.replace(fail_streak=rows * 99))):
        got = {}
        for name, fn in trackers:
            step = jax.jit(lambda s, m, o, p, k, fn=fn: fn(s, m, o, p, k, DEFAULT_TRACKER))
            args = (st, mem, odom, scan, mask)
            got[name] = _timed(step, args, reps)
            est = step(*args)[1]
            got[name]["registrations_per_row"] = float(np.mean(np.asarray(est.registrations)))
        got["ratio_belief_to_paper"] = (
            got["belief_tracker"]["median_s"] / got["paper_tracker"]["median_s"]
        )
        out[phase] = got
    out["edge_refinement"] = _timed(
        jax.jit(lambda m: edge_refinement.refine(m, DEFAULT_TRACKER).pose), (mem,), reps
    )
    out["edge_refinement"]["registrations_per_row"] = float(
        np.mean(np.asarray(edge_refinement.registrations(mem.count, DEFAULT_TRACKER)))
    )
    return out


def amortised_ratio(cost: dict, decisions_per_return: float) -> dict:
    """The belief tracker's tracking cost with its once-per-Return edge measurement spread over
    the run's mean Return decisions, over the paper tracker's tracking cost."""
    track = cost["tracking"]
    per = track["belief_tracker"]["median_s"] + (
        cost["edge_refinement"]["median_s"] / decisions_per_return
    )
    return {
        "decisions_per_return": decisions_per_return,
        "belief_s_per_decision": per,
        "ratio_belief_to_paper": per / track["paper_tracker"]["median_s"],
    }


def _timed(fn, args: tuple, reps: int) -> dict:
    """First-call and median seconds of fn(*args) (blocked on its output)."""
    import jax

    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return {"first_call_s": first, "median_s": float(np.median(times)), "times_s": times}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--run",
        action="append",
        default=[],
        help="run directory of rtnav eval (omit: cost only); repeat it to pool several runs "
        "(e.g. one per seed): every configuration's figures over all their Returns",
    )
    ap.add_argument(
        "--cost-batch", type=int, default=16, help="rows of the cost benchmark (0: skip)"
    )
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument(
        "--anchors",
        default=f"{OFFICE_ANCHORS[0]}:{OFFICE_ANCHORS[1]}",
        help="recorded anchors per synthetic memory, LO:HI (HI exclusive, at most 64) "
        "[default: the office benchmark's]",
    )
    ap.add_argument("--out", default=None, help="JSON path (default results/belief_<backend>.json)")
    args = ap.parse_args()
    try:
        lo, hi = (int(v) for v in args.anchors.split(":"))
    except ValueError:
        ap.error(f"--anchors must be LO:HI, got {args.anchors!r}")
    if not 2 <= lo < hi <= 65:
        ap.error(f"--anchors needs 2 <= LO < HI <= 65, got {args.anchors!r}")
    env = environment()
    result: dict = {"benchmark": "belief", "targets": TARGETS}
    if args.run:
        import json

        roots = [Path(r) for r in args.run]
        configs = {}
        for root in roots:
            cfg = root / "config.json"
            configs[str(root)] = json.loads(cfg.read_text()) if cfg.exists() else None
        if len(roots) == 1:
            result["run"], result["run_config"] = str(roots[0]), configs[str(roots[0])]
        else:
            result["runs"], result["run_configs"] = [str(r) for r in roots], configs
        tables = [_tables(root) for root in roots]
        if len(roots) > 1:
            result["per_run"] = {
                str(r): run_figures(*t) for r, t in zip(roots, tables, strict=True)
            }
        result["configurations"] = run_figures(*pooled(tables))
    if args.cost_batch > 0:
        result["decision_cost"] = decision_cost(args.cost_batch, args.reps, anchors=(lo, hi))
        belief = result.get("configurations", {}).get("online_belief")
        if belief and belief.get("outbound"):
            result["decision_cost"]["amortised"] = amortised_ratio(
                result["decision_cost"], belief["return_decisions"] / belief["outbound"]
            )
    result["environment"] = env
    backend = "cpu" if env["backend"] == "cpu" else "gpu"
    out = args.out or Path(__file__).parent / "results" / f"belief_{backend}.json"
    print(write_result(out, result))


if __name__ == "__main__":
    main()
