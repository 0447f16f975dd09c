"""Metrics: hand cases for SR/AR/SPL/nDTW, McNemar against a hand-computed binomial and the
paper's reported p-values, conditional Return rates and reason tables."""

import math

import numpy as np
import pytest

from rtnav.evaluation.metrics import (
    dtw,
    format_reason_table,
    leg_arrival,
    leg_metrics,
    leg_success,
    mcnemar_exact,
    ndtw,
    override_correctness,
    paired_return_test,
    reason_table,
    return_given_outbound,
    spl,
)
from rtnav.reason_codes import Reason, codes_of


def test_success_and_arrival():
    d = np.array([0.5, 2.99, 3.0, 3.01, 1.0])
    stopped = np.array([True, True, True, True, False])
    np.testing.assert_array_equal(leg_success(d, stopped), [1, 1, 1, 0, 0])
    np.testing.assert_array_equal(leg_arrival(d), [1, 1, 1, 0, 1])


def test_spl_hand_case():
    # (4/5 + 5/5 + 0) / 3; a path shorter than the geodesic counts as 1.
    assert spl([1, 1, 0], [4, 5, 3], [5, 5, 10]) == pytest.approx(0.6)
    assert spl([1], [4], [3]) == pytest.approx(1.0)


def _dtw_reference(q, r):
    """Row-by-row O(nm) recursion in plain Python."""
    n, m = len(r), len(q)
    acc = [[math.inf] * (m + 1) for _ in range(n + 1)]
    acc[0][0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            c = math.dist(r[i - 1], q[j - 1])
            acc[i][j] = c + min(acc[i - 1][j], acc[i][j - 1], acc[i - 1][j - 1])
    return acc[n][m]


def test_dtw_and_ndtw_hand_case():
    path = [(0, 0), (1, 0), (2, 0)]
    ref = [(0, 0), (2, 0)]
    assert dtw(path, ref) == pytest.approx(1.0)  # (0,0)-(0,0), (1,0)-(2,0), (2,0)-(2,0)
    assert ndtw(path, ref) == pytest.approx(math.exp(-1.0 / (2 * 3.0)))
    assert ndtw(ref, ref) == pytest.approx(1.0)
    # A parallel path 1 m off: every matched pair costs 1 m.
    off = [(0, 1), (1, 1), (2, 1)]
    ref3 = [(0, 0), (1, 0), (2, 0)]
    assert ndtw(off, ref3) == pytest.approx(math.exp(-3.0 / (3 * 3.0)))


def test_dtw_matches_reference_on_random_paths():
    rng = np.random.default_rng(0)
    for n, m in [(1, 1), (1, 7), (9, 4), (13, 13)]:
        q, r = rng.normal(size=(m, 2)), rng.normal(size=(n, 2))
        assert dtw(q, r) == pytest.approx(_dtw_reference(q.tolist(), r.tolist()))


def _binomial_two_sided(k, n):
    """Exact two-sided binomial p at 0.5, from the definition (sum of tail probabilities)."""
    k = min(k, n - k)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2**n
    return min(1.0, 2 * tail)


@pytest.mark.parametrize(
    "only_a,only_b,both,neither,paper_p",
    [
        (16, 5, 20, 1, 0.027),  # full Oracle vs online, 42 common episodes
        (1, 9, 2, 12, 0.021),  # standalone vs Return of 24 pairs
        (8, 11, 0, 27, 0.648),  # language-only vs geometry-only, 46 episodes
        (3, 3, 10, 4, None),
        (0, 0, 5, 5, None),
    ],
)
def test_mcnemar(only_a, only_b, both, neither, paper_p):
    a = np.array([1] * only_a + [0] * only_b + [1] * both + [0] * neither, bool)
    b = np.array([0] * only_a + [1] * only_b + [1] * both + [0] * neither, bool)
    perm = np.random.default_rng(1).permutation(a.size)
    r = mcnemar_exact(a[perm], b[perm])
    assert (r.only_a, r.only_b, r.both, r.neither, r.n) == (only_a, only_b, both, neither, a.size)
    expected = 1.0 if only_a + only_b == 0 else _binomial_two_sided(only_b, only_a + only_b)
    assert r.p_value == pytest.approx(expected, rel=1e-9)
    if paper_p is not None:
        assert round(r.p_value, 3) == paper_p
    assert r.rate_a == pytest.approx(a.mean()) and r.rate_b == pytest.approx(b.mean())


def test_paired_return_test_uses_the_common_outbound_subset():
    out_a = np.array([1, 1, 1, 0, 1], bool)
    out_b = np.array([1, 1, 0, 1, 1], bool)
    ret_a = np.array([1, 0, 1, 1, 0], bool)
    ret_b = np.array([0, 0, 0, 0, 1], bool)
    r = paired_return_test(out_a, ret_a, out_b, ret_b)
    assert r.n == 3 and (r.only_a, r.only_b) == (1, 1)


def test_return_given_outbound():
    out = np.array([1, 1, 1, 1, 0], bool)
    ret = np.array([1, 0, 0, 0, 1], bool)  # the last one's Outbound failed: ignored
    arr = np.array([1, 1, 0, 0, 1], bool)
    r = return_given_outbound(out, ret, arr)
    assert (r.n_outbound, r.n_success, r.n_arrival) == (4, 1, 2)
    assert r.sr == pytest.approx(0.25) and r.ar == pytest.approx(0.5)
    assert r.deficit == pytest.approx(0.25)
    with pytest.raises(ValueError, match="arrival"):
        return_given_outbound(out, ret, np.zeros(5, bool))


def test_leg_metrics_hand_case():
    m = leg_metrics(
        final_distance=[1.0, 2.0, 5.0, 4.0],
        stopped=[True, False, True, True],
        path_length=[10.0, 8.0, 12.0, 6.0],
        shortest_length=[8.0, 8.0, 9.0, 6.0],
        min_distance=[0.5, 1.0, 2.5, 3.5],
        ndtw_values=[0.9, 0.8, 0.3, 0.5],
    )
    assert m.n == 4
    assert m.sr == pytest.approx(0.25) and m.ar == pytest.approx(0.5)
    assert m.deficit == pytest.approx(0.25)
    assert m.spl == pytest.approx(0.8 / 4)
    assert m.ne == pytest.approx(3.0)
    assert m.osr == pytest.approx(0.75)
    assert m.ndtw == pytest.approx(0.625)
    assert math.isnan(leg_metrics([1.0], [True], [1.0], [1.0], [1.0]).ndtw)


def test_reason_table():
    R = Reason
    codes = [R.ARB_CONSISTENT, R.ARB_OVERRIDDEN, R.ARB_CONSISTENT, R.HINT_SHOWN, R.ARB_TOO_CLOSE]
    groups = ["oracle", "oracle", "oracle", "oracle", "online"]
    t = reason_table(np.array(codes), np.array(groups), family="arbiter")
    assert list(t) == ["oracle", "online"]
    assert set(t["oracle"]) == {c.name for c in codes_of("arbiter")}  # zeros listed
    assert t["oracle"]["ARB_CONSISTENT"] == (2, pytest.approx(2 / 3))
    assert t["oracle"]["ARB_OVERRIDDEN"] == (1, pytest.approx(1 / 3))
    assert t["oracle"]["ARB_WITHHELD"] == (0, 0.0)
    assert t["online"]["ARB_TOO_CLOSE"] == (1, 1.0)
    everything = reason_table(np.array(codes))
    assert everything["all"]["HINT_SHOWN"] == (1, pytest.approx(0.2))
    text = format_reason_table(t)
    assert "ARB_CONSISTENT" in text and "2 (66.7%)" in text and "online" in text
    with pytest.raises(ValueError, match="unknown reason code"):
        reason_table(np.array([12345]))


def test_override_correctness():
    assert override_correctness([1, 1, 0, 1], [1, 0, 0, 1]) == (3, 2, pytest.approx(2 / 3))
    n, k, share = override_correctness([0, 0], [1, 1])
    assert (n, k) == (0, 0) and math.isnan(share)


def test_bad_input():
    with pytest.raises(ValueError, match="differ in length"):
        mcnemar_exact([1, 0], [1])
    with pytest.raises(ValueError, match="boolean"):
        mcnemar_exact([1, 2], [1, 0])
    with pytest.raises(ValueError, match="radius"):
        leg_success([1.0], [True], radius=0.0)
    with pytest.raises(ValueError, match="1-D"):
        leg_arrival(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="reference"):
        ndtw([(0, 0)], np.zeros((0, 2)))
    with pytest.raises(ValueError, match=">= 0"):
        spl([1], [-1.0], [1.0])


def test_let_through_counts_failed_returns_ending_on_a_stop():
    from rtnav.evaluation.metrics import let_through_stops
    from rtnav.protocol import END_BUDGET, END_INFRASTRUCTURE, END_STOP

    out = [True, True, True, True, False, True]
    ret = [True, False, False, False, False, False]
    end = [END_STOP, END_STOP, END_BUDGET, END_STOP, END_STOP, END_INFRASTRUCTURE]
    infra = [False, False, False, False, False, True]
    lt = let_through_stops(out, ret, end, infra)
    # Failed Returns after a successful Outbound: rows 1-3 (row 5 is infrastructure, row 4's
    # Outbound failed); two of them ended on an executed STOP.
    assert (lt.n_failed, lt.n_on_stop) == (3, 2)
