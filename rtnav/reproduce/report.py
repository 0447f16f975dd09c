"""REPORT.md and report.html of a study: every number from its files (rtnav.reproduce.analysis
writes them to tables.json first), the paper's figures beside them (rtnav.reproduce.
paper_figures), the figures, a generated reading, the resolved configuration, versions and
device. The setup's differences from the paper are fixed text (SETUP_TEXT): they describe what
ran, they are no claims about results."""

from __future__ import annotations

import json
import math
from pathlib import Path

from rtnav.evaluation.table1 import FITTED_LABELS, fitted_cells, fitted_note
from rtnav.reproduce import figures
from rtnav.reproduce import paper_figures as paper
from rtnav.reproduce.analysis import analyse, jsonable, stand_ins
from rtnav.reproduce.document import Document, to_html, to_markdown
from rtnav.reproduce.findings import PROJECT_CONTRASTS
from rtnav.reproduce.reading import reading
from rtnav.reproduce.report_cost import environment_section
from rtnav.reproduce.study import COHORTS, STUDY

REPORT_MD = "REPORT.md"
REPORT_HTML = "report.html"
FIGURES = "figures"
NOT_AVAILABLE = "not available in this build"

SETUP_TEXT = {
    "surrogate": (
        "Policy: rtnav's behavioural surrogate (rtnav/policies/surrogate.py), not a VLM. It "
        "follows a drifting belief of the instruction's route with error processes modelled on "
        "NaVILA's documented closed-loop failures; its numbers are predictions of the method's "
        "behaviour under that model, not NaVILA's. Its parameters were fitted to some of the "
        "paper's figures: those values are fitted, not predicted, and the tables mark them."
    ),
    "oracle_expert": (
        "Policy: the oracle expert, which follows the reference path; a test policy, not a VLA."
    ),
    "scenes": (
        "Scenes: rtnav's procedural floor plans (families {families}), not Matterport3D; "
        "instructions are generated from the reference paths, not written by people."
    ),
    "kinematic": (
        "Body: the kinematic stand-in (a planar base with velocity servos and per-chunk command "
        "noise in MuJoCo MJX, its lag and noise fitted to the trained Go2), where the paper "
        "ran a simulated Unitree Go2 with a locomotion policy; legged contact, slip and gait "
        "effects are absent from these rows."
    ),
    "go2": "Body: the simulated Go2 of rtnav.envs.bodies.go2_body.",
    "ran": (
        "What ran ({body} body): policy: {policy}; body: {body_description}{controller}; "
        "reliability model of the online rows: {reliability}, {source}."
    ),
    "fork": (
        "Outbound fork: every configuration's Return starts from the identical Outbound end "
        "state, so the Outbound column is the same for every row and paired tests use every "
        "episode whose Outbound succeeded. The paper ran each configuration's Outbound anew "
        "(about 19 of its 50 episodes changed Outbound outcome between runs)."
    ),
    "cohort": (
        "Cohort: chosen as the paper chose M50 (the most reliable Outbounds of a "
        "{ratio:.2f}x larger candidate pool), by a recorded pilot Outbound of the policy under "
        "test on the {body} body standing in for a history of past runs (cohorts.json); the "
        "pilot pool is unselected."
    ),
    "cohort_route_factor": (
        "Cohort: the candidates of a {ratio:.2f}x larger pool with the lowest surrogate "
        "per-route difficulty factor (the former rule, the cohort the surrogate was fitted "
        "on); the pilot pool is unselected."
    ),
    "statistics": (
        "Statistics: rates are conditional on Outbound success; 95% CIs are percentile "
        "intervals of a paired bootstrap over cohort episodes ({resamples} resamples, seeded); "
        "p-values are two-sided exact McNemar tests on the paired episodes."
    ),
}


def _cohort_cell(family: dict, by_factor: bool) -> str:
    if by_factor:
        return f"{family['cohort_route_z_max']:.2f}"
    lo, mean = family["cohort_pilot_success_min"], family["candidate_pilot_success_mean"]
    return f"{lo:.2f} / {'-' if mean is None else f'{mean:.2f}'}"


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.1f}"


def _ci(c) -> str:
    return "" if not c or c[0] is None else f" [{_pct(c[0])}, {_pct(c[1])}]"


def _p(x) -> str:
    return "-" if x is None else f"{x:.3g}"


def _num(x, fmt: str = "{:.2f}") -> str:
    return "-" if x is None else fmt.format(x)


