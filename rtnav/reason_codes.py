"""Reason codes: one stable integer per decision outcome, so per-step logs store ints.

Codes are grouped by the emitting component in blocks of 100 (parser 10-19, hint 1xx, arbiter
2xx, terminal verifier 3xx, stuck recovery 4xx, geometry-only follower 5xx, route-state
tracker 6xx, reliability guard 7xx). Integers are part
of the on-disk log format: never renumber a code, only append new ones.
"""

from __future__ import annotations

from enum import IntEnum


class Reason(IntEnum):
    """Every reason code the Return interfaces and the action parser emit."""

    NONE = 0  # no decision recorded for this row (e.g. inactive row)

    # Action text parser (rtnav.policies.actions).
    PARSE_OK = 10  # kind and magnitude read, magnitude already in the allowed set
    PARSE_SNAPPED = 11  # magnitude read and snapped to the nearest allowed value
    PARSE_DEFAULT_MAGNITUDE = 12  # kind read, no number: smallest magnitude used
    PARSE_FALLBACK = 13  # nothing parseable: forward 25 cm substituted

    # Structured route hint, D1 (rtnav.interfaces.hint).
    HINT_SHOWN = 100
    HINT_WITHHELD_LOW_CONFIDENCE = 101  # relocalisation confidence below the authorisation gate
    HINT_WITHHELD_GUARD = 102  # reliability guard did not trust the route state
    HINT_NO_MEMORY = 103  # hint off for this row, no route memory, or no finite estimate

    # Hint-action arbiter, D2 (rtnav.interfaces.arbiter). Table II of the paper.
    ARB_CONSISTENT = 200  # VLA action agrees with the bearing class
    ARB_CONFLICT_NOT_TRAVERSABLE = 201  # conflict, corridor blocked: VLA action kept
    ARB_OVERRIDDEN = 202  # conflict, corridor free, guard passed: replacement executed
    ARB_TOO_CLOSE = 203  # target anchor within the near-anchor exclusion radius
    ARB_WITHHELD = 204  # relocalisation confidence below the authorisation gate
    ARB_GUARD_BLOCKED = 205  # conflict, corridor free, reliability guard refused the override
    ARB_VLA_STOP_KEPT = 206  # VLA proposed STOP: never overridden into motion
    ARB_OFF = 207  # arbitration off for this row, or no finite estimate

    # Terminal verifier, D3 (rtnav.interfaces.verifier).
    VER_ACCEPT = 300  # STOP request supported by the evidence: STOP executed
    VER_VETO = 301  # STOP request contradicted by confident evidence: drive towards home
    VER_DEFER = 302  # STOP request with weak evidence: not executed now, re-decided next query
    VER_FORCE = 303  # no STOP request, but consistent evidence of being home: STOP executed
    VER_NO_STOP_REQUEST = 304  # no STOP request and no reason to force: VLA action kept
    VER_DEFER_EXHAUSTED = 305  # STOP accepted after the configured number of consecutive defers
    VER_VETO_DRIVE = 306  # continuing the drive towards home after a veto
    VER_VETO_GUARD_BLOCKED = 307  # veto wanted, guard refused, veto_defers row: treated as a defer
    VER_FORCE_GUARD_BLOCKED = 308  # forced stop wanted, reliability guard refused: VLA kept
    VER_OFF = 309  # verifier off for this row: VLA action (STOP included) passed through
    VER_DEFER_HELD = 310  # deferrals used up, evidence still weak: the STOP is still not executed
    VER_VETO_GUARD_STOP = 311  # veto wanted, reliability guard refused: the STOP request stands

    # Stuck recovery (rtnav.interfaces.stuck_recovery).
    STUCK_IDLE = 400  # not stuck: VLA action kept
    STUCK_TRIGGERED = 401  # stuck detected this query: first turn step emitted
    STUCK_TURNING = 402  # turning in 45 degree steps towards yaw + 180 degrees
    STUCK_TURN_FLIPPED = 403  # yaw did not change for 2 queries: turn direction flipped
    STUCK_DRIVING = 404  # driving forward until the required net progress
    STUCK_FACING = 405  # turning to face the next anchor
    STUCK_DONE = 406  # attempt completed: VLA action kept from here on
    STUCK_TIMEOUT = 407  # attempt ran out of queries: VLA action kept
    STUCK_ABORTED_STOP = 408  # VLA proposed STOP during an attempt: attempt ended, STOP kept
    STUCK_EXHAUSTED = 409  # stuck, but all attempts of the episode are used: VLA action kept
    STUCK_OFF = 410  # stuck recovery off for this row

    # Geometry-only reverse-polyline follower (rtnav.interfaces.follower).
    FOLLOW_FORWARD = 500
    FOLLOW_TURN_LEFT = 501
    FOLLOW_TURN_RIGHT = 502
    FOLLOW_ARRIVED = 503  # last breadcrumb reached: STOP requested (the verifier decides)
    FOLLOW_NO_ROUTE = 504  # no valid breadcrumb: STOP requested

    # Route-state tracker outcome per decision (rtnav.tracking.estimate.TrackOutcome).
    TRACK_INACTIVE = 600  # row not tracked (no memory, not in Return)
    TRACK_LOCALISED = 601  # consistent registration: belief corrected, route state kept
    TRACK_PROMOTED = 602  # next anchor promoted to current
    TRACK_PROMOTION_GUARD_BLOCKED = 603  # votes passed, reliability guard refused
    TRACK_JUMPED = 604  # confirmed relocalisation to another anchor of the recovery window
    TRACK_JUMP_GUARD_BLOCKED = 605  # confirmed relocalisation, reliability guard refused
    TRACK_PENDING = 606  # disagrees with the belief: kept, awaiting confirmation
    TRACK_CLOSURE_FAILED = 607  # current and next disagree and neither dominates
    TRACK_REJECTED = 608  # no candidate passed the rejection rules: odometry only
    TRACK_ORACLE = 609  # oracle estimate from simulator pose
    TRACK_BELIEF_UPDATED = 610  # route belief updated by registration evidence
    TRACK_BELIEF_PREDICTED = 611  # route belief: no candidate accepted, motion model only
    TRACK_BELIEF_RECOVERY = 612  # route belief: window registered with every yaw seed

    # Reliability guard (rtnav.reliability.guard.GuardReason).
    GUARD_TRUSTED = 700
    GUARD_BLOCKED_POSE = 701
    GUARD_BLOCKED_BEARING = 702
    GUARD_BLOCKED_DISTANCE = 703
    GUARD_NO_GATE = 704
    GUARD_FAILED_OPEN = 705
    GUARD_PER_COMPONENT = 706
    GUARD_BELIEF_TRUSTED = 707  # the route belief's own gate authorised the interfaces
    GUARD_BELIEF_BLOCKED = 708  # the route belief's gate refused (multimodal, diffuse, stale)

    # Remote policy calls (rtnav.policies.remote.reasons.RemoteReason): 80x infrastructure
    # failures (no server produced an action), 81x unusable replies (fallback action).
    REMOTE_UNREACHABLE = 800
    REMOTE_TIMEOUT = 801
    REMOTE_SERVER_ERROR = 802
    REMOTE_DISCONNECTED = 803
    REMOTE_REPLY_MALFORMED = 810
    REMOTE_REPLY_OVERSIZED = 811


