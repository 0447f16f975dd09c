"""The study's pre-registered findings (docs/study_plan.md): each of the paper's findings as a
rule fixed before the study ran, and its verdict on one body's tables.

A finding is a paired contrast of two Table I rows (Return SR of b minus a on their
common-Outbound episodes, exact two-sided McNemar p, paired bootstrap 95 % interval), a
termination-deficit comparison (AR - SR of two rows), or the continuous-Return deficit
(standalone one-way SR minus the language-only Return SR on the same routes). Verdicts:

- "reproduced": the difference has the paper's sign and, where the paper's own test was
  significant (`significant`), p < ALPHA;
- "direction only": the paper's sign, but p >= ALPHA where the paper's test was significant;
- "not reproduced": the opposite sign, or no difference;
- "fitted": the policy's parameters were fitted to every value the finding compares (the
  surrogate and the continuous-Return deficit), so agreement is by construction, not a finding;
- "not run": a row the finding needs is not in the study.

Findings whose one side is a fitted value (the language-only Return rate under the surrogate)
are still judged: the other side is predicted; `anchored_on_fitted` says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

ALPHA = 0.05


@dataclass(frozen=True)
class Finding:
    key: str
    title: str
    paper: str  # the paper's result, as the plan quotes it
    kind: str  # "contrast", "termination", "continuous_deficit"
    a: str = ""
    b: str = ""
    sign: int = 1  # +1: b above a in the paper; -1: b below a
    significant: bool = False  # the paper's own test was significant (p < ALPHA)


FINDINGS: tuple[Finding, ...] = (
    Finding(
        "continuous_deficit", "Continuous Return is harder than the same route one-way",
        "standalone one-way 40.0 % (20/50) vs language-only Return 22.0 % (11/50)",
        "continuous_deficit", "language_only", "oneway", -1, True,
    ),
    Finding(
        "ladder_hint", "Ladder 1: the Oracle hint alone helps little",
        "language-only 23.3 % -> Oracle hint 37.2 % (n = 43, p = 0.180)",
        "contrast", "language_only", "oracle_hint", +1, False,
    ),
    Finding(
        "ladder_arbiter", "Ladder 2: action arbitration makes the information count",
        "Oracle hint 32.4 % -> hint + arbitration 64.9 % (p = 0.008)",
        "contrast", "oracle_hint", "oracle_hint_action", +1, True,
    ),
    Finding(
        "ladder_verifier", "Ladder 3: the terminal verifier adds further",
        "hint + arbitration 70.5 % -> full Oracle 86.0 % (p = 0.125)",
        "contrast", "oracle_hint_action", "full_oracle", +1, False,
    ),
    Finding(
        "ladder_termination", "Ladder 3b: the verifier shrinks the termination deficit",
        "AR - SR: hint + arbitration 11.3 points, full Oracle 4.7 points",
        "termination", "oracle_hint_action", "full_oracle", -1, False,
    ),
    Finding(
        "online_vs_oracle", "Online falls short of full Oracle (the reliability deficit)",
        "full Oracle 85.7 % -> online 59.5 % (n = 42, p = 0.027)",
        "contrast", "full_oracle", "online", -1, True,
    ),
    Finding(
        "online_vs_language", "Online beats language-only",
        "language-only 22.4 % -> online 55.1 % (n = 49, p = 0.0015)",
        "contrast", "language_only", "online", +1, True,
    ),
    Finding(
        "geometry_vs_online", "Geometry-only following falls short of online",
        "online 54.3 % -> geometry-only 23.9 % (n = 46, p = 0.009)",
        "contrast", "online", "geometry_only", -1, True,
    ),
)  # fmt: skip

PROJECT_CONTRASTS: tuple[tuple[str, str], ...] = (
    ("online", "online_ours"),
    ("full_oracle", "online_ours"),
    ("online", "online_belief"),
    ("full_oracle", "online_belief"),
    ("online", "no_gate"),
)
"""The project's rows against the paper's online row and full Oracle (reported, not judged)."""


def plan_pairs() -> list[tuple[str, str]]:
    """Every (a, b) contrast the findings and the project's rows need."""
    pairs = [(f.a, f.b) for f in FINDINGS if f.kind == "contrast"]
    return list(dict.fromkeys(pairs + list(PROJECT_CONTRASTS)))


def _finite(x) -> bool:
    return x is not None and isinstance(x, int | float) and math.isfinite(x)


def _judge(delta, p, finding: Finding) -> str:
    if not _finite(delta) or delta == 0 or math.copysign(1, delta) != finding.sign:
        return "not reproduced"
    if finding.significant and not (_finite(p) and p < ALPHA):
        return "direction only"
    return "reproduced"


def _contrast(f: Finding, contrasts: list[dict]) -> dict:
    row = next((c for c in contrasts if c["a"] == f.a and c["b"] == f.b), None)
    if row is None or not row.get("ran"):
        return {"verdict": "not run"}
    delta = row["sr_b"] - row["sr_a"] if row["pairs"] else float("nan")
    return {
        "verdict": _judge(delta, row["p"], f), "pairs": row["pairs"], "sr_a": row["sr_a"],
        "sr_b": row["sr_b"], "delta": delta, "delta_ci": row["delta_ci"], "p": row["p"],
    }  # fmt: skip


def _termination(f: Finding, table_one: list[dict]) -> dict:
    rows = {r["configuration"]: r for r in table_one}
    if f.a not in rows or f.b not in rows:
        return {"verdict": "not run"}
    da, db = rows[f.a]["deficit"], rows[f.b]["deficit"]
    delta = db - da if _finite(da) and _finite(db) else float("nan")
    return {"verdict": _judge(delta, None, f), "deficit_a": da, "deficit_b": db, "delta": delta}


def _continuous(f: Finding, oneway: dict, fitted_all: bool) -> dict:
    pair = next((p for p in oneway.get("pairs", []) if p["configuration"] == f.a), None)
    if pair is None:
        return {"verdict": "not run"}
    # deficit = standalone - Return: the paper's sign is standalone above the Return.
    delta = -pair["deficit"] if _finite(pair["deficit"]) else float("nan")
    verdict = "fitted" if fitted_all else _judge(delta, pair["p"], f)
    return {
        "verdict": verdict, "pairs": pair["pairs"], "standalone_sr": pair["standalone_sr"],
        "return_sr": pair["return_sr"], "deficit": pair["deficit"],
        "deficit_ci": pair["deficit_ci"], "p": pair["p"],
    }  # fmt: skip


def evaluate(tables: dict, fitted: dict | None) -> list[dict]:
    """The verdict of every finding on one body's tables (`analysis.analyse_body`: needs
    "plan_contrasts", "table_one", "oneway"); fitted: what the policy was fitted to
    (`SurrogateParams.fitted_to`, None for a policy with no fit)."""
    targets = (fitted or {}).get("targets", {})
    fit_config = (fitted or {}).get("configuration")
    out = []
    for f in FINDINGS:
        if f.kind == "contrast":
            got = _contrast(f, tables["plan_contrasts"])
        elif f.kind == "termination":
            got = _termination(f, tables["table_one"])
        else:
            both = "one_way" in targets and "return_given_outbound" in targets
            got = _continuous(f, tables["oneway"], both and fit_config == f.a)
        anchored = fit_config in (f.a, f.b) and "return_given_outbound" in targets
        out.append(
            {
                "key": f.key, "title": f.title, "paper": f.paper, "a": f.a, "b": f.b,
                "sign": f.sign, "needs_significance": f.significant,
                "anchored_on_fitted": bool(anchored and got["verdict"] != "fitted"), **got,
            }
        )  # fmt: skip
    return out
