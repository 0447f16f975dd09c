"""The belief tracker on synthetic round trips (the paper tracker's scenario kit: procedural
scenes, NumPy ray casting, exact or drifting odometry, a kidnap) against NumPy truth, plus
its guard and configuration. The ICP scenarios compile the tracker once per module and are
slow-marked."""

from __future__ import annotations

from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rtnav.evaluation import configurations
from rtnav.evaluation.configurations import GATE_JOINT, GATE_NONE, GATE_PER_COMPONENT
from rtnav.interfaces import decision
from rtnav.kernels.voxel import voxel_downsample
from rtnav.memory import odometry as odo
from rtnav.memory import route_memory as rm
from rtnav.policies.actions import chunk_command
from rtnav.reliability.guard import GuardConfig, GuardReason, belief_guard
from rtnav.tracking import belief_tracker, edge_refinement
from rtnav.tracking import oracle as route_oracle
from rtnav.tracking.belief_config import BELIEF_COLUMNS
from rtnav.tracking.estimate import TrackOutcome
from tests.rtnav.test_route_tracker import CFG, MEMORY, ROUTES, B, office_rows, simulate, wrap_deg

GATE = BELIEF_COLUMNS.index("belief_gate")
W, S_T = CFG.belief.window, len(CFG.belief.yaw_offsets_deg)
TRACKING = W * S_T + 3  # + the scan-odometry registration's 3 seeds
DEAD = replace(CFG, belief=replace(CFG.belief, scan_odometry=False))  # odometry increments only


def test_belief_guard_authorises_by_the_belief_alone():
    ok = jnp.asarray([True, False, False, True])
    rel = jnp.asarray([[0.1, 0.1, 0.1], [1.0, 1.0, 1.0], [0.9, 0.9, 0.9], [0.9, 0.5, 0.9]])
    mode = jnp.asarray([GATE_JOINT, GATE_JOINT, GATE_NONE, GATE_PER_COMPONENT])
    g = belief_guard(ok, rel, GuardConfig(thresholds=(0.7, 0.68, 0.74), mode=mode))
    allowed = [True, False, True, True]
    for op in (g.hint, g.force_stop, g.stop_veto, g.promotion):
        assert np.asarray(op).tolist() == allowed
    # The override also needs the pose reliability over its threshold (row 0: 0.1 < 0.7).
    assert np.asarray(g.override).tolist() == [False, False, True, True]
    loose = belief_guard(ok, rel, GuardConfig(thresholds=(0.7, 0.68, 0.74), mode=mode), False)
    assert np.asarray(loose.override).tolist() == allowed
    assert np.asarray(g.reason).tolist() == [
        GuardReason.BELIEF_TRUSTED, GuardReason.BELIEF_BLOCKED, GuardReason.NO_GATE,
        GuardReason.BELIEF_TRUSTED,
    ]  # fmt: skip
    # Otherwise the calibrated reliabilities only fill `trusted` (logs).
    assert np.asarray(g.trusted).tolist()[0] == [False, False, False]
    assert not np.asarray(g.failed_open).any()
    with pytest.raises(ValueError, match="belief_guard"):
        belief_guard(ok[:2], rel)


def test_online_belief_configuration_rows():
    configs = configurations.resolve("online_ours,online_belief")
    assert [c.belief for c in configs] == [False, True]
    on, bel = configs
    # Both run the project's rules (the ours preset), as does no paper row.
    assert configurations.preset_of(on) == configurations.preset_of(bel) == "ours"
    paper = configurations.resolve("online")[0]
    assert configurations.preset_of(paper) == "paper"
    # Same interfaces and thresholds as the online row under the project's rules; only the
    # estimate, the arbiter's turn dead band and the stuck recovery (full Oracle's: none) differ.
    assert bel.turn_margin_deg > 0 and on.turn_margin_deg == 0
    assert on.stuck_recovery and not bel.stuck_recovery
    assert bel.stuck_recovery == configurations.BUILTIN["full_oracle"].stuck_recovery
    ours = {"name": "", "belief": True, "turn_margin_deg": bel.turn_margin_deg}
    ours["stuck_recovery"] = False
    assert {**on.to_dict(), **ours} == {**bel.to_dict(), "name": ""}
    rc = decision.RowConfig.from_arrays(configurations.row_arrays(configs, np.array([0, 1, 1])))
    assert np.asarray(rc.belief).tolist() == [False, True, True]
    arrays = configurations.row_arrays(configs[:1], np.array([0]))
    arrays.pop("belief")  # arrays of an older writer: no belief rows
    assert not np.asarray(decision.RowConfig.from_arrays(arrays).belief).any()
    with pytest.raises(ValueError, match="online estimate"):
        configurations.Configuration("x", estimate=configurations.ESTIMATE_ORACLE, belief=True)


