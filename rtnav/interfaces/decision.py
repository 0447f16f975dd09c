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

from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from rtnav.interfaces import arbiter as action_arbiter
from rtnav.interfaces import follower as route_follower
from rtnav.interfaces import hint as route_hint
from rtnav.interfaces import stuck_recovery
from rtnav.interfaces import verifier as terminal_verifier
from rtnav.policies.policy import Action
from rtnav.tracking.tracker_config import TRACKER_RULES, TrackerRules

VERIFIER_RULES = ("support_accepts", "defer_scan", "veto_defers", "drive_route")
"""The project's own verifier rules a row may switch on (False: the paper's; RowConfig)."""


@dataclass(frozen=True)
class InterfacesConfig:
    """Every Return interface's settings (the `[interfaces]` table and its sub-tables); static
    in the compiled step. Per-row values (the arbiter's turn margin, the guard's thresholds)
    come from the row's configuration instead (RowConfig)."""

    hint: route_hint.HintConfig = field(default_factory=route_hint.HintConfig)
    arbiter: action_arbiter.ArbiterConfig = field(default_factory=action_arbiter.ArbiterConfig)
    verifier: terminal_verifier.VerifierConfig = field(
        default_factory=terminal_verifier.VerifierConfig
    )
    stuck_recovery: stuck_recovery.StuckConfig = field(default_factory=stuck_recovery.StuckConfig)
    follower: route_follower.FollowerConfig = field(default_factory=route_follower.FollowerConfig)


DEFAULT_INTERFACES = InterfacesConfig()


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
    streak_anchor: jnp.ndarray  # bool: the verifier's anchor streak reads the anchor distance
    stuck_commanded: jnp.ndarray  # bool: stuck detection on commanded, not measured, motion
    defer_accepts: jnp.ndarray  # bool: the defect's ablation (verifier, exhausted_accepts)
    tracker_rules: TrackerRules  # the project's tracker rules per row (paper: all False)
    support_accepts: jnp.ndarray  # bool, ours: home support accepts a low-confidence STOP
    defer_scan: jnp.ndarray  # bool, ours: the defer action is a scan turn (DEFER_SCAN)
    veto_defers: jnp.ndarray  # bool, ours: a guard-refused veto defers (paper: STOP stands)
    drive_route: jnp.ndarray  # bool, ours: veto drives follow the route (DRIVE_ROUTE)

    def tracker_head(self, n: int) -> TrackerRules:
        """The tracker rules of the first n rows (the online rows of a batch)."""
        return jax.tree.map(lambda x: x[:n], self.tracker_rules)

    @classmethod
    def from_arrays(cls, arrays: dict) -> RowConfig:
        """From configurations.row_arrays (arrays without "belief": no belief rows; without
        "turn_margin_deg": the paper's arbiter; a missing rule field: the paper's rule)."""
        off = np.zeros(np.shape(arrays["estimate"]), bool)
        belief = arrays.get("belief", off)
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
            streak_anchor=jnp.asarray(arrays.get("streak_anchor", off), bool),
            stuck_commanded=jnp.asarray(arrays.get("stuck_commanded", off), bool),
            defer_accepts=jnp.asarray(arrays.get("defer_accepts", off), bool),
            tracker_rules=TrackerRules(
                **{f: jnp.asarray(arrays.get(f, off), bool) for f in TRACKER_RULES}
            ),
            **{f: jnp.asarray(arrays.get(f, off), bool) for f in VERIFIER_RULES},
        )


def authorised(est, rc: RowConfig) -> jnp.ndarray:
    """[B] bool: the hint and arbiter may act (relocalisation confidence above the row's
    threshold; the reliability guard is applied per operation through est.guard)."""
    return est.confidence > rc.reloc_confidence


def hint(
    est, rc: RowConfig, in_return: jnp.ndarray, config: InterfacesConfig = DEFAULT_INTERFACES
) -> route_hint.HintFields:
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
        config=config.hint,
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
    config: InterfacesConfig = DEFAULT_INTERFACES,
    measured_pose: jnp.ndarray | None = None,
) -> tuple[Outcome, InterfaceStates]:
    """Run D2, stuck recovery and D3 on a proposal. crumbs [B, K, 2]: anchor positions in the
    odometry frame (the follower's polyline, followed from the estimate's believed pose);
    odom_pose [B, 3]: dead-reckoned pose of the commanded actions; measured_pose [B, 3]: the
    body's measured pose (None: odom_pose), whose net motion stuck recovery reads unless the
    row's stuck_commanded; points [B, N, 2] body frame + mask (the arbiter's corridor)."""
    follow, follower_state = route_follower.follow(
        states.follower, crumbs, crumb_mask, est.pose, config=config.follower
    )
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
        config=config.arbiter.replace(turn_margin_deg=rc.turn_margin_deg),
    )
    motion_pose = odom_pose
    if measured_pose is not None:
        commanded = rc.stuck_commanded[:, None]
        motion_pose = jnp.where(commanded, odom_pose, jnp.asarray(measured_pose, jnp.float32))
    stuck, stuck_state = stuck_recovery.recover(
        states.stuck,
        motion_pose,
        arb.kind,
        arb.chunks,
        est.home_distance,
        est.bearing,
        enabled=rc.stuck_recovery & in_return,
        config=config.stuck_recovery,
    )
    vc = config.verifier
    vc = vc.replace(
        defer_mode=jnp.where(rc.defer_scan, terminal_verifier.DEFER_SCAN, vc.defer_mode),
        drive_toward=jnp.where(rc.drive_route, terminal_verifier.DRIVE_ROUTE, vc.drive_toward),
    )
    ver, ver_state = terminal_verifier.verify(
        states.verifier,
        stuck.kind,
        stuck.chunks,
        est.confidence,
        est.home_distance,
        est.home_bearing,
        # The anchor-close streak reads the robot's distance to home (our reading of the
        # paper's "distance", which reproduces its full-Oracle row); streak_anchor rows read
        # the distance to the target anchor, which forces STOPs up to twice the radius from s0.
        jnp.where(rc.streak_anchor, est.distance, est.home_distance),
        est.anchor_from_start,
        guard_ok=est.guard.force_stop & est.guard.stop_veto,
        enabled=rc.verifier & in_return,
        route_bearing=est.bearing,
        config=vc,
        exhausted_accepts=rc.defer_accepts,
        support_accepts=rc.support_accepts,
        veto_defers=rc.veto_defers,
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
