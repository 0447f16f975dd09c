"""The study's plan, cohorts, bodies, report document and command-line errors."""

from __future__ import annotations

import base64
import json
from dataclasses import replace

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from rtnav.cli.reproduce_cmd import reproduce_command
from rtnav.evaluation.cohort import episode_route_z
from rtnav.evaluation.episode_pool import episode_pool
from rtnav.reproduce import bodies, study_cohorts, study_plan
from rtnav.reproduce.document import Document, to_html, to_markdown

PNG = b"\x89PNG\r\n\x1a\n"


def test_default_plan_meets_the_issue_sizes():
    c = study_plan.StudyConfig()
    assert c.cohort_size >= 500 and c.cohort_size % len(c.families) == 0
    assert c.candidates_per_family == round(c.per_family * 264 / 50)
    # the one-way run (reverse cohort + pilot) fills whole batches of every family
    assert (c.cohort_size + c.pilot_size) % c.batch_size == 0
    assert c.pilot_size % len(c.families) == 0
    assert abs(c.pilot_size / c.cohort_size - 38 / 50) < c.batch_size / c.cohort_size
    s = study_plan.small()
    assert s.cohort_size == len(s.families) and len(s.sweep_names()) == 1
    assert s.sweep_names() == ["online@0.4/0.38/0.44"]
    with pytest.raises(ValueError, match="number of families"):
        study_plan.StudyConfig(episodes=2)


def test_unknown_names_are_kept_as_not_available():
    c = study_plan.StudyConfig(configurations=("language_only", "no_such_row", "online"),
                         sweep_offsets=(0.1, 0.5))  # fmt: skip
    r = study_plan.resolve_plan(c)
    assert [x.name for x in r.table] == ["language_only", "online"]
    assert "unknown configuration" in r.unavailable["no_such_row"]
    # +0.5 clips every threshold to 1
    assert [x.name for x in r.sweep] == ["online@0.8/0.78/0.84", "online@1/1/1"]
    with pytest.raises(ValueError, match="none of the study"):
        study_plan.resolve_plan(study_plan.StudyConfig(configurations=("no_such_row",)))


def test_candidate_pool_is_episode_pool_and_route_z_the_cohort_factor():
    mine, scenes = study_cohorts.candidate_pool("office", 6, 7)  # two scenes, in this process
    ref, ref_scenes = episode_pool("office", 6, 7)
    assert mine == ref and set(scenes) == set(ref_scenes)
    z = study_cohorts.route_z(mine)
    np.testing.assert_allclose(z[[0, 5]], [episode_route_z(ref[i]) for i in (0, 5)], rtol=1e-6)


def _fake_walker(calls):
    """Pilot Outbounds that succeed on pool ids divisible by 4 (ids are 0, 2, 4, 6: pool
    positions 0 and 2), the others ending 1 m + id away; calls records (seed, batch size)."""

    def walker(scenes, seed):
        def walk(batch, stream):
            calls.append((seed, len(batch), stream))
            ids = np.array([e.episode_id for e in batch])
            return {
                "episode_id": ids,
                "success": ids % 4 == 0,
                "distance": 1.0 + ids,
                "infrastructure_failure": np.zeros(len(ids), bool),
            }

        return walk

    return walker


def test_a_selected_cohort_is_the_policy_pilots_best_and_is_kept_on_resume():
    c = study_plan.StudyConfig(families=("office", "aliased"), episodes=4, batch_episodes=4,
                               candidate_ratio=2.0, pilot_ratio=0.5, workers=1)  # fmt: skip
    assert c.cohort == "selected"
    with pytest.raises(ValueError, match="policy under test"):
        study_cohorts.build_cohorts(c)
    calls = []
    got = study_cohorts.build_cohorts(c, _fake_walker(calls))
    # one pilot batch per family, keyed by the family's own pool seed
    assert sorted(s for s, _, _ in calls) == [study_cohorts.pool_seed(0, i, False) for i in (0, 1)]
    for fam in ("office", "aliased"):
        rec = got.record["families"][fam]
        assert rec["chosen"] == [0, 2]  # the two pilot successes, in rank order
        assert rec["pilot_outbounds"]["chosen_episode_ids"] == [0, 4]
        assert rec["cohort_pilot_success_min"] == 1.0 and "candidate_route_z" not in rec
    assert all(e["route_z"] is None for e in got.record["cohort"])
    again = study_cohorts.build_cohorts(c, saved=json.loads(json.dumps(got.record)))
    assert again.cohort == got.cohort and again.record["families"] == got.record["families"]
    with pytest.raises(ValueError, match="unknown cohort rule"):
        study_plan.StudyConfig(cohort="hazard")