def _kit(config):
    """The scenario kit's jitted steps with the belief tracker (config) as `track`."""
    step = jax.jit(lambda o, k, s: odo.integrate_command(o, chunk_command(k) * s, 0.5))
    voxel = jax.jit(lambda p, m: voxel_downsample(p, m, MEMORY.voxel, MEMORY.points))
    record = jax.jit(lambda m, o, p, k, t: rm.record(m, o, p, k, t, jnp.ones(B, bool), MEMORY))
    finalize = jax.jit(lambda m, o, p, k, t: rm.finalize(m, o, p, k, t, jnp.ones(B, bool), MEMORY))
    track = jax.jit(lambda s, m, o, p, k: belief_tracker.track(s, m, o, p, k, config))
    oracle = jax.jit(lambda m, t, s: route_oracle.oracle_estimate(m, t, s, config))
    return dict(
        step=step, voxel=voxel, record=record, finalize=finalize, track=track, oracle=oracle
    )


@pytest.fixture(scope="module")
def fns():
    return _kit(CFG)


@pytest.fixture(scope="module")
def perfect(fns):
    scenes, starts = office_rows()
    return simulate(fns, scenes, starts, ROUTES)


@pytest.mark.slow
def test_perfect_odometry_tracks_the_true_anchor_and_authorises(perfect):
    e, o = perfect.est, perfect.oracle
    # The belief's cells follow the oracle's target rule: the same target throughout.
    assert (e["anchor_index"] == o["anchor_index"]).mean() > 0.97
    assert (e["anchor_index"][-1] == 0).all()
    far = perfect.true_distance > 0.3
    assert wrap_deg(e["bearing"] - perfect.true_bearing)[far].max() < 2.0
    assert np.abs(e["distance"] - perfect.true_distance).max() < 0.06
    # Every decision: W candidates x S_t seeds + scan odometry, evidence accepted, gate open;
    # the first also measures the memory's edges.
    assert (e["registrations"][1:] == TRACKING).all()
    edges = edge_refinement.registrations(perfect.memory.count, CFG)
    np.testing.assert_array_equal(e["registrations"][0], TRACKING + np.asarray(edges))
    assert (e["outcome"] == TrackOutcome.BELIEF_UPDATED).all()
    assert e["belief"][..., GATE].mean() > 0.95
    assert np.isfinite(e["features"]).all()


@pytest.mark.slow
def test_drifted_odometry_is_corrected(fns):
    scenes, starts = office_rows()
    run = simulate(fns, scenes, starts, ROUTES, drift=(1.05, 1.08), noise=0.01)
    far = run.true_distance > 0.3
    err = wrap_deg(run.est["bearing"] - run.true_bearing)[far]
    dead = wrap_deg(run.dead_bearing - run.true_bearing)[far]
    assert np.median(dead) > 8.0 and np.median(err) < 1.5 and err.max() < 6.0
    assert (run.est["anchor_index"] == run.oracle["anchor_index"]).mean() > 0.95


KICK = np.array([1.5, -1.0, 1.2])  # the odometry suddenly believes it moved 1.8 m, 69 deg


@pytest.mark.slow
def test_scan_odometry_ignores_an_odometry_kidnap(fns):
    scenes, starts = office_rows()
    run = simulate(fns, scenes, starts, ROUTES, kidnap=(16, KICK))
    far = run.true_distance > 0.3
    assert wrap_deg(run.est["bearing"] - run.true_bearing)[far].max() < 3.0
    assert (run.est["anchor_index"] == run.oracle["anchor_index"]).mean() > 0.97
    assert (run.est["registrations"][1:] == TRACKING).all()


@pytest.mark.slow
def test_kidnap_without_scan_odometry_closes_the_gate_then_recovers():
    scenes, starts = office_rows()
    run = simulate(_kit(DEAD), scenes, starts, ROUTES, kidnap=(16, KICK))
    e = run.est
    err = wrap_deg(e["bearing"] - run.true_bearing)
    far = run.true_distance > 0.3
    assert (err[18][far[18]] > 20).any()  # the kidnap is visible
    # Wrong fits from the kicked prediction are not evidence: the registrations go stale, the
    # gate closes and every row runs the wide recovery registration.
    assert (e["belief"][17:24, :, GATE] == 0).any(0).all()
    assert (e["outcome"][17:] == TrackOutcome.BELIEF_RECOVERY).any(0).all()
    assert (e["registrations"][17:] > W * S_T).any(0).all()
    late = slice(30, None)
    assert err[late][far[late]].max() < 3.0 and e["relocalised"][late].all()
    assert (e["anchor_index"][late] == run.oracle["anchor_index"][late]).all()


@pytest.mark.slow
def test_deterministic(fns, perfect):
    scenes, starts = office_rows()
    again = simulate(fns, scenes, starts, ROUTES)
    for k, v in perfect.est.items():
        np.testing.assert_array_equal(v, again.est[k], err_msg=k)
