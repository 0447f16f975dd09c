"""Route belief at corners (BeliefConfig.progress_on_arrival_edge, the default): a robot still
arriving at a corner anchor stays in the cell before it; on a straight route, and before the
Return's first anchor, nothing changes."""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rtnav.kernels import pose2d
from rtnav.tracking import belief as rb
from tests.rtnav.belief_memories import straight

OLD = rb.BeliefConfig(floor=0.0, progress_on_arrival_edge=False)
NEW = rb.BeliefConfig(floor=0.0)

correct = partial(jax.jit, static_argnames="cfg")(
    lambda s, m, w, p, a, cfg: rb.correct_offsets(s, m, w, p, a, cfg)
)
rebin = partial(jax.jit, static_argnames="cfg")(lambda s, m, cfg: rb.rebin(s, m, cfg))
predict = partial(jax.jit, static_argnames="cfg")(lambda s, m, d, cfg: rb.predict(s, m, d, cfg))


def corner_memory():
    """An L: anchors 0..2 along +x, then 3..4 up +y from anchor 2 (Return 4 -> 0 turns left
    by 90 degrees at anchor 2, from heading -y to heading -x)."""
    mem = straight(1, 6, [5])
    pose = np.asarray(mem.pose).copy()
    pose[0, 3] = [2.0, 1.0, math.pi / 2]
    pose[0, 4] = [2.0, 2.0, math.pi / 2]
    return mem.replace(pose=jnp.asarray(pose))


def only(k: int, n: int = 6) -> jax.Array:
    p = np.full((1, n), 1e-9, np.float32)
    p[0, k] = 1.0
    return jnp.log(jnp.asarray(p / p[0, :5].sum()))


def registered(robot_in_anchor) -> jax.Array:
    """anchor_in_scan [1, 1, 3] of a robot at robot_in_anchor (x, y, yaw) in the anchor frame."""
    return pose2d.invert(jnp.asarray([[robot_in_anchor]], jnp.float32))


def test_a_robot_arriving_at_a_corner_stays_in_the_cell_before_it():
    mem = corner_memory()
    s = rb.init_belief(mem).replace(log_prob=only(2))
    # Anchor 2's registration: the robot 0.8 m before the corner on the arriving edge
    # (world (2, 0.8)), heading -y.
    reg = registered([0.0, 0.8, -math.pi / 2])
    args = (mem, jnp.asarray([[2]]), reg, jnp.asarray([[True]]))
    old = rebin(correct(s, *args, cfg=OLD), mem, cfg=OLD)
    # Along the leaving edge the robot projects onto 0 m: inside anchor 2's cell (target 1).
    assert float(old.prob[0, 2]) > 0.99
    new = rebin(correct(s, *args, cfg=NEW), mem, cfg=NEW)
    assert float(new.prob[0, 3]) > 0.99
    np.testing.assert_allclose(float(new.progress[0, 3]), 0.2, atol=1e-3)
    # In anchor 3's frame (at (2, 1), heading +y) the robot at (2, 0.8) is 0.2 m behind.
    np.testing.assert_allclose(np.asarray(new.offset[0, 3, :2]), [-0.2, 0.0], atol=1e-3)
    # Past the corner on the leaving edge (world (1.6, 0)): 0.4 m of progress either way.
    past = (mem, jnp.asarray([[2]]), registered([-0.4, 0.0, math.pi]), jnp.asarray([[True]]))
    for cfg in (OLD, NEW):
        got = rebin(correct(s, *past, cfg=cfg), mem, cfg=cfg)
        assert float(got.prob[0, 2]) > 0.99
        np.testing.assert_allclose(float(got.progress[0, 2]), 0.4, atol=1e-3)


def test_motion_before_a_corner_advances_along_the_arriving_edge():
    mem = corner_memory()
    s = rb.init_belief(mem).replace(log_prob=only(2))
    s = correct(s, mem, jnp.asarray([[2]]), registered([0.0, 0.3, -math.pi / 2]),
                jnp.asarray([[True]]), cfg=NEW)  # fmt: skip
    np.testing.assert_allclose(float(s.progress[0, 2]), -0.3, atol=1e-5)
    step = jnp.asarray([[0.2, 0.0, 0.0]])  # 0.2 m forward, towards the corner
    new = predict(s, mem, step, cfg=NEW)
    np.testing.assert_allclose(float(new.progress[0, 2]), -0.1, atol=0.02)
    # Along the leaving edge the same step advances nothing (0.3 m before the cell edge, the
    # truncation alone moves the mean).
    old = predict(s.replace(progress=s.progress.at[0, 2].set(-0.3)), mem, step, cfg=OLD)
    assert float(old.progress[0, 2]) < -0.2


def test_straight_routes_and_the_return_start_are_unchanged():
    # Anchors along +x with uneven gaps: every robot pose gets the same progress either way.
    rng = np.random.default_rng(0)
    mem = straight(1, 6, [6], gaps=np.asarray([[1.0, 0.7, 1.3, 1.0, 0.9]]))
    s = rb.init_belief(mem)
    window = jnp.arange(6)[None]
    robot = rng.uniform([-1.0, -0.5, -math.pi], [1.0, 0.5, math.pi], (1, 6, 3)).astype(np.float32)
    reg = pose2d.invert(jnp.asarray(robot))
    ok = jnp.ones((1, 6), bool)
    a = correct(s, mem, window, reg, ok, cfg=OLD)
    b = correct(s, mem, window, reg, ok, cfg=NEW)
    np.testing.assert_allclose(np.asarray(b.progress), np.asarray(a.progress), atol=1e-6)
    np.testing.assert_allclose(np.asarray(a.progress[0]), -robot[0, :, 0], atol=1e-5)
    # The Return's first anchor (4 of the corner memory) has no arriving edge: its progress
    # is along the leaving one, before it or not.
    mem = corner_memory()
    s = rb.init_belief(mem)
    before = registered([0.5, 0.0, math.pi])  # 0.5 m behind anchor 4, facing home
    for cfg in (OLD, NEW):
        got = correct(s, mem, jnp.asarray([[4]]), before, jnp.asarray([[True]]), cfg=cfg)
        np.testing.assert_allclose(float(got.progress[0, 4]), -0.5, atol=1e-5)


def test_arrival_min_edge_rejects_negative():
    with pytest.raises(ValueError, match="arrival_min_edge"):
        rb.BeliefConfig(arrival_min_edge=-0.1)
