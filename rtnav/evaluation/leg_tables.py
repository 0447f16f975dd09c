"""Columns of the episode table (one row per episode x configuration) and of the decision
table (one row per decision) from a batch's two legs.

`infrastructure_failure` marks an episode x configuration whose Outbound or Return ended with
protocol.END_INFRASTRUCTURE (no policy server answered a decision): it has no navigation
outcome, metrics and reports leave it out, and a resumed run reruns its batch. A failed
policy call is not a decision, but the decision table keeps a row for it, the row's last of
that leg: its policy_reason names the fault (REMOTE_UNREACHABLE, REMOTE_TIMEOUT,
REMOTE_DISCONNECTED, REMOTE_SERVER_ERROR: rtnav.policies.remote.reasons), nothing was executed
(stop False, kind STOP and chunks 0 the placeholder) and no interface decided (their reasons
NONE, overridden False)."""

from __future__ import annotations

import numpy as np

from rtnav.envs.episodes import Episode
from rtnav.evaluation import metrics
from rtnav.evaluation.configurations import Configuration
from rtnav.protocol import END_INFRASTRUCTURE, END_NOT_STARTED, ProtocolConfig
from rtnav.tracking.belief_config import BELIEF_COLUMNS

SHARED_OUTBOUND = "shared_outbound"
"""The configuration column of Outbound decisions: every configuration shares that leg."""

UNITS = {
    "t": "chunk (0.5 s) since the leg's start",
    "x": "m, world", "y": "m, world", "yaw": "rad, world, wrapped to (-pi, pi]",
    "goal_distance": "m", "bearing": "rad, body frame, + left", "distance": "m",
    "home_distance": "m", "true_bearing": "rad, body frame, + left", "true_distance": "m",
    "true_target_bearing": "rad, body frame, + left", "proposed_chunks": "chunk (0.5 s)",
    "chunks": "chunk (0.5 s)",
    "outbound_geodesic": "m", "return_geodesic": "m",
    "outbound_distance": "m", "return_distance": "m",
    "outbound_min_distance": "m", "return_min_distance": "m",
    "outbound_path_length": "m", "return_path_length": "m",
    "outbound_chunks": "chunk (0.5 s)", "return_chunks": "chunk (0.5 s)",
}  # fmt: skip
"""Units of the table columns (stored as Parquet field metadata)."""


def _trace(logs: dict, row: int) -> np.ndarray:
    """[T, 2] positions of one row while it was acting (pose before each active chunk)."""
    active = logs["active"][:, row]
    return np.stack([logs["x"][active, row], logs["y"][active, row]], axis=1)


def _ndtw(trace: np.ndarray, reference: np.ndarray) -> float:
    if len(trace) == 0:
        return float("nan")
    return metrics.ndtw(trace, reference)


def _leg(final, logs, rows: np.ndarray, references: list[np.ndarray], cfg: ProtocolConfig):
    st = final.status
    started = st.end_reason[rows] != END_NOT_STARTED
    dist = final.end_distance[rows]
    success = started & st.stopped[rows] & (dist <= cfg.success_radius)
    arrival = started & (dist <= cfg.success_radius)
    ndtw = np.array(
        [
            _ndtw(_trace(logs, r), ref) if s else np.nan
            for r, ref, s in zip(rows, references, started, strict=True)
        ]
    )
    return {
        "started": started,
        "success": success,
        "arrival": arrival,
        "end_reason": st.end_reason[rows],
        "distance": dist,
        "min_distance": st.min_goal_distance[rows],
        "path_length": st.path_length[rows],
        "chunks": st.chunks[rows],
        "decisions": final.leg_step[rows],
        "ndtw": ndtw,
    }


