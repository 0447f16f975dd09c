"""Protocol bookkeeping: leg ends, budgets, motionless rows, success and arrival."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from rtnav import protocol as P

CFG = P.ProtocolConfig()


def _status(b=5):
    return P.start_leg(jnp.ones((b,), bool), jnp.full((b,), 10.0))


def test_confirm_scan_is_a_full_turn_in_chunks():
    # 360 deg at pi/6 rad/s in 0.5 s chunks of 15 deg.
    assert CFG.confirm_chunks == 24
    assert P.ProtocolConfig(confirm_turn_deg=180.0).confirm_chunks == 12
    assert CFG.chunks(CFG.outbound_budget_s) == 100 and CFG.chunks(CFG.return_budget_s) == 200


def test_each_end_reason():
    st = _status(5)
    stop = jnp.array([True, False, False, False, False])
    fallen = jnp.array([False, True, False, False, False])
    moved = jnp.array([0.0, 0.2, 0.2, 0.0, 0.2])
    st = P.after_chunk(st, stop, moved, jnp.zeros(5), jnp.full((5,), 9.0), 100, fallen, CFG)
    np.testing.assert_array_equal(st.end_reason, [P.END_STOP, P.END_FALLEN, 0, 0, 0])
    np.testing.assert_array_equal(st.active, [False, False, True, True, True])
    assert bool(st.stopped[0]) and not bool(st.stopped[1])
    # Ended rows no longer accumulate anything.
    before = st
    st = P.after_chunk(st, jnp.ones(5, bool), jnp.ones(5), jnp.zeros(5), jnp.zeros(5), 100,
                       jnp.zeros(5, bool), CFG)  # fmt: skip
    np.testing.assert_array_equal(st.chunks[:2], before.chunks[:2])
    np.testing.assert_array_equal(st.path_length[:2], before.path_length[:2])


def test_budget_and_motionless():
    st = _status(2)
    still_limit = CFG.chunks(CFG.motionless_s)
    moved = jnp.array([0.25, 0.0])
    for _ in range(still_limit - 1):
        st = P.after_chunk(st, jnp.zeros(2, bool), moved, jnp.zeros(2), jnp.ones(2), 1000,
                           jnp.zeros(2, bool), CFG)  # fmt: skip
    assert bool(st.active[1])
    st = P.after_chunk(st, jnp.zeros(2, bool), moved, jnp.zeros(2), jnp.ones(2), 1000,
                       jnp.zeros(2, bool), CFG)  # fmt: skip
    assert int(st.end_reason[1]) == P.END_MOTIONLESS and bool(st.active[0])
    # A turn in place counts as motion.
    st2 = _status(1)
    for _ in range(still_limit + 3):
        st2 = P.after_chunk(st2, jnp.zeros(1, bool), jnp.zeros(1), jnp.full((1,), 0.26),
                            jnp.ones(1), 1000, jnp.zeros(1, bool), CFG)  # fmt: skip
    assert bool(st2.active[0])
    st3 = _status(1)
    for _ in range(3):
        st3 = P.after_chunk(st3, jnp.zeros(1, bool), jnp.ones(1), jnp.zeros(1), jnp.ones(1), 3,
                            jnp.zeros(1, bool), CFG)  # fmt: skip
    assert int(st3.end_reason[0]) == P.END_BUDGET
    np.testing.assert_allclose(st3.path_length, 3.0)
    np.testing.assert_allclose(st3.min_goal_distance, 1.0)


def test_success_needs_a_stop_inside_the_radius_and_a_started_leg():
    st = P.start_leg(jnp.array([True, True, True, False]), jnp.full((4,), 5.0))
    st = st.replace(stopped=jnp.array([True, False, True, False]))
    success, arrival = P.leg_success(st, jnp.array([2.9, 2.0, 3.1, 0.0]), CFG)
    np.testing.assert_array_equal(success, [True, False, False, False])
    np.testing.assert_array_equal(arrival, [True, True, False, False])
