"""The rule presets: every row named after the paper resolves to the paper's text rule by rule,
the `ours` preset switches the project's rules on (and only them), single rules stay
overridable, and a bad preset or rule name is a one-line error (exit 2).

The expected values below are written from the paper's text (its method and setup sections),
not read from the code's constants, so a changed default fails here.
"""

import subprocess
import sys
from dataclasses import fields

import numpy as np
import pytest

from rtnav import settings
from rtnav.evaluation import configurations as cf
from rtnav.interfaces import decision
from rtnav.interfaces.arbiter import ArbiterConfig
from rtnav.interfaces.follower import FollowerConfig
from rtnav.interfaces.stuck_recovery import StuckConfig
from rtnav.interfaces.verifier import DEFER_WAIT, DRIVE_LINE, VerifierConfig
from rtnav.reliability.guard import PAPER_RELOC_CONFIDENCE, PAPER_THRESHOLDS, GuardConfig
from rtnav.tracking.tracker_config import TRACKER_RULES, TrackerConfig

RTNAV = [sys.executable, "-c", "from rtnav.cli.main import app; app()"]

PAPER_ROWS = ("language_only", "oracle_hint", "oracle_hint_action", "full_oracle", "online",
              "geometry_only")  # fmt: skip

# The paper's numbers, by component (field: value).
PAPER_ICP = {"max_iterations": 16, "max_correspondence": 0.45, "basin_translation": 0.35,
             "basin_rotation_deg": 20.0, "multimodal_ratio": 0.85, "multimodal_translation": 0.75,
             "multimodal_rotation_deg": 45.0, "confidence_gain": 1.5}  # fmt: skip
PAPER_TRACKER = {"min_inliers": 12, "min_overlap": 0.12, "min_confidence": 0.15,
                 "min_confidence_recovery": 0.35, "closure_translation": 0.75,
                 "closure_bearing_deg": 30.0, "rebuild_ratio": 1.5, "vote_quality_ratio": 0.85,
                 "vote_near": 0.75, "trend_min_drop": 0.05, "votes_needed": 3,
                 "votes_window": 5, "similar_votes_needed": 5, "similar_votes_window": 8,
                 "windows": (4, 8, 16, 32), "recovery_yaw_seeds": 24}  # fmt: skip
# "24 yaw seeds (-180..165 deg every 15 deg)" at every registration.
PAPER_TRACKING_SEEDS = [-180.0 + 15.0 * i for i in range(24)]
PAPER_VERIFIER = {"high_confidence": 0.5, "radius": 3.0, "anchor_radius": 3.0,
                  "confirm_needed": 3, "streak_needed": 2}  # fmt: skip
PAPER_ARBITER = {"min_target_distance": 0.35, "forward_deg": 15.0, "conflict_deg": 30.0,
                 "corridor_length": 1.0, "corridor_half_width": 0.42, "forward_chunks": 3,
                 "turn_chunks": 3}  # fmt: skip
PAPER_STUCK = {"still_queries": 8, "still_motion": 0.15, "min_home_distance": 5.0,
               "drive_progress": 0.8, "max_attempts": 5, "attempt_queries": 12,
               "turn_tolerance_deg": 25.0, "flip_yaw_deg": 12.0, "flip_queries": 2}  # fmt: skip
PAPER_FOLLOWER = {"lookahead": 0.65, "entry_deg": 28.0, "exit_deg": 12.0}


def _check(obj, table):
    for name, want in table.items():
        got = getattr(obj, name)
        assert np.allclose(got, want), f"{type(obj).__name__}.{name} = {got}, paper: {want}"


def test_paper_rows_follow_the_paper_rule_by_rule():
    for row in cf.resolve(list(PAPER_ROWS) + ["no_gate"]):
        assert row.ours_rules == (), row.name
        assert cf.preset_of(row) == "paper"
        assert row.reloc_confidence == 0.90
        assert (row.r_pose, row.r_bearing, row.r_distance) == (0.70, 0.68, 0.74)
        assert row.turn_margin_deg == 0.0 and not row.belief
    assert PAPER_RELOC_CONFIDENCE == 0.90 and tuple(PAPER_THRESHOLDS) == (0.70, 0.68, 0.74)
    assert GuardConfig().fail_open_after == 30
    t = TrackerConfig()
    _check(t.icp, PAPER_ICP)
    _check(t, PAPER_TRACKER)
    assert list(t.grid_offsets_deg) == PAPER_TRACKING_SEEDS
    v = VerifierConfig()
    _check(v, PAPER_VERIFIER)
    assert v.drive_toward == DRIVE_LINE  # "drive towards the estimated home"
    assert v.defer_mode == DEFER_WAIT  # a deferred STOP is not executed; navigation goes on
    _check(ArbiterConfig(), PAPER_ARBITER)
    _check(StuckConfig(), PAPER_STUCK)
    _check(FollowerConfig(), PAPER_FOLLOWER)


