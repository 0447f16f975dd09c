"""`rtnav report` on hand-written tables (no simulation): the figures of a run with online and
sweep rows, a study directory's report, and the pieces the command is made of."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from rtnav.cli import report_cmd
from rtnav.cli.main import app
from rtnav.evaluation.results import RunDir
from tests.rtnav.reproduce.synthetic_study import write_study

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    return out, write_study(out)


def test_figures_of_a_run_with_online_and_sweep_rows(study, tmp_path):
    out, plan = study
    run = RunDir.open(out / "kinematic" / "main")
    configs = plan["configurations"] + plan["sweep"]
    drawn, skipped = report_cmd.draw_figures(run, configs, tmp_path)
    assert set(drawn) == {"arrival_success", "failure_distance", "reliability", "sweep"}
    for path in drawn.values():
        assert path.parent == tmp_path and path.read_bytes()[:8] == PNG
    # These tables carry no scene columns: no floor plan, said so.
    assert skipped == {
        "trajectories": "the run's scenes are not procedural (no floor plan to draw)"
    }


def test_sweep_rows_are_the_runs_guard_settings_loosest_first():
    rows = [
        {"name": "online", "r_pose": 0.7, "r_bearing": 0.68, "r_distance": 0.74},
        {"name": "online@0.9/0.9/0.9", "r_pose": 0.9, "r_bearing": 0.9, "r_distance": 0.9},
        {"name": "online:stuck_recovery=off", "r_pose": 0.1, "r_bearing": 0.1, "r_distance": 0.1},
        {"name": "no_gate", "r_pose": 0.7, "r_bearing": 0.68, "r_distance": 0.74},
        {"name": "full_oracle", "r_pose": 0.7, "r_bearing": 0.68, "r_distance": 0.74},
    ]
    got = report_cmd._sweep_rows(rows)
    assert [n for n, _ in got] == ["no_gate", "online", "online@0.9/0.9/0.9"]
    assert got[0][1] is None and got[2][1] == (0.9, 0.9, 0.9)
    assert report_cmd._sweep_rows(rows[:1]) == []


def test_a_study_directory_gets_its_report_rerendered(study):
    out, _ = study
    (out / "REPORT.md").unlink(missing_ok=True)
    res = CliRunner().invoke(app, ["report", str(out)])
    assert res.exit_code == 0, res.output
    assert (out / "REPORT.md").is_file() and "report_md" in res.output


def test_expected_batches_and_ranges():
    runner = {"runner": {"batch_episodes": 4}}
    assert report_cmd.expected_batches({"episodes": 9, **runner}) == 3
    assert report_cmd.expected_batches({"episodes": 9, "episodes_file": {}, **runner}) is None
    study_run = {"episodes": [[0, "office", 1]] * 5, "settings": runner}
    assert report_cmd.expected_batches(study_run) == 2
    assert report_cmd.expected_batches({"synthetic": 0}) is None
    assert report_cmd.ranges([7, 0, 1, 2, 5, 8]) == "0-2, 5, 7-8"
    assert report_cmd.ranges([3]) == "3"


def test_configurations_come_from_names_or_fields():
    got = report_cmd.run_configurations({"configurations": ["language_only", "full_oracle"]})
    assert [c["name"] for c in got] == ["language_only", "full_oracle"]
    assert [c["arbiter"] for c in got] == [False, True]
    fields = [{"name": "x", "arbiter": True, "estimate": 1}]
    assert report_cmd.run_configurations({"configurations": fields}) == fields
    with pytest.raises(ValueError, match="no configurations"):
        report_cmd.run_configurations({})
