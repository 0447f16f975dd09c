"""Terminal verifier (D3): every outcome from docs/method.md, "Interfaces", under the paper's
rules and the project's (`ours`), a deferred STOP never accepted (and the original defect as an
ablation), the veto drive, jit and batching."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rtnav.interfaces.verifier import (
    DEFAULT_VERIFIER,
    DEFER_APPROACH,
    DEFER_SCAN,
    DEFER_WAIT,
    DRIVE_LINE,
    DRIVE_ROUTE,
    VerifierConfig,
    VerifierState,
    init_state,
    verify,
)
from rtnav.policies.actions import FORWARD, LEFT, RIGHT, STOP
from rtnav.reason_codes import Reason, codes_of

R = Reason
DEFAULTS = dict(
    vla=(FORWARD, 2),
    conf=0.9,
    home=2.0,
    home_bearing=0.0,
    anchor_d=5.0,
    anchor_from_start=8.0,
    guard=True,
    enabled=True,
    confirm=0,
    streak=0,
    defers=0,
    veto_left=0,
    accepts=False,  # exhausted_accepts: the defect's ablation
    ours=False,  # the project's rules: support_accepts, veto_defers, defer scan, route drive
)
WAIT = (FORWARD, 0)  # the paper's defer: nothing moves this chunk, the policy is asked again

# (overrides of DEFAULTS, expected reason, expected executed (kind, chunks), expected new state
#  (confirm, streak, defers, veto_left))
TABLE = [
    # STOP requests
    (dict(vla=(STOP, 0)), R.VER_ACCEPT, (STOP, 0), (1, 0, 0, 0)),
    (dict(vla=(STOP, 0), conf=0.5, home=3.0), R.VER_ACCEPT, (STOP, 0), (1, 0, 0, 0)),
    (dict(vla=(STOP, 0), home=4.0), R.VER_VETO, (FORWARD, 2), (0, 0, 0, 2)),
    (dict(vla=(STOP, 0), home=4.0, home_bearing=60.0), R.VER_VETO, (LEFT, 3), (0, 0, 0, 2)),
    (dict(vla=(STOP, 0), home=4.0, home_bearing=-25.0), R.VER_VETO, (RIGHT, 2), (0, 0, 0, 2)),
    (dict(vla=(STOP, 0), conf=0.49), R.VER_DEFER, WAIT, (0, 0, 1, 0)),
    (dict(vla=(STOP, 0), conf=0.49, ours=True), R.VER_DEFER, (LEFT, 3), (0, 0, 1, 0)),
    (dict(vla=(STOP, 0), conf=0.2, home=9.0), R.VER_DEFER, WAIT, (0, 0, 1, 0)),
    (dict(vla=(STOP, 0), conf=0.2, defers=4), R.VER_DEFER_HELD, WAIT, (0, 0, 5, 0)),
    (dict(vla=(STOP, 0), conf=0.2, defers=4, ours=True), R.VER_DEFER_HELD, (LEFT, 3), (0, 0, 5, 0)),
    (
        dict(vla=(STOP, 0), conf=0.2, defers=4, accepts=True),
        R.VER_DEFER_EXHAUSTED,
        (STOP, 0),
        (0, 0, 0, 0),
    ),
    # a veto the guard refuses: the paper lets the request stand; ours defers it
    (dict(vla=(STOP, 0), home=4.0, guard=False), R.VER_VETO_GUARD_STOP, (STOP, 0), (0, 0, 0, 0)),
    (
        dict(vla=(STOP, 0), home=4.0, guard=False, ours=True),
        R.VER_VETO_GUARD_BLOCKED,
        (LEFT, 3),
        (0, 0, 1, 0),
    ),
    # weak confidence with anchor support near the start: the paper defers (a request is
    # accepted only on high confidence within the radius); ours accepts on home support
    (
        dict(vla=(STOP, 0), conf=0.2, anchor_d=1.0, anchor_from_start=2.0, streak=1),
        R.VER_DEFER,
        WAIT,
        (0, 2, 1, 0),
    ),
    (
        dict(vla=(STOP, 0), conf=0.2, anchor_d=1.0, anchor_from_start=2.0, streak=1, ours=True),
        R.VER_ACCEPT,
        (STOP, 0),
        (0, 2, 0, 0),
    ),
    # no STOP request
    (dict(), R.VER_NO_STOP_REQUEST, (FORWARD, 2), (1, 0, 0, 0)),
    (dict(confirm=2), R.VER_FORCE, (STOP, 0), (3, 0, 0, 0)),
    (dict(confirm=2, conf=0.4), R.VER_NO_STOP_REQUEST, (FORWARD, 2), (0, 0, 0, 0)),
    (dict(confirm=2, home=3.5), R.VER_NO_STOP_REQUEST, (FORWARD, 2), (0, 0, 0, 0)),
    (
        dict(conf=0.1, home=7.0, anchor_d=2.5, anchor_from_start=3.0, streak=1),
        R.VER_FORCE,
        (STOP, 0),
        (0, 2, 0, 0),
    ),
    (
        dict(anchor_d=2.5, anchor_from_start=3.1, streak=1),
        R.VER_NO_STOP_REQUEST,
        (FORWARD, 2),
        (1, 0, 0, 0),
    ),
    (dict(confirm=2, guard=False), R.VER_FORCE_GUARD_BLOCKED, (FORWARD, 2), (3, 0, 0, 0)),
    (
        dict(anchor_d=1.0, anchor_from_start=1.0, streak=1, guard=False),
        R.VER_FORCE_GUARD_BLOCKED,
        (FORWARD, 2),
        (1, 2, 0, 0),
    ),
    (dict(vla=(RIGHT, 1), veto_left=2, home=5.0), R.VER_VETO_DRIVE, (FORWARD, 2), (0, 0, 0, 1)),
    (dict(vla=(STOP, 0), veto_left=2), R.VER_ACCEPT, (STOP, 0), (1, 0, 0, 0)),
    # a non-STOP query resets the defer count
    (dict(defers=3), R.VER_NO_STOP_REQUEST, (FORWARD, 2), (1, 0, 0, 0)),
    # verifier off: everything passes through, STOP included
    (dict(vla=(STOP, 0), enabled=False, home=9.0), R.VER_OFF, (STOP, 0), (0, 0, 0, 0)),
    (dict(enabled=False, confirm=2), R.VER_OFF, (FORWARD, 2), (2, 0, 0, 0)),
]


def _pack(rows):
    cases = [{**DEFAULTS, **row[0]} for row in rows]
    col = lambda k, dtype=np.float32: jnp.asarray(np.array([c[k] for c in cases], dtype))  # noqa: E731
    state = VerifierState(
        confirm=col("confirm", np.int32),
        streak=col("streak", np.int32),
        defers=col("defers", np.int32),
        veto_left=col("veto_left", np.int32),
    )
    args = dict(
        vla_kind=jnp.asarray([c["vla"][0] for c in cases], jnp.int32),
        vla_chunks=jnp.asarray([c["vla"][1] for c in cases], jnp.int32),
        confidence=col("conf"),
        home_distance=col("home"),
        home_bearing=jnp.deg2rad(col("home_bearing")),
        anchor_distance=col("anchor_d"),
        anchor_from_start=col("anchor_from_start"),
        guard_ok=col("guard", bool),
        enabled=col("enabled", bool),
        exhausted_accepts=col("accepts", bool),
        support_accepts=col("ours", bool),
        veto_defers=col("ours", bool),
    )
    ours = col("ours", bool)
    args["config"] = DEFAULT_VERIFIER.replace(
        defer_mode=jnp.where(ours, DEFER_SCAN, DEFAULT_VERIFIER.defer_mode),
        drive_toward=jnp.where(ours, DRIVE_ROUTE, DEFAULT_VERIFIER.drive_toward),
    )
    return state, args


@pytest.fixture(scope="module")
def verify_jit():
    return jax.jit(verify)


def test_table(verify_jit):
    state, args = _pack(TABLE)
    d, s = verify_jit(state, **args)
    for i, row in enumerate(TABLE):
        got = (R(int(d.reason[i])), (int(d.kind[i]), int(d.chunks[i])))
        assert got == (row[1], row[2]), f"row {i}: {row[0]}"
        new = (int(s.confirm[i]), int(s.streak[i]), int(s.defers[i]), int(s.veto_left[i]))
        assert new == row[3], f"row {i} state: {row[0]}"
        assert bool(d.stop[i]) == (row[2][0] == STOP)


def test_table_covers_every_verifier_code():
    assert {row[1] for row in TABLE} == set(codes_of("verifier"))


def _run(
    verify_jit, steps, config=DEFAULT_VERIFIER, state=None, exhausted_accepts=False, ours=False
):
    """Feed one row a sequence of dicts (overrides of DEFAULTS); returns reasons and stops.
    ours: the project's verifier rules (config's defer_mode / drive_toward then unused)."""
    state = init_state(1) if state is None else state
    reasons, stops, actions = [], [], []
    for step in steps:
        _, args = _pack([({**step, "accepts": exhausted_accepts, "ours": ours},)])
        if not ours:
            args["config"] = config
        d, state = verify_jit(state, **args)
        reasons.append(R(int(d.reason[0])))
        stops.append(bool(d.stop[0]))
        actions.append((int(d.kind[0]), int(d.chunks[0])))
    return reasons, stops, actions


@pytest.mark.parametrize("ours, action", [(False, WAIT), (True, (LEFT, 3))])
def test_a_deferred_stop_is_never_accepted(verify_jit, ours, action):
    weak_stop = dict(vla=(STOP, 0), conf=0.2)
    reasons, stops, actions = _run(verify_jit, [weak_stop] * 12, ours=ours)
    assert reasons == [R.VER_DEFER] * 4 + [R.VER_DEFER_HELD] * 8
    assert not any(stops)
    assert all(a == action for a in actions)  # the wait (paper) or in-place scan (ours) goes on
    # Evidence that turns still decides: a confident request near home is accepted.
    reasons, stops, _ = _run(verify_jit, [weak_stop] * 6 + [dict(vla=(STOP, 0))])
    assert reasons[-1] == R.VER_ACCEPT and stops[-1]


def test_the_defect_ablation_accepts_after_the_bound(verify_jit):
    weak_stop = dict(vla=(STOP, 0), conf=0.2)
    reasons, stops, actions = _run(verify_jit, [weak_stop] * 5, exhausted_accepts=True, ours=True)
    assert reasons == [R.VER_DEFER] * 4 + [R.VER_DEFER_EXHAUSTED]
    assert stops == [False] * 4 + [True]
    assert all(a == (LEFT, 3) for a in actions[:4])  # in-place scan, 4 x 45 = 180 degree


def test_defer_count_is_consecutive(verify_jit):
    weak_stop = dict(vla=(STOP, 0), conf=0.2)
    move = dict(conf=0.2)
    reasons, stops, _ = _run(verify_jit, [weak_stop] * 3 + [move] + [weak_stop] * 4)
    assert reasons[:3] == [R.VER_DEFER] * 3 and reasons[3] == R.VER_NO_STOP_REQUEST
    assert reasons[4:] == [R.VER_DEFER] * 4 and not any(stops)


@pytest.mark.parametrize("max_defers", [0, 1, 7])
def test_defer_bound_is_configurable(verify_jit, max_defers):
    cfg = VerifierConfig(max_defers=max_defers)
    steps = [dict(vla=(STOP, 0), conf=0.2)] * (max_defers + 1)
    reasons, stops, _ = _run(verify_jit, steps, cfg, exhausted_accepts=True)
    assert reasons == [R.VER_DEFER] * max_defers + [R.VER_DEFER_EXHAUSTED]
    assert stops == [False] * max_defers + [True]
    reasons, stops, _ = _run(verify_jit, steps, cfg)
    assert reasons == [R.VER_DEFER] * max_defers + [R.VER_DEFER_HELD] and not any(stops)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(
        st.tuples(st.booleans(), st.floats(0.0, 1.0), st.floats(0.0, 8.0), st.booleans()),
        min_size=1,
        max_size=14,
    )
)
@pytest.mark.parametrize("ours", [False, True])
def test_stop_executes_only_on_accept_or_force(verify_jit, ours, seq):
    steps = [
        dict(vla=(STOP, 0) if s else (FORWARD, 1), conf=c, home=h, guard=g) for s, c, h, g in seq
    ]
    reasons, stops, actions = _run(verify_jit, steps, ours=ours)
    streak = 0
    for reason, stop, action in zip(reasons, stops, actions, strict=True):
        # The paper's verifier also executes a STOP whose veto the guard refused.
        terminal = {R.VER_ACCEPT, R.VER_FORCE} | (set() if ours else {R.VER_VETO_GUARD_STOP})
        assert stop == (reason in terminal) == (action[0] == STOP)
        deferred = (R.VER_DEFER, R.VER_VETO_GUARD_BLOCKED, R.VER_DEFER_HELD)
        if reason in deferred:
            assert not stop
        # Held only after max_defers consecutive deferred requests.
        if reason == R.VER_DEFER_HELD:
            assert streak >= VerifierConfig().max_defers
        streak = streak + 1 if reason in deferred else 0
        if stop:
            break


def test_veto_drives_home_for_the_configured_queries(verify_jit):
    far_stop = dict(vla=(STOP, 0), home=6.0, home_bearing=-50.0)
    move = dict(vla=(LEFT, 1), home=6.0, home_bearing=-50.0)
    reasons, stops, actions = _run(verify_jit, [far_stop, move, move, move])
    assert reasons == [R.VER_VETO, R.VER_VETO_DRIVE, R.VER_VETO_DRIVE, R.VER_NO_STOP_REQUEST]
    assert actions[:3] == [(RIGHT, 3)] * 3 and actions[3] == (LEFT, 1)
    assert not any(stops)
    reasons, _, actions = _run(verify_jit, [far_stop, move], VerifierConfig(veto_drive_queries=1))
    assert reasons == [R.VER_VETO, R.VER_NO_STOP_REQUEST]


@pytest.mark.parametrize("toward, want", [(DRIVE_ROUTE, LEFT), (DRIVE_LINE, RIGHT)])
def test_veto_drive_follows_the_route_or_the_line(toward, want):
    # Home lies 50 deg to the right (behind a wall, say); the route's target anchor 60 deg left.
    z = jnp.zeros((1,), jnp.int32)
    state = VerifierState(confirm=z, streak=z, defers=z, veto_left=z)
    cfg = VerifierConfig(drive_toward=toward)
    d, _ = verify(
        state, jnp.array([STOP]), jnp.array([0]), jnp.array([0.9]), jnp.array([6.0]),
        jnp.deg2rad(jnp.array([-50.0])), jnp.array([5.0]), jnp.array([8.0]), config=cfg,
        route_bearing=jnp.deg2rad(jnp.array([60.0])),
    )  # fmt: skip
    assert int(d.reason[0]) == R.VER_VETO and int(d.kind[0]) == want and not bool(d.stop[0])


def test_confirm_counter_forces_after_three_queries(verify_jit):
    near = dict(conf=0.8, home=2.5)
    reasons, stops, _ = _run(verify_jit, [near, near, dict(conf=0.3), near, near, near])
    assert reasons == [R.VER_NO_STOP_REQUEST] * 5 + [R.VER_FORCE]
    assert stops[-1]


def test_defer_approach_mode(verify_jit):
    cfg = VerifierConfig(defer_mode=DEFER_APPROACH)
    _, _, actions = _run(verify_jit, [dict(vla=(STOP, 0), conf=0.1, home_bearing=5.0)], cfg)
    assert actions == [(FORWARD, 1)]
    _, _, actions = _run(verify_jit, [dict(vla=(STOP, 0), conf=0.1, home_bearing=-50.0)], cfg)
    assert actions == [(RIGHT, 1)]


def test_non_finite_estimates_are_weak_evidence(verify_jit):
    nan = float("nan")
    reasons, stops, actions = _run(
        verify_jit, [dict(vla=(STOP, 0), home=nan, home_bearing=nan, anchor_d=nan)]
    )
    assert reasons == [R.VER_DEFER] and not stops[0] and actions == [WAIT]


def _random_inputs(rng, t, b):
    return dict(
        vla_kind=jnp.asarray(rng.choice([FORWARD, LEFT, STOP], (t, b), p=[0.5, 0.2, 0.3])),
        vla_chunks=jnp.asarray(rng.integers(1, 4, (t, b))),
        confidence=jnp.asarray(rng.random((t, b)), jnp.float32),
        home_distance=jnp.asarray(rng.uniform(0, 6, (t, b)), jnp.float32),
        home_bearing=jnp.asarray(rng.uniform(-3, 3, (t, b)), jnp.float32),
        anchor_distance=jnp.asarray(rng.uniform(0, 5, (t, b)), jnp.float32),
        anchor_from_start=jnp.asarray(rng.uniform(0, 6, (t, b)), jnp.float32),
        guard_ok=jnp.asarray(rng.random((t, b)) < 0.8),
    )


def _scan(state, inputs):
    def body(s, x):
        d, s = verify(s, **x)
        return s, d

    return jax.lax.scan(body, state, inputs)


def test_rows_independent_of_batch_composition():
    rng = np.random.default_rng(5)
    t, b = 12, 10
    inputs = _random_inputs(rng, t, b)
    run = jax.jit(_scan)
    state, decisions = run(init_state(b), inputs)
    perm = rng.permutation(b)
    _, permuted = run(init_state(b), {k: v[:, perm] for k, v in inputs.items()})
    one_row = jax.jit(
        jax.vmap(
            lambda x: jax.tree.map(
                lambda y: y[:, 0], _scan(init_state(1), {k: v[:, None] for k, v in x.items()})[1]
            ),
            in_axes=1,
            out_axes=1,
        )
    )(inputs)
    for name in ("kind", "chunks", "stop", "reason"):
        a = np.asarray(getattr(decisions, name))
        np.testing.assert_array_equal(np.asarray(getattr(permuted, name)), a[:, perm])
        np.testing.assert_array_equal(np.asarray(getattr(one_row, name)), a)
    assert len(set(np.asarray(decisions.reason).ravel().tolist())) >= 5


def test_bad_config():
    with pytest.raises(ValueError, match="max_defers"):
        VerifierConfig(max_defers=-1)
    with pytest.raises(ValueError, match="defer_mode"):
        VerifierConfig(defer_mode=3)


def test_paper_defaults():
    # The paper's verifier: defer = the STOP not executed while navigation goes on (our
    # reading: a one-chunk wait), veto drives on the straight line to the estimated home.
    assert DEFAULT_VERIFIER.defer_mode == DEFER_WAIT
    assert DEFAULT_VERIFIER.drive_toward == DRIVE_LINE
    with pytest.raises(ValueError, match="high_confidence"):
        VerifierConfig(high_confidence=1.5)
