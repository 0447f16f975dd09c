"""Reliability of the route state and the guard that authorises operations with it.

A `ReliabilityModel` maps the tracker's features [B, F] (with their names) to reliabilities
[B, 3] = (r_pose, r_bearing, r_distance), each the probability that the quantity lies within
tolerance (docs/method.md: bearing error <= 30 deg, distance error <= 0.5 m, pose both).

`HeuristicReliability` is a hand-written STAND-IN, not a trained or calibrated model: it
scores from the ICP relocalisation confidence, the registration's overlap, basin ambiguity and the
distance to the target. It exists so the guard has an input until a trained model (the
paper's gradient-boosted trees with Platt scaling) is supplied; results obtained with it must
be reported as such.

The guard (per row, per decision) authorises five operations: route-state updates
(promotion and relocalisation jumps), the route hint, the hint-action override, the forced
stop and the stop veto. Modes (per-row data, the integers GATE_* below):
  GATE_JOINT         every operation needs all three components >= their thresholds (paper);
  GATE_NONE          everything authorised (the no-gate ablation);
  GATE_PER_COMPONENT bearing gates hint and override, distance gates forced stop and veto,
                     pose gates route-state updates.
Thresholds (r_pose, r_bearing, r_distance) are [3] or per-row [B, 3] arrays, so threshold
sweeps are data. Fail-open: after `fail_open_after` consecutive vetoed route-state updates
the guard disables itself for the rest of the leg (every operation authorised). The counter
counts promotion requests only: a permitted one resets it, decisions without a request leave
it unchanged.
"""

from __future__ import annotations

from enum import IntEnum
from typing import ClassVar, Protocol

import jax
import jax.numpy as jnp
from flax import struct

POSE, BEARING, DISTANCE = 0, 1, 2
COMPONENTS = ("pose", "bearing", "distance")
GATE_JOINT = 0  # all three reliabilities must pass (the paper's deployed guard)
GATE_NONE = 1  # reliability ignored (the no-gate ablation)
GATE_PER_COMPONENT = 2  # bearing gates hint/arbiter, distance the verifier, pose promotion

PAPER_THRESHOLDS = (0.70, 0.68, 0.74)  # r_pose, r_bearing, r_distance (the paper's guard)
PAPER_RELOC_CONFIDENCE = 0.90  # hint and arbiter authorised above this confidence (the paper)
BEARING_BAD_DEG = 30.0  # a bearing estimate off by more than this is bad (the labels)
DISTANCE_BAD_M = 0.5  # a distance estimate off by more than this is bad; pose: either
"""(r_pose, r_bearing, r_distance) of the paper's deployed guard."""


class GuardReason(IntEnum):
    """Why the guard decided as it did (per row). Proposed for rtnav.reason_codes (7xx)."""

    TRUSTED = 700  # all components the mode checks pass
    BLOCKED_POSE = 701  # first failing component in (pose, bearing, distance) order
    BLOCKED_BEARING = 702
    BLOCKED_DISTANCE = 703
    NO_GATE = 704  # GATE_NONE row: everything authorised
    FAILED_OPEN = 705  # disabled after too many consecutive promotion vetoes
    PER_COMPONENT = 706  # GATE_PER_COMPONENT row: see the per-operation flags
    BELIEF_TRUSTED = 707  # belief row: the route belief's own gate passed (`belief_guard`)
    BELIEF_BLOCKED = 708  # belief row: the route belief's gate refused (multimodal, diffuse, stale)


class ReliabilityModel(Protocol):
    """Scores registration features into reliabilities."""

    name: str

    def score(self, features: jax.Array, names: tuple[str, ...]) -> jax.Array:
        """features [B, F] (columns named by names) -> [B, 3] (r_pose, r_bearing, r_distance)."""
        ...


def column(features: jax.Array, names: tuple[str, ...], name: str) -> jax.Array:
    """The feature column called name: [B]. ValueError naming it if absent."""
    try:
        return features[:, names.index(name)]
    except ValueError:
        raise ValueError(f"feature {name!r} is not among the {len(names)} feature names") from None