def _fake_outbound_walk(calls, fail_at=None):
    """rtnav.evaluation.cohort.outbound_walk's stand-in: _fake_walker's pilots; the call
    numbered fail_at (1-based) raises, as a study killed mid-pilot."""

    def outbound_walk(engine, scenes, seed, size):
        inner = _fake_walker([])(scenes, seed)

        def walk(batch, stream):
            calls.append(batch[0].episode_id)
            if fail_at is not None and len(calls) == fail_at:
                raise RuntimeError("killed")
            return inner(batch, stream)

        return walk

    return outbound_walk


def test_pilots_killed_midway_resume_from_their_saved_batches(tmp_path, monkeypatch):
    from rtnav.reproduce import study

    c = study_plan.StudyConfig(families=("office", "aliased"), episodes=4, batch_episodes=2,
                               candidate_ratio=2.0, pilot_ratio=0.5, workers=1)  # fmt: skip
    engines = {"kinematic": None}  # the stand-in walk never touches the engine
    whole = []
    monkeypatch.setattr(study, "outbound_walk", _fake_outbound_walk(whole))
    (tmp_path / "whole").mkdir()
    ref = study._cohorts(c, tmp_path / "whole", engines, False, lambda _: None)
    assert len(whole) == 4  # 4 candidates per family, batches of 2
    out = tmp_path / "killed"
    out.mkdir()
    first = []
    monkeypatch.setattr(study, "outbound_walk", _fake_outbound_walk(first, fail_at=3))
    with pytest.raises(RuntimeError, match="killed"):
        study._cohorts(c, out, engines, False, lambda _: None)
    assert len(json.loads((out / study.PILOTS_PARTIAL).read_text())) == 2
    again = []
    monkeypatch.setattr(study, "outbound_walk", _fake_outbound_walk(again))
    got = study._cohorts(c, out, engines, True, lambda _: None)
    assert again == whole[2:]  # only the batches not saved are walked again
    assert got.record == ref.record and got.cohort == ref.cohort
    assert not (out / study.PILOTS_PARTIAL).exists()


def test_a_study_borrows_another_studys_cohort_only_under_the_same_cohort_settings(tmp_path):
    from rtnav.reproduce import study

    c = study_plan.StudyConfig(families=("office", "aliased"), episodes=4, batch_episodes=4,
                               candidate_ratio=2.0, pilot_ratio=0.5, workers=1)  # fmt: skip
    src = tmp_path / "source"
    src.mkdir()
    with pytest.raises(ValueError, match="no study.json"):
        study.borrowed_cohorts(c, src)
    got = study_cohorts.build_cohorts(c, _fake_walker([]))
    (src / study.STUDY).write_text(json.dumps({"plan": {"study": c.to_dict()}}))
    (src / study.COHORTS).write_text(json.dumps(got.record))
    # Other rows, sweep or batch size: the same cohort, the same episodes.
    ablation = replace(c, configurations=("online", "geometry_only"), sweep_offsets=())
    record, digest = study.borrowed_cohorts(ablation, src)
    assert len(digest) == 64
    again = study_cohorts.build_cohorts(ablation, saved=record)
    assert again.cohort == got.cohort and again.pilot == got.pilot
    with pytest.raises(ValueError, match="seed 0 there, 1 here"):
        study.borrowed_cohorts(replace(c, seed=1), src)