def _paper(x, fmt: str = "{:.1f}") -> str:
    return "-" if x is None else fmt.format(x)


def _setup(doc: Document, study: dict, cohorts: dict) -> None:
    plan, cfg = study["plan"], study["plan"]["study"]
    doc.h("Setup")
    doc.p(SETUP_TEXT.get(plan["settings"]["policy"], f"Policy: {plan['settings']['policy']}."))
    doc.p(SETUP_TEXT["scenes"].format(families=", ".join(cfg["families"])))
    for body in plan["bodies"]:
        if body in study["runs"]:
            doc.p(SETUP_TEXT.get(body, f"Body: {body}."))
            ran = stand_ins(study, body)
            b, r = ran["body"], ran["reliability_model"]
            doc.p(
                SETUP_TEXT["ran"].format(
                    body=body, policy=ran["policy"]["description"],
                    body_description=b["description"],
                    controller=f" (controller: {b['controller']})" if b.get("controller") else "",
                    reliability=r["name"], source=r["source"],
                )
            )  # fmt: skip
            doc.p(fitted_note(ran.get("fitted"), 'marked "fitted" in the tables below'))
    doc.p(SETUP_TEXT["fork"])
    by_factor = cohorts.get("cohort_rule", "route_factor") == "route_factor"
    if by_factor:
        doc.p(SETUP_TEXT["cohort_route_factor"].format(ratio=cfg["candidate_ratio"]))
    else:
        body = cohorts.get("pilot_body") or "first"
        doc.p(SETUP_TEXT["cohort"].format(ratio=cfg["candidate_ratio"], body=body))
    doc.p(SETUP_TEXT["statistics"].format(resamples=cfg["bootstrap"]))
    fams = cohorts["families"]
    last = "largest cohort route factor" if by_factor else "pilot success: cohort min / pool mean"
    doc.table(
        ["family", "candidates", "cohort", "pilot pool", last],
        [
            [f, v["candidates"], cfg["per_family"], v.get("pilot", 0), _cohort_cell(v, by_factor)]
            for f, v in fams.items()
        ],
    )  # fmt: skip
    doc.p(
        f"Cohort: {len(cohorts['cohort'])} episodes (the paper: {paper.COHORT_EPISODES} of "
        f"{paper.COHORT_CANDIDATES}); pilot pool: {len(cohorts['pilot'])} episodes (the "
        f"paper: {paper.PILOT_EPISODES})."
    )
    rows = [[c["name"], "ran"] for c in plan["configurations"]]
    rows += [[c["name"], "ran (threshold sweep)"] for c in plan["sweep"]]
    rows += [[n, f"{NOT_AVAILABLE} ({why})"] for n, why in plan["unavailable"].items()]
    doc.table(["configuration", "status"], rows)
    doc.table(
        ["body", "status"],
        [
            [b, "ran" if b in study["runs"] else f"{NOT_AVAILABLE} ({v['unavailable']})"]
            for b, v in plan["bodies"].items()
        ],
    )


def _fitted_labels(cells: dict[str, list[str]], name: str) -> str:
    marked = cells.get(name, [])
    return ", ".join(FITTED_LABELS[k] for k in marked) if marked else "-"