@struct.dataclass
class HeuristicReliability:
    """HEURISTIC STAND-IN for a trained reliability model (see the module docstring).

    base = relocalisation confidence x min(1, overlap / overlap_full) x (1 - ambiguity_weight
    x basin ratio when the registration used is multimodal). r_pose = r_distance = base;
    r_bearing = base x clip(target distance / bearing_near, bearing_floor, 1), because a small
    position error swings the bearing of a close anchor. The near-anchor factor is kept out of
    r_pose on purpose: promotion happens near anchors and does not use the bearing. Fields
    are pytree leaves (scalars or [B] arrays).
    """

    overlap_full: float = 0.3  # overlap at and above which the overlap factor is 1
    ambiguity_weight: float = 0.5  # how much a multimodal near-tie lowers every component
    bearing_near: float = 0.5  # m; bearing reliability falls linearly below this distance
    bearing_floor: float = 0.8  # bearing factor at the anchor itself

    name: ClassVar[str] = "heuristic_standin"

    def score(self, features: jax.Array, names: tuple[str, ...]) -> jax.Array:
        conf = jnp.clip(column(features, names, "reloc_confidence"), 0.0, 1.0)
        overlap = column(features, names, "used_overlap")
        multimodal = column(features, names, "used_multimodal") > 0.5
        ratio = column(features, names, "used_ratio")
        dist = column(features, names, "target_distance")
        ovl = jnp.clip(overlap / self.overlap_full, 0.0, 1.0)
        amb = jnp.where(multimodal, self.ambiguity_weight * jnp.clip(ratio, 0.0, 1.0), 0.0)
        base = conf * ovl * (1.0 - amb)
        near = jnp.clip(dist / self.bearing_near, self.bearing_floor, 1.0)
        return jnp.stack([base, base * near, base], axis=-1)


@struct.dataclass
class GuardConfig:
    """Guard parameters; a pytree, so thresholds [3] | [B, 3] and mode () | [B] are data."""

    thresholds: jax.Array | tuple = PAPER_THRESHOLDS  # (r_pose, r_bearing, r_distance)
    mode: jax.Array | int = GATE_JOINT  # GATE_JOINT / GATE_NONE / GATE_PER_COMPONENT
    fail_open_after: int = struct.field(pytree_node=False, default=30)


DEFAULT_GUARD = GuardConfig()


@struct.dataclass
class GuardState:
    """vetoes: [B] int32 consecutive vetoed route-state updates (promotions and relocalisation
    jumps); failed_open: [B] bool."""

    vetoes: jax.Array
    failed_open: jax.Array


@struct.dataclass
class GuardDecision:
    """Authorisation of each operation this decision, all [B] bool (reason [B] int32)."""

    trusted: jax.Array  # [B, 3] component >= threshold
    promotion: jax.Array  # route-state update (anchor promotion, relocalisation jump)
    hint: jax.Array  # D1 structured hint
    override: jax.Array  # D2 hint-action override
    force_stop: jax.Array  # D3 forced stop
    stop_veto: jax.Array  # D3 stop veto
    failed_open: jax.Array
    reason: jax.Array  # GuardReason


def init_guard(batch: int) -> GuardState:
    """A guard with no vetoes for `batch` rows (start of a Return leg)."""
    return GuardState(vetoes=jnp.zeros((batch,), jnp.int32), failed_open=jnp.zeros((batch,), bool))


def all_trusted(batch: int) -> GuardDecision:
    """Every operation authorised (oracle rows)."""
    t = jnp.ones((batch,), bool)
    return GuardDecision(
        trusted=jnp.ones((batch, 3), bool), promotion=t, hint=t, override=t, force_stop=t,
        stop_veto=t, failed_open=jnp.zeros((batch,), bool),
        reason=jnp.full((batch,), GuardReason.NO_GATE, jnp.int32),
    )  # fmt: skip


def decide(reliability: jax.Array, state: GuardState, config: GuardConfig) -> GuardDecision:
    """Guard decision from reliabilities [B, 3] (r_pose, r_bearing, r_distance)."""
    r = jnp.asarray(reliability, jnp.float32)
    if r.ndim != 2 or r.shape[-1] != 3:
        raise ValueError(f"reliability must be [B, 3], got shape {r.shape}")
    b = r.shape[0]
    thr = jnp.broadcast_to(jnp.asarray(config.thresholds, jnp.float32), (b, 3))
    mode = jnp.broadcast_to(jnp.asarray(config.mode, jnp.int32), (b,))
    trusted = r >= thr
    joint = jnp.all(trusted, axis=-1)
    off = (mode == GATE_NONE) | state.failed_open
    per = mode == GATE_PER_COMPONENT

    def gate(component: int) -> jax.Array:
        return off | jnp.where(per, trusted[:, component], joint)

    first_bad = jnp.argmin(trusted, axis=-1)  # first False (0 if all True, masked below)
    blocked = jnp.asarray(
        [GuardReason.BLOCKED_POSE, GuardReason.BLOCKED_BEARING, GuardReason.BLOCKED_DISTANCE]
    )[first_bad]
    reason = jnp.select(
        [state.failed_open, mode == GATE_NONE, per, joint],
        [GuardReason.FAILED_OPEN, GuardReason.NO_GATE, GuardReason.PER_COMPONENT,
         GuardReason.TRUSTED],
        blocked,
    ).astype(jnp.int32)  # fmt: skip
    return GuardDecision(
        trusted=trusted,
        promotion=gate(POSE),
        hint=gate(BEARING),
        override=gate(BEARING),
        force_stop=gate(DISTANCE),
        stop_veto=gate(DISTANCE),
        failed_open=state.failed_open,
        reason=reason,
    )


