"""The report's cost section names the pilots of a borrowed cohort: a study run with
--cohort-from reads its cohort, and the pilot wall time is the source study's."""

from __future__ import annotations

import json

from rtnav.reproduce.report_cost import borrowed_sessions


def test_a_borrowed_cohort_brings_its_pilot_sessions(tmp_path):
    source = tmp_path / "cohort"
    source.mkdir()
    sessions = [
        {"environment": {"device_kind": "cpu"}, "timings": {"cohorts_s": 2000.0}},
        {"environment": {"device_kind": "cpu"}, "timings": {"cohorts_s": 422.5}},
    ]
    (source / "study.json").write_text(json.dumps({"sessions": sessions}))
    study = {"plan": {"cohort_from": {"study": str(source), "cohorts_sha256": "x"}}}
    rows = borrowed_sessions(tmp_path / "repro", study)
    assert rows == [[1, "cpu", "cohorts_s", "2000.0"], [2, "cpu", "cohorts_s", "422.5"]]
    # the recorded path relative to another working directory: found beside the study
    study["plan"]["cohort_from"]["study"] = "elsewhere/cohort"
    assert borrowed_sessions(tmp_path / "repro", study) == rows
    assert borrowed_sessions(tmp_path / "repro", {"plan": {}}) == []
    study["plan"]["cohort_from"]["study"] = "gone"
    assert borrowed_sessions(tmp_path / "repro", study) == []
