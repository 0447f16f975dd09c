"""The report's short reading: sentences generated from the numbers (where this study stands
against the paper's figures), no judgement. The setup's differences from the paper are fixed
text in rtnav.reproduce.report, not here."""

from __future__ import annotations

from rtnav.evaluation.table1 import fitted_cells
from rtnav.reproduce import paper_figures as paper

SIGNIFICANCE = 0.05
FITTED = " [fitted, not a prediction: the policy's parameters were fitted to the paper's figures]"


def _pts(ours: float, theirs: float) -> str:
    d = 100 * ours - theirs
    if abs(d) < 0.05:
        return "equal to the paper's"
    return f"{abs(d):.1f} points {'above' if d > 0 else 'below'} the paper's"


def _inside(ci, value_pct: float) -> str:
    lo, hi = ci if ci else (None, None)
    if lo is None or hi is None:
        return "no CI"
    inside = 100 * lo <= value_pct <= 100 * hi
    return "inside" if inside else "outside"


def table_one_facts(rows: list[dict], fitted: dict | None = None) -> list[str]:
    """Per Table I row with a paper row: SR against the paper's and whether the paper's value
    lies inside our 95% CI; significance agreement of the paired test. A row whose SR was
    fitted (`fitted`: what the policy was fitted to) says so."""
    cells = fitted_cells(rows, fitted)
    facts = []
    for r in rows:
        ref = paper.table_one_row(r["configuration"])
        if ref is None or r["sr"] is None:
            continue
        s = (
            f"{r['configuration']}: SR {100 * r['sr']:.1f}% ({r['successes']}/{r['outbound']}), "
            f"{_pts(r['sr'], ref.sr)} {ref.sr:.1f}% (the paper's value is "
            f"{_inside(r['sr_ci'], ref.sr)} our 95% CI)"
        )
        if ref.ar is not None and r["ar"] is not None:
            s += f"; AR {100 * r['ar']:.1f}%, {_pts(r['ar'], ref.ar)} {ref.ar:.1f}%"
        if ref.p is not None and r["p"] is not None and r["compared_with"] == ref.compared_with:
            ours, theirs = r["p"] < SIGNIFICANCE, ref.p < SIGNIFICANCE
            where = {(True, True): "in both", (False, False): "in neither",
                     (True, False): "here only", (False, True): "in the paper only"}  # fmt: skip
            s += (
                f"; against {r['compared_with']} p = {r['p']:.3g} (paper {ref.p:.3g}; "
                f"significant at 0.05 {where[(ours, theirs)]})"
            )
        fitted_here = [k.upper() for k in ("sr", "ar") if k in cells.get(r["configuration"], [])]
        if fitted_here:
            s += FITTED.replace("[fitted,", f"[{' and '.join(fitted_here)} fitted,")
        facts.append(s + ".")
    return facts


def ladder_facts(rows: list[dict]) -> list[str]:
    """The Oracle ladder: the largest SR step here and in the paper; the online-to-full-Oracle
    gap here and in the paper."""
    by = {r["configuration"]: r for r in rows}
    ladder = ["language_only", "oracle_hint", "oracle_hint_action", "full_oracle"]
    steps = []
    for a, b in zip(ladder, ladder[1:], strict=False):
        pa, pb = paper.table_one_row(a), paper.table_one_row(b)
        if a in by and b in by and by[a]["sr"] is not None and by[b]["sr"] is not None:
            steps.append((b, 100 * (by[b]["sr"] - by[a]["sr"]), pb.sr - pa.sr))
    facts = []
    if steps:
        ours = max(steps, key=lambda s: s[1])
        theirs = max(steps, key=lambda s: s[2])
        facts.append(
            f"The largest SR step of the Oracle ladder is {ours[0]} ({ours[1]:+.1f} points); "
            f"in the paper it is {theirs[0]} ({theirs[2]:+.1f} points)."
        )
        falls = [s[0] for s in steps if s[1] < 0]
        if falls:
            facts.append(f"SR falls along the ladder at {', '.join(falls)}.")
    if "online" in by and "full_oracle" in by and by["online"]["sr"] is not None:
        gap = 100 * (by["full_oracle"]["sr"] - by["online"]["sr"])
        ref = paper.table_one_row("full_oracle").sr - paper.table_one_row("online").sr
        facts.append(
            f"Online SR is {gap:.1f} points below full Oracle (the paper: {ref:.1f} points)."
        )
    return facts


