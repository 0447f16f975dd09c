"""One Return decision for every row: gate the route estimate, then hint, arbitrate, recover
and verify around the policy's proposal. Rows switch interfaces on and off through their
RowConfig, so every configuration of a run shares this one compiled function.

Order (the policy is called between `hint` and `after_policy`):
  estimate -> reliability gate -> hint (D1) -> policy -> geometry-only follower (replaces the
  policy where configured) -> arbiter (D2) -> stuck recovery -> terminal verifier (D3).
Neither the arbiter nor stuck recovery can produce or cancel a STOP; only the verifier decides
what happens to a STOP request.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from flax import struct

from rtnav import action_arbiter, route_follower, route_hint, stuck_recovery, terminal_verifier
from rtnav.policies.base import Action


@struct.dataclass
class RowConfig:
    """A row's configuration as arrays, all [B] (thresholds [B, 3] pose/bearing/distance).

    Belief rows (online with `belief`) are gated by the route belief's own reliability
    (reliability.belief_guard) through est.guard, like every row: nothing here differs."""

    estimate: jnp.ndarray
    hint: jnp.ndarray
    arbiter: jnp.ndarray
    verifier: jnp.ndarray
    stuck_recovery: jnp.ndarray
    follower: jnp.ndarray
    gate: jnp.ndarray
    reloc_confidence: jnp.ndarray
    thresholds: jnp.ndarray
    belief: jnp.ndarray  # bool: an online row's estimate comes from the route belief
    turn_margin_deg: jnp.ndarray  # float: the arbiter's turn dead band (ArbiterConfig)

    @classmethod
    def from_arrays(cls, arrays: dict) -> RowConfig:
        """From configurations.row_arrays (arrays without "belief": no belief rows; without
        "turn_margin_deg": the paper's arbiter)."""
        belief = arrays.get("belief", np.zeros(np.shape(arrays["estimate"]), bool))
        margin = arrays.get("turn_margin_deg", np.zeros(np.shape(arrays["estimate"])))
        return cls(
            estimate=jnp.asarray(arrays["estimate"], jnp.int32),
            hint=jnp.asarray(arrays["hint"], bool),
            arbiter=jnp.asarray(arrays["arbiter"], bool),
            verifier=jnp.asarray(arrays["verifier"], bool),
            stuck_recovery=jnp.asarray(arrays["stuck_recovery"], bool),
            follower=jnp.asarray(arrays["follower"], bool),
            gate=jnp.asarray(arrays["gate"], jnp.int32),
            reloc_confidence=jnp.asarray(arrays["reloc_confidence"], jnp.float32),
            thresholds=jnp.asarray(arrays["thresholds"], jnp.float32),
            belief=jnp.asarray(belief, bool),
            turn_margin_deg=jnp.asarray(margin, jnp.float32),
        )


def authorised(est, rc: RowConfig) -> jnp.ndarray:
    """[B] bool: the hint and arbiter may act (relocalisation confidence above the row's
    threshold; the reliability guard is applied per operation through est.guard)."""
    return est.confidence > rc.reloc_confidence


def hint(est, rc: RowConfig, in_return: jnp.ndarray) -> route_hint.HintFields:
    """D1 fields; shown only on Return rows whose configuration hints."""
    return route_hint.hint_fields(
        est.anchor_index,
        est.distance,
        est.bearing,
        est.remaining,
        est.dx,
        est.dy,
        authorised(est, rc),
        guard_ok=est.guard.hint,
        available=rc.hint & in_return,
    )


@struct.dataclass
class Outcome:
    """The executed action and every interface's reason code, all [B]."""

    kind: jnp.ndarray
    chunks: jnp.ndarray
    stop: jnp.ndarray  # a STOP is executed
    proposed_kind: jnp.ndarray  # the policy's (or follower's) proposal
    proposed_chunks: jnp.ndarray
    follower_reason: jnp.ndarray
    arbiter_reason: jnp.ndarray
    overridden: jnp.ndarray
    stuck_reason: jnp.ndarray
    verifier_reason: jnp.ndarray


@struct.dataclass
class InterfaceStates:
    verifier: terminal_verifier.VerifierState
    stuck: stuck_recovery.StuckState
    follower: route_follower.FollowerState


def init_interfaces(batch: int) -> InterfaceStates:
    return InterfaceStates(
        verifier=terminal_verifier.init_state(batch),
        stuck=stuck_recovery.init_state(batch),
        follower=route_follower.init_state(batch),
    )


def after_policy(
    proposal: Action,
    est,
    rc: RowConfig,
    in_return: jnp.ndarray,
    states: InterfaceStates,
    crumbs: jnp.ndarray,
    crumb_mask: jnp.ndarray,
    odom_pose: jnp.ndarray,
    points: jnp.ndarray,
    points_mask: jnp.ndarray,
) -> tuple[Outcome, InterfaceStates]:
    """Run D2, stuck recovery and D3 on a proposal. crumbs [B, K, 2]: anchor positions in the
    odometry frame (the follower's polyline, followed from the estimate's believed pose);
    odom_pose [B, 3]: dead-reckoned pose (stuck recovery's motion source); points [B, N, 2]
    body frame + mask (the arbiter's traversability corridor)."""
    follow, follower_state = route_follower.follow(states.follower, crumbs, crumb_mask, est.pose)
    use_follower = rc.follower & in_return
    kind = jnp.where(use_follower, follow.kind, proposal.kind)
    chunks = jnp.where(use_follower, follow.chunks, proposal.chunks)

    arb = action_arbiter.arbitrate(
        kind,
        chunks,
        est.bearing,
        est.distance,
        points,
        points_mask,
        authorised(est, rc),
        guard_ok=est.guard.override,
        enabled=rc.arbiter & in_return,
        config=action_arbiter.ArbiterConfig(turn_margin_deg=rc.turn_margin_deg),
    )
    stuck, stuck_state = stuck_recovery.recover(
        states.stuck,
        odom_pose,
        arb.kind,
        arb.chunks,
        est.home_distance,
        est.bearing,
        enabled=rc.stuck_recovery & in_return,
    )
    ver, ver_state = terminal_verifier.verify(
        states.verifier,
        stuck.kind,
        stuck.chunks,
        est.confidence,
        est.home_distance,
        est.home_bearing,
        # The anchor-close streak needs the robot near home, not merely near an anchor that
        # lies near home (which would force STOPs up to twice the radius from s0).
        est.home_distance,
        est.anchor_from_start,
        guard_ok=est.guard.force_stop & est.guard.stop_veto,
        enabled=rc.verifier & in_return,
        route_bearing=est.bearing,
    )
    outcome = Outcome(
        kind=ver.kind,
        chunks=ver.chunks,
        stop=ver.stop,
        proposed_kind=kind,
        proposed_chunks=chunks,
        follower_reason=follow.reason,
        arbiter_reason=arb.reason,
        overridden=arb.overridden,
        stuck_reason=stuck.reason,
        verifier_reason=ver.reason,
    )
    return outcome, InterfaceStates(verifier=ver_state, stuck=stuck_state, follower=follower_state)
