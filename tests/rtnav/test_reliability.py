"""Reliability guard: threshold table, variants, per-row data, fail-open; the heuristic stand-in."""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rtnav.reliability import guard as rel
from rtnav.reliability.guard import GATE_JOINT, GATE_NONE, GATE_PER_COMPONENT, GuardReason

OPS = ("promotion", "hint", "override", "force_stop", "stop_veto")
# Which component each operation needs under GATE_PER_COMPONENT (pose, bearing, distance).
NEEDS = {"promotion": 0, "hint": 1, "override": 1, "force_stop": 2, "stop_veto": 2}


def reference(r, thr, mode, failed_open):
    """Independent rule table: {op: authorised} for one row."""
    ok = [r[i] >= thr[i] for i in range(3)]
    if failed_open or mode == GATE_NONE:
        return dict.fromkeys(OPS, True)
    if mode == GATE_PER_COMPONENT:
        return {op: ok[NEEDS[op]] for op in OPS}
    return dict.fromkeys(OPS, all(ok))


def test_guard_table_every_mode_and_component_combination():
    thr = np.array([0.70, 0.68, 0.74], np.float32)
    rows = []
    for mode, passes, failed in itertools.product(
        (GATE_JOINT, GATE_NONE, GATE_PER_COMPONENT), itertools.product((0, 1), repeat=3), (0, 1)
    ):
        # Values just above / just below each threshold, and the threshold itself (passes).
        r = [thr[i] if (p and i == 0) else thr[i] + 0.01 if p else thr[i] - 0.01
             for i, p in enumerate(passes)]  # fmt: skip
        rows.append((np.array(r, np.float32), mode, bool(failed)))
    r = jnp.asarray(np.stack([x[0] for x in rows]))
    mode = jnp.asarray([x[1] for x in rows], jnp.int32)
    failed = jnp.asarray([x[2] for x in rows])
    state = rel.GuardState(vetoes=jnp.zeros(len(rows), jnp.int32), failed_open=failed)
    d = jax.jit(rel.decide)(r, state, rel.GuardConfig(thresholds=jnp.asarray(thr), mode=mode))
    for i, (ri, mi, fi) in enumerate(rows):
        want = reference(ri, thr, mi, fi)
        for op in OPS:
            assert bool(getattr(d, op)[i]) == want[op], (op, ri, mi, fi)
        np.testing.assert_array_equal(np.asarray(d.trusted[i]), ri >= thr)
        reason = int(d.reason[i])
        if fi:
            assert reason == GuardReason.FAILED_OPEN
        elif mi == GATE_NONE:
            assert reason == GuardReason.NO_GATE
        elif mi == GATE_PER_COMPONENT:
            assert reason == GuardReason.PER_COMPONENT
        elif all(ri >= thr):
            assert reason == GuardReason.TRUSTED
        else:
            first = int(np.argmin(ri >= thr))
            want_reason = (
                GuardReason.BLOCKED_POSE, GuardReason.BLOCKED_BEARING, GuardReason.BLOCKED_DISTANCE
            )[first]  # fmt: skip
            assert reason == want_reason


def test_per_row_thresholds_are_data():
    """One call, a threshold sweep: the same reliability against three rows of thresholds."""
    r = jnp.tile(jnp.asarray([[0.72, 0.70, 0.76]]), (3, 1))
    thr = jnp.asarray([[0.70, 0.68, 0.74], [0.75, 0.68, 0.74], [0.5, 0.5, 0.8]])
    d = rel.decide(r, rel.init_guard(3), rel.GuardConfig(thresholds=thr))
    np.testing.assert_array_equal(np.asarray(d.hint), [True, False, False])
    assert int(d.reason[1]) == GuardReason.BLOCKED_POSE
    assert int(d.reason[2]) == GuardReason.BLOCKED_DISTANCE


def test_fail_open_after_30_consecutive_promotion_vetoes():
    cfg = rel.DEFAULT_GUARD
    assert cfg.fail_open_after == 30
    low = jnp.asarray([[0.1, 0.1, 0.1]] * 2)
    step = jax.jit(
        lambda s, req: rel.record_promotion(s, req, rel.decide(low, s, cfg).promotion, cfg)
    )
    state = rel.init_guard(2)
    req = jnp.asarray([True, False])
    for i in range(29):
        state = step(state, req)
        # Decisions without a request leave row 1's count alone.
        assert int(state.vetoes[0]) == i + 1 and int(state.vetoes[1]) == 0
    assert not bool(state.failed_open[0])
    assert not bool(rel.decide(low, state, cfg).hint[0])
    state = step(state, req)
    assert bool(state.failed_open[0]) and not bool(state.failed_open[1])
    d = rel.decide(low, state, cfg)
    assert all(bool(getattr(d, op)[0]) for op in OPS)
    assert int(d.reason[0]) == GuardReason.FAILED_OPEN
    assert not bool(d.promotion[1])


def test_a_permitted_promotion_resets_the_veto_count():
    state = rel.GuardState(vetoes=jnp.asarray([29, 29]), failed_open=jnp.zeros(2, bool))
    out = rel.record_promotion(
        state, jnp.asarray([True, True]), jnp.asarray([True, False]), rel.DEFAULT_GUARD
    )
    np.testing.assert_array_equal(np.asarray(out.vetoes), [0, 30])
    np.testing.assert_array_equal(np.asarray(out.failed_open), [False, True])


def test_all_trusted_for_oracle_rows():
    d = rel.all_trusted(3)
    assert all(np.asarray(getattr(d, op)).all() for op in OPS)


NAMES = ("reloc_confidence", "used_overlap", "used_multimodal", "used_ratio", "target_distance")


def heuristic(rows):
    f = jnp.asarray(rows, jnp.float32)
    return np.asarray(rel.HeuristicReliability().score(f, NAMES))


def test_heuristic_standin_properties():
    assert rel.HeuristicReliability.name == "heuristic_standin"
    base = [0.9, 0.6, 0.0, 0.0, 2.0]
    r = heuristic(
        [
            base,
            [0.5, 0.6, 0.0, 0.0, 2.0],  # lower confidence
            [0.9, 0.6, 1.0, 0.95, 2.0],  # multimodal near-tie
            [0.9, 0.6, 0.0, 0.95, 2.0],  # ratio alone (not multimodal) changes nothing
            [0.9, 0.6, 0.0, 0.0, 0.0],  # at the anchor
            [0.9, 0.05, 0.0, 0.0, 2.0],  # tiny overlap
        ]
    )
    assert ((r >= 0) & (r <= 1)).all()
    np.testing.assert_allclose(r[0], [0.9, 0.9, 0.9], atol=1e-6)
    assert (r[1] < r[0]).all() and (r[2] < r[0]).all() and (r[5] < r[0]).all()
    np.testing.assert_allclose(r[3], r[0])
    # Near the anchor only the bearing component drops (to the floor factor).
    np.testing.assert_allclose(r[4], [0.9, 0.9 * 0.8, 0.9], atol=1e-6)


def test_bad_input():
    with pytest.raises(ValueError, match="reliability must be"):
        rel.decide(jnp.zeros((2, 2)), rel.init_guard(2), rel.DEFAULT_GUARD)
    with pytest.raises(ValueError, match="'used_overlap'"):
        rel.HeuristicReliability().score(jnp.zeros((1, 1)), ("reloc_confidence",))
