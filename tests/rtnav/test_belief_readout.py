"""Belief read-out (rtnav.tracking.belief_readout.to_estimate_fields): the target's geometry from
its own registration, the target by the Oracle's progress rule, its hysteresis and its reach."""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rtnav.tracking import belief as rb
from rtnav.tracking import belief_readout as br
from tests.rtnav.belief_memories import facing_home, straight

correct = jax.jit(rb.correct_offsets)
fields = jax.jit(br.to_estimate_fields)


def test_target_geometry_from_its_own_registration():
    # Dead-reckoned anchor 1 recorded 0.2 m left of where its scan was taken (x = 1, y = 0);
    # the robot is truly at x = 1.7 facing home, the mode is anchor 2 (target 1).
    mem = straight(1, 6, [4])
    mem = mem.replace(pose=mem.pose.at[0, 1, 1].set(0.2))
    s = facing_home(rb.init_belief(mem))
    s = s.replace(log_prob=jnp.log(jnp.asarray([[0.05, 0.05, 0.85, 0.05, 0.0, 0.0]])))
    window = jnp.asarray([[2, 1]])
    # Each anchor frame seen from the robot: anchor 2 0.3 m behind, anchor 1 0.7 m ahead.
    anchor_in_scan = jnp.asarray([[[-0.3, 0.0, -math.pi], [0.7, 0.0, -math.pi]]])
    both = jnp.asarray([[True, True]])
    s = correct(s, mem, window, anchor_in_scan, both)
    via_mode = fields(s, mem)
    # Through the mode and the recorded edge: target 0.7 m ahead, 0.2 m to the right.
    assert int(via_mode["anchor_index"][0]) == 1
    np.testing.assert_allclose(float(via_mode["bearing"][0]), math.atan2(-0.2, 0.7), atol=1e-5)
    own = fields(s, mem, (window, anchor_in_scan, both))
    np.testing.assert_allclose(float(own["bearing"][0]), 0.0, atol=1e-5)
    np.testing.assert_allclose(float(own["distance"][0]), 0.7, atol=1e-5)
    np.testing.assert_allclose(np.asarray(own["pose"][0, :2]), [1.7, 0.2], atol=1e-5)
    assert abs(abs(float(own["pose"][0, 2])) - math.pi) < 1e-5
    # The target's registration not accepted: the mode's geometry.
    mode_only = fields(s, mem, (window, anchor_in_scan, jnp.asarray([[True, False]])))
    for k in ("bearing", "distance", "pose", "home_distance"):
        np.testing.assert_allclose(np.asarray(mode_only[k]), np.asarray(via_mode[k]), atol=1e-6)
    # Accepted but 1 m from where the mode places the robot (a hypothesis slid along a
    # corridor): the mode's geometry, as it is for a registration turned by 30 degrees.
    for slid in ([1.7, 0.0, -math.pi], [0.7, 0.0, -math.pi + math.radians(30)]):
        far = anchor_in_scan.at[0, 1].set(jnp.asarray(slid))
        got = fields(s, mem, (window, far, both))
        for k in ("bearing", "distance", "pose"):
            np.testing.assert_allclose(np.asarray(got[k]), np.asarray(via_mode[k]), atol=1e-6)


def test_target_by_the_oracles_progress_rule():
    # An L: anchors 0..2 along +x, then 3..4 up +y from anchor 2 (Return: 4 -> 0). The mode is
    # anchor 3 (target 2, the corner); the robot cut the corner and stands 0.3 m beside the
    # segment 2 -> 1, halfway along it, facing home.
    mem = straight(1, 6, [5])
    pose = np.asarray(mem.pose).copy()
    pose[0, 3] = [2.0, 1.0, math.pi / 2]
    pose[0, 4] = [2.0, 2.0, math.pi / 2]
    mem = mem.replace(pose=jnp.asarray(pose))
    s = rb.init_belief(mem)
    s = s.replace(log_prob=jnp.log(jnp.asarray([[0.01, 0.01, 0.01, 0.96, 0.01, 0.0]])))
    robot = np.array([1.5, 0.3, math.pi])  # odometry frame
    at3 = np.array([robot[1] - 1.0, -(robot[0] - 2.0), math.pi / 2])  # in anchor 3's frame
    s = s.replace(offset=s.offset.at[0, 3].set(jnp.asarray(at3)))
    got = fields(s, mem)
    np.testing.assert_allclose(np.asarray(got["pose"][0, :2]), robot[:2], atol=1e-5)
    # The Oracle's rule: the nearest segment ahead is 2 -> 1; its end, anchor 1, is the target.
    assert int(got["anchor_index"][0]) == 1 and int(got["current"][0]) == 2
    np.testing.assert_allclose(float(got["distance"][0]), math.hypot(0.5, 0.3), atol=1e-5)
    plain = jax.jit(
        partial(br.to_estimate_fields, config=rb.BeliefConfig(target_by_projection=False))
    )
    old = plain(s, mem)
    assert int(old["anchor_index"][0]) == 2 and int(old["current"][0]) == 3
    # Never behind the mode's own target: a robot still before the corner keeps target 2.
    before = np.array([2.0, 1.6, -math.pi / 2])
    s2 = s.replace(offset=s.offset.at[0, 3].set(jnp.asarray([0.6, 0.0, math.pi])))
    got2 = fields(s2, mem)
    np.testing.assert_allclose(np.asarray(got2["pose"][0, :2]), before[:2], atol=1e-5)
    assert int(got2["anchor_index"][0]) == 2


