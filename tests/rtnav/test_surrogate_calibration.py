"""Surrogate calibration: cohort selection, the candidate-parameter policy, the closed-loop
evaluation on a tiny pool (rates recomputed from the runner's episode tables), the command's
bad input. One evaluator (two compiled blocks) is shared by the module."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace

import jax
import numpy as np
import pytest

from rtnav.policies.surrogate import SurrogatePolicy
from rtnav.policies.surrogate_params import SurrogateParams
from rtnav.protocol import END_NOT_STARTED, END_STOP, ProtocolConfig
from rtnav.reproduce.surrogate_calibration import (
    PAPER_TARGETS,
    CalibrationConfig,
    CandidatePolicy,
    CohortEvaluator,
    OneWayEngine,
    SearchConfig,
    episode_route_z,
    one_way_protocol,
    provenance,
    search_params,
    select_cohort,
)

EPISODES = 2
CANDIDATES = 5
RADIUS = ProtocolConfig().success_radius

# Every error process off: the surrogate then walks its route as the oracle expert does.
PERFECT = replace(
    SurrogateParams(),
    drift_rate=0.0,
    deviation_hazard=0.0,
    oscillation_hazard=0.0,
    stagnation_hazard=0.0,
    premature_stop_hazard=0.0,
    missed_stop_prob=0.0,
)


@pytest.fixture(scope="module")
def cohort():
    return select_cohort("office", EPISODES, seed=1, candidates=CANDIDATES)


@pytest.fixture(scope="module")
def evaluator(cohort):
    return CohortEvaluator(cohort, seed=0, block_chunks=25)


@pytest.fixture(scope="module")
def hand_chosen(evaluator):
    # The uncalibrated defaults, not the shipped file: the test must not move with a refit.
    return evaluator.measure(SurrogateParams())


@pytest.fixture(scope="module")
def perfect(evaluator, hand_chosen):  # after `hand_chosen`: the blocks are compiled by then
    return evaluator.measure(PERFECT)


def test_cohort_is_the_easiest_routes_and_their_reverses(cohort):
    z = cohort.route_z
    assert z.shape == (CANDIDATES,)
    assert len(cohort.episodes) == EPISODES == len(cohort.reverse)
    # The cohort's factors are the EPISODES smallest of the pool, recomputed per episode.
    got = sorted(episode_route_z(e) for e in cohort.episodes)
    np.testing.assert_allclose(got, np.sort(z)[:EPISODES], rtol=0, atol=0)
    for e, r in zip(cohort.episodes, cohort.reverse, strict=True):
        np.testing.assert_array_equal(r.path, e.path[::-1])
        np.testing.assert_array_equal(r.start[:2], e.path[-1])
        assert r.scene_seed == e.scene_seed and r.scene_seed in cohort.scenes
    d = cohort.describe()
    assert d["candidates"] == CANDIDATES and d["cohort_route_z_max"] == pytest.approx(got[-1])


def test_candidate_policy_puts_its_params_in_every_row():
    p = replace(SurrogateParams(), drift_rate=0.31, return_difficulty=3.5)
    pol = CandidatePolicy(SurrogatePolicy(SurrogateParams()), p)
    state = pol.init(3, jax.random.PRNGKey(0))
    np.testing.assert_allclose(np.asarray(state.params.drift_rate), [0.31] * 3, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(state.params.return_difficulty), [3.5] * 3)
    # reset starts a new leg and keeps the parameters.
    again = pol.reset(state, np.array([True, False, True]), jax.random.PRNGKey(1))
    np.testing.assert_allclose(np.asarray(again.params.drift_rate), [0.31] * 3, rtol=1e-6)


def _success(table, leg: str) -> np.ndarray:
    """A leg's success recomputed from its raw columns: executed STOP within the radius."""
    return (
        (table[f"{leg}_end_reason"] == END_STOP)
        & (table[f"{leg}_distance"] <= RADIUS)
        & (table[f"{leg}_end_reason"] != END_NOT_STARTED)
    )