def test_cohorts_are_interleaved_renumbered_and_recorded():
    c = study_plan.StudyConfig(families=("office", "aliased"), episodes=4, batch_episodes=4,
                         candidate_ratio=2.0, pilot_ratio=0.5, workers=1,
                         cohort="route_factor")  # fmt: skip
    got = study_cohorts.build_cohorts(c)
    assert [e.family for e in got.cohort] == ["office", "aliased"] * 2
    assert [e.episode_id for e in got.cohort] == [0, 2, 4, 6]
    assert [e.episode_id for e in got.reverse] == [1, 3, 5, 7]
    assert [e.episode_id for e in got.pilot] == [8, 10, 12, 14]
    assert len({e.scene_seed for e in got.cohort + got.pilot}) == len(
        {(e.family, e.scene_seed) for e in got.cohort + got.pilot}
    )  # scene seeds are unique across families and pools
    assert all(e.scene_seed in got.scenes for e in got.cohort + got.pilot)
    for fam in ("office", "aliased"):
        rec = got.record["families"][fam]
        z = np.array(rec["candidate_route_z"])
        assert len(z) == 4 and sorted(rec["chosen"]) == sorted(np.argsort(z)[:2].tolist())
    recorded = [e["route_z"] for e in got.record["cohort"]]
    np.testing.assert_allclose(recorded, study_cohorts.route_z(got.cohort), rtol=1e-6)


def test_missing_bodies_are_reported_not_built(monkeypatch):
    monkeypatch.setitem(bodies.BODIES, "go2", ("rtnav.no_such_module", "Go2Body"))
    from rtnav.settings import EvalSettings

    choice = bodies.make_body("go2", EvalSettings())
    assert choice.body is None and "rtnav.no_such_module" in choice.unavailable
    assert bodies.make_body("kinematic", EvalSettings()).body is not None
    with pytest.raises(ValueError, match="unknown body"):
        bodies.parse_bodies("kinematic,legs")


def test_document_renders_tables_and_embeds_figures(tmp_path):
    fig = tmp_path / "figures" / "a.png"
    fig.parent.mkdir()
    fig.write_bytes(PNG + b"rest")
    doc = Document("T")
    doc.p("a < b")
    doc.table(["x", "y|z"], [[1, "2|3"]])
    doc.img(fig, "cap")
    md = to_markdown(doc, tmp_path)
    assert "| x | y\\|z |" in md and "](figures/a.png)" in md
    page = to_html(doc)
    assert "a &lt; b" in page
    assert base64.b64encode(PNG + b"rest").decode() in page
    with pytest.raises(ValueError, match="one cell per header"):
        doc.table(["x"], [[1, 2]])


@pytest.mark.parametrize(
    ("args", "message"),
    [(["--body", "legs"], "unknown body"), (["--episodes", "1"], "number of families"),
     (["--sweep", "a"], "--sweep"), (["--policy", "vla"], "unknown policy"),
     (["--cohort", "hazard"], "unknown cohort rule")],
)  # fmt: skip
def test_command_line_errors(tmp_path, args, message):
    app = typer.Typer()
    app.command()(reproduce_command)
    res = CliRunner().invoke(app, ["--out", str(tmp_path / "r"), *args])
    assert res.exit_code == 2, res.output
    assert message in res.output
    assert not (tmp_path / "r").exists()


def test_plan_replace_keeps_validation():
    with pytest.raises(ValueError, match="listed twice"):
        replace(study_plan.StudyConfig(), configurations=("online", "online"))


def test_resume_keeps_the_plan_when_this_build_only_added_settings(tmp_path):
    """A setting this build added since the study began does not block --resume (its name is
    returned for the session's record); a setting whose value changed does, naming it."""
    from rtnav.reproduce import study

    saved = {"study": {"seed": 0}, "settings": {"lidar": {"beams": 360}}, "configurations": [{}]}
    (tmp_path / study.STUDY).write_text(json.dumps({"plan": saved}))
    mine = {
        "study": {"seed": 0},
        "settings": {"lidar": {"beams": 360, "new_knob": 1.0}, "surrogate": {}},
        "configurations": [{"new_rule": False}],
    }
    added = study._check_out(tmp_path, mine, resume=True)
    assert added == ["settings.lidar.new_knob", "settings.surrogate", "configurations.0.new_rule"]
    mine["settings"]["lidar"]["beams"] = 180
    with pytest.raises(ValueError, match=r"another plan.*settings\.lidar\.beams: 360 -> 180"):
        study._check_out(tmp_path, mine, resume=True)
