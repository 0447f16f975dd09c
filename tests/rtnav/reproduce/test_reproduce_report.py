"""The report stage on a hand-written study directory (every kind of row, online and sweep
rows included): tables.json against the files it was computed from, every figure a PNG that
the HTML page embeds, and the report's statements about what did not run."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from scipy.stats import binomtest

from rtnav.policies.actions import bearing_class
from rtnav.reason_codes import Reason
from rtnav.reproduce.report import build_report
from tests.rtnav.reproduce.synthetic_study import write_study

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    plan = write_study(out)
    written = build_report(out)
    tables = json.loads((out / "tables.json").read_text())["bodies"]["kinematic"]

    def read(run, table):
        files = sorted((out / "kinematic" / run / table).glob("*.parquet"))
        t = pq.read_table(files[0])
        return {c: t.column(c).to_numpy(zero_copy_only=False) for c in t.column_names}

    return out, plan, written, tables, read("main", "episodes"), read("main", "steps")


def test_every_figure_is_drawn_and_embedded(report):
    out, _, written, _, _, _ = report
    figs = {k: p for k, p in written.items() if not k.startswith("report")}
    names = {"arrival_success", "failure_distance", "trajectories", "reliability", "sweep"}
    assert set(figs) == {f"kinematic_{n}" for n in names}
    for p in figs.values():
        assert p.read_bytes()[:8] == PNG and p.stat().st_size > 5000
    page = (out / "report.html").read_text()
    assert page.count("data:image/png;base64,") == len(figs)
    md = (out / "REPORT.md").read_text()
    assert "no_such_row" in md and "no trained policy" in md
    assert md.count("not available in this build") >= 2  # the configuration and the go2 body


def test_table_one_and_contrasts_match_the_files(report):
    _, plan, _, t, eps, _ = report
    names = [c["name"] for c in plan["configurations"]]
    assert [r["configuration"] for r in t["table_one"]] == names

    def col(name, c):
        sel = eps["configuration"] == name
        return eps[c][sel][np.argsort(eps["episode_id"][sel])]

    for r in t["table_one"]:
        out = col(r["configuration"], "outbound_success")
        assert r["outbound"] == out.sum()
        assert r["successes"] == (col(r["configuration"], "return_success") & out).sum()
        if r["compared_with"]:
            a = col(r["compared_with"], "return_success")[out]
            b = col(r["configuration"], "return_success")[out]
            k, n = int((~a & b).sum()), int((a != b).sum())
            assert r["p"] == pytest.approx(binomtest(k, n, 0.5).pvalue if n else 1.0)
    partners = {r["configuration"]: r["compared_with"] for r in t["table_one"]}
    assert partners["no_gate"] == "online" and partners["online"] == "full_oracle"
    ran = {(c["a"], c["b"]): c for c in t["contrasts"]}
    assert ran[("full_oracle", "online")]["ran"] and not ran[("online", "geometry_only")]["ran"]


def test_decision_tables_match_the_step_file(report):
    _, plan, _, t, _, steps = report
    ret = steps["leg"] == "return"
    for name, r in t["reasons"].items():
        sel = ret & (steps["configuration"] == name)
        assert r["decisions"] == sel.sum()
        deferred = (steps["verifier_reason"][sel] == int(Reason.VER_DEFER)).sum()
        assert r["shares"]["STOP deferred"]["count"] == deferred
    auth = t["arbiter"]["online (authorised)"]
    sel = ret & (steps["configuration"] == "online")
    excluded = np.isin(steps["arbiter_reason"][sel], [int(Reason.ARB_WITHHELD),
                       int(Reason.ARB_TOO_CLOSE), int(Reason.ARB_OFF)])  # fmt: skip
    assert auth["n"] == (~excluded).sum()
    assert auth["codes"]["ARB_OVERRIDDEN"]["count"] == steps["overridden"][sel].sum()
    over = steps["overridden"][sel]
    true_class = np.asarray(bearing_class(steps["true_target_bearing"][sel]))
    strict = over & (np.asarray(bearing_class(steps["bearing"][sel])) == true_class)
    assert t["overrides"]["online"]["executed_strict_correct"] == strict.sum()
    sweep = {r["configuration"]: r for r in t["sweep"]}
    assert set(sweep) == {"no_gate", "online", *[c["name"] for c in plan["sweep"]]}
    for name, r in sweep.items():
        sel = ret & (steps["configuration"] == name)
        assert r["authorised"] == (steps["hint_reason"][sel] == int(Reason.HINT_SHOWN)).sum()
    assert any(r["pareto"] for r in t["sweep"])
    rel = t["reliability"]["online"]["bearing"]
    assert 0 < rel["n"] <= sel.sum() and sum(b["count"] for b in rel["diagram"]) == rel["n"]
    picks = t["trajectories"]
    assert len(picks) == 4 and any(p["episode_id"] is not None for p in picks)


def test_report_names_what_ran_and_that_nothing_was_fitted(report):
    """The oracle expert's study: its stand-ins are named and no value is marked fitted."""
    out = report[0]
    md = (out / "REPORT.md").read_text()
    assert "What ran (kinematic body): policy: oracle expert" in md
    assert "body: kinematic stand-in" in md and "online rows: synthetic" in md
    assert "Fitted values: none" in md and "(fitted)" not in md
    assert not any(line.rstrip().endswith("| fitted |") for line in md.splitlines())