def oneway_facts(oneway: dict, fitted: dict | None = None, rows: list[dict] = ()) -> list[str]:
    """The continuous-Return deficit and the pilot pool against the paper's; fitted values
    (the standalone rate, a fitted configuration's Return rate; `rows`: Table I) say so."""
    facts = []
    one_way = bool(fitted) and "one_way" in fitted.get("targets", {})
    returns = {n for n, c in fitted_cells(list(rows), fitted).items() if "sr" in c}
    sr = oneway["standalone_sr"]
    if sr is not None:
        facts.append(
            f"Standalone one-way runs of the cohort's reverse routes succeed in "
            f"{100 * sr:.1f}% ({oneway['standalone_successes']}/"
            f"{oneway['standalone_episodes']}), {_pts(sr, paper.STANDALONE_SR)}"
            f" {paper.STANDALONE_SR:.1f}%{FITTED if one_way else ''}."
        )
    lang = next((p for p in oneway["pairs"] if p["configuration"] == oneway["configuration"]), None)
    if lang and lang["pairs"]:
        theirs = paper.MATCHED_STANDALONE_SR - paper.MATCHED_RETURN_SR
        facts.append(
            f"On the {lang['pairs']} routes whose Outbound succeeded, standalone SR exceeds the "
            f"{lang['configuration']} Return's by {100 * lang['deficit']:.1f} points (p = "
            f"{lang['p']:.3g}); the paper's matched pairs show {theirs:.1f} points "
            f"(p = {paper.MATCHED_P})"
            + (FITTED if one_way and lang["configuration"] in returns else "")
            + "."
        )
    pilot = oneway.get("pilot")
    if pilot and pilot["outbound_sr"] is not None:
        facts.append(
            f"The pilot pool's Outbound SR is {100 * pilot['outbound_sr']:.1f}%, "
            f"{_pts(pilot['outbound_sr'], paper.PILOT_OUTBOUND_SR)} {paper.PILOT_OUTBOUND_SR}%."
        )
    return facts


def online_facts(tables: dict, online: str) -> list[str]:
    """Withheld share and override correctness of the online row against the paper's."""
    facts = []
    reasons = tables["reasons"].get(online)
    if reasons and reasons["decisions"]:
        w = reasons["shares"]["arbiter withheld (confidence)"]["share"]
        facts.append(
            f"{online}: the confidence gate withholds the arbiter at {100 * w:.1f}% of Return "
            f"decisions ({paper.WITHHELD_SHARE:.1f}% in the paper); median relocalisation "
            f"confidence {reasons['median_confidence']:.3f} ({paper.MEDIAN_CONFIDENCE} in the "
            "paper)."
        )
    ov = tables["overrides"].get(online)
    if ov and ov["executed"]:
        ref = 100 * paper.OVERRIDES_CORRECT / paper.OVERRIDES_EXECUTED
        facts.append(
            f"{online}: {ov['executed_correct']}/{ov['executed']} executed overrides are in the "
            f"true directional class ({100 * ov['executed_correct_share']:.1f}%; the paper "
            f"{paper.OVERRIDES_CORRECT}/{paper.OVERRIDES_EXECUTED} = {ref:.1f}%)."
        )
    return facts


def reading(tables: dict, online: str, fitted: dict | None = None) -> list[str]:
    """Every generated sentence of one body's reading (`fitted`: what the policy's parameters
    were fitted to, rtnav.build.stand_ins; its values are marked as fitted)."""
    return (
        table_one_facts(tables["table_one"], fitted)
        + ladder_facts(tables["table_one"])
        + oneway_facts(tables["oneway"], fitted, tables["table_one"])
        + online_facts(tables, online)
    )
