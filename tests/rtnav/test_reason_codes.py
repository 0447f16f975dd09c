"""Reason codes: stable, unique integers with names and families."""

import pytest

from rtnav.reason_codes import FAMILIES, Reason, codes_of, family_of, name_of, names_table


def test_codes_are_unique_and_named():
    values = [int(r) for r in Reason]
    assert len(values) == len(set(values))
    table = names_table()
    assert len(table) == len(values)
    for r in Reason:
        assert name_of(int(r)) == r.name == table[int(r)]


def test_stable_integers_of_logged_codes():
    # Logs store ints: these must never change.
    assert int(Reason.HINT_SHOWN) == 100
    assert int(Reason.ARB_OVERRIDDEN) == 202
    assert int(Reason.VER_DEFER) == 302
    assert int(Reason.VER_DEFER_EXHAUSTED) == 305
    assert int(Reason.STUCK_TRIGGERED) == 401
    assert int(Reason.FOLLOW_ARRIVED) == 503


def test_families_partition_the_codes():
    seen = []
    for family in FAMILIES:
        codes = codes_of(family)
        assert codes, family
        assert all(family_of(int(c)) == family for c in codes)
        assert all(c.name.startswith(family_prefix(family)) for c in codes)
        seen += codes
    assert set(seen) | {Reason.NONE} == set(Reason)
    assert family_of(0) == "none"


def family_prefix(family: str) -> str:
    return {
        "parser": "PARSE_",
        "hint": "HINT_",
        "arbiter": "ARB_",
        "verifier": "VER_",
        "stuck": "STUCK_",
        "track": "TRACK_",
        "guard": "GUARD_",
        "remote": "REMOTE_",
        "follower": "FOLLOW_",
    }[family]


def test_unknown_codes_and_families_raise():
    with pytest.raises(ValueError, match="unknown reason code"):
        name_of(999)
    with pytest.raises(ValueError, match="unknown reason code"):
        family_of(-3)
    with pytest.raises(ValueError, match="unknown reason family"):
        codes_of("planner")


def test_tracker_and_guard_codes_mirror_their_enums():
    from rtnav.policies.remote.reasons import RemoteReason
    from rtnav.reason_codes import Reason
    from rtnav.reliability.guard import GuardReason
    from rtnav.tracking.estimate import TrackOutcome

    pairs = ((TrackOutcome, "TRACK_"), (GuardReason, "GUARD_"), (RemoteReason, "REMOTE_"))
    for enum, prefix in pairs:
        for member in enum:
            assert int(Reason[prefix + member.name]) == int(member)
