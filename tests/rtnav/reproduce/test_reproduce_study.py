"""`rtnav reproduce --small` at an even smaller size, end to end (kinematic body, oracle expert,
three cheap configurations and one name this build lacks): the report's tables against the
episode and decision files, read here with pyarrow and recomputed by hand (scipy's exact
binomial test for every McNemar p), and the figures."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from scipy.stats import binomtest

from rtnav.reproduce import run_and_report
from rtnav.reproduce.study_plan import StudyConfig, small

# Three compiles of the chunk step (Outbound, the main Return, the one-way Return) dominate:
# minutes on 2 CPU cores, so the module runs with `-m slow`; the report stage alone runs in the
# default suite (test_reproduce_report.py, on a hand-written study).
pytestmark = pytest.mark.slow

PNG = b"\x89PNG\r\n\x1a\n"
CONFIGS = ("language_only", "oracle_hint", "full_oracle", "no_such_row")


def tiny(policy: str = "oracle_expert", configs=CONFIGS, sweep=()) -> StudyConfig:
    """--small, smaller: one family (two cohort and two pilot episodes), three cheap rows."""
    c = small(StudyConfig())
    return StudyConfig(
        configurations=configs, families=("office",), episodes=2, batch_episodes=2,
        block_chunks=25, policy=policy, sweep_offsets=sweep, bootstrap=c.bootstrap,
    )  # fmt: skip


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro")
    result = run_and_report(tiny(), out, ["kinematic"])
    return out, result


def _table(folder):
    files = sorted((folder).glob("*.parquet"))
    t = pa.concat_tables([pq.read_table(f) for f in files])
    return {c: t.column(c).to_numpy(zero_copy_only=False) for c in t.column_names}


def _load(out):
    tables = json.loads((out / "tables.json").read_text())["bodies"]["kinematic"]
    eps = _table(out / "kinematic" / "main" / "episodes")
    steps = _table(out / "kinematic" / "main" / "steps")
    oneway = _table(out / "kinematic" / "oneway" / "episodes")
    return tables, eps, steps, oneway


def _col(eps, name, col):
    sel = eps["configuration"] == name
    return eps[col][sel][np.argsort(eps["episode_id"][sel])]


def _mcnemar_p(a, b):
    only_a, only_b = int((a & ~b).sum()), int((~a & b).sum())
    return 1.0 if only_a + only_b == 0 else binomtest(only_b, only_a + only_b, 0.5).pvalue


def test_table_one_counts_and_p_values_match_the_episode_files(study):
    out, _ = study
    t, eps, _, _ = _load(out)
    rows = {r["configuration"]: r for r in t["table_one"]}
    assert list(rows) == ["language_only", "oracle_hint", "full_oracle"]
    n = len(np.unique(eps["episode_id"]))
    assert n == 2
    for name, r in rows.items():
        out_ok = _col(eps, name, "outbound_success")
        succ = _col(eps, name, "return_success") & out_ok
        arr = _col(eps, name, "return_arrival") & out_ok
        assert r["episodes"] == n and r["outbound"] == out_ok.sum()
        assert (r["successes"], r["arrivals"]) == (succ.sum(), arr.sum())
        assert r["successes"] <= r["arrivals"] <= r["outbound"] <= r["episodes"]
        if r["outbound"]:
            assert r["sr"] == pytest.approx(succ.sum() / out_ok.sum())
        for key in ("sr", "ar", "sr_common"):
            if r[key] is not None:
                lo, hi = r[f"{key}_ci"]
                assert lo <= r[key] <= hi
        if r["compared_with"] is not None:
            partner = r["compared_with"]
            pair = _col(eps, partner, "outbound_success") & out_ok
            a = _col(eps, partner, "return_success")[pair]
            b = _col(eps, name, "return_success")[pair]
            assert r["p"] == pytest.approx(_mcnemar_p(a, b), rel=1e-12)
            assert r["pairs"] == pair.sum()
    assert [rows[k]["compared_with"] for k in rows] == [None, "language_only", "oracle_hint"]


def test_decision_tables_add_up_to_the_step_file(study):
    out, _ = study
    t, _, steps, _ = _load(out)
    ret = steps["leg"] == "return"
    for name, r in t["reasons"].items():
        sel = ret & (steps["configuration"] == name)
        assert r["decisions"] == sel.sum()
        forced = int((steps["verifier_reason"][sel] == 303).sum())  # Reason.VER_FORCE
        assert r["shares"]["STOP forced"]["count"] == forced
    for col in t["arbiter"].values():
        assert sum(c["count"] for c in col["codes"].values()) == col["n"]
        assert col["n"] == (ret & (steps["configuration"] == col["configuration"])).sum()
    ov = t["overrides"]["full_oracle"]
    sel = ret & (steps["configuration"] == "full_oracle")
    assert ov["executed"] == steps["overridden"][sel].sum()
    assert ov["executed_correct"] <= ov["executed"]


def test_oneway_deficit_and_pilot_match_the_oneway_file(study):
    out, _ = study
    t, eps, _, oneway = _load(out)
    cohort = json.loads((out / "cohorts.json").read_text())
    ids = np.sort(np.unique(eps["episode_id"]))
    by_id = dict(zip(oneway["episode_id"].tolist(), oneway["outbound_success"], strict=True))
    alone = np.array([by_id[int(e) ^ 1] for e in ids], bool)  # reverse routes have odd ids
    o = t["oneway"]
    assert o["standalone_successes"] == alone.sum() and o["routes"] == len(ids)
    for p in o["pairs"]:
        pair = _col(eps, p["configuration"], "outbound_success")
        ret = _col(eps, p["configuration"], "return_success")
        assert p["pairs"] == pair.sum()
        assert p["p"] == pytest.approx(_mcnemar_p(alone[pair], ret[pair]), rel=1e-12)
    pilot_ids = [e["episode_id"] for e in cohort["pilot"]]
    assert len(pilot_ids) == 2 and all(e % 2 == 0 and e not in ids for e in pilot_ids)
    pilot = np.isin(oneway["episode_id"], pilot_ids)
    assert o["pilot"]["outbound_successes"] == oneway["outbound_success"][pilot].sum()


def test_report_names_what_is_missing_and_embeds_png_figures(study):
    out, result = study
    md = (out / "REPORT.md").read_text()
    page = (out / "report.html").read_text()
    assert "no_such_row" in md and "not available in this build" in md
    assert "| language_only |" in md and "paper" in md
    figures = [p for k, p in result["written"].items() if not k.startswith("report")]
    assert {p.name for p in figures} >= {
        "kinematic_arrival_success.png", "kinematic_failure_distance.png",
    }  # fmt: skip
    for p in figures:
        assert p.read_bytes()[:8] == PNG
        assert f"figures/{p.name}" in md
    assert page.count("data:image/png;base64,") == len(figures)
    assert "Figure 'reliability' not drawn" in md  # no online-estimate row in this study
    study_json = json.loads((out / "study.json").read_text())
    assert study_json["plan"]["unavailable"].keys() == {"no_such_row"}
    assert study_json["environment"]["versions"]["jax"]


def test_resume_reuses_the_finished_runs_and_refuses_another_plan(study):
    out, _ = study
    before = (out / "kinematic" / "main" / "manifest.json").read_text()
    again = run_and_report(tiny(), out, ["kinematic"], resume=True)
    assert (out / "kinematic" / "main" / "manifest.json").read_text() == before
    assert again["written"]["report_md"].exists()
    with pytest.raises(ValueError, match="--resume"):
        run_and_report(tiny(), out, ["kinematic"])
    with pytest.raises(ValueError, match="another plan"):
        run_and_report(tiny(policy="surrogate"), out, ["kinematic"], resume=True)


def test_online_rows_fill_the_reliability_and_sweep_tables(tmp_path):
    out = tmp_path / "online"
    config = tiny("surrogate", ("language_only", "online"), sweep=(-0.3,))
    result = run_and_report(config, out, ["kinematic"])
    t, eps, steps, _ = _load(out)
    assert {"kinematic_reliability.png", "kinematic_sweep.png"} <= {
        p.name for p in result["written"].values()
    }
    ret = steps["leg"] == "return"
    for r in t["sweep"]:
        sel = ret & (steps["configuration"] == r["configuration"])
        assert r["decisions"] == sel.sum()
        assert r["authorised"] == (steps["hint_reason"][sel] == 100).sum()  # HINT_SHOWN
        assert r["overrides"] == steps["overridden"][sel].sum()
    sel = ret & (steps["configuration"] == "online")
    finite = np.isfinite(steps["bearing"][sel]) & np.isfinite(steps["true_bearing"][sel])
    finite &= np.isfinite(steps["distance"][sel]) & np.isfinite(steps["true_distance"][sel])
    r = steps["r_bearing"][sel]
    finite &= np.isfinite(r) & (r >= 0) & (r <= 1)
    assert t["reliability"]["online"]["bearing"]["n"] == finite.sum()
    assert [x["configuration"] for x in t["sweep"]] == ["online@0.4/0.38/0.44", "online"]
