"""The belief tracker's decision feature vector, in the paper tracker's schema.

The reliability model (trained on the paper tracker's decisions) scores a feature vector named
by tracker_features.decision_names. The belief tracker fills the same columns from its own
evidence: "cur" is the belief's mode anchor and "next" the anchor after it (mode - 1), both
from this decision's window registration; the pair rules (closure, rebuild, which side
localises) are the paper's (tracker_rules.closure); the innovation compares the localisation
with the mode hypothesis' predicted pose. Columns of paper-only machinery the belief does not
have are set to their resting values: no pending localisation (0) and no promotion votes (0).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from rtnav.kernels import pose2d
from rtnav.memory import route_memory
from rtnav.memory.route_memory import RouteMemory
from rtnav.tracking import candidates as cand
from rtnav.tracking import feature_windows
from rtnav.tracking import rules as tracker_rules
from rtnav.tracking.tracker_config import TrackerConfig
from rtnav.tracking.tracker_features import decision_vector


@struct.dataclass
class PairEvidence:
    """The mode pair's registration evidence, all [B] fields (h, n, used: Candidates [B])."""

    h: cand.Candidates
    n: cand.Candidates
    used: cand.Candidates
    closure: tracker_rules.Closure
    innovation: jax.Array  # [B, 3] localisation in the mode hypothesis' predicted robot frame
    consistent: jax.Array  # bool: localisation within the consistency bounds of the prediction
    window_values: jax.Array  # [B, len(WINDOW_KEYS)] this decision's temporal-window inputs


def _at(c: cand.Candidates, anchor: jax.Array) -> cand.Candidates:
    """The candidate of anchor [B] in the window c [B, W] (an empty one where it is absent)."""
    hit = (c.index == anchor[:, None]) & c.valid
    found = jnp.any(hit, axis=1)
    got = cand.select(c, jnp.argmax(hit, axis=1))
    none = cand.select(cand.empty(*c.index.shape), jnp.zeros_like(anchor))
    return cand.pick(found, got, none)


def pair_evidence(
    c: cand.Candidates,
    memory: RouteMemory,
    mode: jax.Array,
    mode_robot: jax.Array,
    geo: dict,
    config: TrackerConfig,
) -> PairEvidence:
    """Evidence of the mode pair: c the window's Candidates [B, W]; mode [B] int32;
    mode_robot [B, 3] the mode hypothesis' predicted robot pose (odometry frame); geo: its
    route_estimate.geometry (target distance for the windows)."""
    h = _at(c, mode)
    n = _at(c, jnp.where(mode > 0, mode - 1, -1))
    h_pose = route_memory.take(memory.pose, mode)
    n_pose = route_memory.take(memory.pose, jnp.maximum(mode - 1, 0))
    clo = tracker_rules.closure(h, n, pose2d.compose(pose2d.invert(h_pose), n_pose), config)
    measured = jnp.where(clo.use_n[:, None], clo.pose_n, clo.pose_h)
    src = jnp.where(clo.use_n[:, None], n_pose, h_pose)
    robot = pose2d.compose(src, pose2d.invert(measured))
    innovation = jnp.where(clo.ok[:, None], pose2d.compose(pose2d.invert(mode_robot), robot), 0.0)
    consistent = clo.ok & tracker_rules.within(
        innovation, config.consistency_translation, config.consistency_rotation_deg
    )
    used = cand.pick(clo.use_n, n, h)
    values = jnp.stack(
        [
            jnp.where(clo.ok, used.confidence, 0.0), used.overlap, used.median, used.ratio,
            geo["distance"], jnp.hypot(innovation[:, 0], innovation[:, 1]),
        ],
        axis=-1,
    )  # fmt: skip
    return PairEvidence(
        h=h, n=n, used=used, closure=clo, innovation=innovation, consistent=consistent,
        window_values=values,
    )  # fmt: skip


def decision_features(
    ev: PairEvidence,
    geo: dict,
    mode: jax.Array,
    recovering: jax.Array,
    in_recovery: jax.Array,
    fail_streak: jax.Array,
    windows: feature_windows.FeatureWindows,
    config: TrackerConfig,
) -> jax.Array:
    """[B, len(decision_names(config))]: the paper schema's columns from the belief's evidence.

    geo: route_estimate.geometry of the mode hypothesis; mode [B]; recovering, in_recovery
    [B] bool; fail_streak [B] int; windows: the feature windows with this decision pushed.
    """
    h, n, used, clo = ev.h, ev.n, ev.used, ev.closure
    amb = jnp.where(used.multimodal, config.ambiguous_factor, 1.0)
    zero = jnp.zeros_like(used.confidence)
    cols = {
        "reloc_confidence": jnp.where(clo.ok, used.confidence * amb, 0.0),
        "used_confidence": used.confidence, "used_overlap": used.overlap,
        "used_multimodal": used.multimodal, "used_ratio": used.ratio, "used_is_next": clo.use_n,
        "target_distance": geo["distance"], "target_abs_bearing": jnp.abs(geo["bearing"]),
        "home_distance": geo["home_distance"], "closure_dt": clo.dt,
        "closure_dbearing": clo.dbearing, "closure_failed": clo.failed,
        "rebuilt_cur": clo.rebuilt_h, "rebuilt_next": clo.rebuilt_n,
        "innovation_t": jnp.hypot(ev.innovation[:, 0], ev.innovation[:, 1]),
        "innovation_r": jnp.abs(ev.innovation[:, 2]), "consistent": ev.consistent,
        "pending": zero, "localised": clo.ok, "recovering": recovering,
        "recovery_call": in_recovery, "fail_streak": fail_streak, "votes_recent": zero,
        "votes_long": zero,
        "self_similar": h.multimodal | h.weak | n.multimodal | n.weak, "has_next": mode > 0,
        "anchors_left": mode,
    }  # fmt: skip
    return decision_vector(h, n, cols, windows, config)