@pytest.mark.parametrize("which", ["hand_chosen", "perfect"])
def test_rates_match_the_runners_episode_tables(request, cohort, which):
    m = request.getfixturevalue(which)
    trips, direct = m.round_trips, m.one_way
    ids = [e.episode_id for e in cohort.episodes]
    np.testing.assert_array_equal(trips["episode_id"], ids)
    np.testing.assert_array_equal(direct["episode_id"], [r.episode_id for r in cohort.reverse])
    assert set(trips["configuration"]) == set(direct["configuration"]) == {"language_only"}

    out = _success(trips, "outbound")
    ret = _success(trips, "return")
    one_way = _success(direct, "outbound")
    # A failed Outbound never starts its Return.
    assert np.all(trips["return_end_reason"][~out] == END_NOT_STARTED)
    r = m.rates
    for name in PAPER_TARGETS:
        assert 0.0 <= r[name] <= 1.0
    assert r["outbound"] == pytest.approx(out.mean())
    assert r["one_way"] == pytest.approx(one_way.mean())
    expect_ret = (ret & out).sum() / out.sum() if out.any() else 0.0
    assert r["return_given_outbound"] == pytest.approx(expect_ret)
    assert r["n_outbound_success"] == out.sum() and r["n_one_way_success"] == one_way.sum()
    # The one-way legs had the Return leg's time budget (200 chunks of 0.5 s), not 100.
    p = ProtocolConfig()
    assert direct["outbound_chunks"].max() <= p.chunks(p.return_budget_s)
    assert m.seconds > 0


def test_without_errors_every_leg_succeeds_and_nothing_recompiles(evaluator, perfect):
    r = perfect.rates
    assert r["outbound"] == 1.0 and r["one_way"] == 1.0, r
    assert r["return_given_outbound"] == 1.0, r
    # Same parameters, same rates (seeded); the block compiled for the first evaluation serves
    # every later one and every leg (Outbound, Return, one-way: budgets are data), traced once.
    assert evaluator.measure(PERFECT).rates == r
    blocks = evaluator.round_trip_engine._blocks
    assert len(blocks) == 1
    for fn in blocks.values():
        if hasattr(fn, "_cache_size"):
            assert fn._cache_size() == 1


def test_one_way_engine_refuses_a_mismatched_source(evaluator):
    rt = evaluator.round_trip_engine
    kwargs = dict(
        body=rt.body,
        policy=rt.policy,
        lidar=rt.lidar,
        memory=rt.memory,
        tracker=rt.tracker,
        runner=rt.runner,
        source=rt,
    )
    with pytest.raises(ValueError, match="protocol"):
        OneWayEngine(protocol=rt.protocol, **kwargs)
    with pytest.raises(ValueError, match="policy"):
        OneWayEngine(protocol=one_way_protocol(rt.protocol), **{**kwargs, "policy": object()})
    p = one_way_protocol(ProtocolConfig())
    assert p.outbound_budget_s == ProtocolConfig().return_budget_s


def _toy_rates(p: SurrogateParams) -> dict[str, float]:
    """Smooth stand-in rates with their targets met at error scale 10, spread 4.5, return 3
    (off the search box's centre)."""
    scale = p.drift_rate / SurrogateParams().drift_rate
    one_way = min(1.0, 0.4 * 10.0 / scale)
    return {
        "outbound": min(1.0, max(0.0, 0.9 + 0.1 * (p.route_difficulty_spread - 4.5))),
        "return_given_outbound": min(1.0, one_way * 0.55 * 3.0 / p.return_difficulty),
        "one_way": one_way,
    }


