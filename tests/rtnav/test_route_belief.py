"""Route belief: hand-computed two-anchor step, signed motion, rebinning, windows, aliasing,
tracking, masking/padding, determinism, errors."""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import norm, truncnorm

from rtnav.tracking import belief as rb
from rtnav.tracking import belief_readout as br
from tests.rtnav.belief_memories import facing_home, straight

CFG = rb.BeliefConfig()

# Every filter step runs jitted (eager dispatch compiles each primitive separately, which is
# slow on CPU); configurations are static, so tests with equal configs share compiles.
predict = partial(jax.jit, static_argnames="cfg")(lambda s, m, d, cfg=CFG: rb.predict(s, m, d, cfg))
update = partial(jax.jit, static_argnames="cfg")(
    lambda s, ll, w, v, t=None, cfg=CFG: rb.update(s, ll, w, v, cfg, temperature=t)
)
rebin = partial(jax.jit, static_argnames="cfg")(lambda s, m, cfg=CFG: rb.rebin(s, m, cfg))
correct = jax.jit(rb.correct_offsets)
summary = jax.jit(lambda s: br.summary(s, CFG))
gate = jax.jit(lambda s: br.gate(br.summary(s, CFG), CFG))
fields = jax.jit(br.to_estimate_fields)
top_mass = partial(jax.jit, static_argnums=(1, 2))(rb.window_top_mass)
around = partial(jax.jit, static_argnums=(1,))(rb.window_around_mode)


def test_two_anchor_predict_update_by_hand():
    cfg = rb.BeliefConfig(motion_noise=0.2, progress_std_min=0.05, floor=0.01, cell_lead=0.35)
    mem = straight(1, 6, [2])  # two anchors (the padding slots change nothing)
    s = facing_home(rb.init_belief(mem))
    np.testing.assert_allclose(np.asarray(s.prob), [[0.0, 1.0, 0, 0, 0, 0]])
    d = 0.6
    s = predict(s, mem, jnp.asarray([[d, 0.0, 0.0]]), cfg)
    sigma = math.sqrt(0.05**2 + 0.2**2 * d)
    # Anchor 1's cell is (-inf, 0.65] of route past it (it ends 0.35 m before anchor 0),
    # anchor 0's (0.65, inf).
    edge = 1.0 - 0.35
    p1 = norm.cdf((edge - d) / sigma)
    p0 = 1.0 - p1
    prior = 0.99 * np.array([p0, p1]) + 0.01 / 2
    np.testing.assert_allclose(np.asarray(s.prob[0, :2]), prior, rtol=1e-5)
    mean0 = truncnorm.mean((edge - d) / sigma, np.inf, loc=d, scale=sigma) - 1.0
    mean1 = truncnorm.mean(-np.inf, (edge - d) / sigma, loc=d, scale=sigma)
    np.testing.assert_allclose(np.asarray(s.progress[0, :2]), [mean0, mean1], rtol=1e-4, atol=1e-5)
    # Offsets: the robot (facing home) is at x = 1 - d in the odometry frame.
    np.testing.assert_allclose(np.asarray(s.offset[0, :2, 0]), [1 - d, -d], atol=1e-6)
    np.testing.assert_allclose(np.abs(np.asarray(s.offset[0, :2, 2])), [math.pi] * 2, atol=1e-6)

    ll = np.array([1.5, -0.5])
    s = update(s, jnp.asarray([ll]), jnp.asarray([[0, 1]]), jnp.ones((1, 2), bool),
               jnp.asarray([2.0]), cfg)  # fmt: skip
    post = prior * np.exp(ll / 2.0)
    post = 0.99 * post / post.sum() + 0.01 / 2
    np.testing.assert_allclose(np.asarray(s.prob[0, :2]), post, rtol=1e-5)


def test_motion_is_signed_along_the_route_and_turns_move_nothing():
    cfg = rb.BeliefConfig(floor=0.0)
    mem = straight(1, 6, [6])
    s = facing_home(rb.init_belief(mem))
    s = s.replace(log_prob=jnp.where(jnp.arange(6) == 3, 0.0, -jnp.inf)[None])
    # Walking 1 m towards home moves the mass to anchor 2; walking 1 m away to anchor 4.
    fwd = predict(s, mem, jnp.asarray([[1.0, 0.0, 0.0]]), cfg)
    back = predict(s, mem, jnp.asarray([[-1.0, 0.0, 0.0]]), cfg)
    assert int(jnp.argmax(fwd.prob[0])) == 2 and float(fwd.prob[0, 2]) > 0.9
    assert int(jnp.argmax(back.prob[0])) == 4 and float(back.prob[0, 4]) > 0.9
    # Turning in place: the mass stays, the offsets' yaw follows the turn.
    turn = predict(s, mem, jnp.asarray([[0.0, 0.0, 0.5]]), cfg)
    np.testing.assert_allclose(np.asarray(turn.prob), np.asarray(s.prob), atol=1e-6)
    np.testing.assert_allclose(float(turn.offset[0, 3, 2]), -math.pi + 0.5, atol=1e-5)