def _table_one(doc: Document, t: dict, plan: dict, body: str, fitted: dict | None) -> None:
    rows_by = {r["configuration"]: r for r in t["table_one"]}
    cells = fitted_cells(t["table_one"], fitted)
    extra = ["fitted"] if fitted else []
    n_common = next(iter(rows_by.values()))["n_common"] if rows_by else 0
    ours, side = [], []
    for name in plan["study"]["configurations"]:
        r = rows_by.get(name)
        ref = paper.table_one_row(name)
        if r is None:
            why = NOT_AVAILABLE if name in plan["unavailable"] else "no rows"
            ours.append([name, why, "", "", "", "", ""] + [""] * len(extra))
            side.append([name, why, "", "", "", "", "", ""] + [""] * len(extra))
            continue
        mark = [_fitted_labels(cells, name)] if fitted else []
        vs = r["compared_with"] or "-"
        ours.append([
            name, f"{r['outbound']}/{r['episodes']}", _pct(r["ar"]) + _ci(r["ar_ci"]),
            f"{_pct(r['sr'])} ({r['successes']}/{r['outbound']}){_ci(r['sr_ci'])}",
            f"{_pct(r['sr_common'])} ({r['successes_common']}/{r['n_common']})"
            + _ci(r["sr_common_ci"]),
            f"{_p(r['p'])} (vs {vs}; {r['only_partner']}/{r['only_this']})",
            _pct(r["sr_delta"]) + _ci(r["sr_delta_ci"]),
        ] + mark)  # fmt: skip
        delta = "-" if ref is None or r["sr"] is None else f"{100 * r['sr'] - ref.sr:+.1f}"
        side.append([
            name, f"{r['outbound']} / {ref.outbound if ref else '-'}",
            f"{_pct(r['ar'])} / {_paper(ref.ar if ref else None)}",
            f"{_pct(r['sr'])} / {_paper(ref.sr if ref else None)}", delta,
            f"{_pct(r['sr_common'])} / {_paper(ref.sr_common if ref else None)}",
            f"{_p(r['p'])} / {_paper(ref.p if ref else None, '{:.3g}')}",
            f"{vs} / {ref.compared_with if ref and ref.compared_with else '-'}",
        ] + mark)  # fmt: skip
    doc.h(f"Table I ({body} body)", 3)
    doc.table(
        ["configuration", "Outbound", "AR_ret|out % [95% CI]", "SR_ret|out % [95% CI]",
         f"SR on the common subset (n={n_common}) %", "paired p (partner; discordant "
         "partner-only/this-only)", "SR - partner, points [95% CI]", *extra],
        ours,
    )  # fmt: skip
    doc.h(f"Side by side with the paper ({paper.TABLE_ONE_SOURCE})", 3)
    doc.table(
        ["configuration", "Outbound (ours / paper)", "AR % (ours / paper)",
         "SR % (ours / paper)", "SR - paper (points)",
         f"SR common % (ours / paper, n={paper.COMMON_SUBSET_N})", "p (ours / paper)",
         "tested against (ours / paper)", *extra],
        side,
    )  # fmt: skip
    rows = []
    for c, ref in zip(t["contrasts"], paper.CONTRASTS, strict=True):
        if not c["ran"]:
            rows.append([f"{c['a']} -> {c['b']}", "not run", "", "", ""])
            continue
        rows.append([
            f"{c['a']} -> {c['b']}", f"{c['pairs']} / {ref.n or '-'}",
            f"{_pct(c['sr_a'])} / {ref.sr_a:.1f}", f"{_pct(c['sr_b'])} / {ref.sr_b:.1f}",
            f"{_p(c['p'])} / {ref.p:.3g}",
        ])  # fmt: skip
    doc.h(f"Paired contrasts quoted in the paper ({paper.CONTRASTS_SOURCE})", 3)
    doc.table(["contrast", "pairs (ours / paper)", "SR a % (ours / paper)",
               "SR b % (ours / paper)", "p (ours / paper)"], rows)  # fmt: skip


def _signed(x) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{100 * x:+.1f}"


def _findings(doc: Document, t: dict, body: str) -> None:
    """The pre-registered findings (docs/study_plan.md) and their verdicts, then the project's
    rows against online and full Oracle."""
    doc.h(f"Pre-registered findings ({body} body)", 3)
    doc.p(
        "Each of the paper's findings as the rule fixed before the study ran "
        "(rtnav.reproduce.findings; docs/study_plan.md): the paper's sign of the paired Return "
        "SR difference b - a, and p < 0.05 where the paper's own test was significant. "
        '"fitted": every value compared was a fit target of the policy, so agreement is by '
        'construction; "anchored on a fitted row": one side is a fitted value.'
    )
    rows = []
    for f in t.get("findings", []):
        if f["key"] == "ladder_termination":
            measured = (
                f"AR - SR {_signed(f.get('deficit_a'))} -> {_signed(f.get('deficit_b'))} points"
            )
        elif f["key"] == "continuous_deficit":
            measured = (
                f"standalone {_pct(f.get('standalone_sr'))}% vs Return "
                f"{_pct(f.get('return_sr'))}% on {f.get('pairs', 0)} routes, Return - standalone "
                f"{_signed(None if f.get('deficit') is None else -f['deficit'])} points, "
                f"p = {_p(f.get('p'))}"
            )
        else:
            measured = (
                f"{_pct(f.get('sr_a'))}% -> {_pct(f.get('sr_b'))}% (n = {f.get('pairs', 0)}), "
                f"{_signed(f.get('delta'))} points{_ci(f.get('delta_ci'))}, p = {_p(f.get('p'))}"
            )
        verdict = f["verdict"] + (" (anchored on a fitted row)" if f["anchored_on_fitted"] else "")
        rows.append([f["title"], f"{f['a']} -> {f['b']}", f["paper"], measured, verdict])
    doc.table(["finding", "rows", "paper", "this study", "verdict"], rows)
    wanted = set(PROJECT_CONTRASTS)
    project = [c for c in t.get("plan_contrasts", []) if (c["a"], c["b"]) in wanted and c["ran"]]
    if project:
        doc.p("The project's rows on the same episodes (reported, not judged):")
        doc.table(
            ["a", "b", "pairs", "SR a %", "SR b %", "b - a, points [95% CI]", "p"],
            [[c["a"], c["b"], c["pairs"], _pct(c["sr_a"]), _pct(c["sr_b"]),
              _signed(c["sr_b"] - c["sr_a"]) + _ci(c["delta_ci"]), _p(c["p"])]
             for c in project],
        )  # fmt: skip


