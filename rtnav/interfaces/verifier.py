"""Terminal verifier (D3): treat a VLA STOP as a request; accept, veto, defer or force.

One `verify` call per Return query and row. Evidence of this query first updates two counters:
  confirm: grows while high-confidence (confidence >= high_confidence) and the estimated
           home distance <= radius; resets otherwise;
  streak:  grows while the target anchor's own distance from the start <= anchor_radius and the
           robot's distance (the call site passes the home distance) <= radius; resets
           otherwise.
"Home support" = confirm >= confirm_needed or streak >= streak_needed.

If the VLA requests STOP:
  ACCEPT (STOP executed) when high-confidence with home distance <= radius (ours,
       `support_accepts` rows: also on home support at a low-confidence query);
  VETO when high-confidence with home distance > radius: the STOP is not executed and the row
       drives towards the estimated home for `veto_drive_queries` queries (this one
       included): on the straight line (DRIVE_LINE, the paper's), or along the remembered
       route to the target anchor (DRIVE_ROUTE, ours: `drive_route` rows or drive_toward);
       a veto the guard refuses (VER_VETO_GUARD_STOP) leaves the request standing: the
       STOP is executed (ours, `veto_defers` rows: it is deferred instead,
       VER_VETO_GUARD_BLOCKED);
  DEFER otherwise (weak evidence): the STOP is NOT executed. The row runs the defer action
       (`defer_mode`: by default DEFER_WAIT, one chunk in place before the policy is asked
       again; ours, `defer_scan` rows: DEFER_SCAN, an in-place scan turn) and the verifier
       re-decides at the next query. A deferred STOP is never accepted: after `max_defers`
       consecutive deferred requests a request that is still weak is held (VER_DEFER_HELD,
       the defer action again), so such a row ends only when the evidence turns (accept,
       veto, force) or its budget runs out, a failure. `exhausted_accepts` rows instead accept
       it (VER_DEFER_EXHAUSTED): the original system's defect, kept as an ablation. The count
       resets when the VLA stops requesting STOP or a request is accepted or vetoed.
If the VLA does not request STOP:
  FORCE (STOP executed) on home support and guard passed (VER_FORCE_GUARD_BLOCKED if refused);
  VER_VETO_DRIVE while a veto drive is running; else VER_NO_STOP_REQUEST (VLA action kept).
Rows with the verifier off pass the VLA action through (VER_OFF), STOP included.
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

from rtnav.policies.actions import FORWARD, LEFT, STOP, action_toward
from rtnav.reason_codes import Reason

DEFER_SCAN = 0
"""Defer action (ours): turn in place (left, `defer_scan_chunks`) to give the tracker new views."""
DEFER_APPROACH = 1
"""Defer action (ours): one slow step towards the estimated home (forward 25 cm or a turn)."""
DEFER_WAIT = 2
"""Defer action (our reading of the paper's "navigation continues"): the STOP is not executed,
the row stays in place for one chunk and the policy is asked again."""
DRIVE_ROUTE = 0
"""Veto drives and defer approaches head for the route's target anchor (`route_bearing`): the
way home the robot actually walked, around walls (ours)."""
DRIVE_LINE = 1
"""They head straight for the estimated home (`home_bearing`), walls or not (the paper's)."""


@struct.dataclass
class VerifierConfig:
    """D3 parameters (docs/method.md, "Interfaces"); a frozen pytree, fields may be [B] arrays."""

    high_confidence: float = 0.5  # confidence >= this is high-confidence evidence
    radius: float = 3.0  # m; success radius around the Outbound start
    anchor_radius: float = 3.0  # m; target anchor's own distance from the start for the streak
    confirm_needed: int = 3  # confirm counter that forces / supports a STOP
    streak_needed: int = 2  # anchor-close streak that forces / supports a STOP
    max_defers: int = 4  # consecutive deferred STOP requests before they are held (or accepted)
    # Defer action of rows without the defer_scan rule: DEFER_WAIT (our reading of the paper),
    # DEFER_SCAN or DEFER_APPROACH; defer_scan rows (ours) always scan.
    defer_mode: int = DEFER_WAIT
    defer_scan_chunks: int = 3  # turn left 45 degree per deferred request (4 defers = 180 deg)
    veto_drive_queries: int = 3  # queries driven towards home after a veto (veto query included)
    veto_forward_chunks: int = 2  # forward chunks of a veto-drive step (50 cm)
    # Veto drives of rows without the drive_route rule: DRIVE_LINE, the paper's "drive towards
    # the estimated home"; drive_route rows (ours) follow the remembered route home, because in
    # walled scenes the straight line mostly ends at a wall.
    drive_toward: int = DRIVE_LINE
    forward_deg: float = 15.0  # |home bearing| <= this drives forward, else turns towards it

    def __post_init__(self) -> None:
        checks = {
            "high_confidence": (0.0, 1.0),
            "radius": (0.0, 1e3),
            "anchor_radius": (0.0, 1e3),
            "confirm_needed": (1, 10_000),
            "streak_needed": (1, 10_000),
            "max_defers": (0, 10_000),
            "defer_mode": (DEFER_SCAN, DEFER_WAIT),
            "defer_scan_chunks": (1, 3),
            "veto_drive_queries": (1, 10_000),
            "veto_forward_chunks": (1, 3),
            "drive_toward": (DRIVE_ROUTE, DRIVE_LINE),
            "forward_deg": (0.0, 180.0),
        }
        for name, (lo, hi) in checks.items():
            v = getattr(self, name)
            if isinstance(v, int | float) and not lo <= v <= hi:
                raise ValueError(f"VerifierConfig.{name} must be in [{lo}, {hi}], got {v}")


DEFAULT_VERIFIER = VerifierConfig()
"""Paper defaults."""


@struct.dataclass
class VerifierState:
    """Per-row verifier state, all [B] int32."""

    confirm: jnp.ndarray  # consecutive high-confidence queries within the radius
    streak: jnp.ndarray  # consecutive queries close to an anchor near the start
    defers: jnp.ndarray  # consecutive deferred STOP requests
    veto_left: jnp.ndarray  # remaining queries of the current veto drive


@struct.dataclass
class VerifierDecision:
    """Verifier result per row, all [B]."""

    kind: jnp.ndarray  # int32 executed action kind
    chunks: jnp.ndarray  # int32 executed chunks
    stop: jnp.ndarray  # bool: STOP executed (the Return leg ends)
    reason: jnp.ndarray  # int32 Reason.VER_*


def init_state(batch: int) -> VerifierState:
    """Fresh state for `batch` rows (start of Return)."""
    z = jnp.zeros((batch,), jnp.int32)
    return VerifierState(confirm=z, streak=z, defers=z, veto_left=z)


def verify(
    state: VerifierState,
    vla_kind: jnp.ndarray,
    vla_chunks: jnp.ndarray,
    confidence: jnp.ndarray,
    home_distance: jnp.ndarray,
    home_bearing: jnp.ndarray,
    anchor_distance: jnp.ndarray,
    anchor_from_start: jnp.ndarray,
    guard_ok: jnp.ndarray | None = None,
    enabled: jnp.ndarray | None = None,
    config: VerifierConfig = DEFAULT_VERIFIER,
    route_bearing: jnp.ndarray | None = None,
    exhausted_accepts: jnp.ndarray | bool = False,
    support_accepts: jnp.ndarray | bool = False,
    veto_defers: jnp.ndarray | bool = False,
) -> tuple[VerifierDecision, VerifierState]:
    """One Return query per row (jittable); rules in the module docstring.

    vla_kind, vla_chunks [B] int (the action after arbitration); confidence [B] in [0, 1];
    home_distance [B] m and home_bearing [B] rad (body frame, + left): estimated Outbound start;
    anchor_distance [B] m: estimated distance to the target anchor; anchor_from_start [B] m:
    that anchor's own distance from the start; guard_ok [B] (None: True); enabled [B] (None:
    True); route_bearing [B] rad: the route's target anchor, which veto drives and defer
    approaches head for under DRIVE_ROUTE (None: home_bearing); exhausted_accepts [B] or
    scalar bool: accept a weak request after max_defers deferrals (the defect's ablation);
    support_accepts, veto_defers [B] or scalar bool: the project's rules (module docstring;
    False: the paper's). Defer and drive actions follow config.defer_mode / drive_toward,
    which may be [B] arrays. Non-finite estimates count as weak evidence. Returns (decision,
    new state).
    """
    vla_kind = jnp.asarray(vla_kind, jnp.int32)
    vla_chunks = jnp.asarray(vla_chunks, jnp.int32)
    ones = jnp.ones(vla_kind.shape, bool)
    on = ones if enabled is None else jnp.asarray(enabled, bool)
    trusted = ones if guard_ok is None else jnp.asarray(guard_ok, bool)
    home_distance = jnp.asarray(home_distance, jnp.float32)
    home_bearing = jnp.asarray(home_bearing, jnp.float32)
    radius = jnp.asarray(config.radius, jnp.float32)

    # NaN comparisons are False, so non-finite estimates never count as evidence.
    # The reliability guard gates the two overriding outcomes (veto, force), not the evidence.
    high = jnp.asarray(confidence, jnp.float32) >= config.high_confidence
    near_home = home_distance <= radius
    far_home = home_distance > radius
    anchor_close = (jnp.asarray(anchor_from_start, jnp.float32) <= config.anchor_radius) & (
        jnp.asarray(anchor_distance, jnp.float32) <= radius
    )
    confirm = jnp.where(high & near_home, state.confirm + 1, 0)
    streak = jnp.where(anchor_close, state.streak + 1, 0)
    support = (confirm >= config.confirm_needed) | (streak >= config.streak_needed)

    stop_req = vla_kind == STOP
    accept = stop_req & ((high & near_home) | (support & jnp.asarray(support_accepts, bool)))
    want_veto = stop_req & ~accept & high & far_home
    veto = want_veto & trusted
    # Paper: a veto the guard does not authorise leaves the request standing (executed);
    # veto_defers rows (ours) defer it, so an untrusted veto neither drives nor stops the row.
    stands = want_veto & ~trusted & ~jnp.asarray(veto_defers, bool)
    weak = stop_req & ~accept & ~veto & ~stands
    used_up = weak & (state.defers >= config.max_defers)
    exhausted = used_up & jnp.asarray(exhausted_accepts, bool)
    held = used_up & ~exhausted
    defer = weak & ~exhausted
    want_force = ~stop_req & support
    force = want_force & trusted
    veto_drive = ~stop_req & ~force & (state.veto_left > 0)

    R = Reason
    reason = jnp.select(
        [
            ~on,
            accept,
            veto,
            stands,
            exhausted,
            held,
            defer & want_veto,
            defer,
            force,
            want_force,
            veto_drive,
        ],
        [
            R.VER_OFF,
            R.VER_ACCEPT,
            R.VER_VETO,
            R.VER_VETO_GUARD_STOP,
            R.VER_DEFER_EXHAUSTED,
            R.VER_DEFER_HELD,
            R.VER_VETO_GUARD_BLOCKED,
            R.VER_DEFER,
            R.VER_FORCE,
            R.VER_FORCE_GUARD_BLOCKED,
            R.VER_VETO_DRIVE,
        ],
        R.VER_NO_STOP_REQUEST,
    ).astype(jnp.int32)

    drive_bearing = home_bearing
    if route_bearing is not None:
        along = jnp.asarray(config.drive_toward) == DRIVE_ROUTE
        drive_bearing = jnp.where(along, jnp.asarray(route_bearing, jnp.float32), home_bearing)
    safe_bearing = jnp.where(jnp.isfinite(drive_bearing), drive_bearing, 0.0)
    home_kind, home_chunks = action_toward(
        safe_bearing, config.forward_deg, config.veto_forward_chunks
    )
    approach_kind, approach_chunks = action_toward(safe_bearing, config.forward_deg, 1)
    approach_chunks = jnp.minimum(approach_chunks, 1)
    mode = jnp.asarray(config.defer_mode)
    scan = mode == DEFER_SCAN
    wait = mode == DEFER_WAIT
    # A wait is a non-STOP action of 0 chunks: nothing moves this chunk, the row decides again
    # at the next one.
    defer_kind = jnp.where(scan, LEFT, jnp.where(wait, FORWARD, approach_kind))
    defer_chunks = jnp.where(
        scan,
        jnp.asarray(config.defer_scan_chunks, jnp.int32),
        jnp.where(wait, 0, approach_chunks),
    )

    stop = on & (accept | stands | exhausted | force)
    drive = on & (veto | veto_drive)
    deferring = on & defer
    kind = jnp.where(
        stop, STOP, jnp.where(drive, home_kind, jnp.where(deferring, defer_kind, vla_kind))
    )
    chunks = jnp.where(
        stop, 0, jnp.where(drive, home_chunks, jnp.where(deferring, defer_chunks, vla_chunks))
    )
    # Verifier-off rows keep STOP as the VLA gave it.
    stop = stop | (~on & stop_req)

    veto_left = jnp.where(
        veto,
        jnp.asarray(config.veto_drive_queries, jnp.int32) - 1,
        jnp.where(veto_drive, state.veto_left - 1, jnp.where(accept | force, 0, state.veto_left)),
    )
    new_state = VerifierState(
        confirm=jnp.where(on, confirm, state.confirm).astype(jnp.int32),
        streak=jnp.where(on, streak, state.streak).astype(jnp.int32),
        defers=jnp.where(on & defer, state.defers + 1, jnp.where(on, 0, state.defers)).astype(
            jnp.int32
        ),
        veto_left=jnp.where(on, veto_left, state.veto_left).astype(jnp.int32),
    )
    decision = VerifierDecision(
        kind=kind.astype(jnp.int32), chunks=chunks.astype(jnp.int32), stop=stop, reason=reason
    )
    return decision, new_state
