"""A threshold sweep over a rows file, with the paper's rule and fixed thresholds marked.

Scores every row once with the model, evaluates the whole grid of threshold triples in one
vectorised pass (`sweep.sweep`), finds the Pareto front of authorised fraction vs
wrong-override rate, and writes to out_dir:
  sweep.parquet        one row per triple: sweep.COLUMNS + `pareto` (bool)
  pareto.png           the Pareto plot, the paper's and the rule's triples marked
  sweep_summary.json   the marked triples' figures, the rule's per-head result, the grid
  sweep.md             the marked triples as a table
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rtnav.reliability.guard import PAPER_THRESHOLDS, ReliabilityModel
from rtnav.train_reliability.predict import predict_reliability
from rtnav.train_reliability.rows import Rows
from rtnav.train_reliability.sweep import pareto_front, sweep
from rtnav.train_reliability.thresholds import RuleConfig, paper_rule, without_curves

SWEEP_TABLE = "sweep.parquet"
SWEEP_SUMMARY = "sweep_summary.json"
PARETO_PNG = "pareto.png"


def _row(table: dict, i: int) -> dict:
    return {k: (None if np.isnan(v[i]) else float(v[i])) for k, v in table.items()}


def sweep_rows(
    rows: Rows,
    model: ReliabilityModel,
    grid: np.ndarray,
    out_dir: str | Path,
    rule: RuleConfig | None = None,
) -> dict:
    """Sweep grid [T, 3] (pose, bearing, distance) over rows scored by model; returns the
    summary written to sweep_summary.json."""
    from rtnav.evaluation.results import write_json, write_parquet
    from rtnav.train_reliability.markdown_tables import sweep_markdown
    from rtnav.train_reliability.plots import pareto_plot

    rule = rule or RuleConfig()
    r = predict_reliability(model, rows.features, rows.schema.names)
    table = sweep(r, rows.bad, grid)
    front = pareto_front(table["authorised"], table["wrong_override_rate"])
    chosen = paper_rule(r, rows.bad, rows.episode_id, rule)
    marked_t = {"paper": np.asarray(PAPER_THRESHOLDS, np.float32)}
    if all(t is not None for t in chosen["rule_thresholds"]):
        marked_t["rule"] = np.asarray(chosen["rule_thresholds"], np.float32)
    marked_tab = sweep(r, rows.bad, np.stack(list(marked_t.values())))
    marked = {}
    for i, label in enumerate(marked_t):
        m = _row(marked_tab, i)
        m["thresholds"] = [round(float(v), 6) for v in marked_t[label]]
        marked[label] = m
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_parquet(out_dir / SWEEP_TABLE, {**table, "pareto": front})
    pareto_plot(
        out_dir / PARETO_PNG, table["authorised"], table["wrong_override_rate"], front,
        {f"{k} {tuple(round(v, 2) for v in m['thresholds'])}":
         (m["authorised"], m["wrong_override_rate"]) for k, m in marked.items()},
    )  # fmt: skip
    summary = {
        "model": getattr(model, "name", type(model).__name__),
        "rows": len(rows),
        "triples": int(len(grid)),
        "pareto": int(front.sum()),
        "marked": marked,
        "rule": without_curves(chosen)["heads"],
        "rule_config": rule.to_dict(),
        "grid": {
            h: sorted({round(float(v), 6) for v in np.asarray(grid)[:, k]})
            for k, h in enumerate(("pose", "bearing", "distance"))
        },
    }
    write_json(out_dir / SWEEP_SUMMARY, summary)
    (out_dir / "sweep.md").write_text(sweep_markdown(summary))
    return summary


__all__ = ["PARETO_PNG", "SWEEP_SUMMARY", "SWEEP_TABLE", "sweep_rows"]