def _oneway(doc: Document, t: dict, body: str, fitted: dict | None) -> None:
    o = t["oneway"]
    # The standalone one-way rate of the cohort's reverse routes is a fit target.
    fit = " (fitted)" if fitted and "one_way" in fitted.get("targets", {}) else ""
    doc.h(f"Continuous-Return deficit ({body} body; paper: {paper.ONE_WAY_SOURCE})", 3)
    doc.p(
        f"Standalone one-way runs ({o['configuration']}) of the {o['routes']} reverse routes: "
        f"SR {_pct(o['standalone_sr'])}%{fit} ({o['standalone_successes']}/"
        f"{o['standalone_episodes']}){_ci(o['standalone_sr_ci'])}; the paper "
        f"{paper.STANDALONE_SR:.1f}% ({paper.STANDALONE_SUCCESSES}/{paper.COHORT_EPISODES}), "
        f"with {paper.RETURN_LANGUAGE_ONLY_SR:.1f}% as the Return leg; on its "
        f"{paper.MATCHED_PAIRS} matched pairs {paper.MATCHED_STANDALONE_SR}% vs "
        f"{paper.MATCHED_RETURN_SR}% (p = {paper.MATCHED_P})."
    )
    returns_fitted = {n for n, c in fitted_cells(t["table_one"], fitted).items() if "sr" in c}
    doc.table(
        ["Return configuration", "pairs", "standalone SR %", "Return SR %",
         "standalone - Return, points [95% CI]", "standalone only", "Return only", "p"],
        [
            [p["configuration"], p["pairs"], _pct(p["standalone_sr"]) + fit,
             _pct(p["return_sr"]) + (" (fitted)" if p["configuration"] in returns_fitted else ""),
             _pct(p["deficit"]) + _ci(p["deficit_ci"])
             + (" (fitted)" if fit and p["configuration"] in returns_fitted else ""),
             p["standalone_only"], p["return_only"],
             _p(p["p"])]
            for p in o["pairs"]
        ],
    )  # fmt: skip
    pilot = o.get("pilot")
    if pilot:
        doc.table(
            ["pilot pool", "ours", "paper"],
            [
                ["episodes", pilot["episodes"], paper.PILOT_EPISODES],
                ["Outbound SR %", f"{_pct(pilot['outbound_sr'])} ({pilot['outbound_successes']}"
                 f"/{pilot['episodes']}){_ci(pilot['outbound_sr_ci'])}",
                 f"{paper.PILOT_OUTBOUND_SR}"],
                [f"Return SR_ret|out % ({o['configuration']})",
                 f"{_pct(pilot['return_sr'])} ({pilot['return_successes']}/"
                 f"{pilot['outbound_successes']}){_ci(pilot['return_sr_ci'])}",
                 f"{paper.PILOT_RETURN_SR}"],
            ],
        )  # fmt: skip


def _failures(doc: Document, t: dict, body: str) -> None:
    doc.h(f"Failed Returns ({body} body)", 3)
    doc.table(
        ["configuration", "failures", "median m", "max m", "> 10 m", "arrived, no valid STOP",
         "STOP outside 3 m", "budget", "motionless"],
        [
            [n, f["n"], _num(f["median"]), _num(f["max"]), f["beyond_10m"],
             f["arrived_without_valid_stop"], f["stop_outside_radius"], f["budget"],
             f["motionless"]]
            for n, f in t["failures"].items()
        ],
    )  # fmt: skip
    doc.p(
        f"The paper ({paper.ONLINE_SOURCE}): {paper.ONLINE_FAILURES} online failures, median "
        f"{paper.ONLINE_FAILURE_MEDIAN_M} m, max {paper.ONLINE_FAILURE_MAX_M} m, "
        f"{paper.ONLINE_FAILURES_BEYOND_10M} beyond 10 m, {paper.ONLINE_FAILURES_ACCEPTED_STOP} "
        f"ending on an accepted STOP outside 3 m; Oracle-hint failures median "
        f"{paper.ORACLE_HINT_FAILURE_MEDIAN_M} m."
    )


