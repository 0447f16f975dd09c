"""The pre-registered findings' verdicts (rtnav.reproduce.findings): hand-made tables with known
answers, and the synthetic study's report, where each verdict is recomputed from the episode
file."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from scipy.stats import binomtest

from rtnav.reproduce import findings
from rtnav.reproduce.report import build_report
from tests.rtnav.reproduce.synthetic_study import write_study

SURROGATE_FIT = {
    "configuration": "language_only",
    "targets": {"outbound": 0.9, "return_given_outbound": 0.22, "one_way": 0.40},
}


def _contrast(a, b, sr_a, sr_b, p, pairs=40):
    return dict(a=a, b=b, ran=True, pairs=pairs, sr_a=sr_a, sr_b=sr_b, p=p, delta_ci=(0, 0))


def _tables(over: dict | None = None):
    """Every finding's rows with the paper's direction and p = 0.01."""
    contrasts = [
        _contrast(f.a, f.b, 0.5, 0.5 + 0.2 * f.sign, 0.01)
        for f in findings.FINDINGS
        if f.kind == "contrast"
    ]
    for (a, b), (sr_a, sr_b, p) in (over or {}).items():
        contrasts = [c for c in contrasts if (c["a"], c["b"]) != (a, b)]
        contrasts.append(_contrast(a, b, sr_a, sr_b, p))
    table_one = [
        {"configuration": "oracle_hint_action", "deficit": 0.11},
        {"configuration": "full_oracle", "deficit": 0.05},
    ]
    pair = dict(configuration="language_only", pairs=40, standalone_sr=0.4, return_sr=0.2)
    pair.update(deficit=0.2, deficit_ci=(0.1, 0.3), p=0.004)
    oneway = {"pairs": [pair]}
    return dict(plan_contrasts=contrasts, table_one=table_one, oneway=oneway)


def _verdicts(tables, fitted=None):
    return {f["key"]: f for f in findings.evaluate(tables, fitted)}


def test_the_paper_direction_with_significance_reproduces_every_finding():
    got = _verdicts(_tables())
    assert {k: v["verdict"] for k, v in got.items()} == {
        f.key: "reproduced" for f in findings.FINDINGS
    }
    assert not any(v["anchored_on_fitted"] for v in got.values())


def test_a_significant_finding_without_significance_is_direction_only():
    # The paper's geometry-only gap was significant (p = 0.009): the sign alone is not enough.
    got = _verdicts(_tables({("online", "geometry_only"): (0.6, 0.5, 0.2)}))
    assert got["geometry_vs_online"]["verdict"] == "direction only"
    # The paper's hint step was not significant (p = 0.180): its sign suffices.
    got = _verdicts(_tables({("language_only", "oracle_hint"): (0.2, 0.25, 0.6)}))
    assert got["ladder_hint"]["verdict"] == "reproduced"


def test_the_opposite_sign_or_no_difference_is_not_reproduced():
    # Geometry-only above online, however significant, is the opposite of the paper.
    got = _verdicts(_tables({("online", "geometry_only"): (0.5, 0.9, 1e-6)}))
    assert got["geometry_vs_online"]["verdict"] == "not reproduced"
    got = _verdicts(_tables({("oracle_hint", "oracle_hint_action"): (0.5, 0.5, 1.0)}))
    assert got["ladder_arbiter"]["verdict"] == "not reproduced"
    t = _tables()
    t["table_one"][1]["deficit"] = 0.2  # the verifier widened the termination deficit
    assert _verdicts(t)["ladder_termination"]["verdict"] == "not reproduced"


def test_fitted_values_are_not_findings_and_missing_rows_are_not_run():
    got = _verdicts(_tables(), SURROGATE_FIT)
    # Both sides of the continuous-Return deficit were fit targets of the surrogate.
    assert got["continuous_deficit"]["verdict"] == "fitted"
    assert (
        got["ladder_hint"]["anchored_on_fitted"] and got["online_vs_language"]["anchored_on_fitted"]
    )
    assert not got["geometry_vs_online"]["anchored_on_fitted"]
    t = _tables()
    t["plan_contrasts"] = [
        c for c in t["plan_contrasts"] if "geometry_only" not in (c["a"], c["b"])
    ]
    assert _verdicts(t)["geometry_vs_online"]["verdict"] == "not run"


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("findings")
    write_study(out)
    build_report(out)
    tables = json.loads((out / "tables.json").read_text())["bodies"]["kinematic"]
    files = sorted((out / "kinematic" / "main" / "episodes").glob("*.parquet"))
    t = pq.read_table(files[0])
    eps = {c: t.column(c).to_numpy(zero_copy_only=False) for c in t.column_names}
    return out, tables, eps


def test_the_report_judges_every_finding_from_its_episode_file(study):
    out, tables, eps = study

    def col(name, c):
        sel = eps["configuration"] == name
        return eps[c][sel][np.argsort(eps["episode_id"][sel])].astype(bool)

    names = set(eps["configuration"].tolist())
    got = {f["key"]: f for f in tables["findings"]}
    assert set(got) == {f.key for f in findings.FINDINGS}
    for f in findings.FINDINGS:
        if f.kind != "contrast":
            continue
        if f.a not in names or f.b not in names:
            assert got[f.key]["verdict"] == "not run"
            continue
        both = col(f.a, "outbound_success") & col(f.b, "outbound_success")
        a, b = col(f.a, "return_success")[both], col(f.b, "return_success")[both]
        k, n = int((~a & b).sum()), int((a != b).sum())
        p = binomtest(k, n, 0.5).pvalue if n else 1.0
        delta = b.mean() - a.mean()
        want = (
            "not reproduced"
            if delta == 0 or np.sign(delta) != f.sign
            else "direction only"
            if f.significant and not p < 0.05
            else "reproduced"
        )
        assert got[f.key]["verdict"] == want, f.key
        assert got[f.key]["p"] == pytest.approx(p)
    md = (out / "REPORT.md").read_text()
    assert "Pre-registered findings (kinematic body)" in md
    assert "batch wall s (sum)" in md  # the cost per run, from the run manifests
    for f in findings.FINDINGS:
        assert f.title in md
