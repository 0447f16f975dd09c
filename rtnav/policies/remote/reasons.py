"""Reason codes of remote policy calls (8xx): infrastructure failures and unusable replies.

rtnav.reason_codes mirrors this enum as its `remote` family (REMOTE_<name>, 800-899), as it
mirrors the tracker's and the guard's: the integers are final and go into the same per-row
`reason` array as the parser's codes (10-13), logged as the decision table's `policy_reason`
and named in a run directory's codes.json.

Infrastructure failures (`is_infrastructure`) mean no server produced an action for the row:
its action is a placeholder STOP that must not be executed; the row ends as an infrastructure
failure (its own outcome, never a navigation failure) and is rerun on --resume. The code is the
last attempt's fault: UNREACHABLE (no connection), TIMEOUT (no answer in time), DISCONNECTED
(the connection dropped mid-request), SERVER_ERROR (the server said it failed). Unusable
replies (malformed, oversized) did come from a live server: the row gets NaVILA's fallback
action (forward 25 cm) and drives on, like unparseable text does.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np


class RemoteReason(IntEnum):
    """Why a remote decision is what it is (codes 800-899; never renumber, only append)."""

    UNREACHABLE = 800  # infrastructure: no connection (refused, no route, unknown host)
    TIMEOUT = 801  # infrastructure: no answer in time (per-request timeout, row deadline)
    SERVER_ERROR = 802  # infrastructure: the server answered with an error message each time
    DISCONNECTED = 803  # infrastructure: connected, then reset / closed before a whole reply
    REPLY_MALFORMED = 810  # reply not decodable (bad JSON/msgpack, wrong types): fallback action
    REPLY_OVERSIZED = 811  # reply larger than the configured bound: fallback action


FAMILY = (800, 900)
"""Half-open code range of the remote family."""

INFRASTRUCTURE = frozenset(
    {
        RemoteReason.UNREACHABLE,
        RemoteReason.TIMEOUT,
        RemoteReason.SERVER_ERROR,
        RemoteReason.DISCONNECTED,
    }
)


def is_infrastructure(code: int | np.ndarray) -> np.ndarray:
    """True where a reason code is an infrastructure failure. [B] int -> [B] bool."""
    return np.isin(np.asarray(code), [int(r) for r in INFRASTRUCTURE])


def names_table() -> dict[int, str]:
    """{code: name} of the parser's and the remote codes, as stored beside per-step logs."""
    from rtnav.reason_codes import names_table as core_names

    table = core_names()
    table.update({int(r): "REMOTE_" + r.name for r in RemoteReason})
    return table