def belief_guard(
    belief_ok: jax.Array,
    reliability: jax.Array,
    config: GuardConfig = DEFAULT_GUARD,
    override_needs_pose: bool = True,
) -> GuardDecision:
    """Guard of rows whose route estimate comes from the route belief
    (rtnav.tracking.belief_tracker).

    belief_ok [B] bool: the belief's own reliability gate (belief_readout.gate: one mode, mass
    agreeing with it, low entropy, recently registered). It authorises the hint, the forced
    stop and the stop veto in GATE_JOINT and GATE_PER_COMPONENT modes (which anchor the robot
    is at is one signal, not three); GATE_NONE rows are authorised throughout. The override
    also needs (override_needs_pose, rtnav.tracking.belief_config.BeliefConfig) the decision's pose
    reliability [B, 3][:, 0] to clear the row's pose threshold:
    it replaces the policy's action by one read off the mode's continuous pose alone, and a
    confident anchor index can sit on a wrong offset (a degenerate stretch the registrations
    cannot pin down). Otherwise the calibrated reliabilities temper the evidence
    (route_belief.temperature_from_reliability) and fill `trusted` for the logs. The belief
    has no promotion requests to veto, so it never fails open.
    """
    r = jnp.asarray(reliability, jnp.float32)
    ok = jnp.asarray(belief_ok, bool)
    if r.ndim != 2 or r.shape[-1] != 3 or ok.shape != r.shape[:1]:
        raise ValueError(
            f"belief_guard needs belief_ok [B] and reliability [B, 3], got {ok.shape}, {r.shape}"
        )
    b = r.shape[0]
    thr = jnp.broadcast_to(jnp.asarray(config.thresholds, jnp.float32), (b, 3))
    mode = jnp.broadcast_to(jnp.asarray(config.mode, jnp.int32), (b,))
    off = mode == GATE_NONE
    allowed = off | ok
    reason = jnp.where(
        off,
        GuardReason.NO_GATE,
        jnp.where(ok, GuardReason.BELIEF_TRUSTED, GuardReason.BELIEF_BLOCKED),
    ).astype(jnp.int32)
    trusted = r >= thr
    override = off | (ok & trusted[:, POSE]) if override_needs_pose else allowed
    return GuardDecision(
        trusted=trusted, promotion=allowed, hint=allowed, override=override,
        force_stop=allowed, stop_veto=allowed, failed_open=jnp.zeros((b,), bool), reason=reason,
    )  # fmt: skip


def record_promotion(
    state: GuardState, requested: jax.Array, allowed: jax.Array, config: GuardConfig
) -> GuardState:
    """Counts a vetoed promotion request (requested & ~allowed); a permitted one resets the
    count; the guard fails open once the count reaches `fail_open_after`."""
    requested = jnp.asarray(requested, bool)
    allowed = jnp.asarray(allowed, bool)
    vetoed = requested & ~allowed
    vetoes = jnp.where(vetoed, state.vetoes + 1, jnp.where(requested, 0, state.vetoes))
    return GuardState(
        vetoes=vetoes.astype(jnp.int32),
        failed_open=state.failed_open | (vetoes >= config.fail_open_after),
    )


__all__ = [
    "BEARING",
    "BEARING_BAD_DEG",
    "DISTANCE_BAD_M",
    "COMPONENTS",
    "DEFAULT_GUARD",
    "DISTANCE",
    "GATE_JOINT",
    "GATE_NONE",
    "GATE_PER_COMPONENT",
    "PAPER_RELOC_CONFIDENCE",
    "PAPER_THRESHOLDS",
    "POSE",
    "GuardConfig",
    "GuardDecision",
    "GuardReason",
    "GuardState",
    "HeuristicReliability",
    "ReliabilityModel",
    "all_trusted",
    "belief_guard",
    "column",
    "decide",
    "init_guard",
    "record_promotion",
]