def test_search_moves_toward_the_targets_within_its_budget():
    calls = []

    def evaluate(p):
        calls.append(p)
        return _toy_rates(p)

    search = SearchConfig()
    best, report = search_params(evaluate, PAPER_TARGETS, 15, search)
    evals = report["evaluations"]
    assert len(evals) == len(calls) == 15  # repeats answered from memory, never re-run
    assert len({tuple(e["params"].values()) for e in evals}) == 15
    # The first evaluation is the box centre; the error scale is recomputed from drift_rate.
    e0, s0, r0 = search.centre()
    assert evals[0]["error_scale"] == pytest.approx(e0)
    assert evals[0]["params"]["route_difficulty_spread"] == pytest.approx(s0)
    assert evals[0]["params"]["return_difficulty"] == pytest.approx(r0)
    base = SurrogateParams()
    for e in evals:
        assert e["error_scale"] == pytest.approx(e["params"]["drift_rate"] / base.drift_rate)
        assert e["params"]["hint_compliance"] == base.hint_compliance  # never fitted
        ratio = e["params"]["oscillation_hazard"] / base.oscillation_hazard
        assert ratio == pytest.approx(e["error_scale"], rel=1e-6)  # the mix is kept
    losses = [e["loss"] for e in evals]
    assert report["best"]["loss"] == min(losses) < losses[0] / 4
    assert best.to_dict() == report["best"]["params"]
    assert report["rounds"][0]["round"] == 0 and len(report["rounds"]) >= 2
    with pytest.raises(ValueError, match="budget must be >= 1"):
        search_params(evaluate, PAPER_TARGETS, 0, search)


def test_config_and_provenance():
    with pytest.raises(ValueError, match="unknown scene family 'nope'"):
        CalibrationConfig(family="nope")
    with pytest.raises(ValueError, match="episodes must be >= 1, got 0"):
        CalibrationConfig(episodes=0)
    with pytest.raises(ValueError, match="candidate_ratio"):
        CalibrationConfig(candidate_ratio=0.5)
    with pytest.raises(ValueError, match="SearchConfig.error_scale"):
        SearchConfig(error_scale=(3.0, 2.0))
    assert CalibrationConfig(episodes=50).candidates == 264
    _, report = search_params(_toy_rates, PAPER_TARGETS, 2, SearchConfig())
    report.update(
        family="office",
        seed=1,
        body="kinematic",
        configuration="language_only",
        cohort={"episodes": 2},
        selection="s",
        one_way_budget_s=100.0,
        total_seconds=1.0,
    )
    prov = provenance(report, "rtnav surrogate calibrate --episodes 2")
    best = report["best"]["measured"]
    tv = prov["targets_vs_measured"]
    lo, hi = PAPER_TARGETS["outbound"]
    assert tv["outbound"]["miss"] == pytest.approx(
        max(lo - best["outbound"], best["outbound"] - hi, 0)
    )
    assert tv["one_way"]["miss"] == pytest.approx(abs(best["one_way"] - 0.40))
    assert [e["loss"] for e in prov["evaluations"]] == [e["loss"] for e in report["evaluations"]]
    assert prov["command"].startswith("rtnav surrogate calibrate")
    json.dumps(prov)


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "rtnav.cli.main", "surrogate", "calibrate", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_cli_bad_input_is_a_one_line_error(tmp_path):
    for args, message in (
        (("--episodes", "0"), "episodes must be >= 1, got 0"),
        (("--family", "nope"), "unknown scene family 'nope'"),
        (("--budget", "0"), "budget must be >= 1, got 0"),
        (("--out", str(tmp_path / "missing" / "p.json")), "does not exist"),
    ):
        res = _cli(*args)
        assert res.returncode == 2, (args, res.stderr)
        lines = [ln for ln in res.stderr.splitlines() if ln.startswith("rtnav: error:")]
        assert len(lines) == 1 and message in lines[0], (args, res.stderr)
        assert "Traceback" not in res.stderr
    assert not any(tmp_path.iterdir())


def test_cli_help_explains_the_fit():
    res = _cli("--help")
    assert res.returncode == 0
    text = " ".join(res.stdout.split())
    for word in ("language-only", "one-way", "--budget", "--episodes", "report.json"):
        assert word in text, word
