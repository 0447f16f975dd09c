"""Plain-text tables of evaluation and sweep results (Markdown)."""

from __future__ import annotations

from rtnav.reliability.guard import PAPER_THRESHOLDS
from rtnav.train_reliability.labels import HEADS


def _f(v, digits: int = 3) -> str:
    return "-" if v is None or v != v else f"{v:.{digits}f}"


def eval_markdown(report: dict) -> str:
    """Metrics per model x subset x head, then the thresholds (rule vs the paper's)."""
    lines = [
        f"# Reliability evaluation: {report['rows']['held_out']} held-out rows "
        f"({report['rows']['train']} training rows)",
        "",
        "| model | subset | head | n | bad rate | AUROC | AP | Brier | ECE |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for model, by_subset in report["metrics"].items():
        for subset, by_head in by_subset.items():
            for head in HEADS:
                m = by_head[head]
                lines.append(
                    f"| {model} | {subset} | {head} | {m['n']} | {_f(m['bad_rate'])} | "
                    f"{_f(m['auroc'])} | {_f(m['ap'])} | {_f(m['brier'])} | {_f(m['ece'])} |"
                )
    if report.get("vs_anchor"):
        from rtnav.train_reliability.held_out import HGB  # evaluate imports this module lazily

        model = next(m for m in report["metrics"] if m != HGB)
        lines += [
            "",
            f"AUROC of {model} minus the anchor's, with a 95% interval from a paired bootstrap "
            "over held-out episodes:",
            "",
            "| subset | head | difference | 95% interval | episodes |",
            "|---|---|---|---|---|",
        ]
        for subset, by_head in report["vs_anchor"].items():
            for head in HEADS:
                c = by_head[head]
                lines.append(
                    f"| {subset} | {head} | {c['diff']:+.4f} | [{c['lo']:+.4f}, {c['hi']:+.4f}] "
                    f"| {c['episodes']} |"
                )
    lines += [
        "",
        "Thresholds on reliability, the paper's rule (largest coverage whose bootstrap upper "
        "bound of the trusted bad rate is below the limit) beside the paper's fixed values:",
        "",
        "| model | head | limit | rule t | coverage | bad rate | upper | paper t | coverage "
        "| bad rate | upper |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for model, by_head in report["thresholds"].items():
        for k, head in enumerate(HEADS):
            e = by_head[head]
            r, p = e["rule"], e["paper"]
            lines.append(
                f"| {model} | {head} | {e['max_bad_rate']:.2f} | {_f(r['threshold'], 2)} | "
                f"{_f(r['coverage'])} | {_f(r['bad_rate'])} | {_f(r['upper'])} | "
                f"{PAPER_THRESHOLDS[k]:.2f} | {_f(p['coverage'])} | {_f(p['bad_rate'])} | "
                f"{_f(p['upper'])} |"
            )
    return "\n".join(lines) + "\n"


def sweep_markdown(summary: dict) -> str:
    """The marked triples of a sweep (rule, paper) and the size of its Pareto front."""
    lines = [
        f"# Threshold sweep: {summary['triples']} triples over {summary['rows']} decisions "
        f"(model {summary['model']})",
        "",
        f"Pareto front (authorised fraction vs wrong-override rate): {summary['pareto']} triples",
        "",
        "| triple | pose | bearing | distance | authorised | wrong override | wrong update | "
        "wrong stop | wrong avoided |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for label, m in summary["marked"].items():
        t = m["thresholds"]
        lines.append(
            f"| {label} | {_f(t[0], 2)} | {_f(t[1], 2)} | {_f(t[2], 2)} | {_f(m['authorised'])} | "
            f"{_f(m['wrong_override_rate'])} | {_f(m['wrong_update_rate'])} | "
            f"{_f(m['wrong_stop_rate'])} | {_f(m['wrong_avoided'])} |"
        )
    return "\n".join(lines) + "\n"


__all__ = ["eval_markdown", "sweep_markdown"]