def test_rebin_hands_mass_to_the_cell_a_registration_places_the_robot_in():
    cfg = rb.BeliefConfig(floor=0.0)
    mem = straight(1, 6, [4])
    s = facing_home(rb.init_belief(mem))
    # Registration of anchor 3: the robot is 0.8 m past it towards anchor 2 (past the cell
    # edge at 0.65 m), facing home.
    s = correct(s, mem, jnp.asarray([[3]]), jnp.asarray([[[-0.8, 0.0, -math.pi]]]),
                jnp.asarray([[True]]))  # fmt: skip
    s = rebin(s, mem, cfg)
    assert float(s.prob[0, 2]) > 0.99
    np.testing.assert_allclose(float(s.progress[0, 2]), -0.2, atol=1e-3)
    np.testing.assert_allclose(np.asarray(s.offset[0, 2, :2]), [0.2, 0.0], atol=1e-3)


def test_window_top_mass_breaks_ties_near_the_mode():
    mem = straight(1, 12, [10])
    logp = np.full((1, 12), -np.inf, np.float32)
    logp[0, :10] = np.log(1e-4)
    logp[0, 6], logp[0, 1] = np.log(0.7), np.log(0.29)
    s = rb.init_belief(mem).replace(log_prob=jnp.asarray(logp))
    w, v = top_mass(s, 5, 0.01)
    # The two modes, then the floor anchors nearest the mode (ahead first).
    assert np.asarray(w[0]).tolist() == [6, 1, 5, 7, 4] and bool(v.all())


def test_window_with_puts_a_missing_anchor_in_the_last_slot():
    index = jnp.asarray([[6, 1, 7, 8, 9], [6, 5, 7, 8, 9], [6, 1, 7, 8, 9], [3, 2, 4, -1, -1]])
    valid = jnp.asarray([[True] * 5, [True] * 5, [True] * 5, [True, True, True, False, False]])
    anchor = jnp.asarray([5, 5, -1, 1])
    w, v = rb.window_with(index, valid, anchor, anchor >= 0)
    assert np.asarray(w).tolist() == [[6, 1, 7, 8, 5], [6, 5, 7, 8, 9], [6, 1, 7, 8, 9],
                                      [3, 2, 4, -1, 1]]  # fmt: skip
    assert np.asarray(v).tolist()[3] == [True, True, True, False, True]
    assert bool(np.asarray(v)[:3].all())
    with pytest.raises(ValueError, match="window_with"):
        rb.window_with(index, valid, anchor[:2], anchor[:2] >= 0)


def test_init_offsets_share_the_dead_reckoned_pose():
    mem = straight(1, 6, [3])
    s = rb.init_belief(mem, jnp.asarray([[2.0, 0.1, math.pi]]))
    np.testing.assert_allclose(np.asarray(s.offset[0, :3, :2]), [[2, 0.1], [1, 0.1], [0, 0.1]],
                               atol=1e-6)  # fmt: skip
    assert np.all(np.asarray(s.offset[0, 3:]) == 0)  # unrecorded slots


def test_measurement_formula_and_temperature():
    cfg = rb.BeliefConfig(null_score=0.2, score_epsilon=0.05, inlier_scale=40.0)
    conf = np.array([[0.9, 0.6, 0.9]], np.float32)
    inl = np.array([[80, 20, 80]], np.int32)
    acc = np.array([[True, True, False]])
    ll = np.asarray(rb.measurement_log_likelihood(conf, inl, acc, cfg))
    score = np.array([0.9, 0.6 * 0.5, 0.0])
    np.testing.assert_allclose(ll[0], np.log(score + 0.05) - np.log(0.25), rtol=1e-6)
    t = np.asarray(rb.temperature_from_reliability(jnp.asarray([1.0, 0.5, 0.0]), CFG))
    np.testing.assert_allclose(t, [1.0, 2.0, 1.0 / CFG.min_reliability], rtol=1e-6)