def episode_columns(
    episodes: list[Episode],
    reverse: list[Episode],
    configs: list[Configuration],
    cfg_of_row: np.ndarray,
    ep_of_row: np.ndarray,
    outbound,
    ret,
    cfg: ProtocolConfig,
    batch: int,
) -> dict[str, np.ndarray]:
    out = _leg(outbound.final, outbound.logs, ep_of_row, [episodes[e].path for e in ep_of_row], cfg)
    back = _leg(ret.final, ret.logs, np.arange(len(ep_of_row)), [r.path for r in reverse], cfg)
    cols = {
        "batch": np.full(len(ep_of_row), batch, np.int32),
        "episode_id": np.array([episodes[e].episode_id for e in ep_of_row], np.int64),
        "scene_id": np.array([episodes[e].scene_id for e in ep_of_row]),
        "family": np.array([episodes[e].family for e in ep_of_row]),
        "configuration": np.array([configs[c].name for c in cfg_of_row]),
        "outbound_geodesic": np.array([episodes[e].geodesic_distance for e in ep_of_row]),
        "return_geodesic": np.array([r.geodesic_distance for r in reverse]),
        "instruction": np.array([episodes[e].instruction for e in ep_of_row]),
        "return_instruction": np.array([r.instruction for r in reverse]),
        "anchors": ret.final.memory.count,
        "contacts": ret.final.body.contacts,
        "infrastructure_failure": (out["end_reason"] == END_INFRASTRUCTURE)
        | (back["end_reason"] == END_INFRASTRUCTURE),
    }
    cols.update({f"outbound_{k}": v for k, v in out.items()})
    cols.update({f"return_{k}": v for k, v in back.items()})
    return cols


LOG_FIELDS = (
    "t", "x", "y", "yaw", "goal_distance", "policy_kind", "policy_reason", "proposed_kind",
    "proposed_chunks",
    "kind", "chunks", "stop", "hint_shown", "hint_reason", "arbiter_reason", "overridden",
    "stuck_reason", "verifier_reason", "follower_reason", "track_outcome", "anchor_index",
    "bearing", "distance", "home_distance", "confidence", "r_pose", "r_bearing", "r_distance",
    "true_bearing", "true_distance", "registrations", "true_anchor_index", "true_target_bearing",
) + BELIEF_COLUMNS  # fmt: skip
"""Decision-table columns. true_anchor_index / true_target_bearing: the target by true progress
(the oracle's rule, simulator pose) and its true bearing, labels for anchor-index error and
strict override correctness; belief_*: the route belief's summary (NaN on rows without one)."""


_NO_DECISION = (
    "chunks", "stop", "hint_shown", "hint_reason", "arbiter_reason", "overridden",
    "stuck_reason", "verifier_reason", "follower_reason",
)  # fmt: skip
"""Columns of a failed policy call's row set to zero / NONE / False: nothing decided."""


def step_columns(
    episodes: list[Episode],
    configs: list[Configuration],
    cfg_of_row: np.ndarray,
    ep_of_row: np.ndarray,
    outbound,
    ret,
    batch: int,
) -> dict[str, np.ndarray]:
    """Decision rows of both legs. The Outbound leg is shared: its rows carry the configuration
    SHARED_OUTBOUND. follower_reason is filled only on rows whose configuration follows
    (Reason.NONE elsewhere); yaw is wrapped to (-pi, pi]."""
    parts = []
    for leg, result, eps, names in (
        ("outbound", outbound, np.arange(len(episodes)), None),
        ("return", ret, ep_of_row, cfg_of_row),
    ):
        d = result.logs["deciding"]
        failed_call = result.logs.get("policy_failed")  # host policies only
        if failed_call is not None:
            d = d | failed_call
        t_idx, r_idx = np.nonzero(d)
        fields = LOG_FIELDS + (("features",) if "features" in result.logs else ())
        part = {k: result.logs[k][t_idx, r_idx] for k in fields}
        if failed_call is not None:
            f = failed_call[t_idx, r_idx]
            for k in _NO_DECISION:
                part[k] = np.where(f, np.zeros_like(part[k]), part[k])
            part["kind"] = np.where(f, part["policy_kind"], part["kind"])
        part["leg"] = np.full(len(t_idx), leg)
        part["episode_id"] = np.array([episodes[eps[r]].episode_id for r in r_idx], np.int64)
        part["configuration"] = (
            np.full(len(t_idx), SHARED_OUTBOUND)
            if names is None
            else np.array([configs[names[r]].name for r in r_idx])
        )
        follows = (
            np.zeros(len(t_idx), bool)
            if names is None
            else np.array([configs[names[r]].follower for r in r_idx], bool)
        )
        part["follower_reason"] = np.where(follows, part["follower_reason"], 0).astype(
            part["follower_reason"].dtype
        )
        part["yaw"] = (np.pi - np.mod(np.pi - part["yaw"], 2 * np.pi)).astype(part["yaw"].dtype)
        parts.append(part)
    cols = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    cols["batch"] = np.full(len(cols["t"]), batch, np.int32)
    return cols
