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


FITTED_LABELS = {"outbound": "Outbound", "ar": "AR", "sr": "SR"}
"""Table I's quantities, as the fitted column names them."""


def fitted_cells(rows: list[dict], fitted: dict | None) -> dict[str, list[str]]:
    """configuration -> its Table I quantities ("outbound", "ar", "sr") whose values were
    fitted to the paper's figures rather than predicted, from `fitted` (what the policy's
    parameters were fitted to: rtnav.policies.surrogate_params.SurrogateParams.fitted_to; None:
    nothing). Outbound is fitted in every row (every row returns from the same Outbound, the
    fitted policy's); AR and SR in the configuration the fit ran (its Return rate)."""
    if not fitted:
        return {}
    targets = fitted.get("targets", {})
    cells = {}
    for r in rows:
        name = r["configuration"]
        marked = ["outbound"] if "outbound" in targets else []
        if name == fitted.get("configuration") and "return_given_outbound" in targets:
            marked += ["ar", "sr"]
        if marked:
            cells[name] = marked
    return cells


def _cell(text) -> str:
    """Markdown table cell text: a `|` inside a cell is escaped."""
    return str(text).replace("|", "\\|")


def _pct(x) -> str:
    return "-" if x is None or np.isnan(x) else f"{100 * x:.1f}"


_TARGET_WORDS = {
    "outbound": "Outbound success",
    "return_given_outbound": "{configuration} Return given Outbound",
    "one_way": "standalone one-way success",
}


def _target(value) -> str:
    if isinstance(value, list | tuple):
        return "-".join(f"{v:g}" for v in value)
    return f"{value:g}"


def fitted_note(fitted: dict | None, marked: str = 'the "fitted" column names') -> str:
    """One sentence saying which values were fitted (`marked` names where they are marked) and
    to what (`fitted`: SurrogateParams.fitted_to), or that nothing was."""
    if not fitted:
        return "Fitted values: none (no parameter of this policy was fitted to a paper figure)."
    given = fitted["targets"]
    order = [k for k in _TARGET_WORDS if k in given] + [k for k in given if k not in _TARGET_WORDS]
    targets = ", ".join(
        _TARGET_WORDS.get(k, k).format(configuration=fitted["configuration"])
        + " "
        + _target(given[k])
        for k in order
    )
    where = " with the ".join(
        [f"on {fitted['family']} scenes"] * bool(fitted.get("family"))
        + [f"{fitted['body']} body"] * bool(fitted.get("body"))
    )
    if fitted.get("cohort"):
        where += f"{', ' if where else ''}on the {fitted['cohort']} cohort"
    return (
        f"Fitted, not predicted: the values {marked}. The policy's parameters were fitted to "
        f"the paper's figures ({targets}; fitted {where + ', ' if where else ''}"
        f"{fitted['record']}); every other value is a prediction."
    )


def stand_in_lines(stand_ins: dict) -> list[str]:
    """The Markdown bullet lines naming what ran (rtnav.build.stand_ins) and what was fitted."""
    pol, body, rel = stand_ins["policy"], stand_ins["body"], stand_ins["reliability_model"]
    controller = f"; controller: {body['controller']}" if body.get("controller") else ""
    return [
        f"- Policy: {pol['description']}.",
        f"- Body: {body['description']}{controller}.",
        f"- Reliability model (online rows): {rel['name']}, {rel['source']}.",
        "- " + fitted_note(stand_ins.get("fitted")),
    ]


def format_table(rows: list[dict], stand_ins: dict | None = None) -> str:
    """Markdown table of table_one rows (with an infrastructure-failure column when any row
    left some out). With stand_ins (rtnav.build.stand_ins), a list naming the policy, body and
    reliability model that ran comes first, and a "fitted" column names each row's fitted
    values (`fitted_cells`) when the policy's parameters were fitted."""
    infra = any(r.get("infrastructure_failures", 0) for r in rows)
    fitted = fitted_cells(rows, stand_ins.get("fitted")) if stand_ins else {}
    show_fitted = bool(stand_ins and stand_ins.get("fitted"))
    head = ["configuration", "Outbound", "AR_ret|out (%)", "SR_ret|out (%)", "p vs previous"]
    if infra:
        head.append("infra. failures (left out)")
    if show_fitted:
        head.append("fitted")
    lines = [
        "| " + " | ".join(_cell(h) for h in head) + " |",
        "|" + "---|" * len(head),
    ]
    for r in rows:
        p = "-" if np.isnan(r["p_vs_previous"]) else f"{r['p_vs_previous']:.3g}"
        cells = [
            r["configuration"],
            f"{r['outbound']}/{r['episodes']}",
            _pct(r["ar"]),
            f"{_pct(r['sr'])} ({r['successes']}/{r['outbound']})",
            p,
        ]
        if infra:
            cells.append(r.get("infrastructure_failures", 0))
        if show_fitted:
            marked = fitted.get(r["configuration"], [])
            cells.append(", ".join(FITTED_LABELS[k] for k in marked) if marked else "-")
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    table = "\n".join(lines)
    if stand_ins:
        return "\n".join(stand_in_lines(stand_ins)) + "\n\n" + table
    return table


def summary(rows: list[dict], stand_ins: dict) -> dict:
    """summary.json of a run: what ran (`stand_ins`), the fitted values ("fitted": what the
    policy was fitted to and, under "cells", each configuration's fitted quantities; None when
    nothing was fitted) and the Table I rows, each with its own "fitted" list."""
    cells = fitted_cells(rows, stand_ins.get("fitted"))
    fitted = stand_ins.get("fitted")
    return {
        "stand_ins": {k: v for k, v in stand_ins.items() if k != "fitted"},
        "fitted": None if not fitted else {**fitted, "cells": cells},
        "table1": [{**r, "fitted": cells.get(r["configuration"], [])} for r in rows],
    }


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