def test_paper_rows_run_the_paper_rules_per_row():
    rows = cf.resolve(list(PAPER_ROWS) + ["online_ours"])
    rc = decision.RowConfig.from_arrays(cf.row_arrays(rows, np.arange(len(rows))))
    for name in TRACKER_RULES:
        np.testing.assert_array_equal(np.asarray(getattr(rc.tracker_rules, name)), [0] * 6 + [1])
    for name in decision.VERIFIER_RULES:
        np.testing.assert_array_equal(np.asarray(getattr(rc, name)), [0] * 6 + [1])


def test_ours_preset_switches_exactly_the_projects_rules():
    online, ours, belief = cf.resolve("online,online_ours,online_belief")
    assert set(ours.ours_rules) == set(cf.OURS_RULES) == set(belief.ours_rules)
    assert set(cf.OURS_RULES) == set(TRACKER_RULES) | set(decision.VERIFIER_RULES)
    # Nothing but the rules differs between the paper's online row and the project's.
    differ = {f.name for f in fields(online) if getattr(online, f.name) != getattr(ours, f.name)}
    assert differ == {"name", *cf.OURS_RULES}
    (again,) = cf.resolve(["online:rules=ours"])
    assert again.ours_rules == ours.ours_rules


def test_single_rules_stay_overridable():
    one, back = cf.resolve("online:trend_cap=on,online:rules=ours:trend_cap=off")
    assert one.ours_rules == ("trend_cap",) and cf.preset_of(one) == "mixed"
    assert set(back.ours_rules) == set(cf.OURS_RULES) - {"trend_cap"}
    (paper,) = cf.resolve(["online_ours:rules=paper"])
    assert paper.ours_rules == ()


def test_run_wide_preset_names_the_rows_it_changes():
    s = settings.EvalSettings(
        rules="ours", configurations=("online", "online_belief", "full_oracle:rules=paper")
    )
    assert s.configurations == ("online:rules=ours", "online_belief", "full_oracle:rules=paper")
    assert settings.EvalSettings(rules="paper").configurations == cf.PAPER_TABLE
    rows = cf.resolve(list(s.configurations))
    assert [cf.preset_of(r) for r in rows] == ["ours", "ours", "paper"]


@pytest.mark.parametrize(
    "names, match",
    [
        ("online:rules=fancy", "choose from paper, ours"),
        ("online:trend_caps=on", "key rules or one of"),
        ("online:trend_cap=maybe", "true or false"),
    ],
)
def test_bad_names_are_one_line_errors(names, match):
    with pytest.raises(ValueError, match=match):
        cf.resolve(names)
    with pytest.raises(ValueError, match="choose from paper, ours"):
        settings.EvalSettings(rules="fancy")


@pytest.mark.parametrize(
    "args",
    [["--configs", "online:rules=fancy"], ["--configs", "online:no_such_rule=on"]],
)
def test_cli_exits_2_on_a_bad_preset_or_rule(tmp_path, args):
    out = subprocess.run(
        [*RTNAV, "eval", *args, "--out", str(tmp_path / "r")],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2, out.stderr
    lines = [x for x in out.stderr.strip().splitlines() if x.strip()]
    assert len(lines) == 1 and ("paper, ours" in lines[0] or "no_such_rule" in lines[0])


def test_toml_bad_preset_exits_2(tmp_path):
    cfg = tmp_path / "s.toml"
    cfg.write_text('rules = "fancy"\n')
    out = subprocess.run(
        [*RTNAV, "eval", "--config", str(cfg), "--out",
         str(tmp_path / "r")],
        capture_output=True,
        text=True,
    )  # fmt: skip
    assert out.returncode == 2, out.stderr
    assert "choose from paper, ours" in out.stderr and len(out.stderr.strip().splitlines()) == 1