FAMILIES: dict[str, tuple[int, int]] = {
    "parser": (10, 100),
    "hint": (100, 200),
    "arbiter": (200, 300),
    "verifier": (300, 400),
    "stuck": (400, 500),
    "follower": (500, 600),
    "track": (600, 700),
    "guard": (700, 800),
    "remote": (800, 900),
}
"""Half-open integer ranges [lo, hi) of each emitting component's codes."""

_BY_VALUE: dict[int, Reason] = {int(r): r for r in Reason}


def name_of(code: int) -> str:
    """The name of a reason code, e.g. name_of(202) == 'ARB_OVERRIDDEN'."""
    try:
        return _BY_VALUE[int(code)].name
    except KeyError:
        raise ValueError(f"unknown reason code: {code!r}") from None


def family_of(code: int) -> str:
    """The emitting component of a code ('hint', 'arbiter', ...); 'none' for Reason.NONE."""
    name_of(code)
    for family, (lo, hi) in FAMILIES.items():
        if lo <= int(code) < hi:
            return family
    return "none"


def codes_of(family: str) -> tuple[Reason, ...]:
    """All codes of one family, in numeric order."""
    if family not in FAMILIES:
        raise ValueError(f"unknown reason family: {family!r} (known: {sorted(FAMILIES)})")
    lo, hi = FAMILIES[family]
    return tuple(r for r in Reason if lo <= int(r) < hi)


def names_table() -> dict[int, str]:
    """{code: name} for every code: stored beside per-step logs so they decode by themselves."""
    return {int(r): r.name for r in Reason}