_PAPER_COLUMN = {"Oracle": "oracle", "online": "online", "online (authorised)": "online_authorised"}


def _arbiter(doc: Document, t: dict, body: str) -> None:
    arb = t["arbiter"]
    if not arb:
        return
    labels = list(arb)
    codes = list(next(iter(arb.values()))["codes"])
    header = ["arbiter outcome"]
    for label in labels:
        header.append(f"{label} ({arb[label]['configuration']}, n={arb[label]['n']})")
        if label in _PAPER_COLUMN:
            header.append(f"paper {label} (n={paper.ARBITER_N[_PAPER_COLUMN[label]]})")
    rows = []
    for code in codes:
        row = [code]
        for label in labels:
            c = arb[label]["codes"][code]
            row.append(f"{_pct(c['share'])}% ({c['count']})")
            if label in _PAPER_COLUMN:
                ref = paper.ARBITER.get(code, {}).get(_PAPER_COLUMN[label])
                row.append("-" if ref is None else f"{ref:.1f}%")
        rows.append(row)
    doc.h(f"Arbiter outcomes over Return decisions ({body} body; {paper.ARBITER_SOURCE})", 3)
    doc.table(header, rows)


def _reasons(doc: Document, t: dict, body: str) -> None:
    names = list(t["reasons"])
    labels = list(t["reasons"][names[0]]["shares"]) if names else []
    doc.h(f"Reason-code shares of Return decisions ({body} body)", 3)
    doc.table(
        ["configuration", "decisions", "median confidence", *labels],
        [
            [n, r["decisions"], _num(r["median_confidence"], "{:.3f}")]
            + [f"{_pct(r['shares'][k]['share'])}% ({r['shares'][k]['count']})" for k in labels]
            for n, r in t["reasons"].items()
        ],
    )
    doc.p(
        f"The paper's online run: confidence below 0.90 withholds hint and arbiter at "
        f"{paper.WITHHELD_SHARE}% of Return decisions, median confidence "
        f"{paper.MEDIAN_CONFIDENCE}."
    )


def _overrides(doc: Document, t: dict, body: str) -> None:
    if not t["overrides"]:
        return

    def strict(o):
        k = o.get("executed_strict_correct")
        return "-" if k is None else f"{k} ({_pct(o['executed_strict_correct_share'])}%)"

    rows = [
        [n, o["decisions"], o["executed"], o["executed_correct"],
         _pct(o["executed_correct_share"]), strict(o), o["guard_blocked"],
         o["blocked_would_be_correct"], o["blocked_would_be_wrong"],
         _pct(o["median_episode_override_rate"])]
        for n, o in t["overrides"].items()
    ]  # fmt: skip
    rows.append([
        "paper: online", paper.ARBITER_N["online"], paper.OVERRIDES_EXECUTED,
        paper.OVERRIDES_CORRECT, f"{100 * paper.OVERRIDES_CORRECT / paper.OVERRIDES_EXECUTED:.1f}",
        "-", paper.GUARD_REJECTED, paper.GUARD_REJECTED - paper.GUARD_REJECTED_WRONG,
        paper.GUARD_REJECTED_WRONG, paper.MEDIAN_EPISODE_OVERRIDE_RATE["online"],
    ])  # fmt: skip
    doc.h(f"Post-hoc override correctness ({body} body; simulator's true bearing)", 3)
    doc.table(
        ["configuration", "decisions", "overrides", "in the true class (estimate's target)", "%",
         "in the true class (true target)", "guard-blocked candidates", "would be correct",
         "would be wrong", "median per-episode override rate %"],
        rows,
    )  # fmt: skip
    if next(iter(t["overrides"].values()))["executed_strict_correct"] is None:
        doc.p("The decision tables have no true-target bearing: the strict column is empty.")


