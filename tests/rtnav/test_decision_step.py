"""The decision step's wiring of the interfaces against hand-built cases: stuck recovery reads
the body's measured motion (a robot pushing into a wall while commanding forward is stuck),
the commanded-motion ablation does not see it; the verifier's anchor-close streak reads the
home distance (our reading of the paper), `streak_anchor` rows the distance to the anchor."""

from __future__ import annotations

from types import SimpleNamespace

import jax.numpy as jnp
import numpy as np

from rtnav.evaluation.configurations import resolve, row_arrays
from rtnav.interfaces.decision import RowConfig, after_policy, init_interfaces
from rtnav.policies.actions import FORWARD
from rtnav.policies.policy import Action
from rtnav.reason_codes import Reason

B = 2


def _est(distance, home_distance, confidence=0.2, anchor_from_start=8.0):
    ones = jnp.ones((B,), bool)
    guard = SimpleNamespace(override=ones, force_stop=ones, stop_veto=ones)
    return SimpleNamespace(
        pose=jnp.zeros((B, 3)),
        bearing=jnp.zeros((B,)),
        distance=jnp.full((B,), distance, jnp.float32),
        home_distance=jnp.full((B,), home_distance, jnp.float32),
        home_bearing=jnp.zeros((B,)),
        anchor_from_start=jnp.full((B,), anchor_from_start, jnp.float32),
        confidence=jnp.full((B,), confidence, jnp.float32),
        guard=guard,
    )


def _rows(names: str) -> RowConfig:
    configs = resolve(names)
    return RowConfig.from_arrays(row_arrays(configs, np.arange(len(configs))))


def _step(rc, est, states, odom_pose, measured_pose):
    proposal = Action(kind=jnp.full((B,), FORWARD, jnp.int32), chunks=jnp.full((B,), 2, jnp.int32))
    crumbs = jnp.zeros((B, 4, 2))
    return after_policy(
        proposal, est, rc, jnp.ones((B,), bool), states, crumbs, jnp.ones((B, 4), bool),
        odom_pose, jnp.zeros((B, 8, 2)), jnp.zeros((B, 8), bool), measured_pose=measured_pose,
    )  # fmt: skip


def test_stuck_recovery_sees_a_robot_pinned_against_a_wall():
    rc = _rows("online,online:stuck_commanded=on")
    est = _est(distance=4.0, home_distance=10.0)
    states = init_interfaces(B)
    pinned = jnp.zeros((B, 3))
    triggered = np.zeros(B, bool)
    for q in range(10):
        # Dead reckoning of "forward 50 cm" advances; the body does not move.
        odom = jnp.tile(jnp.array([[0.5 * (q + 1), 0.0, 0.0]]), (B, 1))
        out, states = _step(rc, est, states, odom, pinned)
        triggered |= np.asarray(out.stuck_reason) == Reason.STUCK_TRIGGERED
    assert triggered.tolist() == [True, False]


def test_anchor_streak_reads_the_home_distance_unless_streak_anchor():
    rc = _rows("online:streak_anchor=on,online")
    # Near an anchor that lies near the start, home itself 5 m away, weak confidence.
    est = _est(distance=1.0, home_distance=5.0, anchor_from_start=2.0)
    states = init_interfaces(B)
    forced = np.zeros(B, bool)
    for _ in range(3):
        out, states = _step(rc, est, states, jnp.zeros((B, 3)), jnp.zeros((B, 3)))
        forced |= np.asarray(out.verifier_reason) == Reason.VER_FORCE
    assert forced.tolist() == [True, False]
