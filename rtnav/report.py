"""Table I of a run: per configuration, Outbound count, AR and SR of the Return given Outbound,
and the exact McNemar p-value of Return success against the preceding row (paired on the
episodes whose Outbound succeeded; with the Outbound fork that is every such episode)."""

from __future__ import annotations

import numpy as np

from rtnav import metrics


def table_one(episodes: dict[str, np.ndarray], order: list[str]) -> list[dict]:
    """Rows of Table I in `order` (configuration names) from the episode table columns."""
    rows = []
    prev = None
    for name in order:
        sel = episodes["configuration"] == name
        if not sel.any():
            continue
        ids = episodes["episode_id"][sel]
        order_ids = np.argsort(ids)
        out = episodes["outbound_success"][sel][order_ids].astype(bool)
        succ = episodes["return_success"][sel][order_ids].astype(bool)
        arr = episodes["return_arrival"][sel][order_ids].astype(bool)
        rg = metrics.return_given_outbound(out, succ & out, arr & out)
        row = {
            "configuration": name,
            "episodes": int(sel.sum()),
            "outbound": int(out.sum()),
            "ar": rg.ar,
            "sr": rg.sr,
            "successes": rg.n_success,
            "p_vs_previous": float("nan"),
            "median_final_distance": float(np.median(episodes["return_distance"][sel][out]))
            if out.any()
            else float("nan"),
        }
        if prev is not None:
            p_out, p_succ, p_ids = prev
            if np.array_equal(p_ids, ids[order_ids]):
                test = metrics.paired_return_test(p_out, p_succ, out, succ)
                row["p_vs_previous"] = test.p_value
        rows.append(row)
        prev = (out, succ, ids[order_ids])
    return rows


def format_table(rows: list[dict]) -> str:
    """Markdown table of table_one rows."""
    lines = [
        "| configuration | Outbound | AR_ret|out (%) | SR_ret|out (%) | p vs previous |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        p = "-" if np.isnan(r["p_vs_previous"]) else f"{r['p_vs_previous']:.3g}"
        lines.append(
            f"| {r['configuration']} | {r['outbound']}/{r['episodes']} | {100 * r['ar']:.1f} | "
            f"{100 * r['sr']:.1f} ({r['successes']}/{r['outbound']}) | {p} |"
        )
    return "\n".join(lines)


def arbiter_table(steps: dict[str, np.ndarray], configs: list[str]) -> str:
    """The paper's Table II over Return decisions of the arbitrating configurations: arbiter
    reason shares per configuration, then post-hoc override correctness (is each executed
    override in the simulator's true directional class of the target anchor?)."""
    from rtnav.action_arbiter import override_agrees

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
