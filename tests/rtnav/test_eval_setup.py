"""Configurations, settings, Table I and the eval command's bad-input handling."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.stats import binomtest

from rtnav import settings
from rtnav.evaluation import configurations as C
from rtnav.evaluation import table1


def test_paper_rows_resolve_with_their_interfaces():
    rows = C.resolve(",".join(C.PAPER_TABLE))
    assert [r.name for r in rows] == list(C.PAPER_TABLE)
    by = {r.name: r for r in rows}
    assert not (by["language_only"].hint or by["language_only"].arbiter)
    assert by["oracle_hint"].hint and not by["oracle_hint"].arbiter
    assert by["full_oracle"].verifier and by["full_oracle"].estimate == C.ESTIMATE_ORACLE
    assert by["online"].stuck_recovery and by["online"].estimate == C.ESTIMATE_ONLINE
    assert by["geometry_only"].follower and not by["geometry_only"].hint
    arrays = C.row_arrays(rows, np.array([0, 4, 4]))
    np.testing.assert_array_equal(arrays["hint"], [False, True, True])
    np.testing.assert_allclose(arrays["thresholds"][1], [0.70, 0.68, 0.74])
    # The paper's arbiter everywhere; the belief row carries its turn dead band.
    np.testing.assert_array_equal(arrays["turn_margin_deg"], [0.0, 0.0, 0.0])
    belief = C.row_arrays(C.resolve("online,online_belief"), np.array([0, 1]))
    assert belief["turn_margin_deg"].tolist() == [0.0, C.BUILTIN["online_belief"].turn_margin_deg]
    assert C.BUILTIN["online_belief"].turn_margin_deg > 0
    with pytest.raises(ValueError, match="turn_margin_deg"):
        C.Configuration("x", turn_margin_deg=20.0)


def test_threshold_copies_and_bad_names():
    grid = C.with_thresholds(C.BUILTIN["online"], [(0.5, 0.6, 0.7), (0.9, 0.9, 0.9)])
    assert grid[0].name == "online@0.5/0.6/0.7" and grid[1].r_distance == 0.9
    with pytest.raises(ValueError, match="unknown configuration 'bogus'"):
        C.resolve("online,bogus")
    with pytest.raises(ValueError, match="twice"):
        C.resolve("online,online")
    with pytest.raises(ValueError, match="need an estimate"):
        C.Configuration("x", hint=True)


def test_settings_from_toml_and_overrides(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(
        "episodes = 8\n[protocol]\nreturn_budget_s = 120.0\n[tracker.icp]\nmax_iterations = 8\n"
    )
    s = settings.load(f, {"family": "aliased"})
    assert s.episodes == 8 and s.family == "aliased"
    assert s.protocol.return_budget_s == 120.0 and s.tracker.icp.max_iterations == 8
    d = s.to_dict()
    assert d["protocol"]["return_budget_s"] == 120.0 and d["lidar"]["num_beams"] == 360
    f.write_text("[protocol]\nbogus = 1\n")
    with pytest.raises(ValueError, match="unknown setting protocol.'bogus'"):
        settings.load(f)


def test_table_one_counts_and_paired_p_values():
    rng = np.random.default_rng(0)
    n = 30
    out = rng.random(n) < 0.9
    a = rng.random(n) < 0.3
    b = rng.random(n) < 0.7
    eps = {
        "configuration": np.array(["a"] * n + ["b"] * n),
        "episode_id": np.concatenate([np.arange(n), np.arange(n)[::-1]]),
        "outbound_success": np.concatenate([out, out[::-1]]),
        "return_success": np.concatenate([a, b[::-1]]),
        "return_arrival": np.concatenate([a, b[::-1]]),
        "return_distance": np.ones(2 * n),
    }
    rows = table1.table_one(eps, ["a", "b"])
    assert rows[0]["outbound"] == rows[1]["outbound"] == int(out.sum())
    assert rows[1]["successes"] == int((b & out).sum())
    only_a, only_b = int((a & ~b & out).sum()), int((~a & b & out).sum())
    expect = binomtest(only_b, only_a + only_b, 0.5).pvalue if only_a + only_b else 1.0
    assert rows[1]["p_vs_previous"] == pytest.approx(expect)
    assert "| b |" in table1.format_table(rows)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--configs", "online,bogus"], "unknown configuration 'bogus'"),
        (["--family", "castle"], "unknown scene family 'castle'"),
        (["--episodes", "0"], "episodes must be >= 1"),
        (["--policy", "remote"], "policy 'remote' needs servers"),
        (["--policy", "remote", "--servers", "nohost"], "nohost"),
        (["--policy", "remote", "--protocol", "vla-eval", "--servers", "h:1"], "ws:// URL"),
    ],
)
def test_eval_bad_input_exits_2_with_one_line(args, message, tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "rtnav.cli.main", "eval", *args, "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("rtnav: error:")]
    assert len(lines) == 1 and message in lines[0]
    assert not (out / "manifest.json").exists()


def test_threshold_suffix_makes_sweep_rows():
    rows = C.resolve("online@0.8/0.6/0.74,online@0.5/0.5/0.5,online")
    assert [r.name for r in rows] == ["online@0.8/0.6/0.74", "online@0.5/0.5/0.5", "online"]
    assert (rows[0].r_pose, rows[0].r_bearing, rows[0].r_distance) == (0.8, 0.6, 0.74)
    assert rows[0].estimate == C.BUILTIN["online"].estimate and rows[0].arbiter
    for bad in ("online@0.8/0.6", "online@a/b/c", "online@1.5/0.5/0.5", "bogus@0.5/0.5/0.5"):
        with pytest.raises(ValueError):
            C.resolve(bad)


def test_field_overrides_make_ablation_rows():
    rows = C.resolve(
        "full_oracle:stuck_recovery=on:turn_margin_deg=2,online@0.8/0.6/0.74:gate=none"
    )
    a, b = rows
    assert a.name == "full_oracle:stuck_recovery=on:turn_margin_deg=2"
    assert a.stuck_recovery and a.turn_margin_deg == 2.0 and a.estimate == C.ESTIMATE_ORACLE
    assert (a.hint, a.arbiter, a.verifier) == (True, True, True)
    assert b.gate == C.GATE_NONE and b.r_pose == 0.8 and b.estimate == C.ESTIMATE_ONLINE
    # Unchanged fields are the base's: the override row differs from it in what was named only.
    base = C.BUILTIN["full_oracle"].to_dict()
    changed = {k for k, v in a.to_dict().items() if base[k] != v}
    assert changed == {"name", "stuck_recovery", "turn_margin_deg"}
    for bad in (
        "online:bogus=1",
        "online:hint",
        "online:hint=maybe",
        "online:turn_margin_deg=x",
        "online:turn_margin_deg=30",
        "online:estimate=sonar",
        "full_oracle:belief=on",
    ):
        with pytest.raises(ValueError):
            C.resolve(bad)


def test_remote_policy_from_settings():
    from rtnav.build import frame_provider, make_policy
    from rtnav.envs.render import RgbFrames

    s = settings.load(
        None,
        {
            "policy": "remote",
            "remote": {"servers": ["a:1", "b:2"], "request_timeout_s": 5.0, "rgb": True},
        },
    )
    with make_policy(s.policy, s) as policy:
        assert policy.jittable is False and policy.needs_rgb
        assert policy.config.servers == ("a:1", "b:2") and policy.config.protocol == "navila"
        assert policy.config.pool.request_timeout_s == 5.0
        assert isinstance(frame_provider(policy), RgbFrames)
    no_rgb = settings.load(None, {"policy": "remote", "remote": {"servers": ["a:1"], "rgb": False}})
    with make_policy(no_rgb.policy, no_rgb) as policy:
        assert not policy.needs_rgb and frame_provider(policy) is None
    assert frame_provider(make_policy("surrogate")) is None
    with pytest.raises(ValueError, match="needs servers"):
        settings.load(None, {"policy": "remote"})
    with pytest.raises(ValueError, match="unknown policy"):
        make_policy("gpt")