def test_aliasing_stays_bimodal_then_collapses():
    k = 12
    mem = straight(1, k, [10])
    logp = np.full((1, k), -np.inf, np.float32)
    logp[0, [2, 7]] = np.log(0.5)  # two aliased corridors
    s = rb.BeliefState(
        log_prob=jnp.asarray(logp), progress=jnp.zeros((1, k)), offset=jnp.zeros((1, k, 3)),
        valid=mem.valid,
    )  # fmt: skip
    s = facing_home(s)
    delta = jnp.asarray([[0.05, 0.0, 0.0]])
    for _ in range(6):
        s = predict(s, mem, delta)
        w, v = top_mass(s, 2, CFG.window_locality)
        assert set(np.asarray(w[0]).tolist()) == {2, 7}  # the window covers both modes
        w, v = jnp.asarray([[3, 2, 1, 8, 7, 6]]), jnp.ones((1, 6), bool)  # + neighbours
        ll = jnp.where((w == 2) | (w == 7), 2.0, -1.0)  # identical geometry at both
        s = update(s, ll, w, v)
        p = np.asarray(s.prob[0])
        # ~equal: only the floor mass near the (asymmetric) route ends differs.
        assert abs(p[2] - p[7]) < 1e-3 and p[2] > 0.45
        assert int(summary(s).modes[0]) == 2 and not bool(gate(s)[0])
    ll = jnp.where(w == 7, 3.0, jnp.where(w == 2, -2.0, -1.0))  # disambiguating geometry
    s = update(s, ll, w, v)
    sm = summary(s)
    assert int(sm.mode[0]) == 7 and float(sm.mode_mass[0]) > 0.99
    assert int(sm.modes[0]) == 1 and bool(gate(s)[0])


def test_perfect_measurements_track_true_anchor():
    k, n, step = 12, 10, 0.23  # no position within 2 cm of a cell boundary
    mem = straight(1, k, [n])
    s = facing_home(rb.init_belief(mem))
    pos = float(n - 1)
    delta = jnp.asarray([[step, 0.0, 0.0]])
    while pos - step > 0:
        pos -= step
        # Anchor k's cell: from 0.35 m before k to 0.35 m before k - 1 (CFG.cell_lead).
        true = min(max(math.ceil(pos - CFG.cell_lead), 0), n - 1)
        s = predict(s, mem, delta)
        w, v = around(s, 5)
        assert bool(jnp.any((w == true) & v))
        s = update(s, jnp.where(w == true, 4.0, -2.0), w, v)
        f = fields(s, mem)
        assert int(f["current"][0]) == true
        assert int(f["anchor_index"][0]) == max(true - 1, 0)
        np.testing.assert_allclose(float(f["pose"][0, 0]), pos, atol=1e-4)
        np.testing.assert_allclose(float(f["distance"][0]), abs(pos - max(true - 1, 0)), atol=1e-4)
        np.testing.assert_allclose(float(f["remaining"][0]), pos, atol=1e-4)
        if pos - max(true - 1, 0) > 0.05:  # target straight ahead (robot faces -x)
            assert abs(float(f["bearing"][0])) < 1e-3


