"""Table I of a run: per configuration, Outbound count, AR and SR of the Return given Outbound,
and the exact McNemar p-value of Return success against the preceding row (paired on the
episodes whose Outbound succeeded; with the Outbound fork that is every such episode).

Rows that are infrastructure failures (the episode table's `infrastructure_failure`: no policy
server answered) have no navigation outcome: they are left out of every count, rate and test,
and each configuration reports how many it left out (a column shown when any did)."""

from __future__ import annotations

import numpy as np

from rtnav.evaluation import metrics


def table_one(episodes: dict[str, np.ndarray], order: list[str]) -> list[dict]:
    """Rows of Table I in `order` (configuration names) from the episode table columns.

    episodes: counts only rows with a navigation outcome; infrastructure_failures: the rows
    left out (0 when the table has no `infrastructure_failure` column)."""
    rows = []
    prev = None
    infra_all = episodes.get("infrastructure_failure")
    for name in order:
        sel = episodes["configuration"] == name
        if not sel.any():
            continue
        ids = episodes["episode_id"][sel]
        order_ids = np.argsort(ids)
        out = episodes["outbound_success"][sel][order_ids].astype(bool)
        succ = episodes["return_success"][sel][order_ids].astype(bool)
        arr = episodes["return_arrival"][sel][order_ids].astype(bool)
        infra = (
            np.zeros(out.shape, bool)
            if infra_all is None
            else np.asarray(infra_all)[sel][order_ids].astype(bool)
        )
        rg = metrics.return_given_outbound(out, succ & out, arr & out, infra)
        kept_out = out & ~infra
        distances = episodes["return_distance"][sel][order_ids]
        row = {
            "configuration": name,
            "episodes": int((~infra).sum()),
            "outbound": int(kept_out.sum()),
            "ar": rg.ar,
            "sr": rg.sr,
            "successes": rg.n_success,
            "infrastructure_failures": int(infra.sum()),
            "p_vs_previous": float("nan"),
            "median_final_distance": float(np.median(distances[kept_out]))
            if kept_out.any()
            else float("nan"),
        }
        if prev is not None:
            p_out, p_succ, p_ids, p_infra = prev
            if np.array_equal(p_ids, ids[order_ids]):
                test = metrics.paired_return_test(p_out, p_succ, out, succ, p_infra, infra)
                row["p_vs_previous"] = test.p_value
        rows.append(row)
        prev = (out, succ, ids[order_ids], infra)
    return rows


def format_table(rows: list[dict]) -> str:
    """Markdown table of table_one rows (with an infrastructure-failure column when any row
    left some out)."""
    infra = any(r.get("infrastructure_failures", 0) for r in rows)
    extra_head, extra_rule = (" infra. failures (left out) |", "---|") if infra else ("", "")
    lines = [
        "| configuration | Outbound | AR_ret|out (%) | SR_ret|out (%) | p vs previous |"
        + extra_head,
        "|---|---|---|---|---|" + extra_rule,
    ]
    for r in rows:
        p = "-" if np.isnan(r["p_vs_previous"]) else f"{r['p_vs_previous']:.3g}"
        extra = f" {r.get('infrastructure_failures', 0)} |" if infra else ""
        lines.append(
            f"| {r['configuration']} | {r['outbound']}/{r['episodes']} | {100 * r['ar']:.1f} | "
            f"{100 * r['sr']:.1f} ({r['successes']}/{r['outbound']}) | {p} |" + extra
        )
    return "\n".join(lines)


def arbiter_table(steps: dict[str, np.ndarray], configs: list[str]) -> str:
    """The paper's Table II over Return decisions of the arbitrating configurations: arbiter
    reason shares per configuration, then post-hoc override correctness (is each executed
    override in the simulator's true directional class of the target anchor?)."""
    from rtnav.interfaces.arbiter import override_agrees

    ret = steps["leg"] == "return"
    keep = ret & np.isin(steps["configuration"], configs)
    if not keep.any():
        return ""
    table = metrics.reason_table(
        steps["arbiter_reason"][keep], steps["configuration"][keep], family="arbiter"
    )
    lines = [metrics.format_reason_table(table), "", "post-hoc override correctness:"]
    for name in configs:
        sel = keep & (steps["configuration"] == name)
        agrees = np.asarray(override_agrees(steps["kind"][sel], steps["true_bearing"][sel]))
        n, k, share = metrics.override_correctness(steps["overridden"][sel], agrees)
        lines.append(
            f"  {name}: {k}/{n} overrides in the true class"
            + (f" ({100 * share:.1f}%)" if n else "")
        )
    return "\n".join(lines)