def test_target_hysteresis_keeps_the_anchor_reached():
    # Anchors 0..4 along +x (Return: 4 -> 0); the previous decision reached anchor 2 (target
    # 1). The robot was driven back: the mode is anchor 3, the robot 0.6 m behind anchor 2
    # (beyond the 0.35 m reach, facing home). Plain: the target goes back to 2. With
    # hysteresis the search starts at the anchor reached: the robot is behind segment 2 -> 1,
    # whose end stays the target.
    mem = straight(1, 6, [5])
    s = facing_home(rb.init_belief(mem))
    s = s.replace(log_prob=jnp.log(jnp.asarray([[0.01, 0.01, 0.01, 0.96, 0.01, 0.0]])))
    # Anchor 3's frame faces +x; the robot at x = 2.6 is 0.4 m past it on the way home.
    s = s.replace(offset=s.offset.at[0, 3].set(jnp.asarray([-0.4, 0.0, math.pi])))
    sticky = jax.jit(partial(br.to_estimate_fields, config=rb.BeliefConfig(target_regress_after=2)))
    reached = jnp.asarray([2], jnp.int32)
    off = jax.jit(partial(br.to_estimate_fields, config=rb.BeliefConfig(target_regress_after=0)))
    plain = fields(s, mem)
    assert int(plain["anchor_index"][0]) == 2 and int(plain["current"][0]) == 3
    got = sticky(s, mem, reached=reached)
    assert int(got["anchor_index"][0]) == 1 and int(got["current"][0]) == 2
    np.testing.assert_allclose(float(got["distance"][0]), 1.6, atol=1e-5)
    # Off, `reached` changes nothing.
    same = off(s, mem, reached=reached)
    assert int(same["anchor_index"][0]) == 2
    # A mode two anchors behind the anchor reached moves the target back (a real step back
    # or a wrong advance the evidence undid) ...
    s4 = s.replace(log_prob=jnp.log(jnp.asarray([[0.01, 0.01, 0.01, 0.01, 0.96, 0.0]])))
    s4 = s4.replace(offset=s4.offset.at[0, 4].set(jnp.asarray([-0.5, 0.0, math.pi])))
    assert int(sticky(s4, mem, reached=reached)["anchor_index"][0]) == 3
    # ... and a mode ahead of it advances it as without hysteresis.
    s1 = s.replace(log_prob=jnp.log(jnp.asarray([[0.01, 0.96, 0.01, 0.01, 0.01, 0.0]])))
    s1 = s1.replace(offset=s1.offset.at[0, 1].set(jnp.asarray([-0.5, 0.0, math.pi])))
    assert (
        int(sticky(s1, mem, reached=reached)["anchor_index"][0])
        == int(fields(s1, mem)["anchor_index"][0])
        == 0
    )


def test_target_regress_after_rejects_negative():
    with pytest.raises(ValueError, match="target_regress_after"):
        rb.BeliefConfig(target_regress_after=-1)


def test_target_reach_of_the_read_out():
    # Anchors along +x; mode 3, the robot 0.3 m before anchor 2 on the way home: within the
    # Oracle's 0.35 m reach (target 1), outside a 0.25 m one (target 2 until it gets there).
    mem = straight(1, 6, [5])
    s = facing_home(rb.init_belief(mem))
    s = s.replace(log_prob=jnp.log(jnp.asarray([[0.01, 0.01, 0.01, 0.96, 0.01, 0.0]])))
    s = s.replace(offset=s.offset.at[0, 3].set(jnp.asarray([-0.7, 0.0, math.pi])))
    assert int(fields(s, mem)["anchor_index"][0]) == 1
    tight = jax.jit(partial(br.to_estimate_fields, config=rb.BeliefConfig(target_reach=0.25)))
    got = tight(s, mem)
    assert int(got["anchor_index"][0]) == 2 and int(got["current"][0]) == 3
    np.testing.assert_allclose(float(got["distance"][0]), 0.3, atol=1e-5)
    with pytest.raises(ValueError, match="target_reach"):
        rb.BeliefConfig(target_reach=0.0)
