"""Stuck recovery: the docs/method.md state machine in closed loop with a tiny kinematic world, the
attempt limits, the never-STOP property, jit and batching."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rtnav.interfaces.stuck_recovery import StuckConfig, init_state, recover
from rtnav.policies.actions import FORWARD, LEFT, RIGHT, STOP
from rtnav.reason_codes import Reason, codes_of

R = Reason


@pytest.fixture(scope="module")
def recover_jit():
    return jax.jit(recover)


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


class World:
    """One robot: forward is blocked while facing +x (a wall just ahead); turns may be blocked."""

    def __init__(self, block_left=False, block_all=False):
        self.x, self.y, self.yaw = 0.0, 0.0, 0.0
        self.block_left, self.block_all = block_left, block_all

    def apply(self, kind, chunks):
        if kind == FORWARD and not self.block_all and math.cos(self.yaw) < 0.7:
            self.x += 0.25 * chunks * math.cos(self.yaw)
            self.y += 0.25 * chunks * math.sin(self.yaw)
        turn = math.radians(15 * chunks)
        if kind == LEFT and not (self.block_left or self.block_all):
            self.yaw = _wrap(self.yaw + turn)
        if kind == RIGHT and not self.block_all:
            self.yaw = _wrap(self.yaw - turn)

    def bearing_to(self, px, py):
        return _wrap(math.atan2(py - self.y, px - self.x) - self.yaw)


def _closed_loop(recover_jit, world, queries, vla=lambda q: (FORWARD, 1), home=10.0, **kw):
    state = init_state(1)
    log = []
    for q in range(queries):
        kind, chunks = vla(q)
        d, state = recover_jit(
            state,
            jnp.array([[world.x, world.y, world.yaw]], jnp.float32),
            jnp.array([kind]),
            jnp.array([chunks]),
            jnp.array([home], jnp.float32),
            jnp.array([world.bearing_to(-3.0, 2.0)], jnp.float32),
            **kw,
        )
        out = (int(d.kind[0]), int(d.chunks[0]))
        reason = R(int(d.reason[0]))
        log.append((reason, out, (world.x, world.y, world.yaw)))
        world.apply(*out)
    return log, state


NO_TRIGGER = {
    "home_within_5m": (4.0, (FORWARD, 1), True, R.STUCK_IDLE),
    "home_unknown": (float("nan"), (FORWARD, 1), True, R.STUCK_IDLE),
    "vla_stopping": (10.0, (STOP, 0), True, R.STUCK_IDLE),
    "disabled": (10.0, (FORWARD, 1), False, R.STUCK_OFF),
}


@pytest.fixture(scope="module")
def scenarios(recover_jit):
    """Closed-loop logs of every scenario, run once: {name: (log, final state)}."""
    runs = {
        "free": _closed_loop(recover_jit, World(), 17),
        "left_blocked": _closed_loop(recover_jit, World(block_left=True), 16),
        "walled_in": _closed_loop(recover_jit, World(block_all=True), 120),
        "vla_stop": _closed_loop(
            recover_jit, World(), 12, vla=lambda q: (STOP, 0) if q == 10 else (FORWARD, 1)
        ),
    }
    for name, (home, vla, enabled, _) in NO_TRIGGER.items():
        runs[name] = _closed_loop(
            recover_jit,
            World(),
            20,
            vla=lambda q, vla=vla: vla,
            home=home,
            enabled=jnp.array([enabled]),
        )
    return runs


def test_recovery_turns_round_drives_out_and_faces_the_next_anchor(scenarios):
    log, state = scenarios["free"]
    reasons = [r for r, _, _ in log]
    # 1 first query (no previous pose) + 8 low-motion queries, then the attempt.
    assert reasons[:8] == [R.STUCK_IDLE] * 8
    assert reasons[8] == R.STUCK_TRIGGERED
    assert reasons[9:12] == [R.STUCK_TURNING] * 3
    assert reasons[12:14] == [R.STUCK_DRIVING] * 2
    assert reasons[14] == R.STUCK_FACING and reasons[15] == R.STUCK_DONE
    # First step towards the next anchor's side (it is to the left), 45 degree steps.
    assert [a for _, a, _ in log[8:12]] == [(LEFT, 3)] * 4
    # Driving began within 25 degree of yaw + 180 and ended after >= 0.8 m net progress.
    x0, y0, yaw0 = log[12][2]
    assert abs(_wrap(yaw0 - math.pi)) <= math.radians(25)
    x1, y1, _ = log[14][2]
    assert math.hypot(x1 - x0, y1 - y0) >= 0.8
    # Facing ended with the next anchor ahead (bearing logged at the DONE query).
    x2, y2, yaw2 = log[15][2]
    assert abs(_wrap(math.atan2(2.0 - y2, -3.0 - x2) - yaw2)) <= math.radians(15) + 1e-6
    # The VLA has the control again.
    assert log[15][1] == (FORWARD, 1) and log[16][0] == R.STUCK_IDLE
    assert int(state.attempts[0]) == 1


def test_turn_direction_flips_when_yaw_does_not_change(scenarios):
    log, _ = scenarios["left_blocked"]
    reasons = [r for r, _, _ in log]
    assert reasons[8:11] == [R.STUCK_TRIGGERED, R.STUCK_TURNING, R.STUCK_TURN_FLIPPED]
    assert [a for _, a, _ in log[8:10]] == [(LEFT, 3)] * 2
    assert [a for _, a, _ in log[10:14]] == [(RIGHT, 3)] * 4
    assert reasons[14] == R.STUCK_DRIVING
    assert reasons.count(R.STUCK_TURN_FLIPPED) == 1


def test_attempts_time_out_and_are_limited_per_episode(scenarios):
    cfg = StuckConfig()
    log, state = scenarios["walled_in"]
    reasons = [r for r, _, _ in log]
    triggers = [i for i, r in enumerate(reasons) if r == R.STUCK_TRIGGERED]
    timeouts = [i for i, r in enumerate(reasons) if r == R.STUCK_TIMEOUT]
    assert len(triggers) == cfg.max_attempts == len(timeouts)
    # Each attempt spends attempt_queries queries, then times out on the next one.
    assert all(t - s == cfg.attempt_queries for s, t in zip(triggers, timeouts, strict=True))
    # After the last attempt, being stuck again is only reported.
    assert R.STUCK_EXHAUSTED in reasons[timeouts[-1] :]
    assert int(state.attempts[0]) == cfg.max_attempts


def test_vla_stop_ends_an_attempt_and_is_kept(scenarios):
    log, _ = scenarios["vla_stop"]
    assert log[8][0] == R.STUCK_TRIGGERED
    assert log[10][0] == R.STUCK_ABORTED_STOP and log[10][1] == (STOP, 0)
    assert log[11][0] == R.STUCK_IDLE


@pytest.mark.parametrize("name", list(NO_TRIGGER))
def test_no_trigger(scenarios, name):
    _, vla, _, reason = NO_TRIGGER[name]
    log, state = scenarios[name]
    assert {r for r, _, _ in log} == {reason}
    assert all(a == vla for _, a, _ in log)
    assert int(state.attempts[0]) == 0


def test_scenarios_cover_every_stuck_code(scenarios):
    seen = {r for log, _ in scenarios.values() for r, _, _ in log}
    assert seen == set(codes_of("stuck"))


def _scan(state, xs):
    def body(s, x):
        d, s = recover(s, **x)
        return s, d

    return jax.lax.scan(body, state, xs)


def _random_inputs(rng, t, b, move_prob):
    step = rng.normal(0, 0.3, (t, b, 3)) * (rng.random((t, b, 1)) < move_prob)
    pose = np.cumsum(step, axis=0)
    return dict(
        pose=jnp.asarray(pose, jnp.float32),
        vla_kind=jnp.asarray(
            rng.choice([FORWARD, LEFT, RIGHT, STOP], (t, b), p=[0.6, 0.15, 0.15, 0.1])
        ),
        vla_chunks=jnp.asarray(rng.integers(1, 4, (t, b))),
        home_distance=jnp.asarray(rng.uniform(3, 12, (t, b)), jnp.float32),
        next_bearing=jnp.asarray(rng.uniform(-3, 3, (t, b)), jnp.float32),
    )


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_never_writes_stop(seed):
    rng = np.random.default_rng(seed)
    xs = _random_inputs(rng, 60, 4, move_prob=0.1)
    _, d = _scan_jit(init_state(4), xs)
    vla_stop = np.asarray(xs["vla_kind"]) == STOP
    np.testing.assert_array_equal(np.asarray(d.kind) == STOP, vla_stop)


_scan_jit = jax.jit(_scan)


def test_rows_independent_of_batch_composition():
    rng = np.random.default_rng(11)
    t, b = 60, 6
    xs = _random_inputs(rng, t, b, move_prob=0.1)
    _, d = _scan_jit(init_state(b), xs)
    perm = rng.permutation(b)
    _, dp = _scan_jit(init_state(b), {k: v[:, perm] for k, v in xs.items()})
    one_row = jax.jit(
        jax.vmap(
            lambda x: jax.tree.map(
                lambda y: y[:, 0], _scan(init_state(1), {k: v[:, None] for k, v in x.items()})[1]
            ),
            in_axes=1,
            out_axes=1,
        )
    )(xs)
    for name in ("kind", "chunks", "active", "reason"):
        a = np.asarray(getattr(d, name))
        np.testing.assert_array_equal(np.asarray(getattr(dp, name)), a[:, perm])
        np.testing.assert_array_equal(np.asarray(getattr(one_row, name)), a)
    assert np.asarray(d.active).any()  # the random sequences do trigger recoveries


def test_bad_input(recover_jit):
    with pytest.raises(ValueError, match="still_queries"):
        StuckConfig(still_queries=0)
    with pytest.raises(ValueError, match="pose must be"):
        recover(
            init_state(2), jnp.zeros((2, 2)), jnp.zeros(2), jnp.ones(2), jnp.ones(2), jnp.zeros(2)
        )