def _reliability(doc: Document, t: dict, body: str) -> None:
    if not t["reliability"]:
        return
    rows = [
        [n, head, h["n"], _pct(h["good_share"]), _num(h["auroc"], "{:.3f}"),
         _num(h["brier"], "{:.3f}"), _num(h["ece"], "{:.3f}")]
        for n, per in t["reliability"].items() for head, h in per.items()
    ]  # fmt: skip
    rows += [
        [f"paper ({paper.RELIABILITY_SOURCE})", head, "-", "-", f"{a:.3f}", f"{b:.3f}", f"{e:.3f}"]
        for head, (a, b, e) in paper.RELIABILITY.items()
    ]
    doc.h(f"Reliability of the route estimate over Return decisions ({body} body)", 3)
    doc.table(["configuration", "head", "decisions", "good %", "AUROC", "Brier", "ECE"], rows)


def _sweep(doc: Document, t: dict, body: str) -> None:
    if not t["sweep"]:
        return
    doc.h(f"Guard-threshold sweep ({body} body)", 3)
    doc.table(
        ["configuration", "thresholds (pose/bearing/distance)", "decisions", "authorised %",
         "overrides", "wrong", "wrong %", "SR % [95% CI]", "Pareto"],
        [
            [r["configuration"], "none" if r["thresholds"] is None
             else "/".join(f"{v:g}" for v in r["thresholds"]), r["decisions"],
             _pct(r["authorised_share"]), r["overrides"], r["wrong_overrides"],
             _pct(r["wrong_override_share"]), _pct(r["sr"]) + _ci(r["sr_ci"]),
             "yes" if r["pareto"] else ""]
            for r in t["sweep"]
        ],
    )  # fmt: skip


_CAPTIONS = {
    "arrival_success": "Arrival and success of the Return given Outbound per configuration "
    "(95% CIs); diamonds: the paper. Their gap is the termination deficit.",
    "failure_distance": "Final distance to s0 of Returns that failed after a successful "
    "Outbound; dashed: the 3.0 m radius (left: arrived without a valid STOP).",
    "trajectories": "Return trajectories (decision positions), one episode per outcome "
    "combination, over the floor plan with the route-memory anchors and s0 (star).",
    "reliability": "Reliability diagrams: observed share of good estimates (bearing within "
    "30 deg, distance within 0.5 m, pose both) against the predicted reliability.",
    "sweep": "Authorised fraction of Return decisions against the share of wrong executed "
    "overrides, per guard setting; line: the Pareto front.",
}


def build_report(out: Path) -> dict[str, Path]:
    """Analyse the study in `out`, draw its figures and write REPORT.md and report.html;
    returns {name: path} of everything written."""
    out = Path(out)
    result, data = analyse(out)
    study = json.loads((out / STUDY).read_text())
    cohorts = json.loads((out / COHORTS).read_text())
    plan = study["plan"]
    doc = Document("Reproduction study: round-trip VLN with reliability-aware route memory")
    _setup(doc, study, cohorts)
    written: dict[str, Path] = {}
    for body, raw in result["bodies"].items():
        t = jsonable(raw)
        drawn, skipped = figures.draw_all(t, data[body], cohorts, plan["study"], out / FIGURES,
                                          body)  # fmt: skip
        written.update({f"{body}_{k}": v for k, v in drawn.items()})
        doc.h(f"Results: {body} body")
        doc.p("Reading (generated from the numbers below):")
        fitted = stand_ins(study, body).get("fitted")
        for fact in reading(t, plan["study"]["arbiter_online"], fitted):
            doc.p("- " + fact)
        _table_one(doc, t, plan, body, fitted)
        _findings(doc, t, body)
        _oneway(doc, t, body, fitted)
        _failures(doc, t, body)
        _arbiter(doc, t, body)
        _reasons(doc, t, body)
        _overrides(doc, t, body)
        _reliability(doc, t, body)
        _sweep(doc, t, body)
        doc.h(f"Figures ({body} body)", 3)
        for name, path in drawn.items():
            doc.img(path, _CAPTIONS[name])
        for name, why in skipped.items():
            doc.p(f"Figure '{name}' not drawn: {why}.")
    for body, v in plan["bodies"].items():
        if body not in study["runs"]:
            doc.h(f"Results: {body} body")
            doc.p(f"No rows: the {body} body is {NOT_AVAILABLE} ({v['unavailable']}).")
    environment_section(doc, study, out)
    (out / REPORT_MD).write_text(to_markdown(doc, out) + "\n")
    (out / REPORT_HTML).write_text(to_html(doc) + "\n")
    written.update(report_md=out / REPORT_MD, report_html=out / REPORT_HTML)
    return written