@settings(max_examples=15, deadline=None)
@given(
    count=st.integers(1, 6),
    gaps=st.lists(st.floats(0.3, 2.0), min_size=11, max_size=11),
    dist=st.floats(0.0, 1.5),
    lls=st.lists(st.floats(-3.0, 3.0), min_size=4, max_size=4),
    window=st.lists(st.integers(-1, 11), min_size=4, max_size=4),
)
def test_masked_slots_never_get_mass_and_padding_changes_nothing(count, gaps, dist, lls, window):
    out = []
    for k in (6, 12):
        mem = straight(1, k, [count], np.asarray([gaps[: k - 1]]))
        s = facing_home(rb.init_belief(mem))
        d = jnp.asarray([[dist, 0.0, 0.0]])
        w = jnp.asarray([window], jnp.int32)
        for _ in range(3):
            s = update(predict(s, mem, d), jnp.asarray([lls]), w, jnp.ones((1, 4), bool))
        p = np.asarray(s.prob[0])
        assert np.all(p[count:] == 0.0) and np.all(p[:count] > 0)
        np.testing.assert_allclose(p.sum(), 1.0, rtol=1e-5)
        sm = summary(s)
        assert 0 <= int(sm.mode[0]) < count
        out.append((p[:count], np.asarray(s.offset[0, :count]), float(sm.entropy[0])))
    np.testing.assert_allclose(out[0][0], out[1][0], rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(out[0][1], out[1][1], atol=1e-5)
    np.testing.assert_allclose(out[0][2], out[1][2], atol=1e-5)


def test_empty_row_has_no_mass():
    mem = straight(2, 6, [0, 3])
    s = predict(rb.init_belief(mem), mem, jnp.asarray([[0.3, 0, 0], [0.3, 0, 0]]))
    assert float(s.prob[0].sum()) == 0.0
    np.testing.assert_allclose(float(s.prob[1].sum()), 1.0, rtol=1e-6)
    sm = summary(s)
    assert float(sm.mode_mass[0]) == 0.0 and int(sm.modes[0]) == 0


def test_correct_offsets_from_registration():
    mem = straight(1, 6, [4])
    s = facing_home(rb.init_belief(mem))
    # Robot 0.3 m past anchor 2 towards anchor 1, facing home: the anchor is 0.3 m behind it.
    anchor_in_scan = jnp.asarray([[[-0.3, 0.0, -math.pi], [0.0, 0.0, 0.0]]])
    s = correct(s, mem, jnp.asarray([[2, 3]]), anchor_in_scan, jnp.asarray([[True, False]]))
    np.testing.assert_allclose(np.asarray(s.offset[0, 2, :2]), [-0.3, 0.0], atol=1e-6)
    np.testing.assert_allclose(float(s.progress[0, 2]), 0.3, atol=1e-6)
    assert float(s.progress[0, 3]) == 0.0  # not accepted: unchanged


def test_deterministic():
    mem = straight(2, 6, [6, 5])
    delta = jnp.asarray([[0.4, 0.02, 0.05], [0.3, -0.01, -0.1]])

    def run():
        s = facing_home(rb.init_belief(mem))
        for t in range(4):
            s = predict(s, mem, delta)
            w, v = around(s, 4)
            s = update(s, jnp.sin(w.astype(jnp.float32) + t), w, v)
        return s

    a, b = run(), run()
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    np.testing.assert_allclose(np.asarray(a.prob).sum(-1), [1.0, 1.0], rtol=1e-5)


def test_bad_inputs_raise():
    mem = straight(2, 4, [4, 4])
    s = rb.init_belief(mem)
    with pytest.raises(ValueError, match="odom_delta"):
        rb.predict(s, mem, jnp.zeros((2, 2)))
    with pytest.raises(ValueError, match="distance"):
        rb.predict(s, mem, jnp.zeros((2, 3)), distance=jnp.zeros((3,)))
    with pytest.raises(ValueError, match="memory anchors"):
        rb.predict(s, straight(2, 5, [4, 4]), jnp.zeros((2, 3)))
    w = jnp.zeros((2, 3), jnp.int32)
    with pytest.raises(ValueError, match="log_likelihood"):
        rb.update(s, jnp.zeros((2, 4)), w, jnp.ones((2, 3), bool))
    with pytest.raises(ValueError, match="valid"):
        rb.update(s, jnp.zeros((2, 3)), w, jnp.ones((2, 4), bool))
    with pytest.raises(ValueError, match="window"):
        rb.update(s, jnp.zeros((3,)), jnp.zeros((3,), jnp.int32), jnp.ones((3,), bool))
    with pytest.raises(ValueError, match="temperature"):
        rb.update(s, jnp.zeros((2, 3)), w, jnp.ones((2, 3), bool), temperature=jnp.ones((1,)))
    with pytest.raises(ValueError, match="anchor_in_scan"):
        rb.correct_offsets(s, mem, w, jnp.zeros((2, 3, 2)), jnp.ones((2, 3), bool))
    with pytest.raises(ValueError, match="share a shape"):
        rb.measurement_log_likelihood(jnp.zeros((2, 3)), jnp.zeros((2, 2)), jnp.ones((2, 3)))
    with pytest.raises(ValueError, match="window"):
        rb.window_top_mass(s, 9)
    with pytest.raises(ValueError, match="anchor_in_scan"):
        br.to_estimate_fields(s, mem, (w, jnp.zeros((2, 3, 2)), jnp.ones((2, 3), bool)))
    with pytest.raises(ValueError, match="ahead"):
        rb.window_around_mode(s, 3, ahead=3)
    for bad in (dict(floor=1.0), dict(temperature=0.0), dict(window=2, window_ahead=2),
                dict(motion_noise=-0.1), dict(gate_entropy=1.5)):  # fmt: skip
        with pytest.raises(ValueError):
            rb.BeliefConfig(**bad)
